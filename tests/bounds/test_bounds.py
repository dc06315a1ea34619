"""The bounds against brute force: LPs over every SCM, vertex enumeration of the DP's set,
exact values of random small confounded SCMs, and the XOR bandit."""

from __future__ import annotations

import itertools
import math

import pytest
import torch
from scipy.optimize import linprog

from cil_torchrl.bounds import (
    Episodes,
    TabularModel,
    TabularSCM,
    agreement,
    certify,
    check_gamma,
    dp_bounds,
    fit_tabular,
    robust_policy,
    trajectory_bounds,
    trajectory_terms,
)

GAMMAS = (1.0, 1.5, 2.0, 4.0, 16.0, math.inf)


def _random_policy(n_states: int, n_actions: int, g: torch.Generator) -> torch.Tensor:
    p = torch.rand(n_states, n_actions, generator=g, dtype=torch.float64) ** 3
    return p / p.sum(-1, keepdim=True)


def _bandit_model(joint: torch.Tensor, grid: torch.Tensor) -> TabularModel:
    """One decision: ``joint[x, k] = P(X = x, Y = grid[k])``."""
    px = joint.sum(1)
    n_x = joint.shape[0]
    successor = torch.zeros(1, n_x, 2, dtype=torch.float64)
    successor[..., 1] = 1.0
    return TabularModel(
        counts=px[None],
        propensity=px[None],
        successor=successor,
        has_successor=torch.ones(1, n_x, dtype=torch.bool),
        reward=((joint * grid).sum(1) / px)[None],
        initial=torch.ones(1, dtype=torch.float64),
        expert_value=float((joint * grid).sum()),
        n_episodes=0,
    )


def _lp_bounds(joint, grid, policy, gamma) -> tuple[float, float]:
    """min / max of ``Σ_x π(x) E[Y_x]`` over every SCM (response types ``(X, Y_0 .. Y_{X-1})``)
    that reproduces ``P(X, Y)`` and satisfies the Γ model for every action."""
    n_x, k = joint.shape
    types = list(itertools.product(range(n_x), *[range(k)] * n_x))  # (x_obs, y_0, .., y_{X-1})
    cost = [sum(float(policy[x]) * float(grid[t[1 + x]]) for x in range(n_x)) for t in types]
    a_eq, b_eq = [], []
    for x_obs, y in itertools.product(range(n_x), range(k)):
        a_eq.append([float(t[0] == x_obs and t[1 + x_obs] == y) for t in types])
        b_eq.append(float(joint[x_obs, y]))
    a_ub, b_ub = [], []
    if math.isfinite(gamma):
        px = joint.sum(1)
        for x, y in itertools.product(range(n_x), range(k)):
            # P(Y_x = y, X != x) >= (1 - P(x)) P(y | x) / Γ
            a_ub.append([-float(t[0] != x and t[1 + x] == y) for t in types])
            b_ub.append(-float((1 - px[x]) * joint[x, y] / px[x] / gamma))
    out = []
    for sign in (1.0, -1.0):
        res = linprog(
            [sign * c for c in cost],
            A_ub=a_ub or None,
            b_ub=b_ub or None,
            A_eq=a_eq,
            b_eq=b_eq,
            bounds=(0, None),
            method="highs",
        )
        assert res.status == 0, res.message
        out.append(sign * res.fun)
    return out[0], out[1]


@pytest.mark.parametrize("n_actions", [2, 3])
def test_single_decision_bounds_equal_the_lp_over_every_scm(n_actions):
    g = torch.Generator().manual_seed(n_actions)
    grid = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)
    for _ in range(4):
        joint = torch.rand(n_actions, 3, generator=g, dtype=torch.float64) + 0.05
        joint /= joint.sum()
        model = _bandit_model(joint, grid)
        policy = _random_policy(1, n_actions, g)
        for gamma in (1.0, 1.7, 5.0, math.inf):
            lo, hi = _lp_bounds(joint, grid, policy[0], gamma)
            got = dp_bounds(model, policy, 1, (0.0, 1.0), gamma)
            assert got.lower == pytest.approx(lo, abs=1e-7)
            assert got.upper == pytest.approx(hi, abs=1e-7)


