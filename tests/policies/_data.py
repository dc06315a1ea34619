"""Expert steps drawn from known conditionals, for fitting tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict

#: P(x | z) for z in {0, 1, 2}, x in {0, 1, 2}
TABLE = torch.tensor([[0.7, 0.2, 0.1], [0.1, 0.6, 0.3], [0.3, 0.3, 0.4]])


def steps(
    n: int,
    table: torch.Tensor = TABLE,
    *,
    horizon: int = 1,
    seed: int = 0,
    time_shift: bool = False,
) -> TensorDict:
    """``n`` steps with one-hot ``z`` and ``x ~ table[z]`` (rows rotated by ``t`` if
    ``time_shift``)."""
    g = torch.Generator().manual_seed(seed)
    k = table.shape[0]
    z = torch.randint(0, k, (n,), generator=g)
    t = torch.randint(0, horizon, (n,), generator=g)
    rows = (z + t) % k if time_shift else z
    x = torch.multinomial(table[rows], 1, generator=g).squeeze(-1)
    return TensorDict(
        {
            "observation": torch.nn.functional.one_hot(z, k).float(),
            "observation_mask": torch.ones(n, k, dtype=torch.bool),
            "step_count": t.unsqueeze(-1),
            "action": x,
        },
        [n],
    )


def queries(k: int, t: int = 0, reps: int = 1) -> TensorDict:
    """Each one-hot condition ``z`` at step ``t``, ``reps`` times: ``[reps, k]``."""
    z = torch.arange(k).expand(reps, k)
    return TensorDict(
        {
            "observation": torch.nn.functional.one_hot(z, k).float(),
            "observation_mask": torch.ones(reps, k, k, dtype=torch.bool),
            "step_count": torch.full((reps, k, 1), t, dtype=torch.int64),
        },
        [reps, k],
    )


def frequencies(actions: torch.Tensor, n: int) -> torch.Tensor:
    """``[k, n]`` empirical action frequencies per condition from ``[reps, k]`` samples."""
    return torch.nn.functional.one_hot(actions, n).float().mean(0)
