"""StepSlotTransform: each node of a growing Z reaches a sequence learner once, at its own step."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from cil_torchrl.envs import HighwayEnv
from cil_torchrl.transforms import AdjustmentSetTransform, StepSlotTransform, learner_episodes
from tests._toy_env import MockConfoundedEnv
from tests.transforms.test_adjustment import segments

T = 5
VARIABLES = (*MockConfoundedEnv.variables, MockConfoundedEnv.action)


def growing_z_sets(horizon: int = T) -> dict[str, set[str]]:
    """Z_t = {Z_0..Z_t} ∪ {X_0..X_{t-1}} ∪ {W_s : 2 <= s <= t}: W joins late, then stays."""
    return {
        f"X{t}": {f"Z{s}" for s in range(t + 1)}
        | {f"X{s}" for s in range(t)}
        | {f"W{s}" for s in range(2, t + 1)}
        for t in range(horizon)
    }


def make(z_sets, horizon: int = T) -> StepSlotTransform:
    return StepSlotTransform(z_sets, MockConfoundedEnv.node_index(horizon), VARIABLES, horizon)


@pytest.fixture(scope="module")
def episodes():
    env = MockConfoundedEnv(horizon=T, batch_size=(6,), seed=2)
    return env.rollout(T, env.expert_policy())


def test_step_features_are_the_exact_views_slots_read_once(episodes):
    """Every slot (V, s) of the exact view at step t equals step entry(V_s)'s features of V."""
    z_sets = growing_z_sets()
    exact = AdjustmentSetTransform(z_sets, MockConfoundedEnv.node_index(T), VARIABLES, T)(
        episodes.clone()
    )
    step = make(z_sets)(episodes.clone())
    widths = {"Z": 3, "W": 2, "X": 2}
    offsets = {"Z": 0, "W": 3, "X": 5}  # the step view's layout: Z_t, W_t, X_{t-1}
    assert make(z_sets).observation_size == 7
    checked = 0
    feature = 0
    for slot in AdjustmentSetTransform(z_sets, MockConfoundedEnv.node_index(T), VARIABLES, T).slots:
        w = widths[slot.variable]
        entry = slot.position + (slot.variable == "X")
        for t in range(T):
            in_z = bool(exact["observation_mask"][0, t, feature])
            assert in_z == (
                t >= entry and bool(step["observation_mask"][0, entry, offsets[slot.variable]])
            )
            if in_z:
                torch.testing.assert_close(
                    exact["observation"][:, t, feature : feature + w],
                    step["observation"][
                        :, entry, offsets[slot.variable] : offsets[slot.variable] + w
                    ],
                    rtol=0,
                    atol=0,
                )
                checked += 1
        feature += w
    assert checked == sum(len(z) for z in z_sets.values())
    # outside Z the features are zero; X_{-1} and W_0, W_1 never reach the learner
    assert (
        not step["observation_mask"][:, 0, 5:].any()
        and not step["observation_mask"][:, :2, 3:5].any()
    )
    assert (step["observation"][~step["observation_mask"]] == 0).all()
    assert torch.equal(step["is_init"][..., 0], episodes["step_count"][..., 0] == 0)


def test_size_does_not_grow_with_the_horizon():
    sizes = {h: make(MockConfoundedEnv.naive_z_sets(h), h).observation_size for h in (3, 30)}
    assert sizes == {3: 7, 30: 7}
    env = HighwayEnv(horizon=40, backend="torch", seed=0)
    naive = AdjustmentSetTransform.naive(env)
    assert StepSlotTransform.from_view(naive).observation_size == 17 < naive.observation_size


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_online_with_partial_resets_matches_offline(batch_size):
    env = MockConfoundedEnv(horizon=T, batch_size=batch_size, seed=3, crash_prob=0.3)
    transform = make(growing_z_sets())
    tenv = TransformedEnv(env, transform)
    check_env_specs(tenv)
    rollout = tenv.rollout(4 * T, tenv.expert_policy(), break_when_any_done=False)
    if not batch_size:
        rollout = rollout.unsqueeze(0)
    assert (rollout["step_count"][..., 1:, 0] == 0).any(), "no reset inside the rollout"
    for b, s, e in segments(rollout):
        episode = rollout[b, s:e].exclude("observation", "observation_mask", "next").unsqueeze(0)
        offline = transform(episode.clone())
        torch.testing.assert_close(
            offline["observation"][0], rollout["observation"][b, s:e], rtol=0, atol=0
        )
        assert torch.equal(offline["observation_mask"][0], rollout["observation_mask"][b, s:e])


def test_learner_episodes_keep_the_episode_layout():
    from cil_torchrl.pipeline import collect_episodes

    env = MockConfoundedEnv(horizon=T, batch_size=(4,), seed=0, crash_prob=0.2)
    episodes = collect_episodes(env, env.expert_policy(), 8, progress=False)
    data = learner_episodes(make(MockConfoundedEnv.naive_z_sets(T)), episodes)
    assert data.batch_size == (8, T) and data["observation"].shape == (8, T, 7)
    assert torch.equal(data["collector", "mask"], episodes["collector", "mask"])
    with pytest.raises(ValueError, match="collector"):
        learner_episodes(make(MockConfoundedEnv.naive_z_sets(T)), episodes.exclude("collector"))


def test_sets_that_do_not_only_grow_are_refused():
    # the causal sets {Z_t, X_{t-1}} forget Z_{t-1}: a recurrent state cannot
    with pytest.raises(ValueError, match="Z0 is in the Z set of X0 but not in that of X1"):
        make(MockConfoundedEnv.causal_z_sets(T))
    # W1 joins only at X3: it would have to be read at step 1, where it is not in Z
    late = {a: z - {"W1"} for a, z in MockConfoundedEnv.naive_z_sets(T).items()}
    late["X3"] |= {"W1"}
    late["X4"] |= {"W1"}
    with pytest.raises(ValueError, match="W1 is in the Z set of X3 but not in that of X1"):
        make(late)
    window = AdjustmentSetTransform(
        MockConfoundedEnv.naive_z_sets(T), MockConfoundedEnv.node_index(T), VARIABLES, T, window=2
    )
    with pytest.raises(ValueError, match="exact-history view"):
        StepSlotTransform.from_view(window)


def test_forward_rejects_bad_episodes(episodes):
    transform = make(MockConfoundedEnv.naive_z_sets(T))
    with pytest.raises(ValueError, match="step_count"):
        transform(episodes.exclude("step_count").clone())
    with pytest.raises(ValueError, match="start at step 0"):
        transform(episodes[:, 1:].clone())
    with pytest.raises(ValueError, match="unbatched"):
        transform(episodes[0, 0].clone())
