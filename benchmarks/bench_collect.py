"""Expert collection across worker processes: 2 workers against 1, same shards, same run.

The highway-env backend steps its vehicles in Python, one simulation after another, so expert
collection is CPU-bound in one process. :func:`cil_torchrl.pipeline.collect.collect_shards`
splits the work into shards (one batched env per seed) and collects them in a pool of forked
worker processes, one shard per worker; the episodes are the same bit for bit as one process
collecting the shards one after another (checked here on every round, and by
``tests/pipeline/test_collect_shards.py``).

Each round times the one-process collection and the two-worker one back to back (interleaved,
so a shared machine's load biases both alike); the speed-up is reported per round and as the
ratio of the medians and of the best times. The two-worker time includes starting the worker
processes (fork) and sending the shards back, as a user would pay it.

Usage::

    python benchmarks/bench_collect.py                      # 2 shards x 32 episodes, H=20, 3 rounds
    python benchmarks/bench_collect.py --episodes 64 --rounds 5
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from functools import partial
from pathlib import Path

from _common import RESULTS, add_device_argument, device_of, setup, write_json, write_run_record


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--horizon", type=int, default=20, help="decisions per episode")
    parser.add_argument(
        "--num-envs", type=int, default=8, help="simulations per shard's batched env"
    )
    parser.add_argument("--episodes", type=int, default=32, help="episodes per shard")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    parser.add_argument(
        "--out", type=Path, default=RESULTS / "collect_workers", help="output folder"
    )
    add_device_argument(parser, "the collected tensors")
    args = parser.parse_args()
    device_of(
        parser,
        args.device,
        cpu_only="the highway-env backend simulates in Python on the CPU, in forked workers "
        "(CUDA does not survive a fork)",
    )
    setup(1)
    import torch

    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.pipeline.collect import collect_shards

    make_env = partial(_make_env, HighwayEnv, args.horizon, args.num_envs)
    policy = make_env(0).expert_policy()
    seeds = [0, 1]
    times = {"1 process": [], "2 workers": []}
    identical = []
    for r in range(args.rounds):
        outputs = {}
        for name, workers in (("1 process", 1), ("2 workers", 2)):
            start = time.perf_counter()
            outputs[name] = collect_shards(make_env, seeds, policy, args.episodes, workers=workers)
            times[name].append(time.perf_counter() - start)
        same = (outputs["1 process"] == outputs["2 workers"]).all()
        identical.append(bool(same))
        print(
            f"round {r}: 1 process {times['1 process'][-1]:.1f} s, 2 workers "
            f"{times['2 workers'][-1]:.1f} s, speed-up "
            f"{times['1 process'][-1] / times['2 workers'][-1]:.2f}x, identical {bool(same)}"
        )
    speedups = [a / b for a, b in zip(times["1 process"], times["2 workers"], strict=True)]
    steps = len(seeds) * args.episodes * args.horizon
    summary = {
        "settings": {
            "backend": "highway-env",
            "horizon": args.horizon,
            "num_envs": args.num_envs,
            "episodes_per_shard": args.episodes,
            "shards": len(seeds),
            "rounds": args.rounds,
        },
        "seconds": times,
        "speedup_per_round": speedups,
        "speedup_of_medians": statistics.median(times["1 process"])
        / statistics.median(times["2 workers"]),
        "speedup_of_best": min(times["1 process"]) / min(times["2 workers"]),
        "env_steps_per_round": steps,
        "bit_identical_every_round": all(identical),
        "machine": {
            "cpus": os.cpu_count(),
            "load_average_at_end": os.getloadavg(),
            "torch_threads": torch.get_num_threads(),
        },
    }
    write_json(args.out / "collect_workers.json", summary)
    write_run_record(args.out, "default", sum(map(sum, times.values())), summary["settings"])
    print(
        f"speed-up: median {summary['speedup_of_medians']:.2f}x, best "
        f"{summary['speedup_of_best']:.2f}x (rounds: {', '.join(f'{s:.2f}' for s in speedups)}); "
        f"bit-identical: {all(identical)}"
    )


def _make_env(cls, horizon: int, num_envs: int, seed: int):
    """A module-level factory, so worker processes can unpickle it."""
    return cls(
        horizon=horizon,
        batch_size=[num_envs],
        seed=seed,
        backend="highway-env",
        brake_light="exogenous",
    )


if __name__ == "__main__":
    main()