def _vertex_values(model, policy, gamma, a, b) -> torch.Tensor:
    """Two steps: the policy's exact value under every choice of vertex (a point mass on a
    reward end and a successor, ``end`` included) of every (step, state, action) set."""
    n_s, n_x = model.n_states, model.n_actions
    e = agreement(model, gamma)
    cells = list(itertools.product(range(n_s), range(n_x)))
    options = [(r, nxt) for r in (a, b) for nxt in range(n_s + 1)]
    combos = torch.cartesian_prod(*[torch.arange(len(options))] * len(cells))
    weight = torch.tensor(
        [float(model.initial[s] * policy[s, x]) for s, x in cells], dtype=torch.float64
    )
    values = []
    for last in itertools.product([a, b], repeat=len(cells)):  # step 1: only the reward matters
        q1 = torch.empty(n_s, n_x, dtype=torch.float64)
        for (s, x), r in zip(cells, last, strict=True):
            q1[s, x] = e[s, x] * model.reward[s, x] + (1 - e[s, x]) * r
        ext = torch.cat([(policy * q1).sum(-1), torch.zeros(1, dtype=torch.float64)])
        # step 0: the value of each (cell, vertex), then every combination of vertices
        table = torch.tensor(
            [
                [
                    float(
                        e[s, x] * (model.reward[s, x] + model.successor[s, x] @ ext)
                        + (1 - e[s, x]) * (r + ext[nxt])
                    )
                    for r, nxt in options
                ]
                for s, x in cells
            ],
            dtype=torch.float64,
        )
        values.append((weight * table[torch.arange(len(cells)), combos]).sum(-1))
    return torch.cat(values)


@pytest.mark.parametrize("gamma", [2.0, math.inf])
def test_dp_equals_the_worst_and_best_vertex_of_the_rectangular_set(gamma):
    """Two steps, two states, two actions: the DP's ends are the extreme vertex values."""
    g = torch.Generator().manual_seed(3)
    scm = TabularSCM.random(2, 2, 2, g, expert_concentration=0.5)
    model, policy, a, b = scm.model(2), _random_policy(2, 2, g), -1.0, 1.0
    values = _vertex_values(model, policy, gamma, a, b)
    assert values.numel() == 16 * 6**4
    got = dp_bounds(model, policy, 2, (a, b), gamma)
    assert got.lower == pytest.approx(float(values.min()), abs=1e-9)
    assert got.upper == pytest.approx(float(values.max()), abs=1e-9)


def _plug_in(model, policy, horizon) -> float:
    v = torch.zeros(model.n_states, dtype=torch.float64)
    for _ in range(horizon):
        v = (policy * (model.reward + model.successor @ torch.cat([v, v.new_zeros(1)]))).sum(-1)
    return float(model.initial @ v)


def test_gamma_one_is_the_plug_in_and_infinity_the_natural_bounds_and_monotone():
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        scm = TabularSCM.random(4, 3, 3, g)
        model, policy, horizon = scm.model(5), _random_policy(4, 3, g), 5
        one = dp_bounds(model, policy, horizon, (0.0, 1.0), 1.0)
        assert one.lower == pytest.approx(one.upper, abs=1e-12)
        assert one.lower == pytest.approx(_plug_in(model, policy, horizon), abs=1e-12)
        natural = dp_bounds(model, policy, horizon, (0.0, 1.0), math.inf)
        huge = dp_bounds(model, policy, horizon, (0.0, 1.0), 1e12)
        assert huge.lower == pytest.approx(natural.lower, abs=1e-9)
        assert huge.upper == pytest.approx(natural.upper, abs=1e-9)
        grid = [dp_bounds(model, policy, horizon, (0.0, 1.0), gm) for gm in GAMMAS]
        for narrow, wide in itertools.pairwise(grid):
            assert wide.lower <= narrow.lower + 1e-12
            assert wide.upper >= narrow.upper - 1e-12
        assert natural.width > 0.1  # a confounded SCM: the natural interval is not a point


