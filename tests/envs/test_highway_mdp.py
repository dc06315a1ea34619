"""MDP highway: same mechanisms as the sequential env, per-step reward nodes and a return node."""

from __future__ import annotations

from torchrl.envs.utils import check_env_specs

from cil_torchrl.envs.highway import HighwayEnv
from cil_torchrl.envs.highway_mdp import HighwayMDPEnv
from cil_torchrl.identify import find_sequential_pi_backdoor

SMALL = {"vehicles_count": 10}


def test_specs_and_same_trajectory_as_sequential():
    check_env_specs(HighwayMDPEnv(horizon=3, batch_size=[2], seed=4, traffic_config=SMALL))
    mdp = HighwayMDPEnv(horizon=3, batch_size=[2], seed=4, traffic_config=SMALL)
    seq = HighwayEnv(horizon=3, batch_size=[2], seed=4, traffic_config=SMALL)
    a = mdp.rollout(3, mdp.expert_policy(), break_when_any_done=False)
    b = seq.rollout(3, seq.expert_policy(), break_when_any_done=False)
    assert (a == b).all()


def test_per_step_reward_nodes_and_return_node():
    env = HighwayMDPEnv(horizon=3, seed=0, traffic_config=SMALL, brake_light="exogenous")
    g = env.causal_diagram()
    assert env.outcome_node() == "Y3"
    assert {("Y0", "Y3"), ("Y1", "Y3"), ("Y2", "Y3")} <= set(g.directed)
    assert {("X1", "Y1"), ("D1", "Y1"), ("S1", "Y1"), ("U1", "Y1")} <= set(g.directed)
    assert ("X1", "Y0") not in g.directed  # a reward node reads only its own step
    result = find_sequential_pi_backdoor(g, env.action_nodes(), env.outcome_node())
    assert result.imitable
    assert set(result.z_sets["X2"]) == {f"{v}{s}" for v in "DLAB" for s in range(3)} | {"X0", "X1"}
    physical = HighwayMDPEnv(horizon=3, seed=0, traffic_config=SMALL)
    assert not find_sequential_pi_backdoor(
        physical.causal_diagram(), env.action_nodes(), "Y3"
    ).imitable
