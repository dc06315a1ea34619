"""Throughput of the torch traffic backend against highway-env ``highway-v0``, same run.

Measures decisions (1 s of traffic, 15 physics ticks each) per second:

* highway-env: one ``highway-v0`` simulation stepped with IDLE (reset when the ego crashes);
* ``TorchTrafficBackend``: ``N`` simulations stepped together with IDLE, for each ``N`` and
  each torch thread count given, on each path: ``eager`` (the reference) and ``fused``
  (``fused=True``: a tick's elementwise chains compiled by ``torch.compile``). The paths'
  rounds are interleaved (eager, fused, eager, ...) and each reports its best round, so the
  fused/eager ratio compares the two under the same load.

The first step of the fused path compiles (or loads from the inductor cache); the script
records that step's time and the break-even point: the decisions of ``N`` simulations after
which the fused path has paid back its extra first-step time.

This is the simulator alone; ``bench_envs.py --torch`` measures whole environments stepping
the expert. Every torch figure is also reported as a ratio to the highway-env figure of the
same run (``--highway-steps 0`` skips it). Results go to ``--out``
(``benchmarks/results/bench_torch_backend.json``): each row's ``steps_per_s`` is the eager
path's, ``paths`` holds every path's figures.

Usage::

    python benchmarks/bench_torch_backend.py [--sizes 1 64 1024 4096] [--threads 1 2]
        [--paths eager fused] [--device cpu] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch
from _common import add_device_argument, device_of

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


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class _Path:
    """One simulator path at one ``N``: its first step's time and its best round, in wall
    time and in this process's CPU time (steadier on a shared machine; with several threads
    it also counts their waiting)."""

    def __init__(self, n: int, device: torch.device, fused: bool) -> None:
        self.n, self.device, self.best, self.best_cpu = n, device, 0.0, 0.0
        self.sim = TorchTrafficBackend(n, TrafficConfig(), device, fused=fused)
        self.sim.reset(
            torch.ones(n, dtype=torch.bool, device=device), torch.arange(n, device=device)
        )
        self.action = torch.full((n,), 1, dtype=torch.int64, device=device)
        start = time.perf_counter()
        self.sim.step(self.action)  # warm-up (the fused path compiles here)
        _sync(device)
        self.first_step_s = time.perf_counter() - start

    def round(self, steps: int) -> None:
        start, cpu = time.perf_counter(), time.process_time()
        for _ in range(steps):
            self.sim.step(self.action)
        _sync(self.device)
        self.best = max(self.best, self.n * steps / (time.perf_counter() - start))
        self.best_cpu = max(self.best_cpu, self.n * steps / (time.process_time() - cpu))


def torch_rates(
    n: int, steps: int, repeats: int, device: torch.device, paths: list[str]
) -> dict[str, _Path]:
    """Simulation-decisions per second of ``n`` torch simulations on each path, rounds
    interleaved (best round of each)."""
    runs = {path: _Path(n, device, fused=path == "fused") for path in paths}
    for _ in range(repeats):
        for run in runs.values():
            run.round(steps)
    return runs


def break_even(eager: _Path, fused: _Path) -> float | None:
    """Decisions (of all ``N`` simulations) after which the fused path's extra first-step time
    is paid back; ``None`` if it is not faster."""
    per_step_eager, per_step_fused = eager.n / eager.best, fused.n / fused.best
    if per_step_fused >= per_step_eager:
        return None
    extra = fused.first_step_s - per_step_fused - (eager.first_step_s - per_step_eager)
    return max(extra, 0.0) / (per_step_eager - per_step_fused)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[1, 2], help="torch intra-op thread counts"
    )
    parser.add_argument(
        "--paths", nargs="+", choices=("eager", "fused"), default=["eager", "fused"]
    )
    add_device_argument(parser, "the simulations")
    parser.add_argument(
        "--highway-steps", type=int, default=30, help="highway-env decisions (0: skip it)"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS, help="the JSON written")
    args = parser.parse_args()
    device = device_of(parser, args.device)

    torch.set_num_threads(1)
    baseline = highway_env_steps_per_s(args.highway_steps) if args.highway_steps > 0 else None
    if baseline is not None:
        print(f"highway-env highway-v0: {baseline:.2f} steps/s")
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for n in args.sizes:
            runs = torch_rates(n, max(2, min(20, 4096 // n)), args.repeats, device, args.paths)
            paths = {
                path: {
                    "steps_per_s": run.best,
                    "steps_per_cpu_s": run.best_cpu,
                    "first_step_s": run.first_step_s,
                    "ratio_vs_highway_env": None if baseline is None else run.best / baseline,
                }
                for path, run in runs.items()
            }
            reference = paths["eager" if "eager" in paths else args.paths[0]]
            row = {
                "N": n,
                "torch_threads": threads,
                "path": "eager" if "eager" in paths else args.paths[0],
                "steps_per_s": reference["steps_per_s"],
                "ratio_vs_highway_env": reference["ratio_vs_highway_env"],
                "paths": paths,
            }
            line = f"torch N={n:5d} threads={threads}: " + "  ".join(
                f"{path} {run.best:9.1f}/s ({run.best_cpu:9.1f}/cpu-s; first step "
                f"{run.first_step_s:.1f} s)"
                for path, run in runs.items()
            )
            if {"eager", "fused"} <= runs.keys():
                row["fused_over_eager"] = runs["fused"].best / runs["eager"].best
                row["fused_over_eager_cpu"] = runs["fused"].best_cpu / runs["eager"].best_cpu
                row["break_even_decisions"] = break_even(runs["eager"], runs["fused"])
                line += (
                    f"  fused/eager {row['fused_over_eager']:.2f}x "
                    f"(cpu {row['fused_over_eager_cpu']:.2f}x)"
                )
            rows.append(row)
            print(line, flush=True)
    result = {
        "highway_env_steps_per_s": baseline,
        "device": str(device),
        "torch": rows,
        "torch_version": torch.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load average "
        f"{os.getloadavg()[0]:.1f}",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
