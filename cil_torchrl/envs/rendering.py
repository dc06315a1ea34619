"""Overlays drawn on simulator frames: fog haze, brake light, dashboard warning, lane reading, text.

Pure numpy (plus Pillow for text) on ``H x W x 3`` uint8 frames. Nothing here draws random
numbers: the fog haze is a fixed interference pattern, so rendering can never change an SCM
trajectory. Pixel positions come from :meth:`TrafficBackend.render` (``"ego"``, ``"front"``,
``"lane{k}"``); sizes are derived from the lane spacing so the marks follow the zoom.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = [
    "FOG_COLOUR",
    "BRAKE_COLOUR",
    "WARNING_COLOUR",
    "GHOST_COLOUR",
    "VIEWS",
    "MARK",
    "check_frame_request",
    "cue_marks",
    "fog_haze",
    "fill_rect",
    "caption",
    "pixels_per_metre",
    "draw_traffic_overlays",
]

FOG_COLOUR = (200, 200, 200)
BRAKE_COLOUR = (255, 100, 0)
WARNING_COLOUR = (255, 200, 0)
GHOST_COLOUR = (0, 255, 0)
#: what each viewer sees: the truth (fog drawn), the expert (no haze), the imitator (no haze, no
#: brake light: the drone above the road cannot see it)
VIEWS = ("truth", "expert", "imitator")
#: the side (pixels) of a cue's mark in a frame's top-left corner (:func:`cue_marks`)
MARK = 14
#: highway-env's default zoom, used when a one-lane road gives no lane spacing to measure
_DEFAULT_SCALE = 5.5


def check_frame_request(view: str, index: int, n: int) -> None:
    """Refuse a frame of an unknown ``view`` or of a simulator ``index`` outside ``[0, n)``.

    Raises:
        ValueError: naming the views, or the valid range of indices.
    """
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; choose one of {list(VIEWS)}")
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
        raise ValueError(f"index must be an integer in [0, {n}), got {index!r}")


def cue_marks(
    frame: np.ndarray, nodes: Mapping[str, int], *, step: int, view: str, confounder: str
) -> np.ndarray:
    """``frame`` with the marks and caption of an env with a hidden signal and a lamp.

    Marks in the top-left corner, in place: the lamp ``W`` (:data:`WARNING_COLOUR`, every view)
    and the signal ``R`` (:data:`BRAKE_COLOUR`, not in the ``"imitator"`` view); the caption
    reads ``t``, ``W``, ``R`` (not for the imitator) and, in the ``"truth"`` view, the confounder
    ``U`` under the name ``confounder``.

    Args:
        frame: the ``H x W x 3`` uint8 frame, drawn on in place.
        nodes: the current ``{"W", "R", "U"}`` values of the env shown.
        step: the env's step count.
        view: one of :data:`VIEWS`.
        confounder: the confounder's name in the caption.
    """
    row = 2.5 * MARK
    if nodes["W"]:
        fill_rect(frame, (1.5 * MARK, row), (MARK, MARK), WARNING_COLOUR)
    if nodes["R"] and view != "imitator":
        fill_rect(frame, (3.0 * MARK, row), (MARK, MARK), BRAKE_COLOUR)
    text = f"t={step} W={nodes['W']}"
    if view != "imitator":
        text += f" R={nodes['R']}"
    if view == "truth":
        text += f" {confounder}={nodes['U']}"
    return caption(frame, text)


def fog_haze(frame: np.ndarray, opacity: float = 0.45, colour=FOG_COLOUR) -> np.ndarray:
    """Blends a haze of ``colour`` (grey fog by default) and mean ``opacity`` over ``frame``,
    with a fixed, random-free texture."""
    h, w = frame.shape[:2]
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    texture = np.sin(x / 7.0) * np.cos(y / 5.0) + 0.5 * np.sin((x + 2.0 * y) / 11.0)
    alpha = np.clip(opacity + 0.12 * texture, 0.0, 1.0)[..., None]
    out = (1.0 - alpha) * frame.astype(np.float32) + alpha * np.asarray(colour, np.float32)
    return out.round().astype(np.uint8)


def fill_rect(
    frame: np.ndarray,
    centre: tuple[float, float],
    size: tuple[float, float],
    colour,
    alpha: float = 1.0,
) -> None:
    """Blends an axis-aligned rectangle (``size`` = width, height in pixels) into ``frame`` in
    place."""
    h, w = frame.shape[:2]
    x0, x1 = int(round(centre[0] - size[0] / 2)), int(round(centre[0] + size[0] / 2))
    y0, y1 = int(round(centre[1] - size[1] / 2)), int(round(centre[1] + size[1] / 2))
    x0, x1, y0, y1 = max(x0, 0), min(max(x1, x0 + 1), w), max(y0, 0), min(max(y1, y0 + 1), h)
    if x0 >= x1 or y0 >= y1:
        return
    patch = frame[y0:y1, x0:x1].astype(np.float32)
    frame[y0:y1, x0:x1] = (
        ((1.0 - alpha) * patch + alpha * np.asarray(colour, np.float32)).round().astype(np.uint8)
    )


def caption(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` written in its top-left corner on a dark band."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    box = draw.textbbox((3, 2), text)
    draw.rectangle((0, 0, box[2] + 3, box[3] + 2), fill=(20, 20, 20))
    draw.text((3, 2), text, fill=(255, 255, 255))
    return np.asarray(image).copy()


def pixels_per_metre(pixels: Mapping[str, tuple[float, float]], lane_width: float) -> float:
    """The frame's zoom, measured from the spacing of the lane centres."""
    if "lane0" in pixels and "lane1" in pixels:
        dy = abs(pixels["lane1"][1] - pixels["lane0"][1])
        if dy > 0:
            return dy / lane_width
    return _DEFAULT_SCALE


