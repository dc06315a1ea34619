"""The figures of one experiment's results (rendering only: the numbers come aggregated).

:func:`experiment_figures` draws the π-backdoor experiment's, :func:`mnist_figures` the MNIST
surrogate experiment's; both return ``title -> file`` for the summary and the dashboard.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cil_torchrl.evaluation.aggregate import SeedRun
from cil_torchrl.evaluation.plots import (
    plot_action_variation,
    plot_causal_diagram,
    plot_confusion_matrices,
    plot_histograms,
    plot_learning_curves,
    plot_returns,
)
from cil_torchrl.evaluation.report import labelled

__all__ = ["experiment_figures", "mnist_figures"]


def experiment_figures(
    out: Path,
    env,
    results: Mapping[str, Any],
    runs: Sequence[SeedRun],
    diagram,
    keys: Mapping[str, str],
) -> dict[str, Path]:
    """The π-backdoor experiment's figures under ``out``: title -> file.

    Returns with 95 % intervals, and for a discrete action the confusion matrices, the action
    histograms and (with a binary ``W``) the action variation across ``W``; the first seed's
    learning curves; the causal diagram when it is small enough to read (``env.horizon <= 6``).

    Args:
        out: the folder the figures are written to.
        env: the experiment's env (its action, action names and horizon).
        results: the aggregated results (:func:`~cil_torchrl.evaluation.build_results`).
        runs: the training seeds' runs, in seed order.
        diagram: the env's causal diagram.
        keys: method name -> result key (:func:`~cil_torchrl.evaluation.aggregate.result_keys`).
    """
    names = list(keys.values())
    imitators = names[1:]
    shown = {
        n: labelled(n, results[n]) for n in names
    }  # an invalid causal view is labelled in every plot
    plots = {
        "Expected return (95% CI over training seeds)": plot_returns(
            {shown[n]: results[n] for n in names}, out / "returns.png"
        )
    }
    action_names = getattr(env, "action_names", None)
    if env.action.kind == "discrete":
        plots["Confusion on held-out expert trajectories"] = plot_confusion_matrices(
            {shown[n]: results[n]["confusion"] for n in imitators},
            out / "confusion.png",
            action_names=action_names,
        )
        plots["Action histograms"] = plot_histograms(
            {shown[n]: results[n]["action_histogram"] for n in names},
            out / "actions.png",
            bin_labels=action_names,
            xlabel="action",
            title="Action distribution: expert vs imitators",
        )
    if "w_variation" in results["expert"] and env.action.kind == "discrete":
        plots["Action variation across W"] = plot_action_variation(
            {shown[n]: results[n]["w_variation"] for n in names},
            out / "w_variation.png",
            action_names=action_names,
        )
    curves = {
        shown[keys[n]]: {k: v for k, v in runs[0].history[n].items() if k in ("train", "val")}
        for n in list(keys)[1:]
    }
    curves = {n: c for n, c in curves.items() if c}
    if curves:
        plots["Learning curves (first seed)"] = plot_learning_curves(
            curves, out / "learning_curves.png"
        )
    if env.horizon <= 6 or env.is_single_step:
        plots["Causal diagram"] = plot_causal_diagram(diagram, out / "causal_diagram.png")
    return plots


def mnist_figures(stage: Path, results: Mapping[str, Any]) -> dict[str, Path]:
    """The MNIST experiment's figures under ``stage``: E[Y] with 95 % intervals and P(Y)."""
    methods = ("expert", "causal", "naive")
    return {
        "E[Y] (95% CI over training seeds)": plot_returns(
            {k: results[k] for k in methods},
            stage / "returns.png",
            title="MNIST digits: E[Y]",
            ylabel="E[Y]",
        ),
        "P(Y)": plot_histograms(
            {k: results[k]["y_histogram"] for k in methods},
            stage / "outcome.png",
            bin_labels=["Y=0", "Y=1"],
            xlabel="Y",
        ),
    }
