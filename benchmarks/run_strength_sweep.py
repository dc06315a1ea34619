"""The causal - naive return gap against ``confounding_strength``, per fog mode, on sequential highway.

For every fog mode (``per_step``, ``episode``, ``markov``) and strength ``s`` in 0, 0.25, 0.5,
0.75, 1 the full protocol runs (exogenous brake light, held-out evaluation seeds); the paired
causal - naive gap and its 95 % interval over training seeds are plotted against ``s``. At
``s = 0`` the warning light carries no information about the fog, so the gap should vanish.
Both views are 2-step windows (the expert reads nothing older), so the imitators are fitted well
enough for the bias through ``W`` to be visible against the imitation error.

Usage::

    python benchmarks/run_strength_sweep.py                 # default scale (~10 min on 2 CPU cores)
    python benchmarks/run_strength_sweep.py --scale full    # horizon 100, 1000 episodes
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from _common import headline, make_parser, setup, timed, write_json, write_run_record

STRENGTHS = (0.0, 0.25, 0.5, 0.75, 1.0)
FOG_MODES = ("per_step", "episode", "markov")
SCALES = {
    "default": {"horizon": 20, "episodes": 300, "eval_episodes": 300, "seeds": (0, 1, 2), "epochs": 30, "num_envs": 300,
                "window": 2},
    "full": {"horizon": 100, "episodes": 1000, "eval_episodes": 1000, "seeds": (0, 1, 2), "epochs": 100, "num_envs": 500,
             "window": 2},
}


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "strength_sweep")
    args = parser.parse_args()
    setup(args.threads)
    from cil_torchrl.evaluation import plot_strength_sweep
    from cil_torchrl.pipeline import ExperimentConfig, run_experiment

    scale = SCALES[args.scale]
    runs, total = {}, 0.0
    for fog in FOG_MODES:
        runs[fog] = []
        for strength in STRENGTHS:
            with tempfile.TemporaryDirectory() as tmp:
                config = ExperimentConfig(
                    env="highway", horizon=scale["horizon"], episodes=scale["episodes"],
                    eval_episodes=scale["eval_episodes"], seeds=scale["seeds"], epochs=scale["epochs"],
                    num_envs=scale["num_envs"], strength=strength, window=scale["window"],
                    env_kwargs={"brake_light": "exogenous", "fog": fog}, logger="none", out=Path(tmp),
                    progress=args.progress,
                )
                results, seconds = timed(lambda: run_experiment(config))
            total += seconds
            runs[fog].append({"strength": strength, "wall_time_s": seconds, **headline(results)})
            gap = runs[fog][-1]["gap"]
            print(f"{fog:8s} s={strength:.2f} gap {gap['mean']:8.2f}  95% CI {gap['ci95']}  ({seconds:.0f} s)")
    write_json(args.out / "sweep.json", {"strengths": list(STRENGTHS), "fog_modes": list(FOG_MODES), "runs": runs})
    plot_strength_sweep(STRENGTHS, {fog: [r["gap"] for r in runs[fog]] for fog in FOG_MODES},
                        args.out / "strength_sweep.png", title="Sequential highway: causal - naive gap")
    write_run_record(args.out, args.scale, total, {**scale, "strengths": list(STRENGTHS), "fog_modes": list(FOG_MODES)})
    print(f"wall time {total:.0f} s")


if __name__ == "__main__":
    main()
