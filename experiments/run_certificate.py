"""The bias certificate (no training) of the highway envs: oracle imitators and the first-order gap.

For each setting, ``cil_torchrl.evaluation.certify``: the cue's conditionals counted in one expert
collection, the first-order (importance-weighted) causal - naive gap from a second one, and the
oracle causal and naive imitators rolled out on held-out seeds (the experiment's evaluation seeds
of training seed 0). Intervals are over episodes.

Usage::

    python experiments/run_certificate.py # H=100, both presets, and the s sweeps at H=20 python
    experiments/run_certificate.py --episodes 1000 --out outputs/experiments/certificate
"""

from __future__ import annotations

from _study import make_parser, setup, timed, write_json, write_run_record

STRENGTHS = (0.0, 0.25, 0.5, 0.75, 1.0)


def settings(episodes: int, fogs: tuple[str, ...]) -> list[dict]:
    """(env, preset, strength, fog, horizon) cells: the presets side by side, then the s sweeps."""
    # MDP highway runs the same mechanisms with the same seeds as sequential highway (only its
    # diagram differs), so its certificate is the sequential one's and is not recomputed
    rows = [
        {"env": "highway", "preset": preset, "strength": 1.0, "fog": "per_step", "horizon": 100}
        for preset in ("confounded", "paper")
    ]
    rows += [
        {"env": "single-step-highway", "preset": preset, "strength": 1.0, "horizon": None}
        for preset in ("confounded", "paper")
    ]
    rows += [
        {"env": "highway", "preset": "confounded", "strength": s, "fog": fog, "horizon": 20}
        for fog in fogs
        for s in STRENGTHS
    ]
    rows += [
        {"env": "single-step-highway", "preset": "confounded", "strength": s, "horizon": None}
        for s in STRENGTHS
    ]
    # single-step episodes are one decision: 8x as many cost less than one sequential cell
    return [
        {**row, "episodes": episodes * (8 if row["env"] == "single-step-highway" else 1)}
        for row in rows
    ]


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "certificate")
    parser.add_argument(
        "--episodes",
        type=int,
        default=1000,
        help="episodes per collection and per rollout (8x for single-step highway)",
    )
    parser.add_argument("--only", default=None, help="comma list of envs to run (default: all)")
    parser.add_argument(
        "--fog",
        action="append",
        choices=("per_step", "episode", "markov"),
        default=None,
        help="fog modes of the strength sweep (default: all three)",
    )
    args = parser.parse_args()
    setup(args.threads)
    import cil_torchrl.envs as envs
    from cil_torchrl.evaluation import certify
    from cil_torchrl.pipeline.experiment import (
        CERTIFICATE_SEED_OFFSET,
        EVAL_SEED_OFFSET,
        ExperimentConfig,
    )

    rows, total = [], 0.0
    for cell in settings(args.episodes, tuple(args.fog or ("per_step", "episode", "markov"))):
        if args.only and cell["env"] not in args.only.split(","):
            continue
        env_kwargs = {"fog": cell["fog"]} if "fog" in cell else {}
        config = ExperimentConfig(
            env=cell["env"],
            horizon=cell["horizon"],
            strength=cell["strength"],
            preset=cell["preset"],
            env_kwargs={**env_kwargs, **({"brake_light": "exogenous"} if "fog" in cell else {})},
        )
        kwargs, cls = config.env_arguments(), getattr(envs, envs.ENVIRONMENTS[cell["env"]])

        def make_env(seed: int, kwargs=kwargs, cls=cls):
            return cls(batch_size=[500], seed=seed, **kwargs)

        cert, seconds = timed(
            lambda make_env=make_env, n=cell["episodes"]: certify(
                make_env,
                episodes=n,
                eval_episodes=n,
                data_seed=CERTIFICATE_SEED_OFFSET,
                eval_seed=EVAL_SEED_OFFSET,
                progress=args.progress,
            )
        )
        total += seconds
        rows.append({**cell, "wall_time_s": seconds, **cert.to_dict()})
        gap, first = cert.oracle_gap, cert.first_order
        print(
            f"{cell['env']:20s} {cell['preset']:10s} s={cell['strength']:.2f} "
            f"{cell.get('fog', '-'):8s} H={cell['horizon']}: expert {cert.expert['mean']:.3f} "
            f"causal {cert.oracle_causal['mean']:.3f} naive {cert.oracle_naive['mean']:.3f} gap "
            f"{gap['mean']:.3f} {gap['ci95']} first order {first['mean']:.3f} {first['ci95']} "
            f"({seconds:.0f} s)",
            flush=True,
        )
        write_json(args.out / "certificate.json", {"rows": rows})
    write_run_record(args.out, "default", total, {"episodes": args.episodes, "only": args.only})


if __name__ == "__main__":
    main()
