"""AdjustmentSetTransform: exactly Z_t reaches the learner, online and offline alike."""

from __future__ import annotations

from itertools import pairwise

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from cil_torchrl.envs import Variable
from cil_torchrl.transforms import AdjustmentSetTransform, Slot
from tests._toy_env import MockConfoundedEnv

T = 4
VARIABLES = (*MockConfoundedEnv.variables, MockConfoundedEnv.action)
KEYS = {"U": ("latent", "U"), "Z": ("observed", "Z"), "W": ("observed", "W"), "X": "action"}


def make(z_sets, window=None, horizon=T, **kwargs) -> AdjustmentSetTransform:
    return AdjustmentSetTransform(
        z_sets, MockConfoundedEnv.node_index(horizon), VARIABLES, horizon, window, **kwargs
    )


def random_z_sets(seed: int, horizon: int = T) -> dict[str, set[str]]:
    """Each observed node before X_t joins Z_t with probability 1/2."""
    g = torch.Generator().manual_seed(seed)
    out = {}
    for t in range(horizon):
        candidates = [f"{v}{s}" for s in range(t + 1) for v in ("Z", "W")] + [
            f"X{s}" for s in range(t)
        ]
        keep = torch.rand(len(candidates), generator=g) < 0.5
        out[f"X{t}"] = {c for c, k in zip(candidates, keep.tolist(), strict=True) if k}
    return out


@pytest.fixture(scope="module")
def episodes():
    """Eight expert episodes [8, T] (no crashes), without any learner view."""
    env = MockConfoundedEnv(horizon=T, batch_size=(8,), seed=1)
    return env.rollout(T, env.expert_policy())


def segments(rollout):
    """(env, start, stop) of every complete-from-reset episode in a [N, L] rollout."""
    out = []
    for b in range(rollout.batch_size[0]):
        steps = rollout["step_count"][b, :, 0]
        starts = (steps == 0).nonzero().squeeze(-1).tolist() + [rollout.batch_size[1]]
        out += [(b, s, e) for s, e in pairwise(starts)]
    return out


def assert_online_equals_offline(transform, rollout):
    checked = 0
    for b, s, e in segments(rollout):
        episode = rollout[b, s:e].exclude("observation", "observation_mask", "next").unsqueeze(0)
        offline = transform(episode.clone())
        torch.testing.assert_close(
            offline["observation"][0], rollout["observation"][b, s:e], rtol=0, atol=0
        )
        assert torch.equal(offline["observation_mask"][0], rollout["observation_mask"][b, s:e])
        checked += e - s
    assert checked > 0


class TestLayout:
    def test_slots_grouped_by_variable_then_time(self):
        t = make(MockConfoundedEnv.causal_z_sets(T))
        assert t.slots == tuple(Slot("Z", s) for s in range(T)) + tuple(
            Slot("X", s) for s in range(T - 1)
        )
        assert t.observation_size == 3 * T + 2 * (T - 1)

    def test_encoding_values(self, episodes):
        t = make({"X2": {"Z1", "W2", "X0"}})
        assert t.slots == (Slot("Z", 1), Slot("W", 2), Slot("X", 0))
        out = t(episodes.clone())
        obs, mask = out["observation"], out["observation_mask"]
        z1 = episodes["observed", "Z"][:, 1]
        w2 = episodes["observed", "W"][:, 2]
        x0 = episodes["action"][:, 0]
        expected = torch.cat(
            [
                torch.nn.functional.one_hot(z1, 3).float(),
                (w2 - 1.0) / 2.0,
                torch.nn.functional.one_hot(x0, 2).float(),
            ],
            -1,
        )
        torch.testing.assert_close(obs[:, 2], expected)
        assert mask[:, 2].all()
        assert not mask[:, [0, 1, 3]].any() and not obs[:, [0, 1, 3]].any()

    def test_missing_actions_get_the_empty_set(self, episodes):
        out = make({"X1": {"Z0"}})(episodes.clone())
        assert (
            out["observation_mask"][:, 1].all() and not out["observation_mask"][:, [0, 2, 3]].any()
        )

    def test_accepts_an_imitation_result(self):
        class Result:
            imitable, z_sets, reason = True, {"X0": frozenset({"Z0"})}, ""

        assert make(Result()).slots == (Slot("Z", 0),)
        Result.imitable, Result.reason = False, "Y <- U -> X is open"
        with pytest.raises(ValueError, match="not imitable: Y <- U -> X is open"):
            make(Result())