def test_random_confounded_scms_are_covered_exactly():
    """Per-step latent (assumption M holds): the exact truth lies in the natural DP bounds for
    every policy, and in the Γ-bounds at the true Γ; below it, some policy is missed."""
    g = torch.Generator().manual_seed(1)
    missed_below = 0
    for _ in range(30):
        scm = TabularSCM.random(3, 2, 2, g, expert_concentration=2.0)
        horizon, model, gamma = 3, scm.model(3), scm.true_gamma()
        assert 1.0 < gamma < math.inf
        for _ in range(5):
            policy = _random_policy(3, 2, g)
            truth = scm.value(policy, horizon)
            assert dp_bounds(model, policy, horizon, (0.0, 1.0)).contains(truth, 1e-12)
            assert dp_bounds(model, policy, horizon, (0.0, 1.0), gamma).contains(truth, 1e-12)
            missed_below += not dp_bounds(model, policy, horizon, (0.0, 1.0), 1.0).contains(
                truth, 1e-9
            )
    assert missed_below > 0  # the plug-in is not a bound: Γ* matters


def test_trajectory_bounds_cover_a_non_markov_scm():
    """A latent drawn once per episode: the observed state is not Markov. The trajectory bounds
    (no assumption) cover the exact truth within their sampling error, for every policy."""
    g = torch.Generator().manual_seed(2)
    for _ in range(6):
        scm = TabularSCM.random(3, 2, 2, g, persistent=True, expert_concentration=0.3)
        horizon = 4
        episodes = scm.sample(4000, horizon, g)
        for _ in range(4):
            policy = _random_policy(3, 2, g)
            truth = scm.value(policy, horizon)
            lower, upper = trajectory_terms(episodes, policy, (0.0, 1.0))
            se = max(float(lower.std()), float(upper.std())) / math.sqrt(lower.numel())
            assert trajectory_bounds(episodes, policy, (0.0, 1.0)).contains(truth, 4 * se)


def test_trajectory_bounds_of_the_expert_data_itself_on_a_deterministic_policy():
    """A policy that copies an unconfounded expert exactly is point-identified: w_t = 1."""
    scm = TabularSCM.random(3, 1, 2, torch.Generator().manual_seed(4), expert_concentration=1e-3)
    deterministic = torch.nn.functional.one_hot(scm.expert[:, 0].argmax(-1), 2).double()
    scm = TabularSCM(
        scm.initial, scm.latent, deterministic[:, None], scm.successor, scm.reward
    )  # one latent value: no confounding
    episodes = scm.sample(500, 3, torch.Generator().manual_seed(5))
    bounds = trajectory_bounds(episodes, deterministic, (0.0, 1.0))
    assert bounds.width == pytest.approx(0.0, abs=1e-12)
    assert bounds.lower == pytest.approx(float(episodes.returns().mean()))


def test_fit_tabular_recovers_the_exact_tables():
    g = torch.Generator().manual_seed(6)
    scm = TabularSCM.random(3, 2, 2, g, end_prob=0.0)
    fitted = fit_tabular(scm.sample(20000, 4, g), 3, 2)
    exact = scm.model(4)
    assert torch.allclose(fitted.propensity, exact.propensity, atol=0.02)
    assert torch.allclose(fitted.successor, exact.successor, atol=0.03)
    assert torch.allclose(fitted.reward, exact.reward, atol=0.02)
    assert fitted.expert_value == pytest.approx(exact.expert_value, abs=0.03)


