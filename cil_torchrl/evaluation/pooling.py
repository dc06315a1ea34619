"""Pooling runs of one protocol over disjoint training seeds.

A training seed's expert data, imitators and evaluation seeds depend on that seed only, so two
``results.json`` files of the same settings over disjoint seeds hold independent samples of one
experiment: :func:`pool_seeds` combines them into the statistics one run over all their seeds
would report (per-seed means, intervals over seeds for the imitators, over episodes for the
expert, the paired causal − naive gap and each method's share of the expert per seed).

When the extra seeds were run *after* a look at the first ones, each look spends part of the
error rate; ``confidence`` lets a reader hold the family to 95 % (two looks: ``0.975``, the
Bonferroni split), and the result records the confidence it used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from cil_torchrl.evaluation.metrics import t_critical_value

__all__ = ["POOL_FREE_SETTINGS", "pool_seeds"]

#: ``config`` entries that may differ between pooled runs: which seeds, how a run was executed
#: (output folder, worker processes, progress bars, logger, saved datasets and policies) and
#: whether it ran the bias certificate (on its first seed's seeds, apart from the imitators) —
#: none of which changes a seed's numbers
POOL_FREE_SETTINGS = frozenset(
    {"seeds", "out", "workers", "progress", "logger", "save_data", "save_policies", "certificate"}
)


def _interval(values: Sequence[float], confidence: float) -> dict[str, Any]:
    n = len(values)
    mean = math.fsum(values) / n
    if n < 2:
        return {"mean": mean, "ci": [None, None], "std": None, "n": n}
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    half = t_critical_value(n - 1, confidence) * std / math.sqrt(n)
    return {"mean": mean, "ci": [mean - half, mean + half], "std": std, "n": n}


def _over_episodes(parts: Sequence[Mapping[str, Any]], confidence: float) -> dict[str, Any]:
    """Mean and interval over every episode of the pooled runs, from each run's episode count,
    mean and standard deviation (the exact pooled variance)."""
    counts = [int(p["n_episodes"]) for p in parts]
    means = [math.fsum(p["per_seed"]) / len(p["per_seed"]) for p in parts]
    total = sum(counts)
    mean = math.fsum(n * m for n, m in zip(counts, means, strict=True)) / total
    within = math.fsum((n - 1) * float(p["std"]) ** 2 for n, p in zip(counts, parts, strict=True))
    between = math.fsum(n * (m - mean) ** 2 for n, m in zip(counts, means, strict=True))
    std = math.sqrt((within + between) / (total - 1))
    half = t_critical_value(total - 1, confidence) * std / math.sqrt(total)
    return {"mean": mean, "ci": [mean - half, mean + half], "std": std, "n": total}


def _check_poolable(runs: Sequence[Mapping[str, Any]]) -> list[int]:
    if len(runs) < 2:
        raise ValueError(f"pooling needs at least 2 results, got {len(runs)}")
    for i, run in enumerate(runs):
        if "config" not in run:
            raise ValueError(f"results {i} records no config; it cannot be checked for pooling")
    seeds: list[int] = []
    reference = {k: v for k, v in runs[0]["config"].items() if k not in POOL_FREE_SETTINGS}
    for i, run in enumerate(runs):
        settings = {k: v for k, v in run["config"].items() if k not in POOL_FREE_SETTINGS}
        if settings != reference:
            differ = sorted(
                k for k in settings.keys() | reference.keys() if settings.get(k) != reference.get(k)
            )
            raise ValueError(f"results {i} ran other settings than results 0: {differ}")
        for name in ("expert", "causal", "naive"):
            if len(run[name]["per_seed"]) != len(run["seeds"]):
                raise ValueError(f"results {i}: {name} has no per-seed return for every seed")
        overlap = sorted(set(seeds) & set(run["seeds"]))
        if overlap:
            raise ValueError(f"results {i} repeats seeds {overlap}: pooled seeds must be disjoint")
        seeds.extend(run["seeds"])
    return seeds


def pool_seeds(runs: Sequence[Mapping[str, Any]], confidence: float = 0.95) -> dict[str, Any]:
    """The statistics of one run over the seeds of all ``runs`` (same settings, disjoint seeds).

    Args:
        runs: ``results.json`` dicts (:func:`~cil_torchrl.evaluation.load_results`) whose
            ``config`` agrees everywhere but :data:`POOL_FREE_SETTINGS`.
        confidence: coverage of every interval (``0.95``; ``0.975`` holds two looks at 95 %).

    Returns:
        ``{"seeds", "n_seeds", "confidence", "sources", "expert", "causal", "naive", "gap",
        "share_of_expert"}``: per method its ``per_seed`` means and ``{"mean", "ci", "std",
        "n"}`` (the expert over episodes, as the pipeline reports it; the imitators over
        seeds), the paired gap per seed with its interval, and each imitator's per-seed return
        as a fraction of the expert's on the same seed, with its interval.

    Raises:
        ValueError: fewer than two runs, settings that differ, repeated seeds, missing
            per-seed returns, or a confidence outside ``(0, 1)``.

    Examples:
        >>> def run(seeds, causal, naive):
        ...     method = lambda r: {"per_seed": r, "n_episodes": 2 * len(r), "std": 1.0}
        ...     return {
        ...         "seeds": seeds,
        ...         "config": {"env": "toy", "seeds": seeds},
        ...         "expert": method([10.0] * len(seeds)),
        ...         "causal": method(causal),
        ...         "naive": method(naive),
        ...         "config_hash": str(seeds),
        ...     }
        >>> pooled = pool_seeds([run([0, 1], [9.0, 10.0], [8.0, 8.0]), run([2], [9.5], [7.0])])
        >>> pooled["seeds"], pooled["gap"]["per_seed"], pooled["gap"]["mean"]
        ([0, 1, 2], [1.0, 2.0, 2.5], 1.8333333333333333)
        >>> pool_seeds([run([0], [9.0], [8.0]), run([0], [9.0], [8.0])])
        Traceback (most recent call last):
        ...
        ValueError: results 1 repeats seeds [0]: pooled seeds must be disjoint
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    seeds = _check_poolable(runs)
    per_seed = {
        name: [float(v) for run in runs for v in run[name]["per_seed"]]
        for name in ("expert", "causal", "naive")
    }
    out: dict[str, Any] = {
        "seeds": seeds,
        "n_seeds": len(seeds),
        "confidence": confidence,
        "sources": [run.get("config_hash") for run in runs],
        "expert": {
            "per_seed": per_seed["expert"],
            **_over_episodes([run["expert"] for run in runs], confidence),
        },
    }
    for name in ("causal", "naive"):
        out[name] = {"per_seed": per_seed[name], **_interval(per_seed[name], confidence)}
    gaps = [c - n for c, n in zip(per_seed["causal"], per_seed["naive"], strict=True)]
    out["gap"] = {"per_seed": gaps, **_interval(gaps, confidence)}
    out["share_of_expert"] = {}
    for name in ("causal", "naive"):
        shares = [v / e for v, e in zip(per_seed[name], per_seed["expert"], strict=True)]
        out["share_of_expert"][name] = {"per_seed": shares, **_interval(shares, confidence)}
    return out
