"""BC actors, BehaviourCloningLoss and fit_bc: imitators reproduce known conditionals."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import BCLoss

from cil_torchrl.envs import Variable
from cil_torchrl.policies import BehaviourCloningLoss, fit_bc, make_bc_actor
from cil_torchrl.transforms import AdjustmentSetTransform
from tests._toy_env import MockConfoundedEnv
from tests.policies._data import TABLE, frequencies, queries, steps

X3 = Variable("X", "discrete", observed=True, n=3)
STEER = Variable("A", "continuous", observed=True, low=-2.0, high=2.0)


def fitted_probs(actor, k: int = 3, t: int = 0) -> torch.Tensor:
    with torch.no_grad():
        return actor.get_dist(queries(k, t)).probs[0]


@pytest.fixture(scope="module")
def fitted():
    """A categorical actor fitted on 4000 steps of TABLE, and its FitResult."""
    torch.manual_seed(0)
    actor = make_bc_actor(3, X3, horizon=1, hidden=(32,))
    result = fit_bc(
        actor, steps(4000), epochs=40, batch_size=256, lr=1e-2, patience=5, progress=False
    )
    return actor, result


class TestCategorical:
    def test_loss_decreases_and_probabilities_match_the_table(self, fitted):
        actor, result = fitted
        assert result.history["train"][-1] < result.history["train"][0]
        assert result.best_val <= min(result.history["val"]) + 1e-12
        torch.testing.assert_close(fitted_probs(actor), TABLE, atol=0.04, rtol=0)

    def test_sampling_reproduces_the_conditional(self, fitted):
        actor, _ = fitted
        torch.manual_seed(1)
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            actions = actor(queries(3, reps=4000))["action"]
        torch.testing.assert_close(frequencies(actions, 3), TABLE, atol=0.05, rtol=0)

    def test_deterministic_mode_is_the_argmax(self, fitted):
        actor, _ = fitted
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            actions = actor(queries(3, reps=50))["action"]
        assert (actions == TABLE.argmax(-1)).all()
        deterministic = make_bc_actor(3, X3, horizon=1, hidden=(32,), deterministic=True)
        deterministic.load_state_dict(actor.state_dict())
        with torch.no_grad():
            assert (deterministic(queries(3, reps=50))["action"] == TABLE.argmax(-1)).all()
            assert len(actor(queries(3, reps=200))["action"].unique()) == 3  # sampling by default

    @pytest.mark.filterwarnings("ignore:The name target_actor_network_params:UserWarning")
    def test_torchrl_bcloss_fails_on_categorical_actors(self, fitted):
        actor, _ = fitted
        with pytest.raises(RuntimeError, match="Expected floating point type"):
            BCLoss(actor)(steps(16))


class TestSequential:
    @pytest.mark.parametrize("shared", [True, False])
    def test_per_step_and_shared_policies_fit_step_dependent_conditionals(self, shared):
        torch.manual_seed(0)
        actor = make_bc_actor(3, X3, horizon=3, shared=shared, hidden=(32,), time_embedding=8)
        fit_bc(
            actor,
            steps(6000, horizon=3, time_shift=True),
            epochs=25,
            lr=5e-3,
            patience=None,
            progress=False,
        )
        for t in range(3):  # 600 steps per cell: sampling noise ~0.02, optimiser noise ~0.03
            torch.testing.assert_close(
                fitted_probs(actor, t=t), TABLE.roll(-t, 0), atol=0.07, rtol=0
            )

    def test_a_stationary_network_cannot(self):
        torch.manual_seed(0)
        actor = make_bc_actor(3, X3, horizon=3, shared=True, hidden=(32,), time_embedding=0)
        fit_bc(actor, steps(3000, horizon=3, time_shift=True), epochs=15, lr=1e-2, progress=False)
        error = max((fitted_probs(actor, t=t) - TABLE.roll(-t, 0)).abs().max() for t in range(3))
        assert error > 0.2

    def test_empty_view_learns_the_marginal(self):
        data = steps(3000)
        data = data.set("observation", data["observation"][:, :0]).set(
            "observation_mask", data["observation_mask"][:, :0]
        )
        torch.manual_seed(0)
        actor = make_bc_actor(0, X3, horizon=1, hidden=(8,), allow_empty_view=True)
        fit_bc(actor, data, epochs=20, lr=1e-2, progress=False)
        marginal = torch.bincount(data["action"], minlength=3).float() / 3000
        empty = TensorDict(
            {
                "observation": torch.zeros(1, 0),
                "observation_mask": torch.zeros(1, 0, dtype=torch.bool),
                "step_count": torch.zeros(1, 1, dtype=torch.int64),
            },
            [1],
        )
        torch.testing.assert_close(
            actor.get_dist(empty).probs[0].detach(), marginal, atol=0.02, rtol=0
        )

    def test_acts_in_a_transformed_env(self):
        env = MockConfoundedEnv(horizon=4, batch_size=(5,), seed=0)
        transform = AdjustmentSetTransform(
            MockConfoundedEnv.causal_z_sets(4),
            MockConfoundedEnv.node_index(4),
            (*env.variables, env.action),
            4,
        )
        actor = make_bc_actor(transform.observation_size, env.action, horizon=4, hidden=(16,))
        rollout = TransformedEnv(env, transform).rollout(4, actor)
        assert rollout["action"].shape == (5, 4) and rollout["action"].dtype == torch.int64


class TestContinuous:
    @staticmethod
    def binary_z_steps(z: torch.Tensor, x: torch.Tensor) -> TensorDict:
        """Steps of a one-hot binary ``z`` at step 0 with continuous actions ``x``."""
        n = z.numel()
        return TensorDict(
            {
                "observation": torch.nn.functional.one_hot(z, 2).float(),
                "observation_mask": torch.ones(n, 2, dtype=torch.bool),
                "step_count": torch.zeros(n, 1, dtype=torch.int64),
                "action": x,
            },
            [n],
        )

    @classmethod
    def gaussian_steps(cls, n: int, seed: int = 0) -> TensorDict:
        g = torch.Generator().manual_seed(seed)
        z = torch.randint(0, 2, (n,), generator=g)
        x = torch.tensor([-0.5, 0.5])[z] + torch.tensor([0.1, 0.3])[z] * torch.randn(n, generator=g)
        return cls.binary_z_steps(z, x.clamp(-2, 2))

    @pytest.mark.parametrize("distribution", ["normal", "tanh_normal"])
    def test_gaussian_fits_mean_and_std(self, distribution):
        torch.manual_seed(0)
        actor = make_bc_actor(2, STEER, horizon=1, hidden=(32,), distribution=distribution)
        fit_bc(actor, self.gaussian_steps(4000), epochs=40, lr=1e-2, patience=5, progress=False)
        torch.manual_seed(1)
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            actions = actor(queries(2, reps=4000))["action"]
        torch.testing.assert_close(actions.mean(0), torch.tensor([-0.5, 0.5]), atol=0.03, rtol=0)
        torch.testing.assert_close(actions.std(0), torch.tensor([0.1, 0.3]), atol=0.03, rtol=0)
        assert actions.abs().max() <= 2.0

    @pytest.mark.filterwarnings("ignore:The name target_actor_network_params:UserWarning")
    def test_mse_fits_the_mean_and_matches_torchrl_nll(self):
        torch.manual_seed(0)
        actor = make_bc_actor(2, STEER, horizon=1, hidden=(32,))
        data = self.gaussian_steps(2000)
        ours, theirs = BehaviourCloningLoss(actor)(data)["loss_bc"], BCLoss(actor)(data)["loss_bc"]
        torch.testing.assert_close(
            ours, theirs
        )  # torchrl's BCLoss takes the NLL path for Gaussians
        fit_bc(actor, data, epochs=30, lr=1e-2, loss_function="mse", progress=False)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            torch.testing.assert_close(
                actor(queries(2))["action"][0], torch.tensor([-0.5, 0.5]), atol=0.03, rtol=0
            )

    def test_normal_samples_are_clipped_to_the_bounds(self):
        narrow = Variable("A", "continuous", observed=True, low=-0.1, high=0.1)
        actor = make_bc_actor(3, narrow, horizon=1, hidden=(8,))  # untrained: scale about 1
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            actions = actor(steps(500))["action"]
        assert actions.abs().max() <= 0.1 and (actions.abs() == 0.1).any()

    @classmethod
    def bimodal_steps(cls, n: int, seed: int = 0) -> TensorDict:
        """A cue-averaged expert: ``x = ±0.8`` (noise 0.05) with ``P(+) = 0.3, 0.7`` for
        ``z = 0, 1`` — the shape of a causal imitator's ``P(x | Z)`` over a hidden cue."""
        g = torch.Generator().manual_seed(seed)
        z = torch.randint(0, 2, (n,), generator=g)
        plus = torch.rand(n, generator=g) < torch.tensor([0.3, 0.7])[z]
        x = torch.where(plus, 0.8, -0.8) + 0.05 * torch.randn(n, generator=g)
        return cls.binary_z_steps(z, x.clamp(-1, 1))

    def test_mixture_samples_the_bimodal_conditional_a_gaussian_cannot(self):
        data = self.bimodal_steps(4000)
        share = {}
        for distribution in ("normal", "mixture"):
            torch.manual_seed(0)
            actor = make_bc_actor(2, STEER, horizon=1, hidden=(32,), distribution=distribution)
            fit_bc(actor, data, epochs=100, lr=3e-3, patience=10, progress=False)
            torch.manual_seed(1)
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                actions = actor(queries(2, reps=4000))["action"]  # [reps, z]
            share[distribution] = (actions > 0).float().mean(0), (actions.abs() < 0.5).float()
        plus, between = share["mixture"]
        # the mixture puts each mode at its weight and nothing between the modes ...
        torch.testing.assert_close(plus, torch.tensor([0.3, 0.7]), atol=0.04, rtol=0)
        assert between.mean() < 0.01
        # ... where a Gaussian with the right mean and spread sends a fifth of its samples
        assert share["normal"][1].mean() > 0.15

    def test_mixture_deterministic_action_is_the_heaviest_mode(self):
        torch.manual_seed(0)
        actor = make_bc_actor(2, STEER, horizon=1, hidden=(32,), distribution="mixture")
        fit_bc(actor, self.bimodal_steps(4000), epochs=100, lr=3e-3, patience=10, progress=False)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            mode = actor(queries(2))["action"][0]
        torch.testing.assert_close(mode, torch.tensor([-0.8, 0.8]), atol=0.05, rtol=0)

    def test_mixture_vector_actions_and_clipping(self):
        action = Variable("A", "continuous", observed=True, shape=(2,), low=-0.1, high=0.1)
        actor = make_bc_actor(
            3, action, horizon=2, hidden=(8,), distribution="mixture", components=2
        )
        data = steps(64, horizon=2).set("action", torch.zeros(64, 2))
        out = actor(data.clone())
        assert out["mix_logits"].shape == (64, 2) and out["loc"].shape == (64, 2, 2)
        assert out["action"].shape == (64, 2) and out["action"].abs().max() <= 0.1
        assert BehaviourCloningLoss(actor)(data)["loss_bc"].shape == ()

    def test_vector_actions(self):
        action = Variable("A", "continuous", observed=True, shape=(2,), low=-1.0, high=1.0)
        actor = make_bc_actor(3, action, horizon=2, hidden=(8,))
        data = steps(64, horizon=2).set("action", torch.zeros(64, 2))
        assert actor(data.clone())["action"].shape == (64, 2)
        assert BehaviourCloningLoss(actor)(data)["loss_bc"].shape == ()


