"""The imitation methods an experiment can compare, behind one registry.

A method is a *view* (which :class:`~cil_torchrl.transforms.AdjustmentSetTransform` the
learner sees: ``"causal"`` = the π-backdoor sets, ``"naive"`` = every observed node) and a
*trainer* that turns the expert's steps in that view into a TensorDict policy. Every method is
trained on the same expert buffer and evaluated by the same interventional rollouts.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from cil_torchrl.policies import (
    DISTRIBUTIONS,
    IMITATORS,
    UniformRandomPolicy,
    fit_bc,
    fit_gan,
    fit_sequence_bc,
    make_bc_actor,
    make_gan_actor,
    make_gan_discriminator,
    make_sequence_actor,
)

__all__ = ["Method", "TrainContext", "TrainSettings", "TrainedPolicy", "METHODS", "get_method"]

View = Literal["causal", "naive"]


@dataclasses.dataclass
class TrainedPolicy:
    """A fitted imitator and what its training did.

    Attributes:
        policy: TensorDict policy reading the view's ``"observation"`` keys, writing ``"action"``.
        history: per-epoch (or per-iteration) training curves, name -> values.
        budget: the training budget actually used (epochs, frames, ...), for the results file.

    Examples:
        >>> import torch
        >>> trained = TrainedPolicy(torch.nn.Identity(), {"train": [0.7, 0.5]}, {"epochs": 2})
        >>> trained.history["train"][-1], trained.budget
        (0.5, {'epochs': 2})
    """

    policy: torch.nn.Module
    history: dict[str, list[float]]
    budget: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class TrainContext:
    """What a trainer may use besides the expert's steps.

    Attributes:
        view: the method's :class:`~cil_torchrl.transforms.AdjustmentSetTransform`.
        action: the env's action variable.
        horizon: decisions per episode.
        make_env: builds a fresh ``TransformedEnv`` in the view (on-policy methods only; the
            offline ones never pay for building simulators).
        episodes: the expert's raw episodes, rewards included (``robust-bc`` needs them).
        reward_range: every step reward's known range (``robust-bc``'s assumption R).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.pipeline import collect_episodes, learner_steps
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> env = HighwayEnv(horizon=3, batch_size=[8], backend="torch", seed=0)
        >>> view = AdjustmentSetTransform.naive(env)
        >>> expert = collect_episodes(env, env.expert_policy(), 16, progress=False)
        >>> context = TrainContext(
        ...     view, env.action, env.horizon, lambda: TransformedEnv(env, view.clone())
        ... )
        >>> settings = TrainSettings(epochs=2, progress=False)
        >>> trained = get_method("naive-bc").train(
        ...     context, learner_steps(view, expert), settings, 0
        ... )
        >>> trained.budget["epochs"], sorted(trained.history)
        (2, ['train', 'val'])
    """

    view: Any
    action: Any
    horizon: int
    make_env: Callable[[], EnvBase]
    episodes: TensorDictBase | None = None
    reward_range: tuple[float, float] | None = None


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    """What the trainers read: the one place their defaults live.

    :class:`~cil_torchrl.pipeline.ExperimentConfig` takes its training defaults from here.

    Attributes:
        epochs, batch_size, lr, patience: BC optimisation (Adam; early stopping on held-out
            expert steps); ``batch_size`` counts steps.
        hidden: BC hidden widths (a sequence imitator: ``hidden[0]`` is the recurrent width).
        shared: one BC network with a step embedding (``True``) or one head per step.
        imitator: the BC network (:data:`~cil_torchrl.policies.IMITATORS`).
        distribution: the BC actors' action distribution (``None``: categorical for discrete
            actions, Gaussian for continuous ones; ``"mixture"``: a mixture of Gaussians, see
            :func:`~cil_torchrl.policies.make_bc_actor`).
        sequence_batch_size: episodes per minibatch of a sequence imitator.
        gan_hidden, gan_epochs, gan_batch_size: the conditional GAN's (reference values).
        baseline: budget options of the TorchRL baselines (``{"frames": 20000}``).
        dagger_refit_epochs: the epochs of DAgger's refits between its first fit and its last
            (``None``: ``epochs``; see :class:`~cil_torchrl.baselines.DAggerConfig`).
        robust_gamma: the sensitivity Γ ``robust-bc`` guards against (``inf``: natural bounds).
        progress: progress bars.

    Examples:
        >>> TrainSettings().epochs, TrainSettings(epochs=3).hidden
        (100, (128, 128))
    """

    epochs: int = 100
    batch_size: int = 256
    lr: float = 1e-3
    hidden: tuple[int, ...] = (128, 128)
    shared: bool = True
    patience: int = 10
    imitator: str = "mlp"
    distribution: str | None = None
    sequence_batch_size: int = 16
    gan_hidden: int = 32
    gan_epochs: int = 60
    gan_batch_size: int = 64
    baseline: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    dagger_refit_epochs: int | None = None
    robust_gamma: float = math.inf
    progress: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))


#: trainer(context, steps, settings, seed) -> TrainedPolicy
Trainer = Callable[[TrainContext, TensorDictBase, TrainSettings, int], TrainedPolicy]


@dataclasses.dataclass(frozen=True)
class Method:
    """One entry of :data:`METHODS`.

    Attributes:
        name: command-line name (``causal-bc``, ``naive-bc``, ...).
        view: ``"causal"`` or ``"naive"``.
        train: the trainer (see :data:`Trainer`).
        description: one line for ``--help`` and reports.
        single_step_only: only meaningful for one-decision envs (the conditional GAN).
        imitators: the networks it can fit (``settings["imitator"]``;
            :data:`~cil_torchrl.policies.IMITATORS` for BC, the MLP only otherwise).
        distributions: the action distributions its actor can take (``settings.distribution``
            other than ``None``; none: the method's own).
        own_actor: it trains an actor of its own design and budget (the GAIL family, PPO), so
            the BC imitators' ``distribution`` is not its to take: a run that sets one still
            trains it, with its own.

    Examples:
        >>> method = get_method("causal-bc")
        >>> method.view, method.single_step_only, "gru" in method.imitators
        ('causal', False, True)
    """

    name: str
    view: View
    train: Trainer
    description: str
    single_step_only: bool = False
    imitators: tuple[str, ...] = ("mlp",)
    distributions: tuple[str, ...] = ()
    own_actor: bool = False


def _train_bc(context: TrainContext, steps, settings: TrainSettings, seed) -> TrainedPolicy:
    if settings.imitator != "mlp":  # a sequence imitator on whole episodes of the step view
        return _train_sequence_bc(context, steps, settings, seed)
    actor = make_bc_actor(
        context.view.observation_size,
        context.action,
        context.horizon,
        shared=settings.shared,
        hidden=settings.hidden,
        distribution=settings.distribution,
        keys=context.view.keys,
        # the views come from a verified imitable result: empty sets are valid ones
        allow_empty_view=True,
    )
    fit = fit_bc(
        actor,
        steps,
        seed=seed,
        keys=context.view.keys,
        **_fit_options(settings, settings.batch_size),
    )
    return TrainedPolicy(
        actor, fit.history, {"epochs": fit.epochs, "best_epoch": fit.best_epoch, "imitator": "mlp"}
    )


def _fit_options(settings: TrainSettings, batch_size: int) -> dict:
    """The optimisation settings both BC trainers read; ``batch_size`` counts steps for the MLP,
    episodes for a sequence model."""
    return {
        "epochs": settings.epochs,
        "batch_size": batch_size,
        "lr": settings.lr,
        "patience": settings.patience,
        "progress": settings.progress,
    }


def _train_sequence_bc(
    context: TrainContext, episodes, settings: TrainSettings, seed
) -> TrainedPolicy:
    """The first hidden width is the recurrent state's, the others the head's."""
    cell, hidden = settings.imitator, settings.hidden
    actor = make_sequence_actor(
        context.view.observation_size,
        context.action,
        context.horizon,
        cell=cell,
        recurrent_size=hidden[0],
        hidden=hidden[1:],
        distribution=settings.distribution,
        keys=context.view.keys,
    )
    fit = fit_sequence_bc(
        actor,
        episodes,
        seed=seed,
        keys=context.view.keys,
        **_fit_options(settings, settings.sequence_batch_size),
    )
    return TrainedPolicy(
        actor, fit.history, {"epochs": fit.epochs, "best_epoch": fit.best_epoch, "imitator": cell}
    )


def _train_gan(context: TrainContext, steps, settings: TrainSettings, seed) -> TrainedPolicy:
    hidden = settings.gan_hidden
    size, keys = context.view.observation_size, context.view.keys
    actor = make_gan_actor(size, context.action, hidden=hidden, keys=keys)
    discriminator = make_gan_discriminator(size, context.action, hidden=hidden, keys=keys)
    fit = fit_gan(
        actor,
        discriminator,
        steps,
        epochs=settings.gan_epochs,
        batch_size=settings.gan_batch_size,
        seed=seed,
        progress=settings.progress,
        keys=keys,
    )
    return TrainedPolicy(actor, fit.history, {"epochs": fit.epochs, "best_epoch": fit.best_epoch})


def _train_random(context: TrainContext, steps, settings: TrainSettings, seed) -> TrainedPolicy:
    """No training: the uniformly random policy (the normalised score's floor)."""
    return TrainedPolicy(UniformRandomPolicy(context.action), {}, {"epochs": 0})


#: the :class:`TrainSettings` a BC-fitting baseline takes (``BaselineMethod.bc_settings``)
_BC_SETTINGS = ("epochs", "batch_size", "lr", "patience", "hidden", "shared", "distribution")


def _baseline_options(baseline, settings: TrainSettings, seed: int) -> dict[str, Any]:
    """The options a :class:`~cil_torchrl.baselines.BaselineMethod` trains with."""
    options: dict[str, Any] = {"seed": seed}
    if baseline.bc_settings:  # DAgger fits BC: the same settings as the BC methods
        options.update(
            {name: getattr(settings, name) for name in _BC_SETTINGS},
            refit_epochs=settings.dagger_refit_epochs,
        )
    options.update(settings.baseline)
    return options


def check_baseline_options(methods: Sequence[str], settings: TrainSettings) -> None:
    """Builds the budget of every baseline among ``methods`` from ``settings``, so that a bad
    budget (an unknown option, ``frames`` below ``frames_per_batch``, ...) fails before any
    data is collected or any folder written.

    Examples:
        >>> settings = TrainSettings(baseline={"frames": 500})
        >>> check_baseline_options(["causal-bc"], settings)  # no baseline: nothing to check
        >>> check_baseline_options(["causal-bc", "causal-dagger"], settings)
        Traceback (most recent call last):
        ...
        ValueError: causal-dagger: frames (500) must be >= frames_per_batch (1000)
    """
    from cil_torchrl.baselines import BASELINE_METHODS

    for name in methods:
        baseline = BASELINE_METHODS.get(name)
        if baseline is not None:
            try:
                baseline.check(**_baseline_options(baseline, settings, seed=0))
            except ValueError as error:
                raise ValueError(f"{name}: {error}") from None


def _baseline_trainer(baseline) -> Trainer:
    """Adapts a :class:`~cil_torchrl.baselines.BaselineMethod` (on-policy, in the view env)."""

    def train(context: TrainContext, steps, settings: TrainSettings, seed) -> TrainedPolicy:
        env = context.make_env()
        result = baseline.fit(
            env,
            steps if baseline.uses_expert else None,
            progress=settings.progress,
            **_baseline_options(baseline, settings, seed),
        )
        env.close()
        history = {str(k): v.tolist() for k, v in result.history.items() if v.dim() == 1}
        return TrainedPolicy(result.policy, history, dict(result.budget))

    return train


def _registry() -> dict[str, Method]:
    from cil_torchrl.baselines import BASELINE_METHODS
    from cil_torchrl.pipeline.robust import train_robust

    methods = [
        Method(
            "causal-bc",
            "causal",
            _train_bc,
            "behavioural cloning of P(x_t | z_t) on the π-backdoor sets",
            imitators=IMITATORS,
            distributions=DISTRIBUTIONS,
        ),
        Method(
            "naive-bc",
            "naive",
            _train_bc,
            "behavioural cloning on every observed node",
            imitators=IMITATORS,
            distributions=DISTRIBUTIONS,
        ),
        Method(
            "causal-gan", "causal", _train_gan, "conditional GAN for P(x | z) (paper §3.1)", True
        ),
        Method("naive-gan", "naive", _train_gan, "conditional GAN on every observed node", True),
        Method(
            "robust-bc",
            "naive",
            train_robust,
            "the tabular policy with the best worst case over what the data allow, with its "
            "certificate (docs/bounds.md)",
        ),
        Method(
            "random",
            "naive",  # it reads nothing: the view only decides which env it is evaluated in
            _train_random,
            "uniformly random actions, the floor of the benchmark's normalised score",
            # it fits nothing, so the BC network settings of a run apply to it trivially
            imitators=IMITATORS,
            distributions=DISTRIBUTIONS,
        ),
        *(
            Method(
                b.name,
                b.view,
                _baseline_trainer(b),
                b.description,
                # DAgger fits BC's actor; the others train their own
                distributions=DISTRIBUTIONS if b.bc_settings else (),
                own_actor=not b.bc_settings,
            )
            for b in BASELINE_METHODS.values()
        ),
    ]
    return {m.name: m for m in methods}


#: name -> :class:`Method`
METHODS: dict[str, Method] = _registry()


def get_method(name: str) -> Method:
    """The registered method called ``name`` (a clear error listing the choices otherwise)."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(METHODS)}")
    return METHODS[name]
