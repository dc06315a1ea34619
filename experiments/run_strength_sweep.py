"""The causal - naive gap against ``confounding_strength``, per fog mode, on sequential highway.

For every fog mode (``per_step``, ``episode``, ``markov``) and strength ``s`` in 0, 0.25, 0.5,
0.75, 1 the full protocol runs in the biting preset (``confounded``; ``--preset paper`` for the
reference) with held-out evaluation seeds; the paired causal - naive gap and its 95 % interval over
training seeds are plotted against ``s`` next to the bias certificate's oracle gap and first-order
estimate (intervals over episodes). At ``s = 0`` the warning light carries no information about
the fog, so every gap should vanish.
Both views are 2-step windows (the expert reads nothing older), so the imitators are fitted well
enough for the bias through ``W`` to be visible against the imitation error.

Usage::

    python experiments/run_strength_sweep.py  # default scale (~10 min on 2 CPU cores)
    python experiments/run_strength_sweep.py --scale full  # horizon 100, 1000 episodes
    python experiments/run_strength_sweep.py --fog per_step  # one fog mode
    python experiments/run_strength_sweep.py --strengths 0 1  # chosen strengths, in this order
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from _study import headline, make_parser, setup, timed, write_json, write_run_record

STRENGTHS = (0.0, 0.25, 0.5, 0.75, 1.0)
FOG_MODES = ("per_step", "episode", "markov")
SCALES = {
    "default": {
        "horizon": 20,
        "episodes": 300,
        "eval_episodes": 300,
        "seeds": (0, 1, 2, 3, 4),
        "epochs": 30,
        "num_envs": 300,
        "window": 2,
    },
    "full": {
        "horizon": 100,
        "episodes": 1000,
        "eval_episodes": 1000,
        "seeds": (0, 1, 2, 3, 4),
        "epochs": 100,
        "num_envs": 500,
        "window": 2,
    },
}


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "strength_sweep")
    parser.add_argument(
        "--fog", choices=FOG_MODES, action="append", default=None, help="fog mode(s) (default: all)"
    )
    parser.add_argument(
        "--preset", choices=("confounded", "paper"), default="confounded", help="highway preset"
    )
    parser.add_argument(
        "--strengths",
        type=float,
        nargs="+",
        default=list(STRENGTHS),
        help="strengths, run in this order (sweep.json is rewritten after every finished cell)",
    )
    args = parser.parse_args()
    fog_modes = tuple(args.fog or FOG_MODES)
    strengths = tuple(args.strengths)
    if not strengths or any(not 0.0 <= s <= 1.0 for s in strengths):
        parser.error(f"--strengths must be in [0, 1], got {strengths}")
    setup(args.threads)
    from cil_torchrl.evaluation import plot_strength_sweep
    from cil_torchrl.pipeline import ExperimentConfig, run_experiment

    scale = SCALES[args.scale]
    settings = {
        **scale,
        "preset": args.preset,
        "strengths": list(strengths),
        "fog_modes": list(fog_modes),
    }
    runs, total = {}, 0.0
    for fog in fog_modes:
        runs[fog] = []
        for strength in strengths:
            with tempfile.TemporaryDirectory() as tmp:
                config = ExperimentConfig(
                    env="highway",
                    horizon=scale["horizon"],
                    episodes=scale["episodes"],
                    eval_episodes=scale["eval_episodes"],
                    seeds=scale["seeds"],
                    epochs=scale["epochs"],
                    num_envs=scale["num_envs"],
                    strength=strength,
                    window=scale["window"],
                    preset=args.preset,
                    env_kwargs={"brake_light": "exogenous", "fog": fog},
                    logger="none",
                    out=Path(tmp),
                    progress=args.progress,
                )
                results, seconds = timed(lambda config=config: run_experiment(config))
            total += seconds
            runs[fog].append({"strength": strength, "wall_time_s": seconds, **headline(results)})
            row = runs[fog][-1]
            cert = row["certificate"]
            gap, oracle, first = row["gap"], cert["oracle_gap"], cert["first_order"]
            print(
                f"{fog:8s} s={strength:.2f} gap {gap['mean']:8.2f} {gap['ci95']}  oracle "
                f"{oracle['mean']:8.2f} {oracle['ci95']}  first order {first['mean']:8.2f} "
                f"{first['ci95']}  ({seconds:.0f} s)"
            )
            # a sweep stopped early keeps every finished cell
            write_json(args.out / "sweep.json", {**settings, "runs": runs})
    order = sorted(range(len(strengths)), key=lambda i: strengths[i])
    series = {}
    for fog in fog_modes:
        cells = [runs[fog][i] for i in order]
        series[f"{fog}: trained"] = [r["gap"] for r in cells]
        series[f"{fog}: oracle"] = [r["certificate"]["oracle_gap"] for r in cells]
        series[f"{fog}: first order"] = [r["certificate"]["first_order"] for r in cells]
    plot_strength_sweep(
        sorted(strengths),
        series,
        args.out / "strength_sweep.png",
        title=f"Sequential highway ({args.preset}): causal - naive gap",
    )
    write_run_record(args.out, args.scale, total, settings)
    print(f"wall time {total:.0f} s")


if __name__ == "__main__":
    main()
