"""The TensorBoard dashboard writes readable event files (scalars, histograms, images)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

from cil_torchrl.evaluation import Dashboard  # noqa: E402


def test_tensorboard_dashboard_round_trip(tmp_path):
    dash = Dashboard.create("tensorboard", "tb", tmp_path, config={"epochs": 2, "env": "toy"})
    assert dash.kind == "tensorboard"
    for step, loss in enumerate([0.9, 0.4, 0.2]):
        dash.log_scalars({"causal/train_loss": loss}, step=step)
    dash.log_histogram("returns", [1.0, 2.0, 2.5, 3.0], step=0)
    fig = plt.figure()
    plt.plot([0, 1], [1, 0])
    fig.savefig(tmp_path / "plot.png")
    plt.close(fig)
    dash.log_image("returns_plot", tmp_path / "plot.png", step=0)
    table = dash.log_table("comparison", [{"method": "causal", "mean_return": 1.5}])
    dash.finish()
    events = EventAccumulator(
        str(dash.run_dir), size_guidance={"images": 0, "histograms": 0, "scalars": 0}
    )
    events.Reload()
    tags = events.Tags()
    values = [e.value for e in events.Scalars("causal/train_loss")]
    assert [round(v, 6) for v in values] == [0.9, 0.4, 0.2]
    assert "returns" in tags["histograms"] and "returns_plot" in tags["images"]
    assert table.read_text().splitlines()[1].startswith("causal")