class TestExactlyZ:
    @pytest.mark.parametrize("seed", [0, 1, 2])
    @pytest.mark.parametrize("window", [None, 2, T])
    def test_perturbing_a_node_changes_exactly_the_steps_conditioning_on_it(
        self, episodes, seed, window
    ):
        z_sets = random_z_sets(seed)
        t = make(z_sets, window)
        base = t(episodes.clone())["observation"]
        for node, (var, s) in MockConfoundedEnv.node_index(T).items():
            perturbed = episodes.clone()
            value = perturbed.get(KEYS[var])
            if var == "W":
                value[:, s] = torch.where(value[:, s] < 1.0, value[:, s] + 1.0, value[:, s] - 1.0)
            else:
                value[:, s] = (value[:, s] + 1) % VARIABLES[["U", "Z", "W", "X"].index(var)].n
            changed = (t(perturbed)["observation"] != base).any(-1).all(0)
            unchanged = (t(perturbed)["observation"] == base).all(-1).all(0)
            expected = torch.tensor(
                [node in z_sets[f"X{a}"] and (window is None or a - s < window) for a in range(T)]
            )
            assert torch.equal(changed, expected), node
            assert torch.equal(unchanged, ~expected), node

    def test_latents_are_never_read(self, episodes):
        t = make(MockConfoundedEnv.naive_z_sets(T))
        assert ("latent", "U") not in t.in_keys
        out = t(episodes.exclude("latent").clone())
        torch.testing.assert_close(out["observation"], t(episodes.clone())["observation"])


class TestOnline:
    @pytest.mark.parametrize("window", [None, 1, 2])
    @pytest.mark.parametrize("batch_size", [(), (3,)])
    def test_rollout_with_partial_resets_matches_offline(self, window, batch_size):
        env = MockConfoundedEnv(horizon=T, batch_size=batch_size, seed=3, crash_prob=0.3)
        transform = make(random_z_sets(5), window)
        tenv = TransformedEnv(env, transform)
        rollout = tenv.rollout(4 * T, tenv.expert_policy(), break_when_any_done=False)
        if not batch_size:
            rollout = rollout.unsqueeze(0)
        assert (rollout["step_count"][..., 1:, 0] == 0).any(), "no reset inside the rollout"
        assert_online_equals_offline(transform, rollout)
        # the "next" view at step t is the view at step t + 1 of the same episode
        continuing = ~rollout["next", "done"][..., :-1, 0]
        assert torch.equal(
            rollout["next", "observation"][..., :-1, :][continuing],
            rollout["observation"][..., 1:, :][continuing],
        )

    def test_collector_batches_match_offline(self):
        env = MockConfoundedEnv(horizon=T, batch_size=(3,), seed=4, crash_prob=0.2)
        transform = make(MockConfoundedEnv.naive_z_sets(T))
        tenv = TransformedEnv(env, transform)
        collector = Collector(
            tenv,
            tenv.expert_policy(),
            frames_per_batch=3 * 3 * T,
            total_frames=6 * 3 * T,
            auto_register_policy_transforms=False,
        )
        try:
            for batch in collector:
                assert_online_equals_offline(transform, batch)
        finally:
            collector.shutdown()

    @pytest.mark.parametrize("window", [None, 2])
    @pytest.mark.parametrize("batch_size", [(), (2,)])
    @pytest.mark.parametrize("exclude_latent", [False, True])
    def test_check_env_specs(self, window, batch_size, exclude_latent):
        env = MockConfoundedEnv(horizon=T, batch_size=batch_size, seed=0)
        transform = make(MockConfoundedEnv.causal_z_sets(T), window, exclude_latent=exclude_latent)
        tenv = TransformedEnv(env, transform)
        check_env_specs(tenv)
        spec = tenv.observation_spec
        assert spec["observation"].shape == (*batch_size, transform.observation_size)
        assert spec["observation_mask"].dtype == torch.bool
        assert ("latent" in spec.keys(True)) != exclude_latent
        rollout = tenv.rollout(T, tenv.expert_policy())
        assert ("latent" in rollout) != exclude_latent
        assert ("observed", "Z") in rollout.keys(True)

    def test_history_holds_one_value_per_slot(self):
        env = MockConfoundedEnv(horizon=50, batch_size=(5,), seed=0)
        transform = make(MockConfoundedEnv.naive_z_sets(50), horizon=50)
        TransformedEnv(env, transform).reset()
        assert sum(h.numel() for h in transform._history) == 5 * transform.observation_size
        windowed = make(MockConfoundedEnv.naive_z_sets(50), window=3, horizon=50)
        TransformedEnv(MockConfoundedEnv(horizon=50, batch_size=(5,), seed=0), windowed).reset()
        assert sum(h.numel() for h in windowed._history) == 5 * (
            3 * 3 + 3 * 2 + 3 * 2
        )  # rings of 3 steps

    def test_step_before_reset_is_an_error(self):
        env = MockConfoundedEnv(horizon=T, batch_size=(2,), seed=0)
        tenv = TransformedEnv(env, make(MockConfoundedEnv.causal_z_sets(T)))
        td = env.reset()
        td["action"] = td["expert_action"]
        with pytest.raises(RuntimeError, match="reset before"):
            tenv.step(td)


