"""highway-env simulators held by an env, one per batch entry: building, reseeding, drawing.

Shared by the envs that run highway-env's own tasks (racetrack, merge, roundabout). highway-env
(and pygame) is imported only when simulators are built.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np
import torch

__all__ = ["CHEAP_OBSERVATION", "build_simulators", "reset_simulators", "render_simulator"]

#: the cheapest observation highway-env computes (the envs read the simulator state themselves)
CHEAP_OBSERVATION = MappingProxyType(
    {"type": "Kinematics", "vehicles_count": 1, "features": ("presence",)}
)


def build_simulators(task: str, config: Mapping[str, Any], n: int) -> list:
    """``n`` highway-env ``task`` simulators (a class of ``highway_env.envs``), each with its own
    copy of ``config`` over highway-env's defaults, an infinite ``duration`` (the env's horizon
    ends episodes) and the cheapest observation.

    Examples:
        >>> sims = build_simulators("MergeEnv", {}, 2)
        >>> len(sims), sims[0].config["duration"]
        (2, inf)
    """
    import highway_env.envs  # imports pygame: only once an env is built

    full = {
        **dict(config),
        "duration": math.inf,
        "observation": {**CHEAP_OBSERVATION, "features": ["presence"]},
    }
    cls = getattr(highway_env.envs, task)
    return [cls(config=dict(full), render_mode="rgb_array") for _ in range(n)]


def reset_simulators(sims: Sequence, mask: torch.Tensor, seeds: torch.Tensor) -> list[int]:
    """Resets the simulators where ``mask`` is True with the matching int ``seeds``; returns
    their indices."""
    rows = torch.nonzero(mask.reshape(-1)).reshape(-1).tolist()
    for i in rows:
        sims[i].reset(seed=int(seeds[i]))
    return rows


def render_simulator(sim) -> np.ndarray:
    """An ``rgb_array`` frame of a highway-env simulator, headless (under
    ``SDL_VIDEODRIVER=dummy`` too). Reads the simulator only: its random stream and dynamics are
    untouched, and later steps do not draw frames."""
    if sim.viewer is None:
        from highway_env.envs.common.graphics import EnvViewer

        sim.viewer = EnvViewer(sim)
        sim.viewer.enabled = True  # highway-env disables drawing under SDL_VIDEODRIVER=dummy
    frame = sim.render()
    sim.enable_auto_render = False  # else the next step would also draw every simulator tick
    return frame
