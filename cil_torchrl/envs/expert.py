"""Expert and take-over policies: the TorchRL form of CausalGym's ``see`` / ``do``.

The expert's rule reads latents that never leave the environment (fog, brake light, a drunk
driver), so each env evaluates its expert inside the SCM and publishes the decision as
``"expert_action"``. Collecting with :class:`ExpertPolicy` is observational data (``see``);
collecting with an imitator is an interventional rollout (``do(π)``); :class:`SwitchPolicy`
hands control from the expert to an imitator at a chosen step (PCH mixing).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

__all__ = ["ExpertPolicy", "SwitchPolicy"]


class ExpertPolicy(TensorDictModuleBase):
    """Acts as the expert: writes ``"expert_action"`` into ``"action"``.

    Args:
        action_spec: the env's action spec (kept for introspection by collectors).

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(horizon=3, backend="torch", seed=0)
        >>> td = env.rollout(3, env.expert_policy())
        >>> bool((td["action"] == td["expert_action"]).all())
        True
    """

    in_keys = ["expert_action"]
    out_keys = ["action"]

    def __init__(self, action_spec=None) -> None:
        super().__init__()
        self.action_spec = action_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set("action", tensordict.get("expert_action").clone())
        return tensordict


class SwitchPolicy(TensorDictModuleBase):
    """The expert acts for the first ``switch_step`` steps, then ``imitator`` takes over.

    Args:
        imitator: any TensorDict policy writing ``"action"``.
        switch_step: first step (``step_count``) at which the imitator acts; 0 means the
            imitator acts throughout.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv, SwitchPolicy
        >>> from torchrl.envs.utils import RandomPolicy
        >>> env = HighwayEnv(horizon=4, backend="torch", seed=0)
        >>> policy = SwitchPolicy(RandomPolicy(env.action_spec), switch_step=2)
        >>> td = env.rollout(4, policy, break_when_any_done=False)
        >>> bool((td["action"][:2] == td["expert_action"][:2]).all())
        True
    """

    def __init__(self, imitator: torch.nn.Module, switch_step: int) -> None:
        super().__init__()
        if isinstance(switch_step, bool) or not isinstance(switch_step, int) or switch_step < 0:
            raise ValueError(f"switch_step must be an integer >= 0, got {switch_step!r}")
        self.imitator = imitator
        self.switch_step = switch_step
        self.in_keys = sorted(
            {"expert_action", "step_count", *getattr(imitator, "in_keys", [])}, key=str
        )
        self.out_keys = ["action"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        expert_action = tensordict.get("expert_action").clone()
        self.imitator(tensordict)
        use_expert = tensordict.get("step_count")[..., 0] < self.switch_step
        while use_expert.ndim < expert_action.ndim:
            use_expert = use_expert.unsqueeze(-1)
        action = torch.where(use_expert, expert_action, tensordict.get("action"))
        tensordict.set("action", action)
        return tensordict
