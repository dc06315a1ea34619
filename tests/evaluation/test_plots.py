"""Every figure function writes a real, non-trivial PNG and rejects malformed input."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.image
import numpy as np
import pytest
from matplotlib.axes import Axes

from cil_torchrl.evaluation import metrics, plots

ACTIONS = ["LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER"]
METHODS = ("expert", "causal", "naive")


def _check_png(path: Path, expected: Path, min_width: int = 400) -> np.ndarray:
    assert path == expected and path.is_file()
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 10_000
    pixels = matplotlib.image.imread(path)
    height, width = pixels.shape[:2]
    assert width >= min_width and 250 <= height <= 2000
    assert pixels[..., :3].std() > 0.05  # something is drawn, not a blank canvas
    return pixels


@pytest.fixture(scope="module")
def data():
    gen = np.random.default_rng(0)
    expert = gen.integers(0, 5, 600)

    def imitate(accuracy):
        return np.where(gen.random(600) < accuracy, expert, gen.integers(0, 5, 600))

    w = gen.integers(0, 2, 600)
    return {
        "returns": {
            "expert": metrics.aggregate_returns(gen.normal(50, 5, (1, 40)), over="episodes"),
            "causal": metrics.aggregate_returns(gen.normal(40, 5, (3, 40))),
            "naive": metrics.aggregate_returns(gen.normal(30, 5, (3, 40))),
            "gan": metrics.aggregate_returns(gen.normal(35, 5, (1, 40))),  # one seed: no CI
        },
        "confusion": {
            name: metrics.confusion_matrix(expert, imitate(acc), 5)
            for name, acc in [("causal", 0.9), ("naive", 0.85)]
        },
        "variation": {m: metrics.action_variation(gen.integers(0, 5, 600), w, 5) for m in METHODS},
        "histograms": {m: metrics.action_histogram(gen.integers(0, 2, 100), 2) for m in METHODS},
    }


def test_returns(tmp_path, data):
    path = plots.plot_returns(
        data["returns"], tmp_path / "nested" / "returns.png", title="Highway (Fig. 8)"
    )
    _check_png(path, tmp_path / "nested" / "returns.png")


def test_returns_accepts_mean_key_and_null_ci(tmp_path):
    stats = {"causal - naive": {"mean": 3.0, "ci95": [None, None]}}
    _check_png(plots.plot_returns(stats, tmp_path / "gap.png"), tmp_path / "gap.png", min_width=300)


def test_confusion_matrices(tmp_path, data):
    path = plots.plot_confusion_matrices(
        data["confusion"], tmp_path / "cm.png", action_names=ACTIONS
    )
    pixels = _check_png(path, tmp_path / "cm.png")
    assert pixels.shape[1] > pixels.shape[0]  # side by side
    counts = {m: cm["counts"] for m, cm in data["confusion"].items()}
    path = plots.plot_confusion_matrices(counts, tmp_path / "counts.png", normalized=False)
    _check_png(path, tmp_path / "counts.png")


def test_confusion_matrix_with_unseen_action(tmp_path):
    cm = metrics.confusion_matrix([0, 0, 1], [0, 1, 1], n=3)  # row 2 is NaN
    path = plots.plot_confusion_matrices({"causal": cm}, tmp_path / "cm.png")
    _check_png(path, tmp_path / "cm.png", min_width=300)


def test_action_variation(tmp_path, data):
    path = plots.plot_action_variation(
        data["variation"], tmp_path / "var.png", action_names=ACTIONS
    )
    _check_png(path, tmp_path / "var.png")


def test_histograms(tmp_path, data):
    path = plots.plot_histograms(
        data["histograms"], tmp_path / "hist.png", bin_labels=["Y=0", "Y=1"], distance="tv"
    )
    _check_png(path, tmp_path / "hist.png")


def test_learning_curves(tmp_path):
    epochs = np.arange(25)
    curves = {
        "causal": {
            "train": np.exp(-epochs / 5).tolist(),
            "val": (np.exp(-epochs / 6) + 0.05).tolist(),
        },
        "naive": {
            "train": np.exp(-epochs / 4).tolist(),
            "val": (np.exp(-epochs / 5) + 0.1).tolist(),
        },
    }
    _check_png(
        plots.plot_learning_curves(curves, tmp_path / "lc.png", log_y=True), tmp_path / "lc.png"
    )


def test_strength_sweep(tmp_path):
    gen = np.random.default_rng(1)
    strengths = [0.0, 0.25, 0.5, 0.75, 1.0]
    gaps = [metrics.paired_gap(gen.normal(10 * s, 1, 4), gen.normal(0, 1, 4)) for s in strengths]
    series = {"causal - naive": gaps}
    _check_png(
        plots.plot_strength_sweep(strengths, series, tmp_path / "sweep.png"), tmp_path / "sweep.png"
    )


def test_causal_diagram_uses_the_objects_draw(tmp_path):
    class Drawable:
        def __init__(self):
            self.axes = None

        def draw(self, ax):
            self.axes = ax
            ax.plot([0, 1, 2], [0, 1, 0], "o-", markersize=20)
            ax.annotate("X", (0, 0))

    diagram = Drawable()
    path = plots.plot_causal_diagram(diagram, tmp_path / "diagram.png", title="toy")
    assert isinstance(diagram.axes, Axes)
    _check_png(path, tmp_path / "diagram.png")


def test_style_does_not_leak_and_pyplot_is_not_used(tmp_path, data):
    font_size = matplotlib.rcParams["font.size"]
    backend = matplotlib.get_backend()
    plots.plot_returns(data["returns"], tmp_path / "r.png")
    assert matplotlib.rcParams["font.size"] == font_size
    assert matplotlib.get_backend() == backend


def test_method_colours_are_fixed():
    assert plots.method_color("expert") == plots.METHOD_COLORS["expert"]
    assert len({plots.method_color(m) for m in ("expert", "causal", "naive")}) == 3
    assert plots.method_color("gan", 0) != plots.method_color("gail", 1)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p: plots.plot_returns({}, p), "non-empty"),
        (lambda p: plots.plot_returns({"a": {"mean_return": 1.0}}, p), "ci95"),
        (lambda p: plots.plot_confusion_matrices({"a": [[1, 0, 0], [0, 1, 0]]}, p), "square"),
        (lambda p: plots.plot_confusion_matrices({"a": np.eye(2), "b": np.eye(3)}, p), "2 x 2"),
        (
            lambda p: plots.plot_confusion_matrices({"a": np.eye(2)}, p, action_names=["x"]),
            "action_names",
        ),
        (lambda p: plots.plot_action_variation({"a": [0.1, 0.2], "b": [0.1]}, p), "2 values"),
        (lambda p: plots.plot_histograms({"a": [0.5, 0.5]}, p, distance="kl"), "distance"),
        (lambda p: plots.plot_histograms({"a": [0.5, 0.5], "b": [1.0]}, p), "bins"),
        (lambda p: plots.plot_learning_curves({"a": [0.1, 0.2]}, p), "split"),
        (lambda p: plots.plot_learning_curves({"a": {"train": []}}, p), "non-empty"),
        (
            lambda p: plots.plot_strength_sweep(
                [0.0, 1.0], {"g": [{"mean": 1.0, "ci95": [0, 2]}]}, p
            ),
            "2 strengths",
        ),
        (lambda p: plots.plot_causal_diagram(object(), p), "draw"),
    ],
)
def test_bad_input(tmp_path, call, match):
    path = tmp_path / "bad.png"
    with pytest.raises(ValueError, match=match):
        call(path)
    assert not path.exists()


def test_causal_diagram_of_identify(tmp_path):
    from cil_torchrl.identify import CausalDiagram

    diagram = CausalDiagram(
        directed=[("Z", "X"), ("X", "Y"), ("U", "W"), ("U", "Y")],
        bidirected=[("Z", "Y")],
        latent=["U"],
    )
    path = plots.plot_causal_diagram(diagram, tmp_path / "graph.png", title="single step")
    _check_png(path, tmp_path / "graph.png")
