"""``ConfoundedEnv._pack`` builds each step's TensorDict through tensordict's private
``TensorDict._new_unsafe`` when the values need no validation; this pins that the fast path
gives exactly what the validating constructor gives (a tensordict upgrade that changes the
private constructor fails here, not silently in every env)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from cil_torchrl.envs import HighwayEnv, LunarLanderEnv


def _validated(env, values, flags):
    out = TensorDict(
        {
            **{
                ("observed" if v.observed else "latent", v.name): values[v.name]
                for v in env.variables
            },
            "expert_action": values["expert_action"],
            "step_count": env._step_count.clone(),
        },
        batch_size=env.batch_size,
        device=env.device,
    )
    return out.update(flags)


@pytest.mark.parametrize(
    "make",
    [
        lambda: HighwayEnv(horizon=4, batch_size=[3], seed=0, backend="torch"),
        lambda: HighwayEnv(horizon=4, batch_size=[], seed=0, backend="torch"),
        lambda: LunarLanderEnv(horizon=4, batch_size=[2], seed=0),
    ],
)
def test_fast_pack_equals_the_validating_constructor(make, monkeypatch):
    env = make()
    td = env.rollout(2, env.expert_policy(), break_when_any_done=False)
    step = td[..., -1]
    values = {
        v.name: step["next", "observed" if v.observed else "latent", v.name] for v in env.variables
    }
    values["expert_action"] = step["next", "expert_action"]
    flags = {k: step["next", k] for k in ("reward", "done", "terminated", "truncated")}
    calls = []
    unsafe = TensorDict._new_unsafe
    monkeypatch.setattr(
        TensorDict,
        "_new_unsafe",
        classmethod(lambda cls, *a, **k: calls.append(1) or unsafe(*a, **k)),
    )
    fast = env._pack(values, flags)
    assert calls, "the fast path was not taken"
    monkeypatch.undo()
    slow = _validated(env, values, flags)
    assert type(fast) is type(slow)
    assert fast.batch_size == slow.batch_size and fast.device == slow.device
    assert set(fast.keys(True, True)) == set(slow.keys(True, True))
    for key in slow.keys(True, True):
        assert fast[key].dtype == slow[key].dtype, key
        assert torch.equal(fast[key], slow[key]), key
    assert (
        isinstance(fast["observed"], TensorDict) and fast["observed"].batch_size == env.batch_size
    )
