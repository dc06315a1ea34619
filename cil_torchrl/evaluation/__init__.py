"""Evaluation: metrics, figures, loggers and reports of causal vs naive imitation.

Independent of how the data was produced: everything takes plain tensors, arrays, TensorDict
entries or dicts, so the pipeline composes it after its interventional rollouts.

* :mod:`~cil_torchrl.evaluation.metrics` — returns with 95 % intervals over training seeds,
  paired gaps, L1 / total-variation distances, histograms, confusion matrices, action variation;
* :mod:`~cil_torchrl.evaluation.plots` — the paper's figures (Fig. 8-11, 13) as PNG files;
* :mod:`~cil_torchrl.evaluation.logging` — TorchRL loggers (wandb offline by default, CSV,
  TensorBoard) and a :class:`Dashboard` for tables, histograms, images and config;
* :mod:`~cil_torchrl.evaluation.aggregate` — per-seed runs to the methods' results, the one
  aggregation route of every experiment; :mod:`~cil_torchrl.evaluation.figures` — its figures;
* :mod:`~cil_torchrl.evaluation.results` — the typed results schema and its one builder;
* :mod:`~cil_torchrl.evaluation.report` — ``results.json`` (validated), ``summary.md`` and a
  terminal table;
* :mod:`~cil_torchrl.evaluation.pooling` — runs of one protocol over disjoint seeds pooled into
  the statistics of one run over all of them;
* :mod:`~cil_torchrl.evaluation.certificate` — the bias certificate: oracle (perfectly fitted)
  imitators and the first-order causal − naive gap, computed inside an env before any training.
"""

from __future__ import annotations

from cil_torchrl.evaluation.aggregate import (
    ActionRecord,
    PooledActions,
    SeedRun,
    action_frequencies,
    action_statistics,
    aggregate_methods,
    result_keys,
)
from cil_torchrl.evaluation.certificate import (
    Certificate,
    CueTables,
    Estimate,
    OracleImitator,
    certify,
    collect_cue_data,
    estimate_cue_tables,
    first_order_gap,
)
from cil_torchrl.evaluation.figures import experiment_figures, mnist_figures
from cil_torchrl.evaluation.logging import LOGGER_KINDS, Dashboard, evaluation_scalars, make_logger
from cil_torchrl.evaluation.metrics import (
    MeanCI,
    action_histogram,
    action_variation,
    aggregate_returns,
    binned_histogram,
    confusion_matrix,
    continuous_action_variation,
    l1_distance,
    mean_ci95,
    paired_gap,
    t_critical_value,
    total_variation,
)
from cil_torchrl.evaluation.plots import (
    METHOD_COLORS,
    method_color,
    plot_action_variation,
    plot_causal_diagram,
    plot_confusion_matrices,
    plot_histograms,
    plot_learning_curves,
    plot_returns,
    plot_strength_sweep,
)
from cil_torchrl.evaluation.pooling import POOL_FREE_SETTINGS, pool_seeds
from cil_torchrl.evaluation.report import (
    CERTIFICATE_ESTIMATES,
    NOT_PI_BACKDOOR,
    PI_BACKDOOR,
    REQUIRED_METHODS,
    ROUTES,
    format_table,
    labelled,
    load_results,
    method_names,
    to_jsonable,
    validate_results,
    write_results,
    write_summary,
)
from cil_torchrl.evaluation.results import (
    Identification,
    Interval,
    MethodResult,
    Results,
    ViewRecord,
    build_results,
    validate_bounds,
)

__all__ = [
    # metrics
    "MeanCI",
    "t_critical_value",
    "mean_ci95",
    "aggregate_returns",
    "paired_gap",
    "l1_distance",
    "total_variation",
    "action_histogram",
    "binned_histogram",
    "confusion_matrix",
    "action_variation",
    "continuous_action_variation",
    # plots
    # aggregation
    "ActionRecord",
    "PooledActions",
    "SeedRun",
    "result_keys",
    "action_frequencies",
    "aggregate_methods",
    "action_statistics",
    "experiment_figures",
    "mnist_figures",
    "METHOD_COLORS",
    "method_color",
    "plot_returns",
    "plot_confusion_matrices",
    "plot_action_variation",
    "plot_histograms",
    "plot_learning_curves",
    "plot_strength_sweep",
    "plot_causal_diagram",
    # logging
    "LOGGER_KINDS",
    "make_logger",
    "evaluation_scalars",
    "Dashboard",
    # results schema
    "ROUTES",
    "Interval",
    "MethodResult",
    "ViewRecord",
    "Identification",
    "Results",
    "build_results",
    # report
    "REQUIRED_METHODS",
    "CERTIFICATE_ESTIMATES",
    "PI_BACKDOOR",
    "NOT_PI_BACKDOOR",
    "labelled",
    "to_jsonable",
    "validate_results",
    "validate_bounds",
    "method_names",
    "write_results",
    "load_results",
    "format_table",
    "write_summary",
    # pooling
    "POOL_FREE_SETTINGS",
    "pool_seeds",
    # certificate
    "Estimate",
    "Certificate",
    "CueTables",
    "collect_cue_data",
    "OracleImitator",
    "estimate_cue_tables",
    "first_order_gap",
    "certify",
]
