"""Fixtures of the baseline tests: the toy envs in their causal and naive views, expert steps."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import TransformedEnv

from cil_torchrl.baselines import expert_steps_from_episodes
from cil_torchrl.pipeline.collect import collect_episodes
from cil_torchrl.transforms import AdjustmentSetTransform
from tests._toy_env import ProxyToyEnv, SteerToyEnv

HORIZON = 4
N_ENVS = 8


@pytest.fixture(autouse=True)
def _one_thread():
    """Tiny networks on a shared 2-core machine: one intra-op thread avoids oversubscription."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def make_view(
    env_cls=ProxyToyEnv, view: str = "causal", seed: int = 0, **env_kwargs
) -> TransformedEnv:
    """The toy env (``[8]`` envs, horizon 4) in the causal (``Z_t = {Z_t}``) or naive view.

    Built from the env's node index, so these tests do not depend on the identify package
    (``test_registry_*`` covers the diagram route, ``AdjustmentSetTransform.from_env``/``naive``).
    """
    base = env_cls(horizon=HORIZON, batch_size=[N_ENVS], seed=seed, **env_kwargs)
    z_sets = env_cls.causal_z_sets(HORIZON) if view == "causal" else env_cls.naive_z_sets(HORIZON)
    variables = (*env_cls.variables, env_cls.action)
    return TransformedEnv(
        base, AdjustmentSetTransform(z_sets, env_cls.node_index(HORIZON), variables, HORIZON)
    )


def expert_steps(env: TransformedEnv, episodes: int = 64):
    """Flat expert steps in ``env``'s view, transformed offline from raw expert episodes."""
    base = env.base_env
    raw = collect_episodes(base, base.expert_policy(), episodes, progress=False)
    return expert_steps_from_episodes(raw, env.transform.clone())


@pytest.fixture(scope="module")
def discrete_causal():
    env = make_view(ProxyToyEnv, "causal")
    return env, expert_steps(env)


@pytest.fixture(scope="module")
def continuous_causal():
    env = make_view(SteerToyEnv, "causal")
    return env, expert_steps(env)
