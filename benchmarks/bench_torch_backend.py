"""Throughput of the torch traffic backend against highway-env ``highway-v0``, same run.

Measures decisions (1 s of traffic, 15 physics ticks each) per second:

* highway-env: one ``highway-v0`` simulation stepped with IDLE (reset when the ego crashes);
* ``TorchTrafficBackend``: ``N`` simulations stepped together, for each ``N`` given;
* the two neighbour searches of the torch backend (sorted scan vs dense pairwise) at one ``N``.

Every torch figure is reported as a ratio to the highway-env figure of the same run. Results
go to ``benchmarks/results/bench_torch_backend.json``.

Usage::

    python benchmarks/bench_torch_backend.py [--sizes 1 64 1024 4096] [--threads 1]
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


def torch_steps_per_s(n: int, steps: int, neighbour_search: str = "sorted") -> float:
    """Simulation-decisions per second of ``n`` torch simulations stepped together."""
    sim = TorchTrafficBackend(n, TrafficConfig(), neighbour_search=neighbour_search)
    sim.reset(torch.ones(n, dtype=torch.bool), torch.arange(n))
    action = torch.full((n,), 1, dtype=torch.int64)
    sim.step(action)  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        sim.step(action)
    elapsed = time.perf_counter() - start
    return n * steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--highway-steps", type=int, default=30)
    parser.add_argument("--search-n", type=int, default=1024, help="N for the sorted vs dense comparison")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    baseline = highway_env_steps_per_s(args.highway_steps)
    print(f"highway-env highway-v0: {baseline:.2f} steps/s")
    rows = []
    for n in args.sizes:
        steps = max(2, min(20, 4096 // n))
        rate = torch_steps_per_s(n, steps)
        rows.append({"N": n, "steps_per_s": rate, "ratio_vs_highway_env": rate / baseline})
        print(f"torch N={n:5d}: {rate:10.1f} env-steps/s  ({rate / baseline:8.1f}x highway-env)")
    search = {}
    for mode in ("sorted", "dense"):
        search[mode] = torch_steps_per_s(args.search_n, 2, neighbour_search=mode)
        print(f"neighbour search {mode:6s} at N={args.search_n}: {search[mode]:.1f} env-steps/s")
    result = {
        "highway_env_steps_per_s": baseline,
        "torch": rows,
        "neighbour_search_N": args.search_n,
        "neighbour_search_steps_per_s": search,
        "sorted_over_dense": search["sorted"] / search["dense"],
        "torch_threads": args.threads,
        "torch_version": torch.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}",
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
