"""The imitation methods an experiment can compare, behind one registry.

A method is a *view* (which :class:`~cil_torchrl.transforms.AdjustmentSetTransform` the
learner sees: ``"causal"`` = the π-backdoor sets, ``"naive"`` = every observed node) and a
*trainer* that turns the expert's steps in that view into a TensorDict policy. Every method is
trained on the same expert buffer and evaluated by the same interventional rollouts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, Literal

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from cil_torchrl.policies import (
    IMITATORS,
    fit_bc,
    fit_gan,
    fit_sequence_bc,
    make_bc_actor,
    make_gan_actor,
    make_gan_discriminator,
    make_sequence_actor,
)

__all__ = ["Method", "TrainContext", "TrainedPolicy", "METHODS", "get_method"]

View = Literal["causal", "naive"]


@dataclasses.dataclass
class TrainedPolicy:
    """A fitted imitator and what its training did.

    Attributes:
        policy: TensorDict policy reading the view's ``"observation"`` keys, writing ``"action"``.
        history: per-epoch (or per-iteration) training curves, name -> values.
        budget: the training budget actually used (epochs, frames, ...), for the results file.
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
    """

    view: Any
    action: Any
    horizon: int
    make_env: Callable[[], EnvBase]


#: trainer(context, steps, settings, seed) -> TrainedPolicy
Trainer = Callable[[TrainContext, TensorDictBase, Mapping[str, Any], int], TrainedPolicy]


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
    """

    name: str
    view: View
    train: Trainer
    description: str
    single_step_only: bool = False
    imitators: tuple[str, ...] = ("mlp",)


def _train_bc(context: TrainContext, steps, settings, seed) -> TrainedPolicy:
    imitator = settings.get("imitator", "mlp")
    hidden = tuple(settings.get("hidden", (128, 128)))
    if imitator != "mlp":  # a sequence imitator on whole episodes of the step view
        return _train_sequence_bc(context, steps, settings, seed, imitator, hidden)
    actor = make_bc_actor(
        context.view.observation_size,
        context.action,
        context.horizon,
        shared=settings.get("shared", True),
        hidden=hidden,
        keys=context.view.keys,
        allow_empty_view=True,  # the views come from a verified imitable result: empty sets are valid ones
    )
    fit = fit_bc(
        actor, steps, seed=seed, keys=context.view.keys, **_fit_options(settings, "batch_size", 256)
    )
    return TrainedPolicy(
        actor, fit.history, {"epochs": fit.epochs, "best_epoch": fit.best_epoch, "imitator": "mlp"}
    )


def _fit_options(settings, batch_key: str, batch_default: int) -> dict:
    """The optimisation settings both BC trainers read, with the fitting functions' defaults;
    ``batch_key`` names the minibatch size (steps for the MLP, episodes for a sequence model)."""
    return {
        "epochs": settings.get("epochs", 100),
        "batch_size": settings.get(batch_key, batch_default),
        "lr": settings.get("lr", 1e-3),
        "patience": settings.get("patience", 10),
        "progress": settings.get("progress", True),
    }


def _train_sequence_bc(
    context: TrainContext, episodes, settings, seed, cell: str, hidden
) -> TrainedPolicy:
    """The first hidden width is the recurrent state's, the others the head's."""
    actor = make_sequence_actor(
        context.view.observation_size,
        context.action,
        context.horizon,
        cell=cell,
        recurrent_size=hidden[0],
        hidden=hidden[1:],
        keys=context.view.keys,
    )
    fit = fit_sequence_bc(
        actor,
        episodes,
        seed=seed,
        keys=context.view.keys,
        **_fit_options(settings, "sequence_batch_size", 16),
    )
    return TrainedPolicy(
        actor, fit.history, {"epochs": fit.epochs, "best_epoch": fit.best_epoch, "imitator": cell}
    )


def _train_gan(context: TrainContext, steps, settings, seed) -> TrainedPolicy:
    hidden = settings.get("gan_hidden", 32)
    size, keys = context.view.observation_size, context.view.keys
    actor = make_gan_actor(size, context.action, hidden=hidden, keys=keys)
    discriminator = make_gan_discriminator(size, context.action, hidden=hidden, keys=keys)
    fit = fit_gan(
        actor,
        discriminator,
        steps,
        epochs=settings.get("gan_epochs", 60),
        batch_size=settings.get("gan_batch_size", 64),
        seed=seed,
        progress=settings.get("progress", True),
        keys=keys,
    )
    return TrainedPolicy(actor, fit.history, {"epochs": fit.epochs, "best_epoch": fit.best_epoch})


def _baseline_trainer(baseline) -> Trainer:
    """Adapts a :class:`~cil_torchrl.baselines.BaselineMethod` (on-policy, in the view env)."""

    def train(context: TrainContext, steps, settings, seed) -> TrainedPolicy:
        env = context.make_env()
        options = {"seed": seed, **settings.get("baseline", {})}
        result = baseline.fit(
            env,
            steps if baseline.uses_expert else None,
            progress=settings.get("progress", True),
            **options,
        )
        env.close()
        history = {str(k): v.tolist() for k, v in result.history.items() if v.dim() == 1}
        return TrainedPolicy(result.policy, history, dict(result.budget))

    return train


def _registry() -> dict[str, Method]:
    from cil_torchrl.baselines import BASELINE_METHODS

    methods = [
        Method(
            "causal-bc",
            "causal",
            _train_bc,
            "behavioural cloning of P(x_t | z_t) on the π-backdoor sets",
            imitators=IMITATORS,
        ),
        Method(
            "naive-bc",
            "naive",
            _train_bc,
            "behavioural cloning on every observed node",
            imitators=IMITATORS,
        ),
        Method(
            "causal-gan", "causal", _train_gan, "conditional GAN for P(x | z) (paper §3.1)", True
        ),
        Method("naive-gan", "naive", _train_gan, "conditional GAN on every observed node", True),
        *(
            Method(b.name, b.view, _baseline_trainer(b), b.description)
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
