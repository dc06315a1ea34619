"""Throughput of the torch traffic backend against highway-env ``highway-v0``, same run.

Measures decisions (1 s of traffic, 15 physics ticks each) per second:

* highway-env: one ``highway-v0`` simulation stepped with IDLE (reset when the ego crashes);
* ``TorchTrafficBackend``: ``N`` simulations stepped together with IDLE, for each ``N`` and
  each torch thread count given (best of ``--repeats`` rounds).

This is the simulator alone; ``bench_envs.py --torch`` measures whole environments stepping
the expert. Every torch figure is reported as a ratio to the highway-env figure of the same
run. Results go to ``benchmarks/results/bench_torch_backend.json``.

Usage::

    python benchmarks/bench_torch_backend.py [--sizes 1 64 1024 4096] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

from cil_torchrl.envs.backends import TrafficConfig
from cil_torchrl.envs.backends.torch_traffic import TorchTrafficBackend

RESULTS = Path(__file__).resolve().parent / "results" / "bench_torch_backend.json"


def highway_env_steps_per_s(steps: int) -> float:
    """Decisions per second of a single highway-env ``highway-v0`` simulation."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers highway-v0)

    env = gym.make("highway-v0")
    env.reset(seed=0)
    env.step(1)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(1)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def torch_steps_per_s(n: int, steps: int, repeats: int) -> float:
    """Simulation-decisions per second of ``n`` torch simulations stepped together (best round)."""
    sim = TorchTrafficBackend(n, TrafficConfig())
    sim.reset(torch.ones(n, dtype=torch.bool), torch.arange(n))
    action = torch.full((n,), 1, dtype=torch.int64)
    sim.step(action)  # warm-up
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            sim.step(action)
        best = max(best, n * steps / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[1, 2], help="torch intra-op thread counts"
    )
    parser.add_argument("--highway-steps", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    torch.set_num_threads(1)
    baseline = highway_env_steps_per_s(args.highway_steps)
    print(f"highway-env highway-v0: {baseline:.2f} steps/s")
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for n in args.sizes:
            rate = torch_steps_per_s(n, max(2, min(20, 4096 // n)), args.repeats)
            rows.append(
                {
                    "N": n,
                    "torch_threads": threads,
                    "steps_per_s": rate,
                    "ratio_vs_highway_env": rate / baseline,
                }
            )
            print(
                f"torch N={n:5d} threads={threads}: {rate:10.1f} env-steps/s  "
                f"({rate / baseline:8.1f}x highway-env)"
            )
    result = {
        "highway_env_steps_per_s": baseline,
        "torch": rows,
        "torch_version": torch.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load average "
        f"{os.getloadavg()[0]:.1f}",
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
