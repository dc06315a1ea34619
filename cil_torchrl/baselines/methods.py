"""The registry of TorchRL baselines the experiment runner compares causal imitation against.

Each :class:`BaselineMethod` names the learner's view it trains in and the function that
trains it. ``"causal"`` is the :class:`~cil_torchrl.transforms.AdjustmentSetTransform` of the
π-backdoor ``Z`` sets; ``"naive"`` is :meth:`AdjustmentSetTransform.naive` (every observed node).

===================  =======  ==============================================================
name                 view     what it is
===================  =======  ==============================================================
``"causal-gail"``    causal   GAIL whose policy, critic and discriminator see only ``Z_t``
``"gail"``           naive    GAIL on every observed node (the confounded baseline)
``"ppo-reward"``     naive    PPO on the env's latent reward, with the imitator's inputs
``"causal-dagger"``  causal   DAgger: BC on ``Z_t``, refit on its own expert-labelled states
``"naive-dagger"``   naive    DAgger on every observed node (interaction vs confounding)
===================  =======  ==============================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal

from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from cil_torchrl.baselines.common import BaselineResult, TrainingBudget
from cil_torchrl.baselines.dagger import DAggerConfig, train_dagger
from cil_torchrl.baselines.gail import GAILConfig, train_gail
from cil_torchrl.baselines.ppo import PPOConfig, train_ppo_reward
from cil_torchrl.transforms import AdjustmentSetTransform

__all__ = ["BaselineMethod", "BASELINE_METHODS"]


@dataclasses.dataclass(frozen=True)
class BaselineMethod:
    """A baseline: its name, the view it learns in, and how to train it.

    Attributes:
        name: registry key, recorded in the result.
        view: ``"causal"`` (π-backdoor ``Z`` sets) or ``"naive"`` (all observed nodes).
        uses_expert: whether training needs expert steps (imitation) or only the env's reward.
        train: the training function (:func:`~cil_torchrl.baselines.train_gail`,
            :func:`~cil_torchrl.baselines.train_ppo_reward` or
            :func:`~cil_torchrl.baselines.train_dagger`).
        description: one line for reports.
        config: the budget's dataclass (:class:`~cil_torchrl.baselines.GAILConfig`, ...);
            :meth:`check` builds it.
        bc_settings: whether it fits BC and so takes the experiment's BC settings (``epochs``,
            ``batch_size``, ``lr``, ``patience``, ``hidden``, ``shared``, ``distribution``), as
            DAgger does; the others take only their budget options.

    Examples:
        >>> from cil_torchrl.baselines import BASELINE_METHODS
        >>> BASELINE_METHODS["causal-gail"].view, BASELINE_METHODS["ppo-reward"].uses_expert
        ('causal', False)
        >>> BASELINE_METHODS["naive-dagger"].bc_settings
        True
        >>> BASELINE_METHODS["gail"].check(frames=500)
        Traceback (most recent call last):
        ...
        ValueError: frames (500) must be >= frames_per_batch (1000)
    """

    name: str
    view: Literal["causal", "naive"]
    uses_expert: bool
    train: Callable[..., BaselineResult]
    description: str
    config: type[TrainingBudget]
    bc_settings: bool = False

    def check(self, **options) -> TrainingBudget:
        """The budget ``options`` make (the same error :meth:`fit` would raise, without
        training): check a run's options before anything is collected or written."""
        return self.config.from_options(options)

    def transform(
        self, env: EnvBase, z_sets: Any = None, window: int | None = None
    ) -> AdjustmentSetTransform:
        """The method's learner's view of ``env`` (a ``ConfoundedEnv``).

        Args:
            env: the confounded env.
            z_sets: the π-backdoor sets (action node -> set, or an ``ImitationResult``);
                required for the causal view, ignored by the naive one.
            window: window length of the view (``None``: exact history).

        Raises:
            ValueError: a causal view without ``z_sets``.
        """
        if self.view == "naive":
            return AdjustmentSetTransform.naive(env, window=window)
        if z_sets is None:
            raise ValueError(f"{self.name!r} learns in the causal view: pass the π-backdoor z_sets")
        return AdjustmentSetTransform.from_env(env, z_sets, window=window)

    def fit(
        self,
        env: EnvBase,
        expert_steps: TensorDictBase | None = None,
        *,
        progress: bool | str = True,
        **config,
    ) -> BaselineResult:
        """Trains the method in ``env`` (already in its view) with the given budget options.

        Raises:
            ValueError: expert steps missing for an imitation method, or given to a reward one.
        """
        if self.uses_expert:
            if expert_steps is None:
                raise ValueError(f"{self.name!r} imitates: pass expert_steps")
            return self.train(env, expert_steps, name=self.name, progress=progress, **config)
        if expert_steps is not None:
            raise ValueError(
                f"{self.name!r} learns from the env's reward and takes no expert_steps"
            )
        return self.train(env, progress=progress, **config)


#: name -> :class:`BaselineMethod`, in the order reports list them
BASELINE_METHODS: dict[str, BaselineMethod] = {
    method.name: method
    for method in (
        BaselineMethod(
            "causal-gail",
            "causal",
            True,
            train_gail,
            "GAIL on the π-backdoor view (Z_t only)",
            GAILConfig,
        ),
        BaselineMethod(
            "gail", "naive", True, train_gail, "GAIL on every observed node", GAILConfig
        ),
        BaselineMethod(
            "ppo-reward",
            "naive",
            False,
            train_ppo_reward,
            "PPO on the latent reward, imitator's inputs",
            PPOConfig,
        ),
        BaselineMethod(
            "causal-dagger",
            "causal",
            True,
            train_dagger,
            "DAgger on the π-backdoor view: BC refit on its own expert-labelled states",
            DAggerConfig,
            bc_settings=True,
        ),
        BaselineMethod(
            "naive-dagger",
            "naive",
            True,
            train_dagger,
            "DAgger on every observed node: BC refit on its own expert-labelled states",
            DAggerConfig,
            bc_settings=True,
        ),
    )
}