def test_xor_bandit_no_policy_is_certified():
    scm = TabularSCM.xor_bandit()
    model = scm.model(1)
    assert scm.true_gamma() == math.inf
    assert model.expert_value == 1.0
    for p1 in torch.linspace(0, 1, 11, dtype=torch.float64):
        policy = torch.stack([1 - p1, p1])[None]
        assert scm.value(policy, 1) == pytest.approx(0.5)
        for gamma in (1.01, 2.0, 10.0, math.inf):
            bounds = dp_bounds(model, policy, 1, (0.0, 1.0), gamma)
            assert bounds.lower == pytest.approx(0.5 + 0.5 / gamma)
            cert = certify(gamma=gamma, worst_case=bounds.lower, expert_value=model.expert_value)
            assert cert.verdict == "cannot guarantee"
    _, worst = robust_policy(model, 1, (0.0, 1.0), math.inf)
    assert worst == pytest.approx(0.5)
    # only the plug-in (Γ = 1, no confounding assumed) "certifies", and it is wrong: truth 0.5
    _, plug_in = robust_policy(model, 1, (0.0, 1.0), 1.0)
    assert certify(gamma=1.0, worst_case=plug_in, expert_value=1.0).guaranteed


def test_robust_policy_maximises_the_lower_bound():
    g = torch.Generator().manual_seed(7)
    scm = TabularSCM.random(3, 2, 3, g)
    model, horizon = scm.model(3), 3
    for gamma in (1.0, 3.0, math.inf):
        policy, worst = robust_policy(model, horizon, (0.0, 1.0), gamma)
        assert dp_bounds(model, policy, horizon, (0.0, 1.0), gamma).lower == pytest.approx(worst)
        best_deterministic = max(
            dp_bounds(
                model,
                torch.nn.functional.one_hot(torch.tensor(choice), 3).double(),
                horizon,
                (0.0, 1.0),
                gamma,
            ).lower
            for choice in itertools.product(range(3), repeat=3)
        )
        assert worst >= best_deterministic - 1e-12


def test_robust_policy_certificate_without_confounding():
    """One latent value: the true Γ is 1, where the robust policy is the plug-in optimum and is
    certified (and truly beats the stochastic expert). The natural bounds do not know there is
    no confounding, and do not certify it."""
    g = torch.Generator().manual_seed(8)
    scm = TabularSCM.random(3, 1, 2, g)
    model, horizon = scm.model(3), 3
    assert scm.true_gamma() == 1.0
    policy, worst = robust_policy(model, horizon, (0.0, 1.0), 1.0)
    assert certify(gamma=1.0, worst_case=worst, expert_value=model.expert_value).guaranteed
    assert scm.value(policy, horizon) == pytest.approx(worst)
    assert worst > model.expert_value
    _, natural = robust_policy(model, horizon, (0.0, 1.0), math.inf)
    cert = certify(gamma=math.inf, worst_case=natural, expert_value=model.expert_value)
    assert not cert.guaranteed


@pytest.mark.parametrize("bad", [0.5, float("nan"), "x", -1])
def test_bad_gamma_is_refused(bad):
    with pytest.raises(ValueError, match="gamma must be"):
        check_gamma(bad)


def test_bad_reward_range_and_out_of_range_rewards_are_refused():
    model = TabularSCM.xor_bandit().model(1)
    policy = torch.tensor([[0.5, 0.5]])
    with pytest.raises(ValueError, match="a <= 0 <= b"):
        dp_bounds(model, policy, 1, (0.2, 1.0))
    episodes = Episodes(
        torch.zeros(1, 1, dtype=torch.long),
        torch.zeros(1, 1, dtype=torch.long),
        torch.full((1, 1), 3.0),
        torch.ones(1, 1, dtype=torch.bool),
    )
    with pytest.raises(ValueError, match="outside the assumed reward range"):
        trajectory_bounds(episodes, policy, (0.0, 1.0))
    with pytest.raises(ValueError, match="policy must be"):
        dp_bounds(model, torch.ones(2, 2) / 2, 1, (0.0, 1.0))
    with pytest.raises(ValueError, match="prefix"):
        Episodes(
            torch.zeros(1, 2, dtype=torch.long),
            torch.zeros(1, 2, dtype=torch.long),
            torch.zeros(1, 2),
            torch.tensor([[False, True]]),
        )
