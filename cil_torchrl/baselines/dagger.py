"""DAgger (Ross, Gordon & Bagnell 2011) in a learner's view, with the BC actor and fit of BC.

Dataset Aggregation asks the expert to label the states the *learner* visits. Here the expert
is the env itself: every :class:`~cil_torchrl.envs.ConfoundedEnv` publishes
``"expert_action"``, the expert's decision at the current state, computed inside the SCM from
latents (the brake light, the fog) that no view ever shows the learner. :func:`train_dagger`:

1. fits BC (:func:`~cil_torchrl.policies.make_bc_actor`, :func:`~cil_torchrl.policies.fit_bc`,
   the causal-bc / naive-bc imitator) on the expert's own steps: the paper's first iteration,
   collected with ``β_1 = 1``;
2. for each further iteration ``i = 2, 3, ...``, collects ``frames_per_batch`` steps with a
   TorchRL :class:`~torchrl.collectors.Collector` running the mixture
   ``π_i = β_i π* + (1 - β_i) π̂_i`` (per step: the expert's action with probability ``β_i``,
   else a sample of the current learner), ``β_i = p^(i-1)`` with ``p = beta_decay``; the
   default ``p = 0`` is the paper's parameter-free ``β_i = 1[i = 1]`` (the learner alone rolls
   in after the expert's data);
3. labels every visited step with the ``"expert_action"`` of that step, appends it to all
   earlier data, and refits the same actor on the aggregate (warm-started from the previous
   iterate; the fit holds out 10 % and keeps its best validation epoch, as BC's does; the refits
   before the last take ``refit_epochs`` when it is set).

The result's policy is the last iterate, which samples like BC's.

**What it should do** (derived in ``docs/dagger.md``). Write ``O_t`` for the view (causal:
``Z_t``; naive: every observed node) and ``H_t`` for what the expert reads that the view lacks.
Refitting on the aggregate is follow-the-leader on the labelled states, so a fixed point
``π∞`` of the iteration (a perfect fit, the iterates converged) satisfies

``π∞(x | o) = Σ_h P_{π∞}(H_t = h | O_t = o) π*(x | o, h)``,

the expert's rule averaged over the hidden cue's posterior given the view *under the learner's
own roll-in*, where BC fits the same average under the expert's roll-in ``P_{π*}(h | o)``.

(a) No confounding (the expert reads only ``O_t``): the average is the expert's own rule at
    every state the learner reaches, so DAgger matches the expert there, including states the
    expert's data never visits (it fixes covariate shift).
(b) Confounding in the naive view: the label still depends on ``H_t``, and the fitted policy is
    still a function of ``O_t``, so DAgger converges to the posterior-averaged rule above. When
    ``H_t`` is drawn afresh each step, independent of the past (the confounded highway's
    exogenous brake light, the toy collider), ``P_π(h | o)`` does not depend on the roll-in
    ``π``: DAgger's fixed point *is* naive BC's policy ``P_{π*}(x | o)``, bias and all;
    interaction buys nothing against confounding.
(c) In the causal view ``O_t = Z_t`` is a π-backdoor set; with the same per-step cue,
    ``P_π(h | z)`` is again roll-in free, so DAgger converges to causal BC's ``P(x | z)``, which
    recovers the expert's return.

References:
    * S. Ross, G. J. Gordon and J. A. Bagnell. "A Reduction of Imitation Learning and Structured
      Prediction to No-Regret Online Learning". Proceedings of the 14th International
      Conference on Artificial Intelligence and Statistics (AISTATS), 2011.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor
from tqdm.auto import tqdm

from cil_torchrl.baselines.common import (
    BaselineResult,
    LearnerView,
    TrainingBudget,
    completed_episode_returns,
    validate_expert_steps,
)
from cil_torchrl.policies import fit_bc, make_bc_actor
from cil_torchrl.variables import Variable

__all__ = ["DAggerConfig", "BetaMixture", "train_dagger", "EXPERT_ACTION_KEY"]

#: the key under which a :class:`~cil_torchrl.envs.ConfoundedEnv` publishes the expert's decision
EXPERT_ACTION_KEY = "expert_action"


@dataclasses.dataclass(frozen=True)
class DAggerConfig(TrainingBudget):
    """The budget and hyper-parameters of a DAgger run (all recorded in the result).

    The BC fields default to :class:`~cil_torchrl.pipeline.TrainSettings`' (causal-bc's and
    naive-bc's), so iteration 1 is the BC methods' fit.

    Args:
        frames: learner env steps collected over all iterations after the first.
        frames_per_batch: env steps per iteration (rounded up to a multiple of the env's batch
            size by the collector); GAIL's default, so one ``--frames`` suits both.
        beta_decay: ``p`` of ``β_i = p^(i-1)``; ``0`` (default) is ``β_1 = 1``, then ``0``.
        epochs, batch_size, lr, patience: each fit's :func:`~cil_torchrl.policies.fit_bc`
            options.
        refit_epochs: the epoch budget of the refits between the first fit and the last
            (warm-started, so each only absorbs one iteration's new steps); ``None`` (default):
            ``epochs`` for every refit. The first fit (BC on the expert's steps) and the last
            refit, whose iterate is the result, always take ``epochs``. A protocol that fits to
            the end (``patience == epochs``) would otherwise pay ``iterations + 1`` full fits.
        hidden: the BC network's hidden widths.
        shared: one BC network with a step embedding (``True``) or one head per step.
        distribution: the BC actor's action distribution (``None``: the action's default).
        seed: seeds the networks, the env, the mixture's coins and every fit.

    Examples:
        >>> from cil_torchrl.baselines import DAggerConfig
        >>> config = DAggerConfig(frames=2000, frames_per_batch=500, beta_decay=0.5)
        >>> config.iterations, config.betas
        (4, (0.5, 0.25, 0.125, 0.0625))
        >>> DAggerConfig(frames=2000, frames_per_batch=500, refit_epochs=5).refit_budgets
        (5, 5, 5, 100)
    """

    frames: int = 5_000
    frames_per_batch: int = 1_000
    beta_decay: float = 0.0
    epochs: int = 100
    batch_size: int = 256
    lr: float = 1e-3
    patience: int | None = 10
    refit_epochs: int | None = None
    hidden: tuple[int, ...] = (128, 128)
    shared: bool = True
    distribution: str | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))
        positive = ("frames", "frames_per_batch", "epochs", "batch_size")
        if self.refit_epochs is not None:
            positive = (*positive, "refit_epochs")
        self._check_budget(positive if self.patience is None else (*positive, "patience"))
        if not 0.0 <= self.beta_decay <= 1.0:  # `not` also catches NaN
            raise ValueError(f"beta_decay must lie in [0, 1], got {self.beta_decay!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr!r}")
        if not self.hidden or any(
            isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden
        ):
            raise ValueError(f"hidden must be integers >= 1, got {self.hidden!r}")

    @property
    def betas(self) -> tuple[float, ...]:
        """``β_i`` of the roll-in iterations ``i = 2, ..., iterations + 1`` (:attr:`iterations`
        counts the roll-ins after the expert's data)."""
        return tuple(self.beta_decay ** (i - 1) for i in range(2, self.iterations + 2))

    @property
    def refit_budgets(self) -> tuple[int, ...]:
        """The epoch budget of each roll-in iteration's refit: :attr:`refit_epochs` (or
        :attr:`epochs`), the last refit :attr:`epochs`."""
        between = self.epochs if self.refit_epochs is None else self.refit_epochs
        return (*[between] * (self.iterations - 1), self.epochs)


class BetaMixture(TensorDictModuleBase):
    """The roll-in policy ``β π* + (1 - β) π̂``: per step, the env's ``"expert_action"`` with
    probability ``β``, else the learner's action.

    Args:
        actor: the learner, writing ``"action"``.
        generator: the coins' random stream.
        beta: the expert's share (set :attr:`beta` between collections).
        action_key: where the learner writes its action (the view's ``keys.action``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> learner = TensorDictModule(lambda obs: obs.long() * 0, ["observation"], ["action"])
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.ones(1000),
        ...         "expert_action": torch.ones(1000, dtype=torch.long),
        ...     },
        ...     [1000],
        ... )
        >>> mix = BetaMixture(learner, torch.Generator().manual_seed(0), beta=0.25)
        >>> 0.2 < mix(td)["action"].float().mean().item() < 0.3  # about a quarter expert
        True
        >>> mix.beta = 0.0
        >>> mix(td)["action"].sum().item()  # the learner alone
        0
    """

    def __init__(
        self,
        actor: TensorDictModuleBase,
        generator: torch.Generator,
        beta: float = 0.0,
        *,
        action_key: str = "action",
    ) -> None:
        super().__init__()
        self.actor = actor
        self.generator = generator
        self.beta = beta
        self.action_key = action_key
        self.in_keys = [*actor.in_keys, EXPERT_ACTION_KEY]
        self.out_keys = list(actor.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.actor(tensordict)
        if self.beta <= 0:
            return tensordict
        learner = tensordict.get(self.action_key)
        coin = torch.rand(tensordict.batch_size, generator=self.generator) < self.beta
        coin = coin.to(learner.device).reshape(*coin.shape, *[1] * (learner.ndim - coin.ndim))
        expert = tensordict.get(EXPERT_ACTION_KEY)
        tensordict.set(self.action_key, torch.where(coin, expert, learner))
        return tensordict


def _action_variable(env: EnvBase) -> Variable:
    """The action :class:`~cil_torchrl.variables.Variable` of the view's base env, which must
    publish ``"expert_action"``."""
    base = getattr(env, "base_env", env)
    action = getattr(base, "action", None)
    if not isinstance(action, Variable) or EXPERT_ACTION_KEY not in env.observation_spec:
        raise ValueError(
            f"DAgger queries the env's {EXPERT_ACTION_KEY!r} at the learner's states: pass a "
            "TransformedEnv over a ConfoundedEnv (which publishes it), got "
            f"{type(base).__name__}"
        )
    return action


def _labelled(batch: TensorDictBase, view: LearnerView) -> TensorDict:
    """The collected steps ``[N, T]`` in the view, flat, each labelled with the expert's action
    at that step."""
    keys = view.keys
    flat = batch.reshape(-1)
    steps = flat.select(keys.observation, keys.mask, keys.step).clone()
    steps.set(keys.action, flat.get(EXPERT_ACTION_KEY).clone())
    return steps


def train_dagger(
    env: EnvBase,
    expert_steps: TensorDictBase,
    *,
    name: str = "dagger",
    progress: bool | str = True,
    **config,
) -> BaselineResult:
    """DAgger in the learner's view ``env``: BC, then roll-ins labelled by the env's expert.

    Args:
        env: the learner's view (a batched ``TransformedEnv`` over a
            :class:`~cil_torchrl.envs.ConfoundedEnv`): the π-backdoor
            ``AdjustmentSetTransform`` for causal DAgger, ``AdjustmentSetTransform.naive`` for
            naive DAgger.
        expert_steps: flat valid expert steps ``[N]`` in the same view (see
            :func:`~cil_torchrl.baselines.expert_steps_from_episodes`).
        name: the method's name recorded in the result (``"causal-dagger"``, ``"naive-dagger"``).
        progress: show a progress bar over the iterations (a string is used as its label).
        **config: fields of :class:`DAggerConfig`.

    Returns:
        A :class:`~cil_torchrl.baselines.BaselineResult` whose policy is the last iterate (a BC
        ``ProbabilisticActor``) and whose history ``[iterations + 1]`` (row 0: the BC fit on
        the expert's steps) holds ``frames`` (learner steps so far), ``beta`` (1 in row 0),
        ``steps`` (the aggregate's size), ``fit_epochs``, ``val`` (the fit's best validation loss),
        ``agreement`` (discrete actions: share of the iteration's visited steps whose executed
        action equals the expert's label; NaN in row 0 and for continuous actions) and
        ``episode_return`` (mean latent return of the roll-in episodes completed in the
        iteration; NaN if none). ``budget`` is the config
        plus ``iterations``, ``expert_steps`` and ``aggregate_steps``.

    Raises:
        ValueError: an env without a learner's view or without ``"expert_action"``, expert
            steps that do not match the view, or a bad option.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.baselines import expert_steps_from_episodes, train_dagger
        >>> from cil_torchrl.pipeline import collect_episodes
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> base = HighwayEnv(horizon=4, batch_size=[4], backend="torch", seed=0)
        >>> env = TransformedEnv(base, AdjustmentSetTransform.naive(base))
        >>> expert = collect_episodes(env, base.expert_policy(), 8, progress=False)
        >>> options = dict(frames=32, frames_per_batch=16, epochs=2, hidden=(16,))
        >>> result = train_dagger(
        ...     env, expert_steps_from_episodes(expert), progress=False, **options
        ... )
        >>> result.history["frames"].tolist(), result.budget["aggregate_steps"]
        ([0.0, 16.0, 32.0], 64)
    """
    settings = DAggerConfig.from_options(config)
    view = LearnerView.of(env)
    action = _action_variable(env)
    validate_expert_steps(expert_steps, view)
    fit_options = {
        "epochs": settings.epochs,
        "batch_size": settings.batch_size,
        "lr": settings.lr,
        "patience": settings.patience,
        "progress": False,
        "keys": view.keys,
    }
    data = expert_steps.select(*view.keys.step_keys).clone()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(settings.seed)
        actor = make_bc_actor(
            view.features,
            action,
            view.horizon,
            shared=settings.shared,
            hidden=settings.hidden,
            distribution=settings.distribution,
            keys=view.keys,
            allow_empty_view=True,  # as the BC methods: an empty valid set is a valid view
        )
        fit = fit_bc(actor, data, seed=settings.seed, **fit_options)
        history = [_record(0, 1.0, data, fit, math.nan, math.nan)]  # β_1 = 1
        coins = torch.Generator().manual_seed(settings.seed + 1)
        mixture = BetaMixture(actor, coins, action_key=view.keys.action)
        history += _aggregate(
            env, view, actor, mixture, data, settings, fit_options, progress, name
        )
    history_td = torch.stack(history)
    budget = dataclasses.asdict(settings) | {
        "iterations": settings.iterations,
        "expert_steps": expert_steps.shape[0],
        "aggregate_steps": int(history_td["steps"][-1]),
    }
    return BaselineResult(name, actor, history_td, budget, {})


def _record(
    frames: int, beta: float, data: TensorDictBase, fit, agreement: float, episode_return: float
) -> TensorDict:
    """One row of the history."""
    return TensorDict(
        {
            "frames": torch.tensor(float(frames)),
            "beta": torch.tensor(float(beta)),
            "steps": torch.tensor(float(data.shape[0])),
            "fit_epochs": torch.tensor(float(fit.epochs)),
            "val": torch.tensor(float(fit.best_val)),
            "agreement": torch.tensor(float(agreement)),
            "episode_return": torch.tensor(float(episode_return)),
        }
    )


def _aggregate(
    env: EnvBase,
    view: LearnerView,
    actor: ProbabilisticActor,
    mixture: BetaMixture,
    data: TensorDictBase,
    settings: DAggerConfig,
    fit_options: dict,
    progress: bool | str,
    name: str,
) -> list[TensorDict]:
    """The roll-in iterations: collect with the mixture, label, aggregate, refit (in place)."""
    betas = settings.betas
    collector = settings.collector(env, mixture)
    mixture.beta = betas[0]
    carry = torch.zeros(env.batch_size, device=env.device)
    history, frames = [], 0
    label = progress if isinstance(progress, str) else name
    try:
        with tqdm(
            total=settings.iterations, desc=label, unit="it", disable=not progress, leave=False
        ) as bar:
            for i, batch in enumerate(collector):
                frames += batch.numel()
                labelled = _labelled(batch, view)
                agreement = (
                    (batch.get(view.keys.action) == batch.get(EXPERT_ACTION_KEY)).float().mean()
                    if view.discrete
                    else math.nan
                )
                returns, carry = completed_episode_returns(
                    batch.get(("next", "reward"))[..., 0],
                    batch.get(("next", "done"))[..., 0],
                    carry,
                )
                data = torch.cat([data, labelled])
                options = fit_options | {"epochs": settings.refit_budgets[i]}
                fit = fit_bc(actor, data, seed=settings.seed + i + 1, **options)
                history.append(
                    _record(
                        frames,
                        betas[i],
                        data,
                        fit,
                        float(agreement),
                        float(returns.mean()) if returns.numel() else math.nan,
                    )
                )
                if i + 1 < len(betas):
                    mixture.beta = betas[i + 1]
                bar.update()
    finally:
        collector.shutdown(close_env=False)  # the env belongs to the caller
    return history
