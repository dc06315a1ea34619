"""Metric values against hand-computed examples and closed forms (no scipy)."""

from __future__ import annotations

import json
import math
from itertools import pairwise
from statistics import NormalDist

import numpy as np
import pytest
import torch

from cil_torchrl.evaluation.metrics import (
    action_histogram,
    action_variation,
    aggregate_returns,
    binned_histogram,
    confusion_matrix,
    continuous_action_variation,
    l1_distance,
    mean_ci95,
    paired_gap,
    t_critical_value,
    total_variation,
)


def _t_closed_form(df: int, confidence: float) -> float:
    """Closed-form two-sided t critical values for df = 1, 2, 4 (Student-t quantile formulas)."""
    p = 0.5 + confidence / 2
    if df == 1:
        return math.tan(math.pi * (p - 0.5))
    if df == 2:
        return (2 * p - 1) / math.sqrt(2 * p * (1 - p))
    if df == 4:
        alpha = 4 * p * (1 - p)
        q = math.cos(math.acos(math.sqrt(alpha)) / 3) / math.sqrt(alpha)
        return 2 * math.sqrt(q - 1)
    raise AssertionError(df)


def _only_json_types(obj) -> bool:
    if isinstance(obj, dict):
        return all(isinstance(k, str) and _only_json_types(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(_only_json_types(v) for v in obj)
    return type(obj) in (int, float, bool, str) or obj is None


class TestTCritical:
    @pytest.mark.parametrize("df", [1, 2, 4])
    @pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
    def test_matches_closed_forms(self, df, confidence):
        assert t_critical_value(df, confidence) == pytest.approx(
            _t_closed_form(df, confidence), rel=1e-12
        )

    def test_table_values(self):
        # standard t-table entries (two-sided 95 %)
        for df, expected in [
            (3, 3.182446305),
            (9, 2.262157163),
            (29, 2.045229642),
            (100, 1.983971519),
        ]:
            assert t_critical_value(df) == pytest.approx(expected, abs=1e-9)

    def test_large_df_tends_to_normal_and_is_continuous(self):
        z = NormalDist().inv_cdf(0.975)
        assert t_critical_value(10**7) == pytest.approx(z, abs=1e-6)
        # exact series (df <= 1000) and Cornish-Fisher (df > 1000) agree across the switch
        assert t_critical_value(1001) == pytest.approx(t_critical_value(1000), abs=1e-5)
        assert t_critical_value(1000) > t_critical_value(1001) > z

    def test_decreasing_in_df(self):
        values = [t_critical_value(df) for df in range(1, 60)]
        assert all(a > b for a, b in pairwise(values))

    @pytest.mark.parametrize(
        "df, confidence", [(0, 0.95), (1.5, 0.95), (True, 0.95), (3, 1.0), (3, 0.0)]
    )
    def test_rejects_bad_arguments(self, df, confidence):
        with pytest.raises(ValueError):
            t_critical_value(df, confidence)


class TestMeanCI95:
    def test_known_data(self):
        stats = mean_ci95([1.0, 2.0, 3.0])
        half = _t_closed_form(2, 0.95) * 1.0 / math.sqrt(3)  # s = 1
        assert stats["mean"] == 2.0 and stats["std"] == pytest.approx(1.0) and stats["n"] == 3
        assert stats["half_width"] == pytest.approx(half, rel=1e-12)
        assert stats["ci95"] == pytest.approx([2.0 - half, 2.0 + half], rel=1e-12)

    def test_five_values(self):
        data = [2.0, 4.0, 4.0, 5.0, 10.0]  # mean 5, s^2 = (9+1+1+0+25)/4 = 9
        stats = mean_ci95(data)
        assert stats["std"] == pytest.approx(3.0)
        assert stats["half_width"] == pytest.approx(
            _t_closed_form(4, 0.95) * 3.0 / math.sqrt(5), rel=1e-12
        )

    def test_single_value_has_nan_interval(self):
        stats = mean_ci95([7.5])
        assert stats["mean"] == 7.5 and stats["n"] == 1
        assert math.isnan(stats["half_width"]) and math.isnan(stats["std"])
        assert all(math.isnan(v) for v in stats["ci95"])

    def test_accepts_tensor_numpy_and_list_alike(self):
        data = [0.5, 1.5, 4.0, -2.0]
        from_list = mean_ci95(data)
        # the values are exact in float32, and every input is computed in float64
        assert mean_ci95(torch.tensor(data, dtype=torch.float32)) == from_list
        assert mean_ci95(np.array(data)) == from_list
        assert _only_json_types(from_list)

    def test_dim_keeps_the_other_dims(self):
        values = torch.tensor([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]])
        stats = mean_ci95(values, dim=0)
        assert stats["mean"] == [2.0, 20.0]
        assert stats["half_width"][1] == pytest.approx(10 * stats["half_width"][0])
        assert mean_ci95(values.T, dim=1)["mean"] == [2.0, 20.0]

    def test_coverage_is_95_percent_for_small_n(self):
        # n = 5 normal samples: the t interval covers the true mean 95 % of the time (a z interval
        # would cover only ~88 %). 4000 replicates: binomial s.d. ~0.0035.
        gen = torch.Generator().manual_seed(0)
        samples = 3.0 + 2.0 * torch.randn(5, 4000, generator=gen, dtype=torch.float64)
        lo, hi = (torch.tensor(v) for v in mean_ci95(samples, dim=0)["ci95"])
        coverage = ((lo <= 3.0) & (hi >= 3.0)).double().mean().item()
        assert 0.935 < coverage < 0.965

    @pytest.mark.parametrize("bad", [[], [1.0, float("nan")], [[1.0, 2.0], [3.0]], ["a", "b"]])
    def test_rejects_bad_values(self, bad):
        with pytest.raises(ValueError):
            mean_ci95(bad)

    def test_rejects_bad_dim(self):
        with pytest.raises(ValueError, match="dim"):
            mean_ci95([1.0, 2.0], dim=1)


class TestAggregateReturns:
    def test_hand_example(self):
        stats = aggregate_returns([[1.0, 3.0], [3.0, 5.0], [2.0, 6.0]])  # per seed 2, 4, 4
        assert stats["per_seed"] == [2.0, 4.0, 4.0]
        assert stats["mean_return"] == pytest.approx(10 / 3)
        seed_sd = math.sqrt(((2 - 10 / 3) ** 2 + 2 * (4 - 10 / 3) ** 2) / 2)
        half = _t_closed_form(2, 0.95) * seed_sd / math.sqrt(3)
        assert stats["ci95"] == pytest.approx([10 / 3 - half, 10 / 3 + half])
        assert stats["std"] == pytest.approx(np.std([1, 3, 3, 5, 2, 6], ddof=1))
        assert (stats["n_seeds"], stats["n_episodes"]) == (3, 6)
        assert _only_json_types(stats)

    def test_ragged_seeds(self):
        stats = aggregate_returns([torch.tensor([1.0, 2.0, 3.0]), np.array([10.0])])
        assert stats["per_seed"] == [2.0, 10.0] and stats["n_episodes"] == 4
        assert stats["mean_return"] == 6.0  # mean of per-seed means, not of episodes (4.0)

    def test_over_episodes_pools(self):
        returns = torch.tensor([[1.0, 3.0], [3.0, 5.0]])
        stats = aggregate_returns(returns, over="episodes")
        assert stats["mean_return"] == 3.0
        assert stats["ci95"] == pytest.approx(mean_ci95([1.0, 3.0, 3.0, 5.0])["ci95"])

    def test_one_seed_is_honest(self):
        stats = aggregate_returns(np.array([[1.0, 2.0, 3.0]]))
        assert stats["mean_return"] == 2.0 and stats["n_seeds"] == 1
        assert all(math.isnan(v) for v in stats["ci95"])
        assert stats["std"] == pytest.approx(1.0)

    @pytest.mark.parametrize("bad", [[1.0, 2.0], torch.zeros(2, 2, 2), [[1.0], [float("inf")]], []])
    def test_rejects_bad_shapes(self, bad):
        with pytest.raises(ValueError):
            aggregate_returns(bad)

    def test_rejects_bad_over(self):
        with pytest.raises(ValueError, match="over"):
            aggregate_returns([[1.0]], over="steps")


class TestPairedGap:
    def test_hand_example(self):
        gap = paired_gap([3.0, 4.0, 5.0], [1.0, 3.0, 3.0])  # diffs 2, 1, 2
        assert gap["per_seed"] == [2.0, 1.0, 2.0]
        sd = math.sqrt(((2 - 5 / 3) ** 2 * 2 + (1 - 5 / 3) ** 2) / 2)
        assert gap["mean"] == pytest.approx(5 / 3)
        assert gap["half_width"] == pytest.approx(_t_closed_form(2, 0.95) * sd / math.sqrt(3))

    def test_paired_interval_removes_shared_seed_effects(self):
        # a seed effect shared by both methods cancels: constant difference -> zero width
        seed_effect = torch.tensor([0.0, 10.0, -7.0, 3.0])
        gap = paired_gap(seed_effect + 2.0, seed_effect)
        assert gap["mean"] == pytest.approx(2.0) and gap["half_width"] == pytest.approx(
            0.0, abs=1e-12
        )

    def test_episode_matrices_are_averaged_per_seed(self):
        gap = paired_gap(
            torch.tensor([[1.0, 3.0], [5.0, 7.0]]), torch.tensor([[0.0, 0.0], [1.0, 1.0]])
        )
        assert gap["per_seed"] == [2.0, 5.0]

    def test_rejects_unpaired(self):
        with pytest.raises(ValueError, match="seeds"):
            paired_gap([1.0, 2.0], [1.0, 2.0, 3.0])
        with pytest.raises(ValueError, match="shape"):
            paired_gap(torch.zeros(2, 2, 2), torch.zeros(2, 2, 2))


class TestDistances:
    def test_hand_values(self):
        p, q = [0.2, 0.5, 0.3], [0.4, 0.4, 0.2]
        assert l1_distance(p, q) == pytest.approx(0.4)
        assert total_variation(p, q) == pytest.approx(0.2)

    def test_bounds_on_disjoint_support(self):
        assert l1_distance([1.0, 0.0], [0.0, 1.0]) == 2.0
        assert total_variation([1.0, 0.0], [0.0, 1.0]) == 1.0
        assert l1_distance([0.3, 0.7], [0.3, 0.7]) == 0.0

    def test_tv_is_half_l1_and_batched(self):
        gen = torch.Generator().manual_seed(1)
        p = torch.rand(6, 4, generator=gen)
        q = torch.rand(6, 4, generator=gen)
        p, q = p / p.sum(-1, keepdim=True), q / q.sum(-1, keepdim=True)
        l1, tv = l1_distance(p, q), total_variation(p, q)
        assert len(l1) == 6
        assert tv == pytest.approx([v / 2 for v in l1])
        assert l1 == pytest.approx((p - q).abs().sum(-1).tolist())

    def test_reference_numbers_are_total_variation(self):
        # Causal-RL's "l1_distance" on the histograms (P(Y=0), P(Y=1)) is 0.5 * sum |p - q|
        p, q = [0.25, 0.75], [0.35, 0.65]
        assert total_variation(p, q) == pytest.approx(0.5 * (0.1 + 0.1))
        assert l1_distance(p, q) == pytest.approx(2 * total_variation(p, q))

    @pytest.mark.parametrize(
        "p, q, match",
        [
            ([0.5, 0.6], [0.5, 0.5], "sum to 1"),
            ([1.2, -0.2], [0.5, 0.5], "negative"),
            ([0.5, 0.5], [1.0 / 3] * 3, "shape"),
            ([0.5, float("nan")], [0.5, 0.5], "NaN"),
        ],
    )
    def test_rejects_non_distributions(self, p, q, match):
        with pytest.raises(ValueError, match=match):
            l1_distance(p, q)


class TestHistograms:
    def test_action_histogram(self):
        actions = torch.tensor([[0, 4, 4, 1], [4, 1, 0, 0]])
        assert action_histogram(actions, n=5) == [3 / 8, 2 / 8, 0.0, 0.0, 3 / 8]
        assert action_histogram(actions, n=5, normalize=False) == [3.0, 2.0, 0.0, 0.0, 3.0]

    def test_mask_ignores_padding(self):
        actions = torch.tensor([[1, 1, 0], [2, 0, 0]])
        mask = torch.tensor([[True, True, True], [True, False, False]])
        assert action_histogram(actions, 3, mask=mask, normalize=False) == [1.0, 2.0, 1.0]

    def test_float_integral_values_accepted(self):
        assert action_histogram(np.array([0.0, 1.0, 1.0]), 2) == pytest.approx([1 / 3, 2 / 3])

    @pytest.mark.parametrize(
        "values, n, match",
        [
            ([0, 3], 3, r"\[0, 2\]"),
            ([-1, 0], 3, r"\[0, 2\]"),
            ([0.5], 2, "integer"),
            ([0], 0, "positive"),
        ],
    )
    def test_rejects_bad_categories(self, values, n, match):
        with pytest.raises(ValueError, match=match):
            action_histogram(values, n)

    def test_rejects_bad_mask(self):
        with pytest.raises(ValueError, match="shape"):
            action_histogram([0, 1], 2, mask=[True])
        with pytest.raises(ValueError, match="selects no value"):
            action_histogram([0, 1], 2, mask=[False, False])

    def test_binned_histogram(self):
        hist = binned_histogram([-1.0, -0.5, 0.0, 0.2, 1.0, 0.99], bins=4, range=(-1.0, 1.0))
        assert hist["edges"] == [-1.0, -0.5, 0.0, 0.5, 1.0]
        # bins are [lo, hi) except the last, which also holds 1.0
        assert hist["probs"] == pytest.approx([1 / 6, 1 / 6, 2 / 6, 2 / 6])

    def test_binned_histogram_rejects_out_of_range(self):
        with pytest.raises(ValueError, match="outside range"):
            binned_histogram([0.0, 2.0], bins=2, range=(-1.0, 1.0))
        with pytest.raises(ValueError, match="low < high"):
            binned_histogram([0.0], bins=2, range=(1.0, 1.0))


class TestConfusionMatrix:
    def test_hand_example(self):
        expert = [0, 0, 0, 1, 1, 2]
        imitator = [0, 1, 0, 1, 1, 0]
        cm = confusion_matrix(expert, imitator, n=3)
        assert cm["counts"] == [[2, 1, 0], [0, 2, 0], [1, 0, 0]]
        assert cm["normalized"][0] == pytest.approx([2 / 3, 1 / 3, 0.0])
        assert cm["normalized"][2] == [1.0, 0.0, 0.0]
        assert cm["accuracy"] == pytest.approx(4 / 6) and cm["n"] == 6

    def test_unseen_expert_action_gives_nan_row(self):
        cm = confusion_matrix([0, 0], [0, 1], n=3)
        assert all(math.isnan(v) for v in cm["normalized"][1] + cm["normalized"][2])
        assert cm["counts"][1] == [0, 0, 0]

    def test_mask_and_batched_episodes(self):
        expert = torch.tensor([[0, 1, 1], [1, 0, 0]])
        imitator = torch.tensor([[0, 1, 0], [1, 1, 1]])
        mask = torch.tensor([[True, True, False], [True, True, False]])
        cm = confusion_matrix(expert, imitator, 2, mask=mask)
        assert cm["counts"] == [[1, 1], [0, 2]]

    def test_shape_mismatch(self):
        with pytest.raises(ValueError, match="shape"):
            confusion_matrix([0, 1], [0, 1, 1], 2)


class TestActionVariation:
    def test_hand_example(self):
        actions = [0, 1, 1, 2, 2, 2, 0, 0]
        w = [1, 1, 1, 1, 0, 0, 0, 0]
        v = action_variation(actions, w, n=3)
        assert v["p_w1"] == [0.25, 0.5, 0.25]
        assert v["p_w0"] == [0.5, 0.0, 0.5]
        assert v["variation"] == [-0.25, 0.5, -0.25]
        assert (v["n_w1"], v["n_w0"]) == (4, 4)
        assert sum(v["variation"]) == pytest.approx(0.0)

    def test_policy_ignoring_w_has_zero_variation(self):
        actions = torch.tensor([0, 1, 2, 3, 4] * 4)
        w = torch.tensor([0] * 10 + [1] * 10)
        assert action_variation(actions, w, n=5)["variation"] == [0.0] * 5

    def test_mask(self):
        v = action_variation([1, 0, 1, 1], [0, 0, 1, 1], 2, mask=[True, False, True, True])
        assert v["p_w0"] == [0.0, 1.0] and v["n_w0"] == 1

    def test_empty_group_and_non_binary_w(self):
        with pytest.raises(ValueError, match="W=1"):
            action_variation([0, 1], [0, 0], 2)
        with pytest.raises(ValueError, match="binary"):
            action_variation([0, 1], [0, 2], 2)
        with pytest.raises(ValueError, match="shape"):
            action_variation([0, 1], [0, 1, 1], 2)

    def test_continuous_scalar_actions(self):
        v = continuous_action_variation([0.1, 0.3, -0.2, -0.4, 0.0], w=[1, 1, 0, 0, 0])
        assert v["mean_w1"] == pytest.approx(0.2) and v["mean_w0"] == pytest.approx(-0.2)
        assert v["mean_difference"] == pytest.approx(0.4)
        assert v["std_w1"] == pytest.approx(np.std([0.1, 0.3], ddof=1))
        assert (v["n_w1"], v["n_w0"]) == (2, 3)
        assert _only_json_types(v)

    def test_continuous_vector_actions_and_mask(self):
        actions = torch.tensor(
            [[[1.0, 0.0], [3.0, 2.0]], [[5.0, 4.0], [100.0, 100.0]]]
        )  # [E=2, T=2, D=2]
        w = torch.tensor([[1, 1], [0, 0]])
        mask = torch.tensor([[True, True], [True, False]])
        v = continuous_action_variation(actions, w, mask=mask)
        assert v["mean_w1"] == [2.0, 1.0] and v["mean_w0"] == [5.0, 4.0]
        assert v["mean_difference"] == [-3.0, -3.0]
        assert all(math.isnan(s) for s in v["std_w0"])  # one value in the group

    def test_continuous_shape_errors(self):
        with pytest.raises(ValueError, match="shape"):
            continuous_action_variation(torch.zeros(3, 2, 2), [0, 1, 1])


def test_outputs_are_json_serialisable():
    outputs = [
        mean_ci95([1.0, 2.0]),
        aggregate_returns(torch.ones(2, 3)),
        paired_gap([1.0, 2.0], [0.0, 0.5]),
        confusion_matrix([0, 1], [1, 1], 2),
        action_variation([0, 1], [0, 1], 2),
        binned_histogram([0.0], 1, (0.0, 1.0)),
    ]
    for out in outputs:
        assert _only_json_types(out), out
        json.dumps(out)
