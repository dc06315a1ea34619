"""The keys of a learner's view: one object owns them, every layer above reads it.

A learner never sees an env's SCM nodes directly: an
:class:`~cil_torchrl.transforms.AdjustmentSetTransform` (or a
:class:`~cil_torchrl.transforms.StepSlotTransform`) writes the view under a few keys, and the
imitators, the baselines, the pipeline and the evaluation read them. :class:`ViewKeys` names
those keys once, like the ``_AcceptedKeys`` each TorchRL loss carries
(``torchrl.objectives.common``): a transform built with a custom ``out_key`` reports it in
``transform.keys``, and every method built from that transform reads the same keys.
"""

from __future__ import annotations

import dataclasses

from tensordict import NestedKey, TensorDictBase
from torchrl.envs import Compose, EnvBase, TransformedEnv

__all__ = ["ViewKeys", "VIEW_KEYS"]


@dataclasses.dataclass(frozen=True)
class ViewKeys:
    """The keys a learner's view is written under and read from.

    Attributes:
        observation: float ``[..., F]``, the encoded covariates (zeros outside ``Z_t``).
        mask: bool ``[..., F]``, True exactly on the slots of ``Z_t``.
        step: int ``[..., 1]``, the step of the decision (the env's ``"step_count"``).
        action: the action taken (the expert's in a dataset, the imitator's in a rollout).
        episode_mask: bool ``[E, T]`` of a collection: True on the steps that belong to the
            episode of each row (``("collector", "mask")``, written by the collection, not by the
            transform).
        is_init: bool ``[..., 1]``, True on the first step of an episode (recurrent
            imitators reset their state there).

    Examples:
        >>> from cil_torchrl.transforms import VIEW_KEYS, ViewKeys
        >>> VIEW_KEYS.observation, VIEW_KEYS.mask, VIEW_KEYS.episode_mask
        ('observation', 'observation_mask', ('collector', 'mask'))
        >>> keys = ViewKeys(observation="z", mask="z_mask")
        >>> keys.network_inputs
        ('z', 'z_mask', 'step_count')
        >>> keys.step_keys
        ('z', 'z_mask', 'step_count', 'action')
    """

    observation: NestedKey = "observation"
    mask: NestedKey = "observation_mask"
    step: NestedKey = "step_count"
    action: NestedKey = "action"
    episode_mask: NestedKey = ("collector", "mask")
    is_init: NestedKey = "is_init"

    @property
    def network_inputs(self) -> tuple[NestedKey, NestedKey, NestedKey]:
        """``(observation, mask, step)``: what an imitator's network reads, in that order."""
        return (self.observation, self.mask, self.step)

    @property
    def step_keys(self) -> tuple[NestedKey, NestedKey, NestedKey, NestedKey]:
        """``(observation, mask, step, action)``: one expert step of a training set."""
        return (*self.network_inputs, self.action)

    @classmethod
    def of(cls, env: EnvBase) -> ViewKeys:
        """The keys of the learner's view an env is wrapped in (:data:`VIEW_KEYS` without one).

        Walks ``env``'s transforms (a ``TransformedEnv``, nested or composed) for the view
        transform, the one whose ``keys`` is a :class:`ViewKeys`.

        Raises:
            ValueError: two view transforms with different keys.

        Examples:
            >>> from torchrl.envs import TransformedEnv
            >>> from cil_torchrl.envs import HighwayEnv
            >>> from cil_torchrl.transforms import AdjustmentSetTransform
            >>> base = HighwayEnv(horizon=3, backend="torch", seed=0)
            >>> env = TransformedEnv(
            ...     base, AdjustmentSetTransform.naive(base, out_key="z", mask_key="z_mask")
            ... )
            >>> ViewKeys.of(env).network_inputs
            ('z', 'z_mask', 'step_count')
        """
        found: set[ViewKeys] = set()
        while isinstance(env, TransformedEnv):
            transform = env.transform
            parts = list(transform) if isinstance(transform, Compose) else [transform]
            found |= {t.keys for t in parts if isinstance(getattr(t, "keys", None), ViewKeys)}
            env = env.base_env
        if len(found) > 1:
            raise ValueError(f"the env holds views with different keys: {sorted(map(str, found))}")
        return found.pop() if found else VIEW_KEYS

    def check_episodes(self, episodes: TensorDictBase) -> None:
        """Raises ``ValueError`` unless ``episodes`` carry :attr:`episode_mask`.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> VIEW_KEYS.check_episodes(TensorDict({}, [2, 3]))
            Traceback (most recent call last):
            ...
            ValueError: episodes lack ('collector', 'mask'); collect them with collect_episodes
        """
        if self.episode_mask not in episodes.keys(include_nested=True):
            raise ValueError(
                f"episodes lack {self.episode_mask!r}; collect them with collect_episodes"
            )


#: the default keys, used by every transform and method unless told otherwise
VIEW_KEYS = ViewKeys()
