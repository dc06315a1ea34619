"""Finite-sample intervals around the plug-in bounds: coverage of exact truths from finite data,
never narrower than the plug-in, deterministic, and checked inputs."""

from __future__ import annotations

import math

import pytest
import torch

from cil_torchrl.bounds import (
    TabularSCM,
    bootstrap_dp_bounds,
    check_confidence,
    dp_bounds,
    fit_robust,
    fit_tabular,
    trajectory_bounds,
    trajectory_confidence,
)

XOR_RANGE = (0.0, 1.0)


def _xor_policies(episodes):
    """The policies a learner fits to the same data: naive BC's ``P̂(x)``, the robust imitator,
    and the uniform policy; the truth of every policy is 0.5."""
    robust = fit_robust(episodes, 1, 2, XOR_RANGE)
    return {
        "naive": fit_tabular(episodes, 1, 2).propensity,
        "robust": robust.policy,
        "uniform": torch.full((1, 2), 0.5, dtype=torch.float64),
    }


def test_xor_bandit_plug_in_misses_and_the_intervals_cover():
    """The XOR bandit's natural lower end equals its truth, so the plug-in bound of a policy
    fitted to the data misses it by sampling error on many seeds; the 95 % intervals cover it
    at about their nominal rate (a miss is a one-sided 2.5 % event), and this sample of seeds
    is covered fully at 99.9 %."""
    plug_in_missed, covered = 0, {0.95: 0, 0.999: 0}
    total = 0
    for seed in range(20):
        data = TabularSCM.xor_bandit().sample(1000, 1, torch.Generator().manual_seed(seed))
        policies = _xor_policies(data)
        for table in policies.values():
            plug_in = dp_bounds(fit_tabular(data, 1, 2), table, 1, XOR_RANGE)
            plug_in_missed += not plug_in.contains(0.5)
        total += 2 * len(policies)
        for level in covered:
            ci = bootstrap_dp_bounds(data, 1, 2, policies, XOR_RANGE, [math.inf], confidence=level)
            for name, table in policies.items():
                trajectory = trajectory_confidence(data, table, XOR_RANGE, level)
                covered[level] += ci[name][math.inf].contains(0.5) + trajectory.contains(0.5)
    assert plug_in_missed >= 10  # of 60: the finite-sample problem is real
    assert covered[0.95] >= 0.9 * total  # measured: 120 of 120 with 200 replicates (116 with 100)
    assert covered[0.999] == total


def test_intervals_contain_the_plug_in_and_widen_with_confidence():
    g = torch.Generator().manual_seed(3)
    scm = TabularSCM.random(3, 2, 2, g, expert_concentration=2.0)
    data = scm.sample(300, 3, g)
    policy = {"p": torch.full((3, 2), 0.5, dtype=torch.float64)}
    model = fit_tabular(data, 3, 2)
    for gamma in (1.0, 2.0, math.inf):
        plug_in = dp_bounds(model, policy["p"], 3, XOR_RANGE, gamma)
        narrow = bootstrap_dp_bounds(data, 3, 2, policy, XOR_RANGE, [gamma], confidence=0.5)
        wide = bootstrap_dp_bounds(data, 3, 2, policy, XOR_RANGE, [gamma], confidence=0.99)
        n, w = narrow["p"][gamma], wide["p"][gamma]
        assert w.lower <= n.lower <= plug_in.lower and plug_in.upper <= n.upper <= w.upper
    t80 = trajectory_confidence(data, policy["p"], XOR_RANGE, 0.8)
    t99 = trajectory_confidence(data, policy["p"], XOR_RANGE, 0.99)
    plug_in = trajectory_bounds(data, policy["p"], XOR_RANGE)
    assert t99.lower < t80.lower < plug_in.lower and plug_in.upper < t80.upper < t99.upper


def test_bootstrap_is_a_function_of_the_data():
    data = TabularSCM.xor_bandit().sample(200, 1, torch.Generator().manual_seed(0))
    policy = {"u": torch.full((1, 2), 0.5, dtype=torch.float64)}
    first = bootstrap_dp_bounds(data, 1, 2, policy, XOR_RANGE, [2.0, math.inf], replicates=30)
    again = bootstrap_dp_bounds(data, 1, 2, policy, XOR_RANGE, [2.0, math.inf], replicates=30)
    assert first == again


def test_random_scms_from_finite_data_are_covered_by_the_intervals():
    """Per-step latents (assumption M): from 400 episodes, the bootstrap interval of the natural
    DP bounds and the trajectory interval cover the exact truth of fixed random policies."""
    g = torch.Generator().manual_seed(7)
    misses = checks = 0
    for _ in range(8):
        scm = TabularSCM.random(3, 2, 2, g, expert_concentration=2.0)
        data = scm.sample(400, 3, g)
        p = torch.rand(3, 2, generator=g, dtype=torch.float64)
        policy = {"p": p / p.sum(-1, keepdim=True)}
        truth = scm.value(policy["p"], 3)
        ci = bootstrap_dp_bounds(data, 3, 2, policy, XOR_RANGE, [math.inf], replicates=100)
        for interval in (ci["p"][math.inf], trajectory_confidence(data, policy["p"], XOR_RANGE)):
            misses += not interval.contains(truth)
            checks += 1
    assert misses == 0, f"{misses} of {checks} intervals missed the exact truth"


@pytest.mark.parametrize("bad", [0, 1, 1.5, -0.1, float("nan"), "x"])
def test_bad_confidence_is_refused(bad):
    with pytest.raises(ValueError, match="confidence must be a number in"):
        check_confidence(bad)


def test_bad_replicates_are_refused():
    data = TabularSCM.xor_bandit().sample(20, 1, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="replicates must be an integer >= 2"):
        bootstrap_dp_bounds(
            data, 1, 2, {"u": torch.full((1, 2), 0.5)}, XOR_RANGE, [2.0], replicates=1
        )
