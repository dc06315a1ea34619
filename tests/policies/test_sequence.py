"""Sequence imitators: exact where an MLP is, long memory where a window is not, in collectors
too."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from cil_torchrl.envs import Variable
from cil_torchrl.pipeline import collect_episodes
from cil_torchrl.policies import (
    MIXTURE_COMPONENTS,
    fit_bc,
    fit_sequence_bc,
    make_bc_actor,
    make_sequence_actor,
    sequence_env_transforms,
)
from cil_torchrl.transforms import (
    AdjustmentSetTransform,
    StepSlotTransform,
    learner_episodes,
    learner_steps,
)
from tests._toy_env import MockConfoundedEnv
from tests.policies._data import TABLE

C3 = Variable("C", "discrete", observed=True, n=3)
X3 = Variable("X", "discrete", observed=True, n=3)


def full_history(horizon: int, actions: bool = True) -> dict[str, set[str]]:
    """Z_t = {C_0..C_t} (∪ {X_0..X_{t-1}}): sets that only grow."""
    return {
        f"X{t}": {f"C{s}" for s in range(t + 1)}
        | ({f"X{s}" for s in range(t)} if actions else set())
        for t in range(horizon)
    }


def index(horizon: int) -> dict[str, tuple[str, int]]:
    return {f"{v}{t}": (v, t) for t in range(horizon) for v in "CX"}


def episodes(n: int, horizon: int, policy, *, seed: int, n_c: int = 3) -> TensorDict:
    """Episodes [n, horizon] of iid covariates C_t ~ U{0..n_c-1} and X_t ~ policy(C_0, C_t)."""
    g = torch.Generator().manual_seed(seed)
    c = torch.randint(0, n_c, (n, horizon), generator=g)
    x = torch.stack([policy(c[:, 0], c[:, t], g) for t in range(horizon)], 1)
    steps = torch.arange(horizon).expand(n, horizon)
    return TensorDict(
        {
            ("observed", "C"): c,
            "action": x,
            "step_count": steps.unsqueeze(-1),
            ("collector", "mask"): torch.ones(n, horizon, dtype=torch.bool),
        },
        [n, horizon],
    )


def table_policy(c0, ct, g):
    """X_t ~ TABLE[(C_0 + C_t) mod 3]: the first and the current covariate matter."""
    return torch.multinomial(TABLE[(c0 + ct) % 3], 1, generator=g).squeeze(-1)


def sequence_probs(actor, data) -> torch.Tensor:
    with torch.no_grad(), set_recurrent_mode(True):
        return actor.get_dist(data.exclude("action")).probs


class TestShortHorizonToy:
    """H = 3, X_t ~ TABLE[(C_0 + C_t) mod 3]: an MLP on the exact view, a GRU and a causal
    transformer are all exact."""

    H = 3

    @pytest.fixture(scope="class")
    @classmethod
    def fitted(cls):
        H = cls.H
        z_sets = full_history(H)
        variables = (C3, X3)
        train = episodes(3000, H, table_policy, seed=0)
        test = episodes(300, H, table_policy, seed=1)
        torch.manual_seed(0)
        mlp_view = AdjustmentSetTransform(z_sets, index(H), variables, H)
        mlp = make_bc_actor(mlp_view.observation_size, X3, H, hidden=(64,))
        fit_bc(
            mlp,
            learner_steps(mlp_view, train),
            epochs=30,
            batch_size=256,
            lr=3e-3,
            patience=5,
            progress=False,
        )
        probs = {}
        step_view = StepSlotTransform(z_sets, index(H), variables, H)
        for cell in ("gru", "transformer"):
            actor = make_sequence_actor(
                step_view.observation_size, X3, H, cell=cell, recurrent_size=32, hidden=(32,)
            )
            fit_sequence_bc(
                actor,
                learner_episodes(step_view, train),
                epochs=30,
                batch_size=64,
                lr=3e-3,
                patience=5,
                progress=False,
            )
            probs[cell] = sequence_probs(actor, learner_episodes(step_view, test))
        with torch.no_grad():
            probs["mlp"] = mlp.get_dist(mlp_view(test.clone())).probs
        truth = TABLE[(test["observed", "C"][:, :1] + test["observed", "C"]) % 3]
        return probs, truth

    def test_all_recover_the_conditional_and_agree(self, fitted):
        probs, truth = fitted
        tv = {name: 0.5 * (p - truth).abs().sum(-1).mean().item() for name, p in probs.items()}
        assert all(v < 0.05 for v in tv.values()), str(tv)
        # each estimate carries its own finite-sample error (up to 0.05 from the truth), so two
        # exact learners may disagree by up to the sum; 0.075 still fails any systematic gap
        for cell in ("gru", "transformer"):
            gap = 0.5 * (probs["mlp"] - probs[cell]).abs().sum(-1).mean().item()
            assert gap < 0.075, (cell, gap)


class TestLongMemory:
    """X_t = C_0 (95 %), C_t iid bits, H = 21: at t = 20 the covariate that matters is 20 steps
    back."""

    H = 21

    @staticmethod
    def copy_first(c0, ct, g):
        flip = torch.rand(c0.shape, generator=g) < 0.05
        return torch.where(flip, 1 - c0, c0)

    @pytest.mark.parametrize("cell", ["gru", "transformer"])
    def test_sequence_model_remembers_what_a_two_step_window_cannot(self, cell):
        z_sets = full_history(self.H, actions=False)  # past actions would leak C_0
        variables = (
            Variable("C", "discrete", observed=True, n=2),
            Variable("X", "discrete", observed=True, n=2),
        )
        x2 = variables[1]
        train = episodes(400, self.H, self.copy_first, seed=0, n_c=2)
        test = episodes(400, self.H, self.copy_first, seed=1, n_c=2)
        torch.manual_seed(0)
        step_view = StepSlotTransform(z_sets, index(self.H), variables, self.H)
        gru = make_sequence_actor(
            step_view.observation_size, x2, self.H, cell=cell, recurrent_size=16, hidden=(16,)
        )
        fit_sequence_bc(
            gru,
            learner_episodes(step_view, train),
            epochs=40,
            batch_size=20,
            lr=1e-2,
            patience=10,
            progress=False,
        )
        window = AdjustmentSetTransform(z_sets, index(self.H), variables, self.H, window=2)
        assert "C0" in window.dropped["X20"]
        mlp = make_bc_actor(window.observation_size, x2, self.H, hidden=(32,))
        fit_bc(
            mlp,
            learner_steps(window, train),
            epochs=30,
            batch_size=256,
            lr=3e-3,
            patience=5,
            progress=False,
        )
        c0 = test["observed", "C"][:, 0]
        gru_acc = (
            (sequence_probs(gru, learner_episodes(step_view, test))[:, 20].argmax(-1) == c0)
            .float()
            .mean()
        )
        with torch.no_grad():
            mlp_acc = (
                (mlp.get_dist(window(test.clone())).probs[:, 20].argmax(-1) == c0).float().mean()
            )
        # the best achievable agreement with C_0 is 1, chance is 0.5
        assert gru_acc > 0.95, float(gru_acc)
        assert abs(float(mlp_acc) - 0.5) < 0.1, float(mlp_acc)


class TestContinuous:
    @pytest.mark.parametrize("cell", ["lstm", "transformer"])
    def test_gaussian_head_fits_a_delayed_mean(self, cell):
        """A_t ~ N(0.5 (C_0 - 1), 0.2^2): the location recovers 0.5 (C_0 - 1) at every step."""
        H = 6
        steer = Variable("X", "continuous", observed=True, low=-2.0, high=2.0)
        data = episodes(
            600,
            H,
            lambda c0, ct, g: 0.5 * (c0 - 1.0) + 0.2 * torch.randn(c0.shape, generator=g),
            seed=0,
        )
        view = StepSlotTransform(full_history(H, actions=False), index(H), (C3, steer), H)
        torch.manual_seed(0)
        actor = make_sequence_actor(
            view.observation_size, steer, H, cell=cell, recurrent_size=16, hidden=(16,)
        )
        fit_sequence_bc(
            actor,
            learner_episodes(view, data),
            epochs=40,
            batch_size=32,
            lr=1e-2,
            patience=10,
            progress=False,
        )
        test = episodes(200, H, lambda c0, ct, g: torch.zeros(c0.shape), seed=1)
        with torch.no_grad(), set_recurrent_mode(True):
            dist = actor.get_dist(learner_episodes(view, test).exclude("action"))
        target = 0.5 * (test["observed", "C"][:, :1].float() - 1.0)
        assert (dist.mean - target).abs().mean() < 0.05  # the three means lie 0.5 apart
        assert (dist.stddev - 0.2).abs().mean() < 0.05

    def test_mixture_head(self):
        """``distribution="mixture"`` puts the same mixture head on the recurrent features."""
        H = 3
        steer = Variable("X", "continuous", observed=True, low=-1.0, high=1.0)
        data = episodes(8, H, lambda c0, ct, g: torch.zeros(c0.shape), seed=0)
        view = StepSlotTransform(full_history(H, actions=False), index(H), (C3, steer), H)
        actor = make_sequence_actor(
            view.observation_size, steer, H, cell="gru", recurrent_size=8, distribution="mixture"
        )
        with torch.no_grad(), set_recurrent_mode(True):
            dist = actor.get_dist(learner_episodes(view, data).exclude("action"))
        assert type(dist).__name__ == "GaussianMixture"
        assert dist.mixture_distribution.logits.shape == (8, H, MIXTURE_COMPONENTS)
        assert dist.sample().shape == (8, H)


@pytest.mark.parametrize("cell", ["gru", "lstm", "transformer"])
def test_collector_steps_match_the_offline_recurrent_pass(cell):
    """Step by step in a collector (state carried, reset at every episode start, across batches)
    the actor's logits equal one recurrent pass over the collected rows."""
    H = 4
    env = MockConfoundedEnv(horizon=H, batch_size=(3,), seed=0, crash_prob=0.3)
    view = StepSlotTransform(
        MockConfoundedEnv.naive_z_sets(H),
        MockConfoundedEnv.node_index(H),
        (*env.variables, env.action),
        H,
    )
    torch.manual_seed(0)
    actor = make_sequence_actor(
        view.observation_size, env.action, H, cell=cell, recurrent_size=8, hidden=(8,)
    )
    tenv = TransformedEnv(env, Compose(view, sequence_env_transforms(actor)))
    collector = Collector(
        tenv,
        actor,
        frames_per_batch=3 * 2 * H,
        total_frames=2 * 3 * 2 * H,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
    )
    state = {"gru": "recurrent_state", "lstm": "recurrent_state_h", "transformer": "context"}[cell]
    try:
        for i, batch in enumerate(collector):
            assert batch["is_init"][:, 1:].any(), "no episode start inside the batch"
            if i:  # a later batch starts mid-episode: its first state is carried over, not zero
                assert batch[state][:, 0].abs().sum() > 0
            with torch.no_grad(), set_recurrent_mode(True):
                offline = actor.get_dist(batch.exclude("logits", "action", "next")).logits
            torch.testing.assert_close(
                offline, batch["logits"].log_softmax(-1), rtol=1e-5, atol=1e-5
            )
    finally:
        collector.shutdown()


