"""Paper App. B.1: MNIST digits, where no π-backdoor set exists and the surrogate route imitates.

Identification finds the imitation surrogate ``{S}`` (front-door through the image ``W``); the
surrogate policy is solved from the expert's data, naive BC copies the marginal ``P(X)``; both are
evaluated by interventional rollouts on held-out seeds against the SCM's exact values
(``E[Y] = 0.756`` for the expert, ``≈ 0.664`` for cloning the marginal).

Usage::

    python experiments/run_mnist.py --mnist-root tests/data/mnist
    python experiments/run_mnist.py --scale full
"""

from __future__ import annotations

from pathlib import Path

from _study import REPO, headline, make_parser, prune_outputs, setup, timed, write_run_record

SCALES = {
    "default": {"episodes": 5000, "eval_episodes": 5000, "seeds": (0, 1, 2, 3, 4)},
    "full": {"episodes": 20000, "eval_episodes": 20000, "seeds": (0, 1, 2, 3, 4)},
}


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "mnist")
    parser.add_argument(
        "--mnist-root",
        type=Path,
        default=REPO / "tests" / "data" / "mnist",
        help="folder of the MNIST IDX files",
    )
    args = parser.parse_args()
    setup(args.threads)
    from cil_torchrl.pipeline.mnist import run_mnist_experiment

    scale = SCALES[args.scale]
    results, seconds = timed(
        lambda: run_mnist_experiment(
            args.mnist_root,
            episodes=scale["episodes"],
            eval_episodes=scale["eval_episodes"],
            seeds=scale["seeds"],
            out=args.out,
            progress=args.progress,
        )
    )
    prune_outputs(args.out)
    summary = headline(results)
    write_run_record(
        args.out, args.scale, seconds, scale, {"headline": summary, "exact": results.get("exact")}
    )
    for key, stats in summary.items():
        print(f"{key:7s} {stats['mean']:.4f}  95% CI {stats['ci95']}")
    print(f"exact: {results.get('exact')}")
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
