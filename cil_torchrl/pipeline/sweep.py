"""Sweeps: a grid of experiments, one Ray task per cell, resumable cell by cell.

A :class:`SweepGrid` spans environments × presets × confounding strengths × fog modes ×
horizons; every other setting (methods, seeds, episodes, epochs, logger, ...) applies to every
cell. One cell is one :func:`~cil_torchrl.pipeline.run_experiment` in ``OUT/cells/<name>``, a
:class:`~cil_torchrl.pipeline.runs.RunFolder` of its own: a cell already complete for its
configuration is skipped (its results are read back), an interrupted one resumes from its
cached seeds, and the expert data are cached once for the whole sweep (``OUT/cache``), so cells
that differ only in their methods or training settings share them.

:func:`run_sweep` runs the cells as Ray tasks (``@ray.remote`` with ``num_cpus=cpus_per_cell``;
at most ``max_concurrent`` in flight, the ``ray.wait`` pattern of the Ray docs), on a local
embedded cluster by default or on an existing one (``address="auto"`` or ``"ray://HOST:PORT"``:
``OUT`` must then be on storage every node shares). A failing cell is reported with its error
and the others go on; Ctrl-C cancels the running cells (each leaves no ``results.json`` and
marks its wandb run interrupted) and the same command later completes only the missing ones.
The merged outputs (:func:`~cil_torchrl.evaluation.sweep_report.write_sweep_outputs`):
``sweep.json``, ``summary.md`` and the gap-vs-strength plots.
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import json
import os
import secrets
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

import cil_torchrl.envs as envs
from cil_torchrl._io import atomic_write_text
from cil_torchrl._signals import sigterm_as_interrupt
from cil_torchrl.evaluation.results_io import load_results, to_jsonable
from cil_torchrl.pipeline.config import ExperimentConfig, run_folder
from cil_torchrl.pipeline.experiment import run_experiment
from cil_torchrl.pipeline.grid_file import check_axis, check_option, load_grid_file
from cil_torchrl.pipeline.runs import RunConflictError, refuse_symlinks

__all__ = [
    "AXES",
    "RAY_HINT",
    "SWEEP_CLAIM",
    "SweepCell",
    "SweepGrid",
    "check_address",
    "run_cells",
    "run_sweep",
]

#: the grid's axes (plural: the file keys and command-line options ``--envs`` ...)
AXES = ("envs", "presets", "strengths", "fogs", "horizons")
#: how to get Ray when it is missing
RAY_HINT = "pip install 'cil-torchrl[ray]'"
#: the file that marks a folder as a sweep's (and holds its id)
SWEEP_CLAIM = ".cil-sweep.json"
_CONFIG_FIELDS = frozenset(f.name for f in dataclasses.fields(ExperimentConfig))
#: settings the grid owns: a cell's axes and where it writes
_GRID_OWNED = frozenset({"env", "strength", "horizon", "out", "progress"})


def _env_parameters(env: str) -> frozenset[str]:
    if env not in envs.ENVIRONMENTS:
        raise ValueError(f"unknown environment {env!r}; choose from {', '.join(envs.ENVIRONMENTS)}")
    if env == "mnist":
        raise ValueError(
            "mnist has no π-backdoor set (it runs the surrogate route); sweep the other "
            "environments"
        )
    cls = getattr(envs, envs.ENVIRONMENTS[env])
    return frozenset(inspect.signature(cls.__init__).parameters)


@dataclasses.dataclass(frozen=True)
class SweepCell:
    """One experiment of a sweep: its folder name under ``OUT/cells`` and its settings.

    Examples:
        >>> cells = SweepGrid(envs=["highway"], strengths=[0.0, 1.0]).cells("outputs/sweep")
        >>> [cell.name for cell in cells], cells[1].config.strength
        (['highway-s0', 'highway-s1'], 1.0)
    """

    name: str
    config: ExperimentConfig


@dataclasses.dataclass
class SweepGrid:
    """A grid of experiments.

    Attributes:
        envs: environment names (``cil_torchrl.envs.ENVIRONMENTS``, except mnist).
        strengths: ``confounding_strength`` values.
        fogs: fog modes (``None``: the env's default); envs without fog get one cell.
        presets: env presets (``None``: the env's default).
        horizons: horizons (``None``: the env's default).
        options: settings of every cell: :class:`~cil_torchrl.pipeline.ExperimentConfig` fields
            (``methods``, ``seeds``, ``episodes``, ...) or env arguments (``brake_light``), each
            env argument given to the envs that take it.

    Examples:
        >>> grid = SweepGrid(
        ...     envs=["highway", "racetrack"],
        ...     strengths=[0.0, 1.0],
        ...     fogs=["markov"],
        ...     options={"seeds": [0, 1], "brake_light": "exogenous"},
        ... )
        >>> [cell.name for cell in grid.cells("sweep")]
        ['highway-fog_markov-s0', 'highway-fog_markov-s1', 'racetrack-fog_markov-s0',
        'racetrack-fog_markov-s1']
        >>> cell = grid.cells("sweep")[0]
        >>> cell.config.env_kwargs, cell.config.seeds, str(cell.config.out)
        ({'brake_light': 'exogenous', 'fog': 'markov'}, (0, 1), 'sweep/cells/highway-fog_markov-s0')
    """

    envs: Sequence[str]
    strengths: Sequence[float] = (1.0,)
    fogs: Sequence[str | None] = (None,)
    presets: Sequence[str | None] = (None,)
    horizons: Sequence[int | None] = (None,)
    options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in AXES:
            setattr(self, name, check_axis(name, getattr(self, name)))
        for env in self.envs:
            _env_parameters(env)
        owned = sorted(set(self.options) & _GRID_OWNED)
        if owned:
            raise ValueError(
                f"{owned} are set by the grid (use the axes {', '.join(AXES)}), not as cell options"
            )
        env_args = set().union(*(_env_parameters(env) for env in self.envs))
        unknown = sorted(set(self.options) - _CONFIG_FIELDS - env_args)
        if unknown:
            raise ValueError(
                f"unknown sweep options {unknown}: neither experiment settings nor arguments of "
                f"{list(self.envs)}"
            )
        self.options = {
            k: check_option(ExperimentConfig, k, v) if k in _CONFIG_FIELDS else v
            for k, v in self.options.items()
        }

    @classmethod
    def from_file(
        cls, path: str | os.PathLike, overrides: Mapping[str, Any] | None = None
    ) -> SweepGrid:
        """A grid from a YAML (``.yaml`` / ``.yml``) or TOML (``.toml``) file.

        The file holds the axes (``envs``, ``presets``, ``strengths``, ``fogs``, ``horizons``;
        a single value is a one-value axis) and any cell option at the top level, e.g.::

            envs: [highway, racetrack]
            strengths: [0.0, 0.5, 1.0]
            methods: [causal - bc, naive - bc]
            seeds: [0, 1, 2, 3, 4]
            episodes: 100

        Args:
            path: the file.
            overrides: axes and options that replace the file's (e.g. given on the command line).

        Raises:
            ValueError: for an unknown suffix, a malformed or unsafe file (read by
                :func:`~cil_torchrl.pipeline.grid_file.load_grid_file`), unknown keys or values
                of the wrong type.
        """
        path = Path(path)
        data = {**load_grid_file(path), **dict(overrides or {})}
        if "envs" not in data:
            raise ValueError(f"{path} names no envs")
        axes = {name: data.pop(name) for name in AXES if name in data}
        return cls(**axes, options=data)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready axes and options."""
        return to_jsonable(
            {**{name: getattr(self, name) for name in AXES}, "options": self.options}, "grid"
        )

    def cells(self, out: str | os.PathLike) -> list[SweepCell]:
        """Every cell of the grid, its folder under ``out/cells``, in axis order."""
        cells = []
        for env in self.envs:
            accepted = _env_parameters(env)
            fogs = self.fogs if "fog" in accepted else (None,)
            for preset in self.presets:
                for fog in fogs:
                    for horizon in self.horizons:
                        for strength in self.strengths:
                            cells.append(
                                self._cell(Path(out), env, accepted, preset, fog, horizon, strength)
                            )
        return cells

    def _cell(self, out: Path, env: str, accepted, preset, fog, horizon, strength) -> SweepCell:
        settings = {k: v for k, v in self.options.items() if k in _CONFIG_FIELDS}
        env_kwargs = dict(settings.pop("env_kwargs", {}))
        env_kwargs.update(
            {k: v for k, v in self.options.items() if k not in _CONFIG_FIELDS and k in accepted}
        )
        parts = [env]
        if preset is not None:
            if "preset" in _CONFIG_FIELDS:
                settings["preset"] = preset
            elif "preset" in accepted:
                env_kwargs["preset"] = preset
            else:
                raise ValueError(f"{env} takes no preset")
            parts.append(str(preset))
        if fog is not None:
            env_kwargs["fog"] = fog
            parts.append(f"fog_{fog}")
        if horizon is not None:
            parts.append(f"h{horizon}")
        parts.append(f"s{strength:g}")
        name = "-".join(parts)
        config = ExperimentConfig(
            env=env,
            strength=float(strength),
            horizon=horizon,
            env_kwargs=env_kwargs,
            out=out / "cells" / name,
            progress=False,
            **settings,
        )
        return SweepCell(name, config)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ImportError(
            f"cil-torchrl sweep runs on Ray, which is not installed: {RAY_HINT}"
        ) from None
    return ray


def _claimed_id(out: Path) -> str | None:
    """The sweep id ``out`` is claimed for (``None``: free to claim); refuses anything else."""
    claim = out / SWEEP_CLAIM
    refuse_symlinks(out)
    if claim.is_file():
        try:
            sweep_id = json.loads(claim.read_text(encoding="utf-8")).get("sweep_id")
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            sweep_id = None
        if not isinstance(sweep_id, str) or not sweep_id:
            raise RunConflictError(
                f"{claim} is not a sweep's claim (no sweep_id); choose a new or empty --out"
            )
        return sweep_id
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RunConflictError(
            f"--out {out} is not empty and holds no sweep; choose a new or empty folder"
        )
    return None


def _claim(out: Path) -> str:
    """Claims ``out`` for a sweep (refusing a non-empty folder no sweep wrote); its sweep id."""
    sweep_id = _claimed_id(out)
    if sweep_id is not None:
        return sweep_id
    sweep_id = f"{out.name}-{secrets.token_hex(3)}"
    atomic_write_text(out / SWEEP_CLAIM, json.dumps({"sweep_id": sweep_id}) + "\n")
    return sweep_id


def check_address(address: str | None, timeout: float = 5.0) -> None:
    """Refuses a Ray address nothing answers at, in ``timeout`` seconds instead of hanging.

    ``None`` (a local cluster) and ``"auto"`` (found by Ray itself, which fails fast) pass;
    ``HOST:PORT`` and ``ray://HOST:PORT`` must accept a TCP connection.

    Raises:
        ValueError: a malformed address.
        ConnectionError: nothing listens there.

    Examples:
        >>> check_address("127.0.0.1:1", timeout=1.0)
        Traceback (most recent call last):
        ...
        ConnectionError: no Ray cluster answers at 127.0.0.1:1 (...); start one ...
    """
    if address is None or address in ("auto", "local"):
        return
    target = address.removeprefix("ray://")
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--address takes 'auto', HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as err:
        raise ConnectionError(
            f"no Ray cluster answers at {address} ({err.strerror or err}); start one "
            "(`ray start --head`) or leave --address out for a local cluster"
        ) from None


def _run_cell(
    config: ExperimentConfig, cache_dir: str, group: str | None, force: bool, threads: int
) -> dict[str, Any]:
    """The body of one Ray task: the cell's experiment, its results as JSON-ready data."""
    import torch

    torch.set_num_threads(threads)
    start = time.perf_counter()
    results = run_experiment(config, force=force, cache_dir=cache_dir, group=group)
    return {"results": to_jsonable(results), "wall_time_s": time.perf_counter() - start}


def _error_line(err: BaseException) -> str:
    """The last line of a cell's error (Ray wraps the task's exception and its traceback)."""
    cause = getattr(err, "cause", None)
    if isinstance(cause, BaseException):
        return f"{type(cause).__name__}: {cause}"
    lines = [line for line in str(err).strip().splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


def run_sweep(
    grid: SweepGrid,
    out: str | os.PathLike,
    *,
    address: str | None = None,
    cpus_per_cell: float = 1,
    max_concurrent: int | None = None,
    threads: int = 1,
    force: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Runs every cell of ``grid`` as a Ray task; writes the merged outputs under ``out``.

    The engine is :func:`run_cells`, with the grid recorded and the sweep's own outputs
    (:func:`~cil_torchrl.evaluation.sweep_report.write_sweep_outputs`).

    Args:
        grid: the cells.
        out: the sweep folder (``cells/``, ``cache/``, ``sweep.json``, ``summary.md``, plots).
        address: ``None`` for a local embedded cluster (or the Ray session the caller already
            started with ``ray.init``), ``"auto"`` or ``"ray://HOST:PORT"`` for an existing one.
        cpus_per_cell: Ray CPUs each cell reserves.
        max_concurrent: at most this many cells in flight (default: as many as the cluster's
            CPUs allow).
        threads: torch threads inside each cell.
        force: clear a cell folder that holds a run of other settings (see
            :func:`~cil_torchrl.pipeline.run_experiment`).
        progress: a progress bar counting cells.

    Returns:
        The sweep record also written to ``out/sweep.json``.

    Raises:
        ImportError: Ray is not installed (the message says how to install it).
        KeyboardInterrupt: after cancelling the running cells and writing the record so far
            (SIGTERM too, as :class:`~cil_torchrl._signals.Terminated`); its message says
            what was left.
        ConnectionError: nothing answers at ``address``.
    """
    from cil_torchrl.evaluation.sweep_report import write_sweep_outputs

    return run_cells(
        grid.cells(out),
        out,
        describe={"grid": grid.to_dict()},
        write_outputs=write_sweep_outputs,
        address=address,
        cpus_per_cell=cpus_per_cell,
        max_concurrent=max_concurrent,
        threads=threads,
        force=force,
        progress=progress,
    )


def run_cells(
    cells: Sequence[SweepCell],
    out: str | os.PathLike,
    *,
    describe: Mapping[str, Any],
    write_outputs: Callable[[Path, Mapping[str, Any]], Any],
    address: str | None = None,
    cpus_per_cell: float = 1,
    max_concurrent: int | None = None,
    threads: int = 1,
    force: bool = False,
    progress: bool = True,
    unit: str = "cell",
) -> dict[str, Any]:
    """Runs experiment cells as Ray tasks, resumably: the engine of sweeps and benchmarks.

    A cell whose folder is already complete for its configuration is skipped (its results read
    back); the others run at most ``max_concurrent`` at a time, and one cell's failure is
    reported while the others go on. The address, the folder and the cluster's CPUs are checked
    before ``out`` is claimed. The record ``{"sweep_id", **describe, "engine", "cells"}`` is
    handed to ``write_outputs(out, record)`` however the run ends (also after Ctrl-C or SIGTERM)
    once ``out`` is claimed.

    Args:
        cells: the experiments, each with its own folder (``cell.config.out``).
        out: the run's folder (``cache/`` holds the shared expert data).
        describe: what the record says the cells are (a sweep's grid, a benchmark's tasks).
        write_outputs: writes the run's merged outputs from the record.
        address, cpus_per_cell, max_concurrent, threads, force, progress: see
            :func:`run_sweep`.
        unit: what the progress bar and the interrupt message count.

    Returns:
        The record.

    Raises:
        ImportError: Ray is not installed (the message says how to install it).
        KeyboardInterrupt: after cancelling the running cells and writing the record so far.
        ConnectionError: nothing answers at ``address``.
    """
    ray = _import_ray()
    if max_concurrent is not None and max_concurrent < 1:
        raise ValueError(f"max_concurrent must be >= 1, got {max_concurrent}")
    if cpus_per_cell <= 0:
        raise ValueError(f"cpus_per_cell must be > 0, got {cpus_per_cell}")
    out = Path(out)
    check_address(address)
    _claimed_id(out)  # a folder that is no sweep's is refused before Ray starts
    records: dict[str, dict[str, Any]] = {}
    pending = []
    for cell in cells:
        folder = run_folder(cell.config)
        entry = {"name": cell.name, "config": cell.config.to_dict(), "config_hash": folder.hash}
        if folder.state() == "complete":
            records[cell.name] = {
                **entry,
                "status": "skipped",
                "results": load_results(folder.results_path),
            }
        else:
            records[cell.name] = {**entry, "status": "pending"}
            pending.append(cell)
    started_here = not ray.is_initialized()
    if started_here:
        env_vars = {"OMP_NUM_THREADS": str(threads), "RL_WARNINGS": "0", "WANDB_SILENT": "true"}
        try:
            ray.init(
                address=address,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": env_vars},
                configure_logging=False,
            )
        except KeyboardInterrupt as err:
            raise type(err)(
                f"while connecting to Ray ({address or 'a local cluster'}): no {unit} had started, "
                "and --out was not touched"
            ) from None
    signals = contextlib.ExitStack()
    sweep_id, bar, running = None, None, {}
    try:
        signals.enter_context(sigterm_as_interrupt())  # ray.init set a SIGTERM handler of its own
        engine = {
            "name": "ray",
            "ray_version": ray.__version__,
            "address": address or "local",
            "cluster_cpus": ray.cluster_resources().get("CPU", 0.0),
            "nodes": len([n for n in ray.nodes() if n.get("Alive")]),
            "cpus_per_cell": cpus_per_cell,
            "max_concurrent": max_concurrent,
        }
        if cpus_per_cell > engine["cluster_cpus"]:
            raise ValueError(
                f"--cpus-per-cell {cpus_per_cell:g} is more than the cluster's "
                f"{engine['cluster_cpus']:g} CPUs: no cell could ever start"
            )
        sweep_id = _claim(out)  # only once the settings and the cluster have proved usable
        task = ray.remote(num_cpus=cpus_per_cell, max_retries=0)(_run_cell)
        limit = max_concurrent or max(1, int(engine["cluster_cpus"] // cpus_per_cell))
        cache_dir = str(out / "cache")
        group = sweep_id if any(cell.config.logger == "wandb" for cell in cells) else None
        queue = list(pending)
        bar = tqdm(
            total=len(cells),
            initial=len(cells) - len(pending),
            desc=f"{unit}s",
            unit=unit,
            disable=not progress,
        )
        while queue or running:
            while queue and len(running) < limit:
                cell = queue.pop(0)
                running[task.remote(cell.config, cache_dir, group, force, threads)] = cell
                records[cell.name]["status"] = "running"
            (done,), _ = ray.wait(list(running), num_returns=1)
            cell = running.pop(done)
            try:
                outcome = ray.get(done)
                records[cell.name].update(status="done", **outcome)
            except Exception as err:  # one cell's failure is reported, the sweep goes on
                records[cell.name].update(status="failed", error=_error_line(err))
            bar.update(1)
            bar.set_postfix(failed=sum(r["status"] == "failed" for r in records.values()))
    except KeyboardInterrupt as err:
        for ref in running:
            ray.cancel(
                ref
            )  # KeyboardInterrupt inside the task: no results.json, wandb run marked interrupted
        ray.wait(list(running), num_returns=len(running), timeout=60)
        for name, entry in records.items():
            if entry["status"] in ("running", "pending"):
                records[name]["status"] = "interrupted"
        summary = _interrupted_summary(records, len(running), sweep_id, unit)
        raise type(err)(summary) from None
    finally:
        if bar is not None:
            bar.close()
        if sweep_id is not None:
            record = {
                "sweep_id": sweep_id,
                **describe,
                "engine": engine,
                "cells": [records[cell.name] for cell in cells],
            }
            write_outputs(out, record)
        signals.close()
        if started_here:
            ray.shutdown()
    return record


def _interrupted_summary(
    records: Mapping[str, Mapping[str, Any]],
    cancelled: int,
    sweep_id: str | None,
    unit: str = "cell",
) -> str:
    """What an interrupted run left, for its one-line message (true whatever had run)."""
    if sweep_id is None:
        return f"before any {unit} started, and --out was not touched"
    statuses = [r["status"] for r in records.values()]
    finished = statuses.count("done") + statuses.count("skipped")
    return (
        f"{cancelled} running {unit}(s) cancelled, {finished} of {len(statuses)} complete; the "
        "same command completes the missing ones"
    )
