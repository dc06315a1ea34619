"""``cil-torchrl sweep``: a grid of experiments on Ray, resumable cell by cell."""

from __future__ import annotations

import argparse

from cil_torchrl.cli._common import add_command, comma_values
from cil_torchrl.cli.experiment import FOG_MODES, add_cell_options, cell_settings

__all__ = ["add_parser", "run"]

_EPILOG = """\
examples:
  cil-torchrl sweep --envs highway,racetrack --strengths 0,0.5,1 --seeds 5 --episodes 100 \
      --out outputs/sweep
  cil-torchrl sweep --grid sweep.yaml --max-concurrent 2
  cil-torchrl sweep --grid sweep.toml --address ray://head-node:10001 --cpus-per-cell 2

A grid file (YAML or TOML) holds the axes envs, presets, strengths, fogs, horizons and any
experiment option (methods, seeds, episodes, epochs, logger, ...) at the top level; options
given on the command line replace the file's.

Outputs under --out: cells/<cell>/ (one experiment folder each), cache/ (expert data shared by
the cells), sweep.json (every cell's config and results, and the engine), summary.md and
gap_vs_strength_*.png. Running the same command again skips the finished cells; after Ctrl-C
it completes only the missing ones. On a multi-node cluster --out must be shared storage.
"""

#: the axes' command-line options: destination -> how a comma list's items are read
_AXIS_TYPES = {"envs": str, "presets": str, "strengths": float, "fogs": str, "horizons": int}


def _comma_list(kind):
    def parse(text: str):
        return comma_values(
            text,
            kind,
            f"expected a comma list of {kind.__name__} values, got {text!r}",
            f"expected at least one value, got {text!r}",
        )

    return parse


def run(args: argparse.Namespace) -> int:
    from cil_torchrl.pipeline.sweep import SweepGrid, run_sweep

    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    options = cell_settings(args)
    options.pop("progress")  # the cells run without bars; --no-progress hides the sweep's
    axes = {
        name: getattr(args, name) for name in _AXIS_TYPES if getattr(args, name, None) is not None
    }
    if "horizon" in options:  # --horizon: one horizon for every cell
        if "horizons" in axes:
            raise ValueError("give --horizon or --horizons, not both")
        axes["horizons"] = [options.pop("horizon")]
    for fog in axes.get("fogs", ()):
        if fog not in FOG_MODES:
            raise ValueError(f"--fogs takes {', '.join(FOG_MODES)}, got {fog!r}")
    if args.grid is not None:
        grid = SweepGrid.from_file(args.grid, overrides={**axes, **options})
    else:
        if "envs" not in axes:
            raise ValueError("sweep needs --envs (or a --grid file)")
        grid = SweepGrid(**axes, options={"brake_light": "exogenous", **options})
    if args.grid is not None and "brake_light" not in grid.options:
        grid.options["brake_light"] = (
            "exogenous"  # as `experiment` does: the SCM whose π-backdoor sets exist
        )
    record = run_sweep(
        grid,
        args.out,
        address=args.address,
        cpus_per_cell=args.cpus_per_cell,
        max_concurrent=args.max_concurrent,
        threads=args.threads,
        force=args.force,
        progress=not args.no_progress,
    )
    statuses = [cell["status"] for cell in record["cells"]]
    failed = [cell for cell in record["cells"] if cell["status"] == "failed"]
    print(
        f"{len(statuses)} cells: {statuses.count('done')} run, {statuses.count('skipped')} "
        f"already complete, {len(failed)} failed"
    )
    for cell in failed:
        print(f"  failed {cell['name']}: {cell['error']}")
    print(f"sweep: {args.out}/sweep.json\nsummary: {args.out}/summary.md")
    return 1 if failed else 0


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "sweep",
        run,
        "run a grid of experiments on Ray (resumable)",
        "Run one experiment per cell of a grid (envs x presets x strengths x fog modes x horizons) "
        "as Ray tasks, on a local embedded cluster or an existing one; skip finished cells; merge "
        "the results.",
        _EPILOG,
        interrupted="the same command completes the missing cells",
    )
    parser.add_argument("--grid", default=None, help="a YAML or TOML grid file")
    parser.add_argument(
        "--envs", type=_comma_list(str), default=None, help="comma list of environments"
    )
    parser.add_argument(
        "--presets", type=_comma_list(str), default=None, help="comma list of env presets"
    )
    parser.add_argument(
        "--strengths",
        type=_comma_list(float),
        default=None,
        help="comma list of confounding strengths (default: 1)",
    )
    parser.add_argument(
        "--fogs",
        type=_comma_list(str),
        default=None,
        help=f"comma list of fog modes ({', '.join(FOG_MODES)}; envs without fog get one cell)",
    )
    parser.add_argument(
        "--horizons", type=_comma_list(int), default=None, help="comma list of horizons"
    )
    parser.add_argument(
        "--out", default="outputs/sweep", help="the sweep folder (default: outputs/sweep)"
    )
    parser.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster: 'auto' or ray://HOST:PORT (default: a local embedded "
        "cluster)",
    )
    parser.add_argument(
        "--cpus-per-cell", type=float, default=1, help="Ray CPUs each cell reserves (default: 1)"
    )
    parser.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        help="at most this many cells at once (default: as many as the cluster's CPUs allow)",
    )
    add_cell_options(parser, defaults=False)
