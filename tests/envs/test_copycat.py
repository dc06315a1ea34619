"""CopycatHighwayEnv: the ABS light, the persistent brake light, identification, plumbing,
measures."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs

import cil_torchrl.envs.copycat as module
from cil_torchrl.envs import ENVIRONMENTS, CopycatHighwayEnv
from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs.copycat import agreement, lock_in_rate
from cil_torchrl.identify import check_sequential_pi_backdoor, find_sequential_pi_backdoor


def rollout(seed=0, n=64, horizon=30, **kwargs):
    env = CopycatHighwayEnv(horizon=horizon, batch_size=[n], seed=seed, **kwargs)
    return env, env.rollout(horizon, env.expert_policy(), break_when_any_done=False)


def in_episode(td) -> torch.Tensor:
    """Steps whose previous step belongs to the same episode (no reset in between)."""
    done = td["next", "done"][..., 0]
    return torch.cat([torch.zeros_like(done[:, :1]), ~done[:, :-1]], 1)


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_check_env_specs(batch_size):
    check_env_specs(CopycatHighwayEnv(horizon=4, batch_size=batch_size, seed=0))


def test_registered_and_layout():
    assert ENVIRONMENTS["copycat"] == "CopycatHighwayEnv"
    env, td = rollout(n=2, horizon=3)
    assert set(td["observed"].keys()) == {"D", "L", "A", "B", "K"} and set(td["latent"].keys()) == {
        "I",
        "speed",
    }
    assert env.observed_variables() == ("D", "L", "A", "B", "K", "X")
    assert env.action_nodes() == ["X0", "X1", "X2"] and env.outcome_node() == "Y3"


def test_same_seed_same_trajectory_also_in_a_fresh_process():
    _, a = rollout(seed=3, n=4, horizon=20)
    _, b = rollout(seed=3, n=4, horizon=20)
    _, c = rollout(seed=4, n=4, horizon=20)
    assert (a == b).all() and not torch.equal(a["observed", "K"], c["observed", "K"])
    code = (
        "from cil_torchrl.envs import CopycatHighwayEnv;env = CopycatHighwayEnv(horizon=20, "
        "batch_size=[4], seed=3);td = env.rollout(20, env.expert_policy(), "
        "break_when_any_done=False);print(td['observed', 'K'].sum().item(), "
        "td['action'].sum().item(), repr(td['next', 'reward'].sum().item()))"
    )
    fresh = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    k, x, r = (a[key].sum().item() for key in (("observed", "K"), "action", ("next", "reward")))
    here = f"{k} {x} {r!r}\n"
    assert fresh == here


def test_abs_light_follows_the_previous_action():
    _, td = rollout(seed=1, n=128, horizon=30)
    k, a, inside = td["observed", "K"], td["action"], in_episode(td)
    prev_slower = (
        torch.cat([torch.zeros_like(a[:, :1], dtype=torch.bool), a[:, :-1] == scm.SLOWER], 1)
        & inside
    )
    for cell, p in ((prev_slower, 0.95), (~prev_slower, 0.05)):
        m = cell.sum().item()
        assert m > 500 and abs(k[cell].float().mean().item() - p) < 4 * (p * (1 - p) / m) ** 0.5


def test_brake_light_is_a_persistent_chain_and_the_expert_obeys_it():
    _, td = rollout(seed=2, n=128, horizon=30, brake_prob=0.4, brake_persistence=0.7)
    i, inside = td["latent", "I"], in_episode(td)
    assert abs(i.float().mean().item() - 0.4) < 0.02
    stay = (i[:, 1:] == i[:, :-1])[inside[:, 1:]].float().mean().item()
    assert abs(stay - (0.7 + 0.3 * (0.4**2 + 0.6**2))) < 0.02
    d, x = td["observed", "D"].bool(), td["expert_action"]
    assert (x[d & i.bool()] == scm.SLOWER).all() and (x[~d] == scm.FASTER).all()
    dodge = d & ~i.bool() & td["observed", "A"].bool()
    assert (x[dodge] == scm.LANE_LEFT).all()


def test_the_expert_never_reads_the_abs_light():
    _, plain = rollout(seed=5, n=16, horizon=20)
    _, blind = rollout(seed=5, n=16, horizon=20, confounding_strength=0.0)
    assert torch.equal(
        plain["expert_action"], blind["expert_action"]
    )  # K draws are made either way
    assert not torch.equal(plain["observed", "K"], blind["observed", "K"])


def test_strength_zero_makes_the_light_noise_and_drops_the_edge():
    env, td = rollout(seed=6, n=128, horizon=30, confounding_strength=0.0)
    assert env.abs_probabilities == (0.05, 0.05)
    assert abs(td["observed", "K"].float().mean().item() - 0.05) < 0.01
    assert ("X0", "K1") not in set(env.causal_diagram(3).directed)
    assert ("X0", "K1") in set(CopycatHighwayEnv(horizon=3, seed=0).causal_diagram().directed)


def test_identification_admits_the_abs_light_only_with_the_past_actions():
    env = CopycatHighwayEnv(horizon=4, seed=0)
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    result = find_sequential_pi_backdoor(g, actions, y)
    assert result.imitable
    z = {a: sorted(v) for a, v in result.z_sets.items()}
    assert all(
        f"X{s}" in z[f"X{t}"] for t in range(4) for s in range(t)
    )  # the past actions are needed
    assert not any(g.variable_of(v) == "K" for zs in z.values() for v in zs)
    with_k = {a: [*v, *(f"K{t}" for t in range(int(a[1:]) + 1))] for a, v in z.items()}
    assert check_sequential_pi_backdoor(g, actions, y, with_k)  # the criterion admits K ...
    current = {
        f"X{t}": [f"{v}{t}" for v in "DABLK"] for t in range(4)
    }  # ... not a window without X_{t-1}
    assert not check_sequential_pi_backdoor(g, actions, y, current)


def test_partial_reset():
    env = CopycatHighwayEnv(horizon=20, batch_size=[3], seed=7)
    td = env.reset()
    for _ in range(4):
        td = env.step(env.expert_policy()(td))["next"].exclude(
            "reward", "done", "terminated", "truncated"
        )
    before = td.clone()
    reset = env.reset(td.set("_reset", torch.tensor([[True], [False], [False]])))
    for key in (
        ("observed", "K"),
        ("observed", "D"),
        ("latent", "I"),
        ("latent", "speed"),
        "expert_action",
    ):
        assert torch.equal(reset[key][1:], before[key][1:])
    assert reset["step_count"].reshape(-1).tolist() == [0, 4, 4]


@pytest.mark.parametrize(
    "action", [torch.tensor([5, 0]), torch.tensor([1.0, 1.0]), torch.tensor([[1], [1]])]
)
def test_bad_actions(action):
    env = CopycatHighwayEnv(horizon=4, batch_size=[2], seed=0)
    with pytest.raises(ValueError):
        env.step(env.reset().set("action", action))


@pytest.mark.parametrize(
    "kwargs, match",
    [({"brake_prob": 2.0}, "brake_prob"), ({"brake_persistence": -0.5}, "brake_persistence"),
     ({"k_on": float("nan")}, "k_on"), ({"k_off": 1.1}, "k_off"), ({"backend": "carla"}, "backend"),
     ({"confounding_strength": -0.1}, "confounding_strength")],
)  # fmt: skip
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CopycatHighwayEnv(horizon=4, **kwargs)


def test_render_views_and_stream_untouched():
    def run(render):
        env = CopycatHighwayEnv(horizon=10, batch_size=[2], seed=8)
        td, frames, out = env.reset(), [], []
        for _ in range(10):
            if render:
                frames.append(
                    (env.render(0, "truth"), env.render(0, "imitator"), int(env._nodes["K"][0]))
                )
            td = env.step(env.expert_policy()(td))
            out.append(td["next"].clone())
            td = td["next"]
        return torch.stack(out), frames

    plain, _ = run(False)
    rendered, frames = run(True)
    assert (plain == rendered).all()
    lit = [k for *_, k in frames]
    assert 0 in lit and 1 in lit
    for truth, imitator, k in frames:
        assert truth.shape == (150, 600, 3)
        magenta = (np.abs(imitator.astype(int) - np.array(module.ABS_COLOUR)).sum(-1) == 0).any()
        assert magenta == bool(k)


def test_lock_in_rate_and_agreement():
    a = torch.tensor(
        [[3, 4, 4, 4, 4, 4, 3], [4, 3, 4, 4, 4, 4, 4], [3, 3, 3, 3, 3, 3, 3], [3, 3, 3, 3, 4, 4, 4]]
    )
    mask = torch.ones_like(a, dtype=torch.bool)
    mask[3, 5:] = False  # the run is cut by the episode's end
    assert lock_in_rate(a, mask, run=5) == {"rate": 1 / 3, "episodes": 3}
    assert lock_in_rate(a, mask, run=1) == {"rate": 1.0, "episodes": 3}
    assert agreement(a, torch.full_like(a, 3), mask) == pytest.approx(
        ((a == 3) & mask).sum().item() / mask.sum().item()
    )
    with pytest.raises(ValueError, match="run"):
        lock_in_rate(a, mask, run=0)
    with pytest.raises(ValueError, match="empty"):
        agreement(a, a, torch.zeros_like(mask))


def test_parallel_env_and_collector():
    parallel = ParallelEnv(
        2, lambda: CopycatHighwayEnv(horizon=6, batch_size=[2], seed=0), mp_start_method="spawn"
    )
    try:
        assert parallel.rollout(6, break_when_any_done=False)["observed", "K"].shape == (2, 2, 6)
    finally:
        parallel.close()
    env = CopycatHighwayEnv(horizon=6, batch_size=[4], seed=0)
    collector = Collector(env, env.expert_policy(), frames_per_batch=24, total_frames=48)
    assert [b.batch_size for b in collector] == [torch.Size([4, 6])] * 2
    collector.shutdown()


def test_experiment_command_runs(tmp_path):
    from cil_torchrl.cli import main

    out = tmp_path / "run"
    args = (
        "experiment copycat --horizon 4 --episodes 8 --eval-episodes 8 --seeds 2 --num-envs 4 "
        "--epochs 2 --logger none --no-progress"
    )
    code = main([*args.split(), "--out", str(out)])
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert not any(v.startswith("K") for z in results["z_sets"].values() for v in z)
