"""Paper App. B.2, Fig. 13: conditional-GAN imitators on single-step highway, 128 samples, 10 seeds.

The causal GAN fits ``P(x | z)`` on the π-backdoor set ``{Z}``, the naive GAN on every observed
node ``{Z, W}``; both sample their action and are evaluated by interventional rollouts on held-out
seeds. Fig. 13a is ``E[Y]`` with 95 % intervals over the 10 training seeds, Fig. 13b the L1
distance between the imitators' and the expert's action histograms.

Usage::

    python experiments/run_single_step.py                 # default scale (~3 min on 2 CPU cores)
    python experiments/run_single_step.py --scale full    # 5000 evaluation episodes per seed
"""

from __future__ import annotations

from _study import headline, make_parser, prune_outputs, run_fresh, setup, write_run_record

SCALES = {
    "default": {"episodes": 128, "eval_episodes": 1000, "seeds": tuple(range(10)), "num_envs": 500},
    "full": {"episodes": 128, "eval_episodes": 5000, "seeds": tuple(range(10)), "num_envs": 1000},
}


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "single_step")
    parser.add_argument(
        "--backend", choices=("torch", "highway-env"), default="torch", help="traffic backend"
    )
    args = parser.parse_args()
    setup(args.threads)
    from cil_torchrl.pipeline import ExperimentConfig

    scale = {**SCALES[args.scale], "backend": args.backend}
    config = ExperimentConfig(
        env="single-step-highway",
        episodes=scale["episodes"],
        eval_episodes=scale["eval_episodes"],
        seeds=scale["seeds"],
        num_envs=scale["num_envs"],
        backend=args.backend,
        methods=("causal-gan", "naive-gan"),
        logger="none",
        out=args.out,
        progress=args.progress,
    )
    results, seconds = run_fresh(config)
    prune_outputs(args.out)
    summary = headline(results)
    write_run_record(args.out, args.scale, seconds, scale, {"headline": summary})
    rows = {k: v for k, v in summary.items() if k != "certificate"} | {
        f"cert {k}": v for k, v in summary.get("certificate", {}).items()
    }
    for key, stats in rows.items():
        l1 = f"  L1 {stats['l1']:.3f}" if "l1" in stats else ""
        print(f"{key:18s} {stats['mean']:.4f}  95% CI {stats['ci95']}{l1}")
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