class TestWindow:
    def test_slots_are_lags_and_old_nodes_are_dropped(self):
        t = make(MockConfoundedEnv.naive_z_sets(T), window=2)
        assert t.slots == (Slot("Z", 0), Slot("Z", 1), Slot("W", 0), Slot("W", 1), Slot("X", 1))
        assert t.dropped["X2"] == {"Z0", "W0", "X0"}
        assert "X1" not in t.dropped

    def test_lag_slots_read_the_value_lag_steps_back(self, episodes):
        t = make(MockConfoundedEnv.naive_z_sets(T), window=3)
        obs = t(episodes.clone())["observation"]
        z = torch.nn.functional.one_hot(episodes["observed", "Z"], 3).float()
        for step in range(T):
            for lag in range(3):
                expected = z[:, step - lag] if step >= lag else torch.zeros_like(z[:, 0])
                torch.testing.assert_close(obs[:, step, 3 * lag : 3 * lag + 3], expected)


class TestReplayBuffer:
    def test_one_storage_serves_every_learner(self, episodes):
        storage = LazyTensorStorage(8)
        causal, naive = (
            make(MockConfoundedEnv.causal_z_sets(T)),
            make(MockConfoundedEnv.naive_z_sets(T)),
        )
        buffers = [
            TensorDictReplayBuffer(storage=storage, transform=t, batch_size=5)
            for t in (causal, naive)
        ]
        buffers[0].extend(episodes)
        assert "observation" not in storage[:8]
        for buffer, t in zip(buffers, (causal, naive), strict=True):
            sample = buffer.sample()
            assert sample["observation"].shape == (5, T, t.observation_size)
            expected = t(episodes[sample["index"][:, 0]].clone())
            torch.testing.assert_close(sample["observation"], expected["observation"])


class TestBadInput:
    @pytest.mark.parametrize(
        "z_sets, message",
        [
            ({"X1": {"U0"}}, "latent node 'U0'"),
            ({"X1": {"Z2"}}, "'Z2', which is not before its action"),
            ({"X1": {"X1"}}, "'X1', which is not before its action"),
            ({"X1": {"Q0"}}, "unknown conditioning"),
            ({"Q1": {"Z0"}}, "unknown action"),
            ({"X1": {"Z0"}, "Z1": set()}, "several variables"),
            ({}, "z_sets is empty"),
            ({"X1": "Z0"}, "collection of node names"),
        ],
    )
    def test_bad_z_sets(self, z_sets, message):
        with pytest.raises(ValueError, match=message):
            make(z_sets)

    def test_action_outside_horizon(self):
        with pytest.raises(ValueError, match="outside 0..1"):
            AdjustmentSetTransform(
                {"X3": {"Z0"}}, MockConfoundedEnv.node_index(4), VARIABLES, horizon=2
            )

    def test_node_times_come_from_the_index(self):
        index = MockConfoundedEnv.node_index(T) | {"V0": ("Z", 9)}
        with pytest.raises(ValueError, match="not before"):
            AdjustmentSetTransform({"X1": {"V0"}}, index, VARIABLES, T)

    @pytest.mark.parametrize(
        "kwargs, message", [({"horizon": 0}, "horizon"), ({"window": 0}, "window")]
    )
    def test_bad_horizon_or_window(self, kwargs, message):
        with pytest.raises(ValueError, match=message):
            AdjustmentSetTransform(
                MockConfoundedEnv.causal_z_sets(T),
                MockConfoundedEnv.node_index(T),
                VARIABLES,
                **{"horizon": T, **kwargs},
            )

    def test_bad_variables_or_index(self):
        with pytest.raises(ValueError, match="Variable"):
            AdjustmentSetTransform(
                MockConfoundedEnv.causal_z_sets(T), MockConfoundedEnv.node_index(T), ("Z", "X"), T
            )
        with pytest.raises(ValueError, match="causal diagram"):
            AdjustmentSetTransform(MockConfoundedEnv.causal_z_sets(T), object(), VARIABLES, T)
        with pytest.raises(ValueError, match="must be \\(variable, time\\)"):
            AdjustmentSetTransform(MockConfoundedEnv.causal_z_sets(T), {"Z0": "Z"}, VARIABLES, T)

    def test_forward_rejects_bad_episodes(self, episodes):
        t = make(MockConfoundedEnv.causal_z_sets(T))
        with pytest.raises(ValueError, match="exceed the horizon"):
            t(episodes.reshape(-1).clone())
        with pytest.raises(ValueError, match="start at step 0"):
            t(episodes[:, 1:].clone())
        with pytest.raises(ValueError, match="unbatched"):
            t(episodes[0, 0].clone())
        bad = episodes.clone()
        bad["observed", "Z"][0, 0] = 7
        with pytest.raises(ValueError, match="must lie in 0..2"):
            t(bad)
        bad = episodes.clone()
        bad["action"] = bad["action"].float()
        with pytest.raises(ValueError, match="must hold integers"):
            t(bad)
        nan = episodes.clone()
        nan["observed", "W"][0, 0, 0] = float("nan")
        with pytest.raises(ValueError, match="NaN"):
            make(MockConfoundedEnv.naive_z_sets(T))(nan)


