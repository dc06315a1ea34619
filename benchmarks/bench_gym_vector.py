"""gymnasium throughput: the vector entry (``gymnasium.make_vec``, one batched TorchRL env) next to
the single gymnasium env, in the same run.

Both step the same id in the same view with uniformly random actions (episodes restart when they
end: the single env by ``reset()``, the vector env by its same-step autoreset), with one torch
thread. A row reports env steps per second of each and ``ratio`` = vector over single; the runs
are interleaved round by round and each keeps its best round (:func:`bench_envs.best_of_rounds`),
so the load of a shared machine biases both alike. Rows merge into
``benchmarks/results/envs.json`` (``gym-single/<id>`` and ``gym-vector/<id>/N``).

    python benchmarks/bench_gym_vector.py                       # Highway-v0 at N = 256
    python benchmarks/bench_gym_vector.py --ids cil_torchrl/LunarLander-v0 --num-envs 64 256
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch
from bench_envs import best_of_rounds, record_rows

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

__all__ = ["single_run", "vector_run", "rows"]


def single_run(env_id: str, steps: int, **kwargs):
    """A callable stepping ``gymnasium.make(env_id)`` ``steps`` times; returns the steps."""
    import gymnasium

    env = gymnasium.make(env_id, view="causal", **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)

    def run() -> int:
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        return steps

    return run


def vector_run(env_id: str, num_envs: int, steps: int, **kwargs):
    """A callable stepping ``gymnasium.make_vec(env_id, num_envs)`` ``steps`` times; returns the
    env steps (``num_envs`` per call)."""
    import gymnasium

    venv = gymnasium.make_vec(env_id, num_envs=num_envs, view="causal", **kwargs)
    venv.reset(seed=0)
    venv.action_space.seed(0)

    def run() -> int:
        for _ in range(steps):
            venv.step(venv.action_space.sample())
        return steps * num_envs

    return run


def rows(env_id: str, sizes: list[int], steps: int, repeats: int, **kwargs) -> list[dict]:
    """The single env's row and one vector row per size, measured interleaved in one run."""
    runs = {"single": single_run(env_id, steps, **kwargs)}
    for n in sizes:
        runs[n] = vector_run(env_id, n, max(1, steps // 20), **kwargs)
    fps = best_of_rounds(runs, repeats)
    out = [{"name": f"gym-single/{env_id}", "frames_per_s": round(fps["single"], 1)}]
    for n in sizes:
        out.append(
            {
                "name": f"gym-vector/{env_id}/{n}",
                "frames_per_s": round(fps[n], 1),
                "baseline": f"gym-single/{env_id}",
                "ratio": round(fps[n] / fps["single"], 1),
            }
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ids", nargs="+", default=["cil_torchrl/Highway-v0"])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[256])
    parser.add_argument("--steps", type=int, default=400, help="single-env steps per round")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (best kept)")
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--no-record", action="store_true", help="print only")
    args = parser.parse_args()
    torch.set_num_threads(1)
    np.random.seed(0)
    import cil_torchrl  # noqa: F401, PLC0415  (registers the ids)

    measured = []
    for env_id in args.ids:
        measured += rows(env_id, args.num_envs, args.steps, args.repeats, horizon=args.horizon)
    for row in measured:
        print(row)
    if not args.no_record:
        record_rows(measured)


if __name__ == "__main__":
    main()