def draw_traffic_overlays(
    frame: np.ndarray,
    pixels: Mapping[str, tuple[float, float]],
    *,
    lane_width: float,
    vehicle_length: float,
    view: str = "truth",
    fog: bool = False,
    true_lane: int | None = None,
    perceived_lane: int | None = None,
    brake_light: bool = False,
    warning: bool = False,
    text: str | None = None,
) -> np.ndarray:
    """The highway overlays of the paper's Fig. 3 on a copy of ``frame``.

    Args:
        frame: ``H x W x 3`` uint8 simulator frame.
        pixels: pixel positions from :meth:`TrafficBackend.render`.
        lane_width: lane width (m), to size the marks.
        vehicle_length: vehicle length (m), to place the lights at the cars' ends.
        view: ``"truth"`` (everything), ``"expert"`` (no haze) or ``"imitator"`` (no haze, no
            brake light).
        fog: whether it is foggy (grey haze in the ``"truth"`` view).
        true_lane: the ego's true lane.
        perceived_lane: the lane reading; a green "ghost" of the ego is drawn there when it
            differs from ``true_lane``.
        brake_light: the front car's brake light (orange, at its rear).
        warning: the dashboard warning light (yellow, at the ego's front).
        text: an optional caption.

    Examples:
        >>> import numpy as np
        >>> frame = np.zeros((150, 600, 3), np.uint8)
        >>> px = {
        ...     "ego": (100.0, 75.0),
        ...     "front": (160.0, 75.0),
        ...     "lane0": (100.0, 53.0),
        ...     "lane1": (100.0, 75.0),
        ... }
        >>> out = draw_traffic_overlays(
        ...     frame, px, lane_width=4.0, vehicle_length=5.0, brake_light=True
        ... )
        >>> out[75, 146].tolist()
        [255, 100, 0]
    """
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; choose one of {list(VIEWS)}")
    out = frame.copy()
    scale = pixels_per_metre(pixels, lane_width)
    half = vehicle_length * scale / 2.0
    light = (0.8 * scale, 1.6 * scale)
    if fog and view == "truth":
        out = fog_haze(out)
    ego = pixels["ego"]
    if perceived_lane is not None and true_lane is not None and perceived_lane != true_lane:
        lane_key, true_key = f"lane{perceived_lane}", f"lane{true_lane}"
        if lane_key in pixels and true_key in pixels:
            ghost = (ego[0], ego[1] + pixels[lane_key][1] - pixels[true_key][1])
            fill_rect(out, ghost, (2 * half * 1.1, 2.2 * scale), GHOST_COLOUR, alpha=0.25)
            fill_rect(out, ghost, (2 * half, 2.0 * scale), GHOST_COLOUR, alpha=0.45)
    if brake_light and view != "imitator" and "front" in pixels:
        front = pixels["front"]
        fill_rect(out, (front[0] - half + light[0] / 2, front[1]), light, BRAKE_COLOUR)
    if warning:
        fill_rect(out, (ego[0] + half - light[0] / 2, ego[1]), light, WARNING_COLOUR)
    if text:
        out = caption(out, text)
    return out
