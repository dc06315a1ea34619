"""Statistical fidelity of the torch traffic backend against highway-env, on the highway SCM.

Runs the expert of :class:`~cil_torchrl.envs.highway.HighwayEnv` (same configuration, same
horizon) on both backends and compares, over the steps before a crash: the per-step rates of
D, A, B, W, the distribution of the true lane, the ego speed; and per episode: crash rate,
length and return. For each statistic it reports both values, their difference, a tolerance
(3 standard errors of the difference for means, clustered by episode for per-step values; the
1 % two-sample Kolmogorov-Smirnov critical value for distributions, which ignores the
within-episode correlation of per-step speeds; ``3 sqrt(lanes / n)`` for the lane total
variation) and whether the
difference is inside it. Writes ``outputs/experiments/fidelity_torch_backend.{json,png}``.

Usage::

    python experiments/diagnostics/fidelity_torch_backend.py [--horizon 20] [--episodes-highway 80]
    [--episodes-torch 2000]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from cil_torchrl.envs.highway import HighwayEnv

#: outside the tracked tree; the record docs/torch_backend.md cites is in experiments/results/
OUTPUTS = Path(__file__).resolve().parents[2] / "outputs" / "experiments"


def rollout(backend: str, episodes: int, horizon: int, seed: int) -> dict[str, np.ndarray]:
    """Expert episodes on one backend: per-step arrays over valid steps and per-episode arrays."""
    env = HighwayEnv(horizon=horizon, batch_size=[episodes], backend=backend, seed=seed)
    td = env.rollout(horizon, env.expert_policy(), break_when_any_done=False)
    env.close()
    terminated = td["next", "terminated"][..., 0]
    # valid: steps up to and including the first termination
    before = torch.cumsum(terminated.long(), 1) - terminated.long()
    valid = before == 0
    out = {name: td["observed", name][valid].numpy() for name in ("D", "A", "B", "W")}
    out["lane"] = td["latent", "lane"][valid].numpy()
    out["speed"] = td["latent", "speed"][valid].numpy()
    out["episode"] = torch.arange(episodes)[:, None].expand_as(valid)[valid].numpy()
    out["crashed"] = terminated.any(1).numpy().astype(float)
    out["length"] = valid.sum(1).numpy().astype(float)
    out["return"] = (td["next", "reward"][..., 0] * valid).sum(1).numpy()
    return out


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    grid = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(np.sort(a), grid, side="right") / len(a)
    fb = np.searchsorted(np.sort(b), grid, side="right") / len(b)
    return float(np.abs(fa - fb).max())


def mean_variance(values: np.ndarray, episode: np.ndarray | None) -> float:
    """Variance of the mean; per-step values are clustered by episode (steps of one episode
    are correlated), per-episode values (``episode=None``) are independent."""
    if episode is None:
        return values.var(ddof=1) / len(values)
    sums, counts = np.bincount(episode, values), np.bincount(episode).astype(float)
    keep = counts > 0
    resid = sums[keep] - values.mean() * counts[keep]
    e = keep.sum()
    return float((resid**2).sum() / counts.sum() ** 2 * e / (e - 1))


def compare(h: dict[str, np.ndarray], t: dict[str, np.ndarray], lanes: int) -> list[dict]:
    rows = []
    for name in ("D", "A", "B", "W", "speed", "crashed", "length", "return"):
        a, b = h[name].astype(float), t[name].astype(float)
        per_step = name in ("D", "A", "B", "W", "speed")
        se = math.sqrt(
            mean_variance(a, h["episode"] if per_step else None)
            + mean_variance(b, t["episode"] if per_step else None)
        )
        rows.append(
            {
                "statistic": f"mean {name}",
                "highway_env": a.mean(),
                "torch": b.mean(),
                "difference": b.mean() - a.mean(),
                "tolerance": 3 * se,
                "agrees": bool(abs(b.mean() - a.mean()) <= 3 * se),
                "n_highway_env": len(a),
                "n_torch": len(b),
            }
        )
    for name in ("speed", "length", "return"):
        # speeds follow the same controller transients on both backends (atoms at 29.1456, ...)
        # that float32 and float64 round differently: compare them on a 0.01 m/s grid.
        a, b = (
            (np.round(h[name], 2), np.round(t[name], 2)) if name == "speed" else (h[name], t[name])
        )
        crit = 1.628 * math.sqrt((len(a) + len(b)) / (len(a) * len(b)))
        d = ks_statistic(a, b)
        rows.append(
            {
                "statistic": f"KS {name}",
                "highway_env": None,
                "torch": None,
                "difference": d,
                "tolerance": crit,
                "agrees": bool(d <= crit),
                "n_highway_env": len(a),
                "n_torch": len(b),
            }
        )
    pa = np.bincount(h["lane"], minlength=lanes) / len(h["lane"])
    pb = np.bincount(t["lane"], minlength=lanes) / len(t["lane"])
    tv = 0.5 * float(np.abs(pa - pb).sum())
    tol = 3 * math.sqrt(lanes / len(h["lane"]))
    rows.append(
        {
            "statistic": "TV true lane",
            "highway_env": pa.tolist(),
            "torch": pb.tolist(),
            "difference": tv,
            "tolerance": tol,
            "agrees": bool(tv <= tol),
            "n_highway_env": len(h["lane"]),
            "n_torch": len(t["lane"]),
        }
    )
    return rows


def plot(h: dict[str, np.ndarray], t: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ("D", "A", "B", "W", "lane", "speed", "length", "return")
    fig, axes = plt.subplots(2, 4, figsize=(16, 7))
    for ax, name in zip(axes.flat, names, strict=True):
        a, b = h[name].astype(float), t[name].astype(float)
        bins = (
            np.arange(-0.5, max(a.max(), b.max()) + 1.5)
            if name in ("D", "A", "B", "W", "lane", "length")
            else 30
        )
        ax.hist(a, bins=bins, density=True, alpha=0.5, label="highway-env")
        ax.hist(b, bins=bins, density=True, alpha=0.5, label="torch")
        ax.set_title(name)
    axes.flat[0].legend()
    fig.suptitle("Expert on the sequential highway SCM: highway-env vs torch backend")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--episodes-highway", type=int, default=80)
    parser.add_argument("--episodes-torch", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    torch.set_num_threads(1)

    start = time.perf_counter()
    h = rollout("highway-env", args.episodes_highway, args.horizon, args.seed)
    t_h = time.perf_counter() - start
    start = time.perf_counter()
    t = rollout("torch", args.episodes_torch, args.horizon, args.seed + 1)
    t_t = time.perf_counter() - start
    rows = compare(h, t, lanes=4)
    for r in rows:
        print(
            f"{r['statistic']:14s} highway-env {r['highway_env']!s:>28.28s} torch "
            f"{r['torch']!s:>28.28s} diff {r['difference']:+.4f} tol {r['tolerance']:.4f} "
            f"{'ok' if r['agrees'] else 'DIFFERS'}"
        )
    OUTPUTS.mkdir(parents=True, exist_ok=True)
    result = {
        "horizon": args.horizon,
        "episodes_highway_env": args.episodes_highway,
        "episodes_torch": args.episodes_torch,
        "seconds_highway_env": t_h,
        "seconds_torch": t_t,
        "comparisons": rows,
    }
    (OUTPUTS / "fidelity_torch_backend.json").write_text(
        json.dumps(result, indent=2, default=float) + "\n"
    )
    plot(h, t, OUTPUTS / "fidelity_torch_backend.png")
    print(
        f"highway-env {t_h:.0f} s, torch {t_t:.1f} s; wrote "
        f"{OUTPUTS / 'fidelity_torch_backend.json'}"
    )


if __name__ == "__main__":
    main()
