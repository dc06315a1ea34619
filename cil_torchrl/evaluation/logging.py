"""Experiment logging through TorchRL's loggers, and a :class:`Dashboard` on top of them.

:func:`make_logger` builds a :mod:`torchrl.record.loggers` logger:

* ``"wandb"`` — :class:`~torchrl.record.loggers.WandbLogger`, **offline by default**: no account
  or network needed, the run is written under ``<log_dir>/wandb/offline-run-*`` and can be
  uploaded later with ``wandb sync <log_dir>/wandb/offline-run-*``. TorchRL's own
  ``WandbLogger(offline=True)`` sets ``os.environ["WANDB_MODE"] = "dryrun"`` for the whole
  process (and keeps it after the run); here the mode is passed to ``wandb.init(mode=...)``
  instead, so the caller's environment is left untouched. TorchRL's default
  ``log_env_packages=True`` copies the full package list into the run config; it is off here
  (wandb already stores ``requirements.txt`` with the run).
* ``"csv"`` — :class:`~torchrl.record.loggers.CSVLogger`: ``<log_dir>/<exp_name>/scalars/*.csv``.
* ``"tensorboard"`` — :class:`~torchrl.record.loggers.TensorboardLogger`; needs the optional
  ``tensorboard`` package (``pip install 'cil-torchrl[tensorboard]'``).
* ``"none"`` — no logger (``None``); a :class:`Dashboard` over it logs nothing.

:class:`Dashboard` adds what an imitation experiment logs besides scalars: a comparison table
of methods (a ``wandb.Table`` on wandb, a CSV file otherwise), histograms, images (the PNGs of
:mod:`.plots`), the config, and :meth:`Dashboard.finish`.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger, WandbLogger

from cil_torchrl.evaluation.report import labelled, method_names, to_jsonable

__all__ = ["LOGGER_KINDS", "LoggerKind", "make_logger", "evaluation_scalars", "Dashboard"]

LoggerKind = Literal["wandb", "csv", "tensorboard", "none"]
LOGGER_KINDS: tuple[str, ...] = ("wandb", "csv", "tensorboard", "none")
_TENSORBOARD_HINT = "pip install 'cil-torchrl[tensorboard]'"


def _flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as one level with ``"a/b"`` keys (for CSV and TensorBoard hparams)."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{name}/"))
        else:
            flat[name] = value
    return flat


def _scalar_hparams(config: Mapping[str, Any]) -> dict[str, Any]:
    """TensorBoard's hparams take only numbers, strings and bools: lists become strings."""
    return {
        key: value if isinstance(value, (int, float, str, bool)) else str(value)
        for key, value in _flatten(config).items()
    }


def make_logger(
    kind: LoggerKind = "wandb",
    exp_name: str = "cil",
    log_dir: str | os.PathLike = "logs",
    config: Mapping[str, Any] | None = None,
    *,
    project: str = "cil-torchrl",
    offline: bool = True,
    **wandb_kwargs: Any,
) -> Logger | None:
    """A TorchRL logger of ``kind`` writing under ``log_dir``, with ``config`` logged.

    Args:
        kind: ``"wandb"``, ``"csv"``, ``"tensorboard"`` or ``"none"``.
        exp_name: the experiment (run) name.
        log_dir: the folder the logs go to (created).
        config: the experiment's configuration (JSON-able after :func:`~.report.to_jsonable`:
            sets, tensors and paths are converted).
        project: the wandb project.
        offline: wandb only — write the run locally (default) rather than to the server.
        **wandb_kwargs: extra :func:`wandb.init` arguments (e.g. ``settings``, ``tags``).

    Returns:
        The logger, or ``None`` for ``kind="none"``.

    Raises:
        ValueError: for an unknown ``kind``, or wandb arguments given to another kind.
        ImportError: for ``"tensorboard"`` when the ``tensorboard`` package is missing.

    Examples:
        >>> import tempfile
        >>> logger = make_logger("csv", "demo", tempfile.mkdtemp(), {"lr": 1e-3})
        >>> logger.log_scalar("train/loss", 0.5, step=0)
        >>> type(logger).__name__
        'CSVLogger'
    """
    if kind not in LOGGER_KINDS:
        raise ValueError(f"unknown logger kind {kind!r}; choose one of {LOGGER_KINDS}")
    if wandb_kwargs and kind != "wandb":
        raise ValueError(
            f"{sorted(wandb_kwargs)} are wandb.init arguments; the {kind!r} logger takes none"
        )
    if kind == "none":
        return None
    safe_config = to_jsonable(dict(config or {}), "config")
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    if kind == "wandb":
        wandb_kwargs.setdefault("mode", "offline" if offline else "online")
        return WandbLogger(
            exp_name,
            offline=False,  # the mode goes to wandb.init: TorchRL's offline=True edits os.environ
            save_dir=str(log_dir),
            project=project,
            log_env_packages=False,
            config=safe_config,
            **wandb_kwargs,
        )
    if kind == "tensorboard":
        if importlib.util.find_spec("tensorboard") is None:
            raise ImportError(
                f"the 'tensorboard' logger needs the tensorboard package: {_TENSORBOARD_HINT}"
            )
        logger: Logger = TensorboardLogger(exp_name, log_dir=str(log_dir))
        if safe_config:
            logger.log_hparams(_scalar_hparams(safe_config))
        return logger
    logger = CSVLogger(exp_name, log_dir=str(log_dir))
    if safe_config:
        logger.log_hparams(_flatten(safe_config))
    return logger