class TestFromEnv:
    def test_from_env_matches_the_node_index(self, episodes):
        env = MockConfoundedEnv(horizon=T, seed=0)
        t = AdjustmentSetTransform.from_env(
            env, MockConfoundedEnv.causal_z_sets(T), allow_invalid=True
        )
        assert t.is_pi_backdoor is False  # Z is only a proxy of the confounder U
        torch.testing.assert_close(
            t(episodes.clone())["observation"],
            make(MockConfoundedEnv.causal_z_sets(T))(episodes.clone())["observation"],
        )

    def test_naive_is_all_observed_before_each_action(self):
        env = MockConfoundedEnv(horizon=T, seed=0)
        t = AdjustmentSetTransform.naive(env)
        assert t.z_sets == {a: frozenset(z) for a, z in MockConfoundedEnv.naive_z_sets(T).items()}
        assert (
            AdjustmentSetTransform.naive(env, window=2).slots
            == make(MockConfoundedEnv.naive_z_sets(T), window=2).slots
        )

    def test_from_env_rejects_foreign_actions_and_diagram_latents(self):
        env = MockConfoundedEnv(horizon=T, seed=0)
        with pytest.raises(ValueError, match="not action nodes"):
            AdjustmentSetTransform.from_env(env, {"X9": set()})
        with pytest.raises(ValueError, match="latent node 'U0'"):
            AdjustmentSetTransform.from_env(env, {"X1": {"U0"}})
        with pytest.raises(ValueError, match="latent node 'Y4'"):
            AdjustmentSetTransform.from_env(env, {"X1": {f"Y{T}"}})

    def test_accepts_a_real_identification_result(self):
        from cil_torchrl.identify import CausalDiagram, find_pi_backdoor

        variables = (
            Variable("Z", "discrete", observed=True, n=2),
            Variable("W", "discrete", observed=True, n=2),
            Variable("X", "discrete", observed=True, n=2),
        )
        diagram = CausalDiagram(
            [("Z", "X"), ("X", "Y"), ("Z", "Y"), ("W", "X")], bidirected=[("W", "Y")], latent=["Y"]
        )
        result = find_pi_backdoor(diagram, "X", "Y")
        assert result.imitable
        t = AdjustmentSetTransform(result, diagram, variables, horizon=1)
        assert t.z_sets == {"X": frozenset({"Z", "W"})}  # W blocks X <- W <-> Y
        assert t.slots == (Slot("Z", 0), Slot("W", 0))

    def test_single_step_descendants_are_rejected(self):
        from cil_torchrl.identify import CausalDiagram

        variables = (
            Variable("Z", "discrete", observed=True, n=2),
            Variable("S", "discrete", observed=True, n=2),
            Variable("X", "discrete", observed=True, n=2),
        )
        diagram = CausalDiagram([("Z", "X"), ("X", "S"), ("S", "Y")], latent=["Y"])
        t = AdjustmentSetTransform({"X": {"Z"}}, diagram, variables, horizon=1)
        assert t.slots == (Slot("Z", 0),)
        with pytest.raises(ValueError, match="'S', which is not before its action"):
            AdjustmentSetTransform({"X": {"S"}}, diagram, variables, horizon=1)
