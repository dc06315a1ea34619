"""Paper §5.2, Fig. 11: expert vs causal vs naive behavioural cloning on racetrack (continuous steering).

Two settings, both with current-step views (``window=1``): the reference's defaults, where causal
and naive imitation are not expected to differ (docs/environments.md explains why), and the
documented knob setting where they should: ``u_prob=0.5``, ``w_probs=(0.95, 0.05, 0.05, 0.05)``,
``drunk_noise=0.3``. Racetrack runs on highway-env only (one simulator per
batch entry).

Usage::

    python benchmarks/run_racetrack.py                 # default scale (~8 min on 2 CPU cores)
    python benchmarks/run_racetrack.py --scale full    # the reference's 500 episodes, horizon 200
"""
from __future__ import annotations

from _common import headline, make_parser, prune_outputs, run_fresh, setup, write_run_record

SCALES = {
    "default": {"horizon": 200, "episodes": 40, "eval_episodes": 40, "seeds": (0, 1, 2, 3, 4), "epochs": 30, "num_envs": 40},
    "full": {"horizon": 200, "episodes": 500, "eval_episodes": 500, "seeds": (0, 1, 2, 3, 4), "epochs": 100, "num_envs": 100},
}

#: setting name -> (env constructor arguments, history window). The expert steers from the current
#: C_t and H_t only, so a one-step window keeps what it reads; with the exact 200-step history,
#: 40 episodes were far too few and both imitators left the road at once (returns 10 vs 132).
SETTINGS = {
    "defaults": ({}, 1),
    "knob": ({"u_prob": 0.5, "w_probs": (0.95, 0.05, 0.05, 0.05), "drunk_noise": 0.3}, 1),
}


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "racetrack")
    parser.add_argument("--settings", default=",".join(SETTINGS), help=f"comma list of {', '.join(SETTINGS)}")
    args = parser.parse_args()
    names = [s for s in args.settings.split(",") if s]
    unknown = sorted(set(names) - set(SETTINGS))
    if unknown:
        parser.error(f"unknown settings {unknown}; choose from {list(SETTINGS)}")
    setup(args.threads)
    from cil_torchrl.pipeline import ExperimentConfig

    scale = SCALES[args.scale]
    summaries, total = {}, 0.0
    for name in names:
        env_kwargs, window = SETTINGS[name]
        out = args.out / name
        config = ExperimentConfig(
            env="racetrack", horizon=scale["horizon"], episodes=scale["episodes"], eval_episodes=scale["eval_episodes"],
            seeds=scale["seeds"], epochs=scale["epochs"], num_envs=scale["num_envs"], window=window,
            env_kwargs=env_kwargs, logger="none", out=out, progress=args.progress,
        )
        results, seconds = run_fresh(config)
        prune_outputs(out)
        summaries[name] = headline(results)
        write_run_record(out, args.scale, seconds, {**scale, "env_kwargs": env_kwargs, "window": window},
                         {"headline": summaries[name]})
        total += seconds
        for key, stats in summaries[name].items():
            print(f"{name:8s} {key:7s} {stats['mean']:8.2f}  95% CI {stats['ci95']}")
        print(f"{name}: {seconds:.0f} s")
    print(f"wall time {total:.0f} s")


if __name__ == "__main__":
    main()