def _interval_scalars(prefix: str, entry: Mapping[str, Any], centre: str) -> dict[str, float]:
    out = {f"{prefix}/{centre}": entry[centre]}
    lo, hi = entry.get("ci95", (None, None))
    if lo is not None and hi is not None:
        out.update({f"{prefix}/ci95_lo": lo, f"{prefix}/ci95_hi": hi})
    return {key: float(value) for key, value in out.items() if value is not None}


def evaluation_scalars(results: Mapping[str, Any]) -> dict[str, float]:
    """The evaluation numbers of ``results`` as flat scalars for a dashboard.

    ``<method>/mean_return`` and ``<method>/ci95_lo|hi`` per method, ``gap/mean`` and
    ``gap/ci95_lo|hi`` (causal - naive, paired over seeds), and ``certificate/<name>/mean`` /
    ``ci95_lo|hi`` for each ``{mean, ci95}`` entry of a bias certificate. Intervals that cannot
    be estimated (``null``) are left out.

    Examples:
        >>> evaluation_scalars(
        ...     {
        ...         "expert": {"mean_return": 2.0, "ci95": [None, None]},
        ...         "causal": {"mean_return": 1.5, "ci95": [1.0, 2.0]},
        ...         "gap": {"mean": 0.5, "ci95": [0.1, 0.9]},
        ...         "certificate": {"oracle_gap": {"mean": 0.6, "ci95": [0.5, 0.7]}},
        ...     }
        ... )
        ... # doctest: +NORMALIZE_WHITESPACE
        {'expert/mean_return': 2.0, 'causal/mean_return': 1.5, 'causal/ci95_lo': 1.0,
         'causal/ci95_hi': 2.0, 'gap/mean': 0.5, 'gap/ci95_lo': 0.1, 'gap/ci95_hi': 0.9,
         'certificate/oracle_gap/mean': 0.6, 'certificate/oracle_gap/ci95_lo': 0.5,
         'certificate/oracle_gap/ci95_hi': 0.7}
    """
    safe = to_jsonable(results)
    scalars: dict[str, float] = {}
    for method in method_names(safe):
        scalars.update(_interval_scalars(method, safe[method], "mean_return"))
    if isinstance(safe.get("gap"), Mapping):
        scalars.update(_interval_scalars("gap", safe["gap"], "mean"))
    certificate = safe.get("certificate")
    if isinstance(certificate, Mapping):
        for name, entry in certificate.items():
            if isinstance(entry, Mapping) and "mean" in entry:
                scalars.update(_interval_scalars(f"certificate/{name}", entry, "mean"))
    view = safe.get("view")
    if isinstance(view, Mapping) and isinstance(
        view.get("valid"), bool
    ):  # the causal view is a π-backdoor set
        scalars["view/valid"] = float(view["valid"])
    return scalars


def _check_name(name: str) -> str:
    parts = Path(name).parts
    if not name or Path(name).is_absolute() or ".." in parts:
        raise ValueError(f"log name {name!r} must be a non-empty relative name without '..'")
    return name