def test_collect_episodes_with_a_sequence_actor():
    H = 4
    env = MockConfoundedEnv(horizon=H, batch_size=(4,), seed=0)
    view = StepSlotTransform(
        MockConfoundedEnv.naive_z_sets(H),
        MockConfoundedEnv.node_index(H),
        (*env.variables, env.action),
        H,
    )
    actor = make_sequence_actor(view.observation_size, env.action, H, recurrent_size=8, hidden=())
    tenv = TransformedEnv(env, Compose(view, sequence_env_transforms(actor)))
    with set_exploration_type(ExplorationType.RANDOM):
        rollouts = collect_episodes(tenv, actor, 8, progress=False)
    assert (
        rollouts.batch_size == (8, H)
        and rollouts["is_init"][:, 0].all()
        and not rollouts["is_init"][:, 1:].any()
    )


def test_bad_arguments():
    with pytest.raises(ValueError, match="cell"):
        make_sequence_actor(3, X3, 4, cell="rnn")
    with pytest.raises(ValueError, match=r"heads \(3\) must divide d_model \(8\)"):
        make_sequence_actor(3, X3, 4, cell="transformer", recurrent_size=8, heads=3)
    with pytest.raises(ValueError, match="layers"):
        make_sequence_actor(3, X3, 4, cell="transformer", recurrent_size=8, layers=0)
    with pytest.raises(ValueError, match="recurrent_size"):
        make_sequence_actor(3, X3, 4, recurrent_size=0)
    view = StepSlotTransform(full_history(4), index(4), (C3, X3), 4)
    data = learner_episodes(view, episodes(8, 4, table_policy, seed=0))
    actor = make_sequence_actor(view.observation_size, X3, 4, recurrent_size=4)
    with pytest.raises(ValueError, match=r"episodes \[E, T\]"):
        fit_sequence_bc(actor, data.reshape(-1), progress=False)
    with pytest.raises(ValueError, match="lacks the keys"):
        fit_sequence_bc(actor, data.exclude("is_init"), progress=False)


