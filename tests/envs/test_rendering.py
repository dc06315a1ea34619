"""Overlay drawing: the marks land where they should and nothing draws random numbers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cil_torchrl.envs import rendering

PX = {
    "ego": (100.0, 75.0),
    "front": (160.0, 75.0),
    "lane0": (100.0, 53.0),
    "lane1": (100.0, 75.0),
    "lane2": (100.0, 97.0),
}
KW = {"lane_width": 4.0, "vehicle_length": 5.0}


def frame() -> np.ndarray:
    return np.full((150, 600, 3), 90, np.uint8)


def test_fog_haze_is_deterministic_and_random_free():
    torch_state, np_state = torch.get_rng_state(), np.random.get_state()[1].copy()
    a, b = rendering.fog_haze(frame()), rendering.fog_haze(frame())
    assert np.array_equal(a, b) and a.mean() > 110  # greyer than the input
    assert torch.equal(torch.get_rng_state(), torch_state) and np.array_equal(
        np.random.get_state()[1], np_state
    )


def test_views_gate_the_marks():
    args = dict(fog=True, brake_light=True, warning=True, true_lane=1, perceived_lane=2)
    truth = rendering.draw_traffic_overlays(frame(), PX, view="truth", **KW, **args)
    expert = rendering.draw_traffic_overlays(frame(), PX, view="expert", **KW, **args)
    imitator = rendering.draw_traffic_overlays(frame(), PX, view="imitator", **KW, **args)
    brake_px, warn_px = (75, 148), (75, 111)
    assert expert[brake_px].tolist() == list(rendering.BRAKE_COLOUR)
    assert imitator[brake_px].tolist() == [90, 90, 90]  # the drone cannot see the brake light
    assert imitator[warn_px].tolist() == list(rendering.WARNING_COLOUR)
    assert truth[10, 300].tolist() != [90, 90, 90] and expert[10, 300].tolist() == [
        90,
        90,
        90,
    ]  # haze only in truth
    ghost = expert[97, 100]
    assert ghost[1] > ghost[0] and ghost[1] > 90  # green ghost at the perceived lane


def test_no_ghost_when_reading_is_true_and_caption():
    out = rendering.draw_traffic_overlays(
        frame(), PX, true_lane=1, perceived_lane=1, text="t=0", **KW
    )
    assert out[97, 100].tolist() == [90, 90, 90]
    assert out[5, 5].tolist() != [90, 90, 90]


def test_bad_view():
    with pytest.raises(ValueError):
        rendering.draw_traffic_overlays(frame(), PX, view="drone", **KW)