class Dashboard:
    """What an experiment logs, on any TorchRL logger (or none).

    Scalars go through the logger's ``log_metrics``; tables, histograms and images use the
    backend's native form when it has one (``wandb.Table`` / ``wandb.Histogram`` /
    ``wandb.Image``, TensorBoard histograms and images) and files under the run folder
    otherwise (``tables/<name>.csv``, ``histograms/<name>_<step>.csv``,
    ``images/<name>_<step>.png``).

    Args:
        logger: a TorchRL logger (e.g. from :func:`make_logger`), or ``None`` to log nothing.

    Examples:
        >>> import tempfile
        >>> dash = Dashboard.create("csv", "demo", tempfile.mkdtemp(), config={"epochs": 2})
        >>> for epoch, loss in enumerate([0.9, 0.4]):
        ...     dash.log_scalars({"causal/train_loss": loss}, step=epoch)
        >>> table = dash.log_table("comparison", [{"method": "causal", "mean_return": 1.0}])
        >>> table.name
        'comparison.csv'
        >>> dash.finish()
    """

    def __init__(self, logger: Logger | None) -> None:
        if logger is not None and not isinstance(logger, Logger):
            raise ValueError(
                f"logger must be a torchrl Logger or None, got {type(logger).__name__}"
            )
        self.logger = logger
        self._finished = False

    @classmethod
    def create(
        cls,
        kind: LoggerKind,
        exp_name: str,
        log_dir: str | os.PathLike,
        config: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> Dashboard:
        """A dashboard over :func:`make_logger` ``(kind, exp_name, log_dir, config, **kwargs)``."""
        return cls(make_logger(kind, exp_name, log_dir, config, **kwargs))

    # ------------------------------------------------------------------ properties
    @property
    def kind(self) -> str:
        """``"wandb"``, ``"csv"``, ``"tensorboard"`` or ``"none"``."""
        if self.logger is None:
            return "none"
        kinds = {WandbLogger: "wandb", CSVLogger: "csv", TensorboardLogger: "tensorboard"}
        for cls, kind in kinds.items():
            if isinstance(self.logger, cls):
                return kind
        return type(self.logger).__name__

    @property
    def run_dir(self) -> Path | None:
        """The folder of this run's files (``None`` without a logger)."""
        if self.logger is None:
            return None
        if self.kind == "wandb":
            return Path(self.logger.experiment.dir).parent  # .../offline-run-*/files -> run folder
        return Path(self.logger.experiment.log_dir)

    def _active(self) -> bool:
        if self._finished:
            raise RuntimeError("this Dashboard has finished; create a new one to log more")
        return self.logger is not None

    def _file(self, folder: str, name: str, suffix: str) -> Path:
        path = self.run_dir / folder / f"{_check_name(name)}{suffix}"
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    # ------------------------------------------------------------------ logging
    def log_scalars(
        self, metrics: Mapping[str, Any] | TensorDictBase, step: int | None = None
    ) -> None:
        """Logs scalar metrics at ``step``, e.g. one epoch of training.

        Args:
            metrics: name -> float or one-element tensor, or a TensorDict of them (e.g. a
                ``LossModule``'s ``loss_*`` output; nested keys are joined with ``"/"``).
            step: the step (epoch, iteration) of the values.
        """
        if not self._active():
            return
        if isinstance(metrics, TensorDictBase):
            metrics = metrics.flatten_keys("/").to_dict()
        for name, value in metrics.items():
            if isinstance(value, torch.Tensor) and value.numel() != 1:
                raise ValueError(
                    f"metric {name!r} must be a scalar, got a tensor of shape {tuple(value.shape)}"
                )
        self.logger.log_metrics(dict(metrics), step=step)

    def log_config(self, config: Mapping[str, Any]) -> None:
        """Logs (more) configuration: the run config on wandb, hparams on CSV / TensorBoard."""
        if not self._active():
            return
        safe = to_jsonable(dict(config), "config")
        if self.kind == "wandb":
            self.logger.log_hparams(safe)
        elif self.kind == "tensorboard":
            self.logger.log_hparams(_scalar_hparams(safe))
        else:
            self.logger.log_hparams(_flatten(safe))

    def log_table(self, name: str, rows: Sequence[Mapping[str, Any]]) -> Path | None:
        """Logs a table of rows (dicts; columns in order of first appearance).

        Returns:
            The CSV file written (non-wandb loggers), else ``None``.
        """
        if not rows or not all(isinstance(r, Mapping) for r in rows):
            raise ValueError(f"table {name!r} needs a non-empty list of row dicts")
        if not self._active():
            return None
        columns = list(dict.fromkeys(key for row in rows for key in row))
        data = [[to_jsonable(row.get(col), f"{name}[{col!r}]") for col in columns] for row in rows]
        if self.kind == "wandb":
            import wandb

            self.logger.experiment.log({_check_name(name): wandb.Table(columns=columns, data=data)})
            return None
        path = self._file("tables", name, ".csv")
        with path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(columns)
            writer.writerows([["" if v is None else v for v in row] for row in data])
        return path

    def log_results(self, results: Mapping[str, Any], name: str = "comparison") -> Path | None:
        """Logs the methods of ``results`` (see :mod:`.report`) as a comparison table.

        One row per method: ``method, mean_return, ci95_lo, ci95_hi, n_seeds, n_episodes, l1,
        tv``. The numbers also go out as scalars (:func:`evaluation_scalars`: each method's mean
        and interval, the paired gap, the certificate): the run summary on wandb, scalars at
        step 0 on TensorBoard and CSV, so runs of a grid can be compared on the dashboard. A learner
        whose view is not a valid π-backdoor is labelled so in ``method``; with a ``"view"`` entry
        (the causal view's verdicts) a second table ``view`` lists per action its set, size and
        validity, and the scalar ``view/valid`` is 1 or 0.
        """
        safe = to_jsonable(results)
        rows = []
        for method in method_names(safe):
            entry = safe[method]
            rows.append(
                {
                    "method": labelled(method, entry),
                    "mean_return": entry["mean_return"],
                    "ci95_lo": entry["ci95"][0],
                    "ci95_hi": entry["ci95"][1],
                    **{key: entry.get(key) for key in ("n_seeds", "n_episodes", "l1", "tv")},
                }
            )
        path = self.log_table(name, rows)
        view = safe.get("view")
        if isinstance(view, Mapping) and isinstance(
            view.get("actions"), Mapping
        ):  # the causal view's verdicts
            self.log_table(
                "view",
                [
                    {
                        "action": action,
                        "size": check["size"],
                        "valid": check["valid"],
                        "z": " ".join(safe["z_sets"].get(action, [])),
                    }
                    for action, check in view["actions"].items()
                ],
            )
        if not self._active():
            return path
        scalars = evaluation_scalars(safe)
        if self.kind == "wandb":
            # summary values: one per run, what the runs table (and a sweep's group) compares
            self.logger.experiment.summary.update(scalars)
        else:
            self.logger.log_metrics(scalars, step=0)
        return path

    def log_histogram(
        self, name: str, values: Any, step: int | None = None, bins: int = 64
    ) -> Path | None:
        """Logs a histogram of raw ``values`` (e.g. steering actions, episode returns).

        Returns:
            The CSV of bin edges and counts (CSV logger), else ``None``.
        """
        if isinstance(values, torch.Tensor):
            values = values.detach().cpu()
        array = np.asarray(values, dtype=float).ravel()
        if array.size == 0 or not np.isfinite(array).all():
            raise ValueError(f"histogram {name!r} needs a non-empty array of finite values")
        if not self._active():
            return None
        if self.kind in ("wandb", "tensorboard"):
            self.logger.log_histogram(_check_name(name), array, step=step, bins=bins)
            return None
        counts, edges = np.histogram(array, bins=bins)
        path = self._file("histograms", name, f"_{0 if step is None else step}.csv")
        with path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(["bin_low", "bin_high", "count"])
            writer.writerows(
                zip(edges[:-1].tolist(), edges[1:].tolist(), counts.tolist(), strict=True)
            )
        return path

    def log_image(
        self, name: str, image: str | os.PathLike, step: int | None = None
    ) -> Path | None:
        """Logs an image file (a plot, a confusion matrix, a causal-diagram PNG).

        Returns:
            The copy under ``images/`` (CSV logger), else ``None``.
        """
        image = Path(image)
        if not image.is_file():
            raise ValueError(f"image {image} does not exist")
        if not self._active():
            return None
        if self.kind == "wandb":
            import wandb

            self.logger.experiment.log({_check_name(name): wandb.Image(str(image))})
            return None
        if self.kind == "tensorboard":
            import matplotlib.image

            pixels = matplotlib.image.imread(image)
            self.logger.experiment.add_image(
                _check_name(name), pixels, global_step=step, dataformats="HWC"
            )
            return None
        path = self._file("images", name, f"_{0 if step is None else step}{image.suffix}")
        shutil.copyfile(image, path)
        return path

    def finish(self, exit_code: int = 0) -> None:
        """Closes the run (wandb ``finish``, TensorBoard ``close``, CSV files flushed); idempotent.

        Args:
            exit_code: how the run ended: ``0`` finished; anything else marks a wandb run as failed
                (e.g. ``130`` for an interrupt), so an unfinished run never looks complete.

        On wandb, when no other run is active in the process, wandb's background service is also
        stopped (``wandb.teardown()``): the service writes the ``.wandb`` file asynchronously, and
        only its shutdown guarantees the offline run is complete (ready for ``wandb sync``) when
        this returns. The next run starts a new service.
        """
        if self._finished:
            return
        self._finished = True
        if self.logger is None:
            return
        if self.kind == "wandb":
            import wandb

            self.logger.experiment.finish(exit_code=exit_code)
            if wandb.run is None:
                # wandb-core closes the run file asynchronously after finish() returns; stopping
                # its service (no other run is active) makes the run complete on disk now.
                wandb.teardown()
        elif self.kind == "tensorboard":
            self.logger.experiment.close()
        else:
            for handle in self.logger.experiment.files.values():
                handle.close()
            self.logger.experiment.files.clear()

    def __enter__(self) -> Dashboard:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.finish()

    def __repr__(self) -> str:
        return f"Dashboard(kind={self.kind!r}, run_dir={self.run_dir})"
