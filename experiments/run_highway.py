"""Paper §5.1, Fig. 8-10: expert vs causal vs naive behavioural cloning on sequential highway.

The biting preset (``--preset confounded``, default) or the paper's SCM (``--preset paper``, with
its exogenous brake light), horizon 100, π-backdoor sets from the unrolled diagram, the bias
certificate, per-step sampling imitators, interventional evaluation on held-out env seeds, 95 %
intervals over training seeds; confusion matrices on held-out expert trajectories (Fig. 9) and the
action variation across ``W = 0 / 1`` (Fig. 10). Also records the identification verdict for the
physical brake light, whose honest diagram is not π-backdoor imitable.

Usage::

    python experiments/run_highway.py                 # default scale (~8 min on 2 CPU cores)
    python experiments/run_highway.py --scale full    # the paper's: 1000 expert / 1000 evaluation
    python experiments/run_highway.py --window 2 --out outputs/experiments/highway_window2  # 2-step
    python experiments/run_highway.py --preset paper --out outputs/experiments/highway_paper
"""

from __future__ import annotations

from _study import (
    headline,
    make_parser,
    prune_outputs,
    run_fresh,
    setup,
    timed,
    write_json,
    write_run_record,
)

SCALES = {
    "default": {
        "horizon": 100,
        "episodes": 200,
        "eval_episodes": 200,
        "seeds": (0, 1, 2, 3, 4),
        "epochs": 30,
        "num_envs": 200,
    },
    "full": {
        "horizon": 100,
        "episodes": 1000,
        "eval_episodes": 1000,
        "seeds": (0, 1, 2, 3, 4),
        "epochs": 100,
        "num_envs": 500,
    },
}


def physical_brake_light_identification(horizon: int) -> dict:
    """The π-backdoor verdict for the physical brake light (``S -> I``), and how long it took."""
    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.pipeline.experiment import identify_env

    env = HighwayEnv(
        horizon=horizon, batch_size=[1], backend="torch", seed=0, brake_light="physical"
    )
    result, seconds = timed(lambda: identify_env(env))
    env.close()
    clauses = result.reason.split("; ")
    return {
        "brake_light": "physical",
        "horizon": horizon,
        "imitable": result.imitable,
        "failed_actions": sum("cannot enter" in c for c in clauses),
        "first_reason": clauses[0].split(" in the c-factor")[0],
        "identify_time_s": seconds,
    }


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "highway")
    parser.add_argument(
        "--backend", choices=("torch", "highway-env"), default="torch", help="traffic backend"
    )
    parser.add_argument(
        "--window",
        type=int,
        default=None,
        help="history window of both views (default: the exact full history)",
    )
    parser.add_argument(
        "--preset", choices=("confounded", "paper"), default="confounded", help="highway preset"
    )
    args = parser.parse_args()
    setup(args.threads)
    from cil_torchrl.pipeline import ExperimentConfig

    settings = {
        **SCALES[args.scale],
        "backend": args.backend,
        "brake_light": "exogenous",
        "window": args.window,
        "preset": args.preset,
    }
    config = ExperimentConfig(
        env="highway",
        horizon=settings["horizon"],
        episodes=settings["episodes"],
        eval_episodes=settings["eval_episodes"],
        seeds=settings["seeds"],
        epochs=settings["epochs"],
        num_envs=settings["num_envs"],
        backend=args.backend,
        env_kwargs={"brake_light": "exogenous"},
        window=args.window,
        preset=args.preset,
        logger="none",
        out=args.out,
        progress=args.progress,
    )
    results, seconds = run_fresh(config)
    prune_outputs(args.out)
    physical = physical_brake_light_identification(settings["horizon"])
    write_json(args.out / "brake_light_physical.json", physical)
    summary = headline(results)
    write_run_record(args.out, args.scale, seconds, settings, {"headline": summary})
    # the certificate has its own "expert" (seed 0's rollout): prefix its rows, never overwrite
    rows = {k: v for k, v in summary.items() if k != "certificate"} | {
        f"cert {k}": v for k, v in summary.get("certificate", {}).items()
    }
    for key, stats in rows.items():
        print(f"{key:18s} {stats['mean']:9.1f}  95% CI {stats['ci95']}")
    print(f"physical brake light imitable: {physical['imitable']} ({physical['first_reason']})")
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
