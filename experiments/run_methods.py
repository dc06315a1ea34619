"""Issue 7: every imitation method on sequential highway and racetrack, at moderate scale.

Methods: causal-bc, naive-bc (behavioural cloning on the π-backdoor sets / every observed node),
causal-gail, gail (TorchRL GAILLoss + ClipPPOLoss in the causal / naive view) and ppo-reward (PPO
on the env reward: not imitation, an upper reference). All are trained on the same expert buffer
per seed and evaluated by interventional rollouts on held-out seeds, with 95 % intervals over
training seeds. Views are fixed windows (2 steps on highway, the current step on racetrack): the
experts read no further back, and the exact full history is too wide for these data sizes.

Usage::

    python experiments/run_methods.py                 # default scale (~10 min on 2 CPU cores)
    python experiments/run_methods.py --scale full
"""

from __future__ import annotations

from _study import headline, make_parser, prune_outputs, run_fresh, setup, write_run_record

METHODS = ("causal-bc", "naive-bc", "causal-gail", "gail", "ppo-reward")
SCALES = {
    "default": {
        "highway": {
            "horizon": 20,
            "episodes": 200,
            "eval_episodes": 100,
            "seeds": (0, 1, 2, 3, 4),
            "epochs": 30,
            "num_envs": 100,
            "frames": 10_000,
            "window": 2,
        },
        "racetrack": {
            "horizon": 50,
            "episodes": 80,
            "eval_episodes": 40,
            "seeds": (0, 1, 2, 3, 4),
            "epochs": 60,
            "num_envs": 40,
            "frames": 4_000,
            "window": 1,
        },
    },
    "full": {
        "highway": {
            "horizon": 100,
            "episodes": 1000,
            "eval_episodes": 1000,
            "seeds": (0, 1, 2, 3, 4),
            "epochs": 100,
            "num_envs": 500,
            "frames": 200_000,
            "window": 2,
        },
        "racetrack": {
            "horizon": 200,
            "episodes": 500,
            "eval_episodes": 500,
            "seeds": (0, 1, 2, 3, 4),
            "epochs": 100,
            "num_envs": 100,
            "frames": 100_000,
            "window": 1,
        },
    },
}


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "methods")
    parser.add_argument(
        "--envs", default="highway,racetrack", help="comma list of highway, racetrack"
    )
    args = parser.parse_args()
    names = [e for e in args.envs.split(",") if e]
    unknown = sorted(set(names) - {"highway", "racetrack"})
    if unknown:
        parser.error(f"unknown envs {unknown}")
    setup(args.threads)
    from cil_torchrl.pipeline import ExperimentConfig

    total = 0.0
    for env in names:
        scale = SCALES[args.scale][env]
        out = args.out / env
        config = ExperimentConfig(
            env=env,
            horizon=scale["horizon"],
            episodes=scale["episodes"],
            eval_episodes=scale["eval_episodes"],
            seeds=scale["seeds"],
            epochs=scale["epochs"],
            num_envs=scale["num_envs"],
            methods=METHODS,
            window=scale["window"],
            env_kwargs={"brake_light": "exogenous"} if env == "highway" else {},
            baseline_options={"frames": scale["frames"]},
            logger="none",
            out=out,
            progress=args.progress,
        )
        results, seconds = run_fresh(config)
        prune_outputs(out)
        summary = headline(results, ("expert", "causal", "naive", *METHODS[2:]))
        write_run_record(
            out, args.scale, seconds, {**scale, "methods": list(METHODS)}, {"headline": summary}
        )
        total += seconds
        for key, stats in summary.items():
            print(f"{env:9s} {key:11s} {stats['mean']:9.2f}  95% CI {stats['ci95']}")
        print(f"{env}: {seconds:.0f} s")
    print(f"wall time {total:.0f} s")


if __name__ == "__main__":
    main()
