"""The uniformly random policy: the floor of a benchmark's normalised score.

Atari and D4RL normalise a return ``R`` as ``100 · (R − R_random) / (R_expert − R_random)``, with
``R_random`` the return of a policy that ignores its inputs and acts uniformly at random. This
module is that policy for any action :class:`~cil_torchrl.variables.Variable`: a uniform category
of a discrete action, a uniform value in ``[low, high]`` of a bounded continuous one. It draws
from torch's global generator, which the pipeline seeds before every evaluation, so its returns
repeat exactly like every other method's.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from cil_torchrl.variables import Variable

__all__ = ["UniformRandomPolicy"]


class UniformRandomPolicy(TensorDictModuleBase):
    """Writes a uniformly random ``"action"`` for every env of the batch.

    Args:
        action: the env's action variable (discrete, or continuous with both bounds).
        action_key: where the action is written.

    Raises:
        ValueError: a continuous action without both bounds (no uniform distribution).

    Examples:
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> policy = UniformRandomPolicy(Variable("X", "discrete", observed=False, n=5))
        >>> _ = torch.manual_seed(0)
        >>> policy(TensorDict({}, batch_size=[4]))["action"]
        tensor([4, 4, 3, 0])
        >>> steer = Variable("X", "continuous", observed=False, low=-1.0, high=1.0)
        >>> a = UniformRandomPolicy(steer)(TensorDict({}, batch_size=[1000]))["action"]
        >>> bool(a.min() >= -1.0 and a.max() <= 1.0), round(a.mean().item(), 1)
        (True, 0.0)
    """

    def __init__(self, action: Variable, action_key: str = "action") -> None:
        super().__init__()
        if action.kind == "continuous" and (action.low is None or action.high is None):
            raise ValueError(
                f"a uniformly random {action.name!r} needs both bounds, got "
                f"[{action.low}, {action.high}]"
            )
        self.action = action
        self.in_keys = []
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = (*tensordict.batch_size, *self.action.shape)
        device = tensordict.device
        if self.action.kind == "discrete":
            value = torch.randint(self.action.n, shape, device=device)
        else:
            low, high = self.action.low, self.action.high
            value = low + (high - low) * torch.rand(shape, device=device)
        tensordict.set(self.out_keys[0], value)
        return tensordict
