"""Guard rails of the views: non-imitable results, empty views, horizon mismatch, standard
transforms."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import CatTensors, Compose, ObservationNorm, TransformedEnv
from torchrl.envs.utils import check_env_specs

from cil_torchrl.envs import HighwayEnv
from cil_torchrl.identify import find_sequential_pi_backdoor
from cil_torchrl.policies import make_bc_actor
from cil_torchrl.transforms import AdjustmentSetTransform, ObservedTensor
from cil_torchrl.transforms.adjustment import diagram_fingerprint


def _highway(horizon: int = 3, batch: int = 4, **kwargs) -> HighwayEnv:
    return HighwayEnv(horizon=horizon, batch_size=[batch], backend="torch", seed=0, **kwargs)


def _identify(env):
    return find_sequential_pi_backdoor(env.causal_diagram(), env.action_nodes(), env.outcome_node())


class TestNotImitable:
    def test_readme_idiom_on_the_default_highway_raises_naming_path_and_alternatives(self):
        env = _highway()  # brake_light="physical": not π-backdoor imitable
        result = _identify(env)
        assert not result.imitable and dict(result.z_sets) == {}
        for z_sets in (result.z_sets, result, {a: set() for a in env.action_nodes()}):
            with pytest.raises(ValueError) as info:
                AdjustmentSetTransform.from_env(env, z_sets)
            message = str(info.value)
            assert (
                "X0 <- I0 <- S0 -> " in message and "is open" in message
            )  # the open path (through the latent brake light and traffic state)
            assert 'brake_light="exogenous"' in message and "find_imitation_surrogate" in message

    def test_empty_sets_for_an_imitable_env_point_at_the_result(self):
        env = _highway(brake_light="exogenous")
        with pytest.raises(
            ValueError, match="imitable with non-empty sets: pass ImitationResult.z_sets"
        ):
            AdjustmentSetTransform.from_env(env, {})
        view = AdjustmentSetTransform.from_env(
            env, _identify(env).z_sets
        )  # the README idiom, imitable env
        assert view.observation_size > 0

    def test_make_bc_actor_refuses_an_empty_view_unless_asked(self):
        env = _highway(brake_light="exogenous")
        with pytest.raises(
            ValueError, match=r"observation_size=0.*brake_light='exogenous'.*allow_empty_view=True"
        ):
            make_bc_actor(0, env.action, env.horizon)
        actor = make_bc_actor(0, env.action, env.horizon, allow_empty_view=True)
        td = TensorDict(
            {
                "observation": torch.zeros(2, 0),
                "observation_mask": torch.zeros(2, 0, dtype=torch.bool),
                "step_count": torch.zeros(2, 1, dtype=torch.int64),
            },
            [2],
        )
        assert actor(td)["action"].shape == (2,)
        with pytest.raises(ValueError, match="non-negative integer"):
            make_bc_actor(-1, env.action, env.horizon)


class TestHorizonMismatch:
    @pytest.mark.parametrize("env_horizon", [5, 2])
    def test_a_view_for_another_horizon_is_refused_when_attached(self, env_horizon):
        view = AdjustmentSetTransform.naive(_highway(horizon=3))
        with pytest.raises(
            ValueError, match=f"built for horizon 3, but the env runs {env_horizon} steps"
        ):
            TransformedEnv(_highway(horizon=env_horizon), view)

    def test_matching_horizon_runs(self):
        env = _highway(horizon=3)
        rollout = TransformedEnv(env, AdjustmentSetTransform.naive(env)).rollout(3)
        assert rollout["observation_mask"][:, -1].any(-1).all()  # the last decision sees its set

    def test_offline_episodes_longer_than_the_view_are_refused(self):
        env = _highway(horizon=5)
        episodes = env.rollout(5, env.expert_policy())
        with pytest.raises(ValueError, match="exceed the horizon 3"):
            AdjustmentSetTransform.naive(_highway(horizon=3))(episodes)


class TestStandardTransforms:
    def test_cat_tensors_and_observation_norm_work_on_observed_tensors(self):
        base = _highway(horizon=5, batch=32, brake_light="exogenous")
        names = [v.name for v in base.variables if v.observed]
        norm = ObservationNorm(in_keys=["features"], standard_normal=True)
        env = TransformedEnv(
            base,
            Compose(
                ObservedTensor.from_env(base),
                CatTensors([("observed_tensor", v) for v in names], "features", del_keys=False),
                norm,
                AdjustmentSetTransform.naive(base),  # the view still reads the untouched nodes
            ),
        )
        norm.init_stats(num_iter=20, reduce_dim=(0, 1), cat_dim=0)
        check_env_specs(env)
        rollout = env.rollout(5)
        features = rollout["next", "features"].reshape(-1, len(names))
        assert features.shape[-1] == len(names) and torch.isfinite(features).all()
        assert features.abs().max() < 10  # standardised, no exploded feature
        assert (features.mean(0).abs() < 0.5).all() and ((features.std(0) - 1).abs() < 0.5).all()
        # the feature is the node's value (before normalisation)
        raw = ObservedTensor.from_env(base)(
            rollout.select(*[("observed", v) for v in names]).clone()
        )
        assert torch.equal(raw["observed_tensor", "L"][..., 0], rollout["observed", "L"].float())

    def test_onehot_encoding_matches_the_view(self):
        base = _highway(horizon=3, batch=8, brake_light="exogenous")
        env = TransformedEnv(base, ObservedTensor.from_env(base, encoding="onehot"))
        check_env_specs(env)
        td = env.reset()
        lanes = base.variable("L").n
        onehot = td["observed_tensor", "L"]
        assert onehot.shape == (8, lanes) and torch.equal(onehot.argmax(-1), td["observed", "L"])

    def test_bad_arguments(self):
        base = _highway()
        with pytest.raises(ValueError, match="encoding"):
            ObservedTensor.from_env(base, encoding="binary")
        with pytest.raises(ValueError, match="out_root"):
            ObservedTensor.from_env(base, out_root="observed")
        with pytest.raises(ValueError, match="at least one observed"):
            ObservedTensor([v for v in base.variables if not v.observed])


class TestDiagramFingerprint:
    """A view refuses an env whose causal diagram is not the one it was verified on (issue 27)."""

    @staticmethod
    def _exogenous_views():
        from cil_torchrl.pipeline.experiment import build_views, identify_env

        env = _highway(horizon=3, brake_light="exogenous")
        return env, build_views(env, identify_env(env))

    @pytest.mark.parametrize("kind", ["physical", "copycat", "racetrack"])
    def test_a_view_of_the_exogenous_highway_is_refused_elsewhere(self, kind):
        from cil_torchrl.envs import CopycatHighwayEnv, RacetrackEnv
        from cil_torchrl.identify import check_z_sets

        env, views = self._exogenous_views()
        other = {
            "physical": lambda: _highway(horizon=3, brake_light="physical"),
            "copycat": lambda: CopycatHighwayEnv(horizon=3, batch_size=[4], seed=0),
            "racetrack": lambda: RacetrackEnv(horizon=3, batch_size=[4], seed=0),
        }[kind]()
        if kind != "racetrack":  # the view's sets are not valid in that env's own diagram
            check = check_z_sets(
                other.causal_diagram(),
                other.action_nodes(),
                other.outcome_node(),
                views["causal"].received_z_sets,
            )
            assert not check.valid and views["causal"].is_pi_backdoor
        for view in (views["causal"], views["naive"]):
            with pytest.raises(ValueError, match="built for another causal diagram") as err:
                TransformedEnv(other, view.clone())
            assert type(other).__name__ in str(err.value)

    def test_the_same_diagram_attaches(self):
        env, views = self._exogenous_views()
        same = _highway(horizon=3, brake_light="exogenous")
        assert views["causal"].fingerprint == diagram_fingerprint(same.causal_diagram())
        rollout = TransformedEnv(same, views["causal"].clone()).rollout(3)
        assert rollout["observation"].shape[:2] == (4, 3)

    def test_a_step_view_checks_too(self):
        from cil_torchrl.transforms import StepSlotTransform

        env, views = self._exogenous_views()
        exact = AdjustmentSetTransform.from_env(
            env,
            find_sequential_pi_backdoor(
                env.causal_diagram(), env.action_nodes(), env.outcome_node()
            ),
        )
        step_view = StepSlotTransform.from_view(exact)
        with pytest.raises(ValueError, match="built for another causal diagram"):
            TransformedEnv(_highway(horizon=3, brake_light="physical"), step_view)


def test_a_non_imitable_env_points_to_the_bounds_command():
    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.transforms import AdjustmentSetTransform

    env = HighwayEnv(horizon=3, backend="torch", seed=0, brake_light="physical")
    with pytest.raises(ValueError, match=r"run `cil-torchrl bounds highway` \(docs/bounds.md\)"):
        AdjustmentSetTransform.from_env(env, env.identify())