def test_torchrl_recurrent_mode_does_not_infer_episode_starts():
    """Pins a TorchRL 0.14 limitation worked around by StepSlotTransform.forward, which writes
    ``"is_init"`` (``step_count == 0``) into offline episodes: GRUModule in recurrent mode
    needs the key and does not derive it from the data."""
    from torchrl.modules import GRUModule

    gru = GRUModule(
        input_size=2, hidden_size=3, in_key="x", out_key="y", default_recurrent_mode=True
    )
    with pytest.raises(KeyError, match="is_init"):
        gru(TensorDict({"x": torch.zeros(2, 4, 2)}, [2, 4]))


def test_transformer_context_holds_one_episode():
    """The context buffer holds ``horizon`` steps: a longer episode is refused, in both modes."""
    H = 3
    view = StepSlotTransform(full_history(H), index(H), (C3, X3), H)
    actor = make_sequence_actor(view.observation_size, X3, H, cell="transformer", recurrent_size=8)
    data = learner_episodes(view, episodes(2, H, table_policy, seed=0)).exclude("action")
    step = data[:, 0].clone()
    for _ in range(H):
        step = actor(step)
        step = step.set("is_init", torch.zeros_like(step["is_init"]))
        step.update(step["next"].select("context", "context_length"))
    with pytest.raises(ValueError, match="the context holds 3 steps"):
        actor(step)
    longer = torch.cat([data, data], 1).set("is_init", torch.zeros(2, 2 * H, 1, dtype=torch.bool))
    with pytest.raises(ValueError, match="the context holds 3 steps"), set_recurrent_mode(True):
        actor(longer)
