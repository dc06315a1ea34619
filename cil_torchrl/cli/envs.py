"""``cil-torchrl envs``: list the confounded environments, their SCM variables and presets."""

from __future__ import annotations

import argparse
import json

from cil_torchrl.cli._common import add_command

__all__ = ["add_parser", "run", "describe_environments"]


def describe_environments() -> list[dict]:
    """One record per environment: name, class, observed and latent variables, action, presets
    (name -> arguments), the experiment's default preset and the certificate's cue (or None)."""
    import cil_torchrl.envs as envs

    rows = []
    for name, class_name in envs.ENVIRONMENTS.items():
        cls = getattr(envs, class_name)
        doc = (cls.__doc__ or "").strip().splitlines()
        rows.append(
            {
                "name": name,
                "class": class_name,
                "summary": doc[0] if doc else "",
                "observed": list(cls.observed_variables()),
                "latent": list(cls.latent_variables()),
                "action": {
                    "name": cls.action.name,
                    "kind": cls.action.kind,
                    "n": cls.action.n,
                    "low": cls.action.low,
                    "high": cls.action.high,
                },
                "presets": {name: dict(args) for name, args in cls.presets.items()},
                "experiment_preset": cls.experiment_preset,
                "cue": cls.cue,
            }
        )
    return rows


def run(args: argparse.Namespace) -> int:
    rows = describe_environments()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        action = row["action"]
        kind = (
            f"{action['n']} choices"
            if action["kind"] == "discrete"
            else f"[{action['low']}, {action['high']}]"
        )
        print(f"{row['name']:<20} {row['class']}: {row['summary']}")
        print(f"{'':<20}   observed: {', '.join(row['observed'])}")
        print(f"{'':<20}   latent:   {', '.join(row['latent'])}")
        print(f"{'':<20}   action:   {action['name']} ({action['kind']}, {kind})")
        presets = ", ".join(
            f"{p} (experiment default)" if p == row["experiment_preset"] else p
            for p in row["presets"]
        )
        print(f"{'':<20}   presets:  {presets}")
    return 0


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "envs",
        run,
        "list the confounded environments",
        "List the confounded environments with their observed and latent SCM variables and "
        "presets (--json: each preset's arguments).",
    )
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON")