class TestFitting:
    def test_seeded_fits_are_reproducible(self):
        def run(seed):
            torch.manual_seed(0)
            actor = make_bc_actor(3, X3, horizon=1, hidden=(16,))
            return actor, fit_bc(
                actor, steps(1000), epochs=5, batch_size=64, seed=seed, progress=False
            )

        (a1, r1), (a2, r2), (_, r3) = run(0), run(0), run(1)
        assert r1.history == r2.history and r1.history != r3.history
        for p1, p2 in zip(a1.parameters(), a2.parameters(), strict=True):
            assert torch.equal(p1, p2)

    def test_early_stopping_keeps_the_best_epoch(self):
        torch.manual_seed(0)
        data = steps(400)
        data["action"] = torch.randint(
            0, 3, (400,), generator=torch.Generator().manual_seed(5)
        )  # pure noise
        actor = make_bc_actor(3, X3, horizon=1, hidden=(64, 64))
        result = fit_bc(
            actor,
            data,
            epochs=200,
            batch_size=32,
            lr=3e-2,
            val_fraction=0.25,
            patience=3,
            progress=False,
        )
        assert result.epochs == result.best_epoch + 4 < 200
        assert result.best_val == min(result.history["val"]) < result.history["val"][-1]

    def test_set_keys_and_reductions(self):
        actor = make_bc_actor(3, X3, horizon=1, hidden=(8,))
        data = steps(32)
        loss = BehaviourCloningLoss(actor)
        loss.set_keys(action="expert_action")
        renamed = loss(data.clone().rename_key_("action", "expert_action"))["loss_bc"]
        renamed.backward()
        assert "expert_action" in loss.in_keys
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
        per_step = BehaviourCloningLoss(actor, reduction="none")(data)["loss_bc"]
        assert per_step.shape == (32,)
        torch.testing.assert_close(per_step.mean(), renamed.detach())
        torch.testing.assert_close(
            BehaviourCloningLoss(actor, reduction="sum")(data)["loss_bc"].detach(),
            per_step.sum().detach(),
        )


