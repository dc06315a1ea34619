"""Presets: the paper preset is today's parameterisation, explicit arguments win, errors are clear,
and every preset keeps the Fig. 4 / Fig. 2 identification (no W in any Z; U -> W iff s > 0)."""

from __future__ import annotations

import pytest
import torch
from tensordict.nn import TensorDictModuleBase

from cil_torchrl.envs import (
    ConfoundedEnv,
    HighwayEnv,
    HighwayMDPEnv,
    RacetrackEnv,
    SingleStepHighwayEnv,
)
from cil_torchrl.pipeline import ExperimentConfig, identify_env

#: the reference parameterisation before presets existed (the constructor's old defaults)
PAPER_HIGHWAY = dict(
    u_prob=0.2,
    l_dist=(0.2, 0.6, 0.2),
    i_prob=0.9,
    w_probs=(0.9, 0.6, 0.4, 0.1),
    fog="per_step",
    fog_persistence=0.9,
    brake_light="physical",
)


def _rollout(env, steps):
    return env.rollout(steps, env.expert_policy(), break_when_any_done=False)


def test_paper_preset_is_the_default_and_the_old_parameterisation():
    explicit = HighwayEnv(horizon=6, batch_size=[8], backend="torch", seed=3, **PAPER_HIGHWAY)
    default = HighwayEnv(horizon=6, batch_size=[8], backend="torch", seed=3)
    named = HighwayEnv(horizon=6, batch_size=[8], backend="torch", seed=3, preset="paper")
    assert default.preset == named.preset == explicit.preset == "paper"
    a, b, c = (_rollout(e, 6) for e in (explicit, default, named))
    for key in (("next", "reward"), "action", ("observed", "W"), ("latent", "I")):
        assert torch.equal(a.get(key), b.get(key)) and torch.equal(a.get(key), c.get(key))
    assert (default.brake_response, default.fog_faster) == ("tailgating", "half_speed")


def test_explicit_arguments_override_the_preset():
    env = HighwayEnv(
        horizon=2, backend="torch", seed=0, preset="confounded", u_prob=0.5, fog="markov"
    )
    assert (env.u_prob, env.fog, env.brake_response, env.brake_light) == (
        0.5,
        "markov",
        "always",
        "exogenous",
    )
    single = SingleStepHighwayEnv(backend="torch", seed=0, preset="confounded", witness="weather")
    assert single.witness == "weather" and single.preset == "confounded"


@pytest.mark.parametrize("cls", [HighwayEnv, HighwayMDPEnv, SingleStepHighwayEnv, RacetrackEnv])
def test_unknown_presets_name_the_choices(cls):
    with pytest.raises(
        ValueError, match=r"unknown preset 'sunny' for \w+; choose one of \['paper'"
    ):
        cls.check_preset("sunny")
    assert cls.experiment_preset in cls.presets and "paper" in cls.presets


@pytest.mark.parametrize("strength", [-0.1, 1.01, float("nan"), "strong"])
def test_out_of_range_strength_is_rejected(strength):
    with pytest.raises(ValueError, match="confounding_strength must"):
        HighwayEnv(
            horizon=2, backend="torch", seed=0, preset="confounded", confounding_strength=strength
        )


def test_experiment_config_defaults_to_the_biting_preset():
    assert ExperimentConfig(env="highway").preset == "confounded"
    assert ExperimentConfig(env="single-step-highway").preset == "confounded"
    assert ExperimentConfig(env="highway", preset="paper").env_arguments()["preset"] == "paper"
    assert len(ExperimentConfig().seeds) >= 5
    with pytest.raises(ValueError, match="choose one of"):
        ExperimentConfig(env="highway", preset="sunny")


def _w_edges(diagram):
    return {e for e in diagram.directed if e[1].startswith("W")} | {
        e for e in diagram.bidirected if "W" in "".join(e)
    }


@pytest.mark.parametrize("cls", [HighwayEnv, HighwayMDPEnv])
@pytest.mark.parametrize("strength", [0.0, 0.5, 1.0])
def test_sequential_identification_per_preset(cls, strength):
    env = cls(
        horizon=3, backend="torch", seed=0, preset="confounded", confounding_strength=strength
    )
    result = identify_env(env)
    assert result.imitable
    assert not any(node.startswith("W") for z in result.z_sets.values() for node in z)
    # the mechanisms: W_t <- I_t always, W_t <- U_t exactly when s > 0; no other edge into W
    expected = {(f"I{t}", f"W{t}") for t in range(3)} | (
        {(f"U{t}", f"W{t}") for t in range(3)} if strength > 0 else set()
    )
    assert _w_edges(env.causal_diagram()) == expected
    # the same sets as the paper's SCM (the mechanisms changed, not the graph)
    paper = identify_env(
        cls(
            horizon=3,
            backend="torch",
            seed=0,
            preset="paper",
            brake_light="exogenous",
            confounding_strength=strength,
        )
    )
    assert result.z_sets == paper.z_sets


@pytest.mark.parametrize("preset", ["paper", "confounded"])
@pytest.mark.parametrize("strength", [0.0, 1.0])
def test_single_step_identification_per_preset(preset, strength):
    env = SingleStepHighwayEnv(
        backend="torch", seed=0, preset=preset, confounding_strength=strength
    )
    result = identify_env(env)
    assert result.imitable and sorted(result.z_sets["X"]) == ["Z"]
    assert (("U", "W") in env.causal_diagram().directed) == (strength > 0)


def test_confounded_expert_obeys_the_brake_light_everywhere():
    env = HighwayEnv(horizon=10, batch_size=[64], backend="torch", seed=1, preset="confounded")
    td = _rollout(env, 10)
    brake = td["latent", "I"].bool()
    assert brake.float().mean().item() == pytest.approx(0.5, abs=0.05)  # exogenous coin flip
    assert (td["expert_action"][brake] == 4).all()  # SLOWER whenever the light is on


class _AlwaysFaster(TensorDictModuleBase):
    in_keys, out_keys = ["expert_action"], ["action"]

    def forward(self, td):
        return td.set("action", torch.full_like(td["expert_action"], 3))


def test_confounded_fog_penalises_faster_and_blinds_the_warning():
    env = HighwayEnv(horizon=10, batch_size=[64], backend="torch", seed=2, preset="confounded")
    td = env.rollout(10, _AlwaysFaster(), break_when_any_done=False)
    fog = td["latent", "U"].bool()
    reward = td["next", "reward"][..., 0]
    assert (reward[fog] == -20.0).all()  # FASTER in fog: the reckless penalty, tailgating or not
    w, brake = td["observed", "W"].float(), td["latent", "I"].bool()
    assert w[fog & brake].mean() < 0.25 and w[~fog & brake].mean() > 0.75


def test_single_step_confounded_witness_is_clear_weather():
    env = SingleStepHighwayEnv(batch_size=[2048], backend="torch", seed=0, preset="confounded")
    td = env.reset()
    w, fog, tail = td["observed", "W"].bool(), td["latent", "U"].bool(), td["latent", "L"].bool()
    assert not (w & fog).any() and torch.equal(w, tail & ~fog)


def test_base_class_hooks_raise_clear_errors():
    assert ConfoundedEnv.cue is None
    with pytest.raises(NotImplementedError, match="does not implement the certificate hooks"):
        ConfoundedEnv.cue_cells(object(), None)
    with pytest.raises(NotImplementedError, match="does not implement the certificate hooks"):
        ConfoundedEnv.expert_action_given_cue(object(), None)