class TestBadInput:
    def test_bad_actor_arguments(self):
        with pytest.raises(ValueError, match="categorical"):
            make_bc_actor(3, X3, horizon=1, distribution="normal")
        with pytest.raises(ValueError, match="tanh_normal' needs a bounded"):
            make_bc_actor(
                3, Variable("A", "continuous", observed=True), horizon=1, distribution="tanh_normal"
            )
        with pytest.raises(ValueError, match="'normal', 'tanh_normal' or 'mixture'"):
            make_bc_actor(3, STEER, horizon=1, distribution="categorical")
        with pytest.raises(ValueError, match="components must be an integer >= 1, got 0"):
            make_bc_actor(3, STEER, horizon=1, distribution="mixture", components=0)
        with pytest.raises(ValueError, match="categorical"):
            make_bc_actor(3, X3, horizon=1, distribution="mixture")
        with pytest.raises(ValueError, match="must be a Variable"):
            make_bc_actor(3, "X", horizon=1)
        with pytest.raises(ValueError, match="horizon"):
            make_bc_actor(3, X3, horizon=0)
        with pytest.raises(ValueError, match="hidden"):
            make_bc_actor(3, X3, horizon=1, hidden=())

    def test_bad_inputs_to_the_actor(self):
        actor = make_bc_actor(3, X3, horizon=2, hidden=(8,))
        with pytest.raises(ValueError, match=r"shape \[\.\.\., 3\]"):
            actor(
                steps(4)
                .set("observation", torch.zeros(4, 5))
                .set("observation_mask", torch.ones(4, 5, dtype=torch.bool))
            )
        with pytest.raises(ValueError, match="step_count must lie in 0..1"):
            actor(steps(4).set("step_count", torch.full((4, 1), 2)))

    def test_bad_loss_inputs(self):
        actor = make_bc_actor(3, X3, horizon=1, hidden=(8,))
        with pytest.raises(ValueError, match="integer expert actions"):
            BehaviourCloningLoss(actor)(steps(4).set("action", torch.zeros(4, 3)))
        with pytest.raises(ValueError, match="'mse' needs a continuous actor"):
            BehaviourCloningLoss(actor, loss_function="mse")(steps(4))
        with pytest.raises(ValueError, match="loss_function"):
            BehaviourCloningLoss(actor, loss_function="huber")
        with pytest.raises(ValueError, match="float expert actions"):
            BehaviourCloningLoss(make_bc_actor(3, STEER, horizon=1, hidden=(8,)))(steps(4))

    def test_bad_fit_arguments(self):
        actor = make_bc_actor(3, X3, horizon=1, hidden=(8,))
        with pytest.raises(ValueError, match="lacks the keys"):
            fit_bc(actor, steps(10).exclude("step_count"), progress=False)
        with pytest.raises(ValueError, match="val_fraction"):
            fit_bc(actor, steps(10), val_fraction=1.0, progress=False)
        with pytest.raises(ValueError, match="too few"):
            fit_bc(actor, steps(1), progress=False)
        with pytest.raises(ValueError, match="epochs"):
            fit_bc(actor, steps(10), epochs=0, progress=False)
        with pytest.raises(ValueError, match="TensorDict"):
            fit_bc(actor, {"action": torch.zeros(3)}, progress=False)
