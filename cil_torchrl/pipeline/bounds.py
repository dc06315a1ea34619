"""``cil-torchrl bounds ENV``: what the bounds say of each imitator, against the simulator's truth.

Per training seed: collect the expert's episodes, fit the tables of the learner's discrete state
(the current step's observed nodes), and for the expert, naive BC (the tabular ``P̂(x | s)``),
the robust imitator and a uniformly random policy compute the assumption-free trajectory bounds
and the DP bounds on a Γ grid (``docs/bounds.md``); then roll every policy out on held-out seeds
(the same seeds for every policy: paired) for its true value. The XOR bandit has no simulator to
roll out: its truth is exact. Causal BC exists only where a π-backdoor set does; its
identification verdict is recorded, and an imitable env is referred to ``cil-torchrl experiment``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import TransformedEnv

from cil_torchrl.bounds import (
    Episodes,
    StateSpace,
    TabularPolicy,
    TabularSCM,
    bootstrap_dp_bounds,
    check_confidence,
    check_gamma,
    dp_bounds,
    fit_robust,
    known_reward_range,
    trajectory_confidence,
    trajectory_terms,
    true_gamma,
)
from cil_torchrl.data import collect_episodes, episode_returns
from cil_torchrl.envs import make_env
from cil_torchrl.evaluation import mean_ci95, paired_gap, to_jsonable, validate_bounds
from cil_torchrl.pipeline.config import EVAL_SEED_OFFSET
from cil_torchrl.transforms import VIEW_KEYS, AdjustmentSetTransform

__all__ = [
    "BOUNDS_ENVS",
    "DEFAULT_GAMMAS",
    "POLICIES",
    "BoundsConfig",
    "bound_policies",
    "run_bounds",
    "summarise_bounds",
    "write_bounds",
]

#: the envs ``cil-torchrl bounds`` knows a reward range for (the XOR bandit is tabular)
BOUNDS_ENVS = ("highway", "highway-mdp", "xor-bandit")
DEFAULT_GAMMAS = (1.0, 1.25, 1.5, 2.0, 3.0, 5.0, 10.0, 100.0, math.inf)
#: the policies bounded, in display order
POLICIES = ("expert", "naive-bc", "robust-bc", "random")
_XOR_RANGE = (0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class BoundsConfig:
    """One ``cil-torchrl bounds`` run.

    Attributes:
        env: one of :data:`BOUNDS_ENVS`.
        horizon: decisions per episode (the XOR bandit: 1).
        episodes: expert episodes per training seed.
        eval_episodes: rollout episodes per policy and seed (the truth).
        seeds: training seeds (claims need >= 5).
        gammas: the Γ grid of the DP bounds (``inf`` = natural).
        robust_gamma: the Γ the robust imitator guards against.
        env_kwargs: env arguments (default: the physical brake light, which has no π-backdoor set).
        num_envs: envs stepped side by side.
        confidence: the nominal coverage of the finite-sample intervals around the plug-in
            bounds (:mod:`cil_torchrl.bounds.confidence`).
        bootstrap: episode-bootstrap replicates of the DP bounds' intervals (``0``: none; the
            trajectory bounds' intervals need none).

    Raises:
        ValueError: an unknown env, a bad count, Γ or seed list.

    Examples:
        >>> BoundsConfig(env="xor-bandit").horizon
        1
        >>> BoundsConfig(env="highway", horizon=20).env_kwargs["brake_light"]
        'physical'
    """

    env: str = "highway"
    horizon: int | None = None
    episodes: int = 1000
    eval_episodes: int = 200
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    gammas: tuple[float, ...] = DEFAULT_GAMMAS
    robust_gamma: float = math.inf
    env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    num_envs: int = 100
    backend: str = "torch"
    confidence: float = 0.95
    bootstrap: int = 200
    progress: bool = False

    def __post_init__(self) -> None:
        if self.env not in BOUNDS_ENVS:
            raise ValueError(f"unknown bounds env {self.env!r}; choose one of {list(BOUNDS_ENVS)}")
        horizon = 1 if self.env == "xor-bandit" and self.horizon is None else self.horizon
        horizon = 20 if horizon is None else horizon
        if self.env == "xor-bandit" and horizon != 1:
            raise ValueError(f"the XOR bandit has one decision, got horizon {horizon}")
        for name, value in (
            ("horizon", horizon),
            ("episodes", self.episodes),
            ("eval_episodes", self.eval_episodes),
            ("num_envs", self.num_envs),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        seeds = tuple(self.seeds)
        if not seeds or len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
            raise ValueError(f"seeds must be distinct non-negative integers, got {self.seeds!r}")
        gammas = tuple(sorted(check_gamma(g) for g in self.gammas))
        if not gammas or gammas[-1] != math.inf:
            gammas = (*gammas, math.inf)  # the natural bounds are always reported
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "seeds", seeds)
        object.__setattr__(self, "gammas", gammas)
        object.__setattr__(self, "robust_gamma", check_gamma(self.robust_gamma))
        object.__setattr__(self, "confidence", check_confidence(self.confidence))
        if (
            isinstance(self.bootstrap, bool)
            or not isinstance(self.bootstrap, int)
            or self.bootstrap == 1
            or self.bootstrap < 0
        ):
            raise ValueError(
                f"bootstrap must be 0 (none) or an integer >= 2, got {self.bootstrap!r}"
            )
        kwargs = dict(self.env_kwargs)
        if self.env != "xor-bandit":
            kwargs.setdefault("brake_light", "physical")
        object.__setattr__(self, "env_kwargs", kwargs)


def _gamma_key(gamma: float) -> str:
    return "inf" if math.isinf(gamma) else f"{gamma:g}"


def _policy_tables(model, robust, n_states: int, n_actions: int) -> dict[str, torch.Tensor]:
    """``[H, S, X]`` or ``[S, X]`` tables of the learner's policies (unseen states: uniform)."""
    uniform = torch.full((n_states, n_actions), 1.0 / n_actions, dtype=torch.float64)
    seen = model.counts.sum(1, keepdim=True) > 0
    return {
        "naive-bc": torch.where(seen, model.propensity, uniform),
        "robust-bc": robust.policy,
        "random": uniform,
    }


def _bounds_of(
    episodes: Episodes, model, table, reward_range, config, true_gamma: float | None
) -> dict[str, Any]:
    lower, upper = trajectory_terms(episodes, table, reward_range)
    n = lower.numel()
    return {
        "trajectory": [float(lower.mean()), float(upper.mean())],
        "trajectory_se": [float(lower.std() / n**0.5), float(upper.std() / n**0.5)]
        if n > 1
        else [None, None],
        "trajectory_ci": list(
            trajectory_confidence(episodes, table, reward_range, config.confidence)
        ),
        "dp": {
            _gamma_key(g): list(dp_bounds(model, table, config.horizon, reward_range, g))
            for g in config.gammas
        },
    } | (
        {"dp_true_gamma": list(dp_bounds(model, table, config.horizon, reward_range, true_gamma))}
        if _finite(true_gamma)
        else {}
    )


def _finite(gamma: float | None) -> bool:
    return gamma is not None and not math.isinf(gamma)


def bound_policies(
    episodes: Episodes,
    n_states: int,
    n_actions: int,
    reward_range: tuple[float, float],
    config: BoundsConfig,
    true_gamma: float | None = None,
) -> tuple[dict[str, Any], Any, dict[str, torch.Tensor], float]:
    """Everything computed from the expert's data alone: the robust imitator, the learner's
    policy tables and each one's trajectory and DP bounds (with ``true_gamma``, the simulator's
    Γ*, when finite: the DP bounds and their interval at it too, ``dp_true_gamma``).

    Returns:
        ``(bounds per policy, the robust imitator, the tables, seconds the plug-in bounds took)``
        (the bootstrap's intervals, ``dp_ci``, are not in that time).
    """
    started = time.perf_counter()
    robust = fit_robust(episodes, n_states, n_actions, reward_range, config.robust_gamma)
    tables = _policy_tables(robust.model, robust, n_states, n_actions)
    record = {
        name: _bounds_of(episodes, robust.model, t, reward_range, config, true_gamma)
        for name, t in tables.items()
    }
    elapsed = time.perf_counter() - started
    if config.bootstrap:
        extra = (true_gamma,) if _finite(true_gamma) else ()
        intervals = bootstrap_dp_bounds(
            episodes,
            n_states,
            n_actions,
            tables,
            reward_range,
            (*config.gammas, *extra),
            replicates=config.bootstrap,
            confidence=config.confidence,
        )
        for name, per_gamma in intervals.items():
            record[name]["dp_ci"] = {_gamma_key(g): list(per_gamma[g]) for g in config.gammas}
            if extra:
                record[name]["dp_ci_true_gamma"] = list(per_gamma[true_gamma])
    return record, robust, tables, elapsed


def _data_gamma(env, rollouts, space: StateSpace, n_actions: int) -> float:
    """Γ* of the expert on ``rollouts``: the latent cells the expert reads and its exact
    propensity in each (``env.expert_latent_cells``, ``env.expert_propensity``: the simulator's
    truth), with ``P(u | s)`` the cells' frequencies in the data."""
    mask = rollouts.get(VIEW_KEYS.episode_mask)
    s = space.encode(rollouts.select("observed"))[mask]
    u = env.expert_latent_cells(rollouts)[mask]
    propensity = env.expert_propensity(rollouts)[mask]
    counts = torch.zeros(space.n_states, 4, dtype=torch.float64)  # u = 2 I + F
    counts.index_put_((s, u), torch.ones_like(s, dtype=torch.float64), accumulate=True)
    totals = torch.zeros(space.n_states, 4, n_actions, dtype=torch.float64)
    totals.index_put_((s, u), propensity, accumulate=True)
    latent = counts / counts.sum(1, keepdim=True).clamp(min=1)
    expert = totals / counts[..., None].clamp(min=1)
    return true_gamma(latent, expert)


def _seed_highway(config: BoundsConfig, seed: int) -> dict[str, Any]:
    def build(env_seed: int):
        return make_env(
            config.env,
            horizon=config.horizon,
            batch_size=[min(config.num_envs, config.episodes, config.eval_episodes)],
            seed=env_seed,
            backend=config.backend,
            **config.env_kwargs,
        )

    env = build(seed)
    reward_range = known_reward_range(env)
    space = StateSpace.from_env(env)
    n_actions = env.action.n
    rollouts = collect_episodes(env, env.expert_policy(), config.episodes, progress=False)
    gamma = _data_gamma(env, rollouts, space, n_actions)
    env.close()
    episodes = space.episodes(rollouts)
    record, robust, tables, elapsed = bound_policies(
        episodes, space.n_states, n_actions, reward_range, config, gamma
    )
    returns = episodes.returns()
    record["expert"] = {"identified": float(returns.mean())}
    eval_seed = EVAL_SEED_OFFSET + seed
    view = None
    for name in POLICIES:
        eval_env = build(eval_seed)
        if name == "expert":
            truth = collect_episodes(
                eval_env, eval_env.expert_policy(), config.eval_episodes, progress=False
            )
        else:
            view = view or AdjustmentSetTransform.naive(eval_env)
            policy = TabularPolicy(tables[name], space, view)
            with torch.random.fork_rng(devices=[]):  # the policy samples from torch's RNG
                torch.manual_seed(eval_seed)
                truth = collect_episodes(
                    TransformedEnv(eval_env, view.clone()),
                    policy,
                    config.eval_episodes,
                    progress=False,
                )
        eval_env.close()
        values = episode_returns(truth).double()
        record[name]["truth"] = float(values.mean())
        record[name]["truth_se"] = float(values.std() / values.numel() ** 0.5)
    return {
        "seed": seed,
        "eval_seed": eval_seed,
        "reward_range": list(reward_range),
        "expert_value": float(returns.mean()),
        "true_gamma": _gamma_key(gamma),
        "states_seen": int((robust.model.counts.sum(1) > 0).sum()),
        "bounds_time_s": elapsed,
        "certificate": robust.certificate.to_dict(),
        "policies": record,
    }


def _seed_xor(config: BoundsConfig, seed: int) -> dict[str, Any]:
    scm = TabularSCM.xor_bandit()
    episodes = scm.sample(config.episodes, 1, torch.Generator().manual_seed(seed))
    record, robust, tables, elapsed = bound_policies(episodes, 1, 2, _XOR_RANGE, config)
    for name, table in tables.items():
        record[name] |= {"truth": scm.value(table, 1), "truth_se": 0.0}
    expert = scm.expert_value(1)
    record["expert"] = {
        "identified": float(episodes.returns().mean()),
        "truth": expert,
        "truth_se": 0.0,
    }
    return {
        "seed": seed,
        "eval_seed": None,
        "reward_range": list(_XOR_RANGE),
        "expert_value": float(episodes.returns().mean()),
        "true_gamma": _gamma_key(scm.true_gamma()),
        "states_seen": 1,
        "bounds_time_s": elapsed,
        "certificate": robust.certificate.to_dict(),
        "policies": record,
    }


def _covered(interval: Sequence[float], truth: float, slack: float = 0.0) -> bool:
    return interval[0] - slack <= truth <= interval[1] + slack


def _aggregate(config: BoundsConfig, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per policy over seeds: the truth, the mean bounds, coverage counts and widths."""
    out: dict[str, Any] = {}
    gamma_star = max(float(r["true_gamma"]) for r in runs)
    for name in POLICIES:
        truths = torch.tensor([r["policies"][name]["truth"] for r in runs], dtype=torch.float64)
        entry: dict[str, Any] = {"truth": mean_ci95(truths) if len(runs) > 1 else truths.item()}
        if name == "expert":
            ident = [r["policies"]["expert"]["identified"] for r in runs]
            entry["identified"] = sum(ident) / len(ident)
            out[name] = entry
            continue
        per = [r["policies"][name] for r in runs]
        traj = [p["trajectory"] for p in per]
        entry["trajectory"] = [sum(t[i] for t in traj) / len(traj) for i in (0, 1)]
        entry["trajectory_covered"] = sum(_covered(p["trajectory"], p["truth"]) for p in per)
        # within two standard errors of the bound's estimate and of the rollout truth
        entry["trajectory_covered_2se"] = sum(
            _covered(p["trajectory"], p["truth"], 2 * (max(p["trajectory_se"]) + p["truth_se"]))
            for p in per
        )
        entry["trajectory_width"] = sum(t[1] - t[0] for t in traj) / len(traj)
        entry["trajectory_ci_covered"] = sum(_covered(p["trajectory_ci"], p["truth"]) for p in per)
        entry["dp"], entry["dp_covered"] = {}, {}
        for g in config.gammas:
            key = _gamma_key(g)
            ends = [p["dp"][key] for p in per]
            entry["dp"][key] = [sum(e[i] for e in ends) / len(ends) for i in (0, 1)]
            entry["dp_covered"][key] = sum(_covered(p["dp"][key], p["truth"]) for p in per)
            if config.bootstrap:
                entry.setdefault("dp_ci_covered", {})[key] = sum(
                    _covered(p["dp_ci"][key], p["truth"]) for p in per
                )
        # at each seed's true Γ: the natural bounds where Γ* is infinite
        for kind in ("dp", "dp_ci") if config.bootstrap else ("dp",):
            entry[f"{kind}_covered_at_true_gamma"] = sum(
                _covered(p.get(f"{kind}_true_gamma", p[kind]["inf"]), p["truth"]) for p in per
            )
        if all("dp_true_gamma" in p for p in per):
            ends = [p["dp_true_gamma"] for p in per]
            entry["dp_true_gamma"] = [sum(e[i] for e in ends) / len(ends) for i in (0, 1)]
        out[name] = entry
    robust = [r["policies"]["robust-bc"]["truth"] for r in runs]
    out["gaps"] = (
        {
            f"robust-bc - {other}": paired_gap(
                robust, [r["policies"][other]["truth"] for r in runs]
            )
            for other in ("expert", "naive-bc", "random")
        }
        if len(runs) > 1
        else {}
    )
    out["true_gamma"] = _gamma_key(gamma_star)
    return out


def run_bounds(config: BoundsConfig, *, log=print) -> dict[str, Any]:
    """Run ``config`` and return the ``bounds.json`` record (nothing is written here).

    Examples:
        >>> record = run_bounds(BoundsConfig(env="xor-bandit", episodes=400), log=None)
        >>> record["summary"]["robust-bc"]["truth"]["mean"], record["summary"]["true_gamma"]
        (0.5, 'inf')
        >>> sorted({r["certificate"]["verdict"] for r in record["runs"]})
        ['cannot guarantee']
    """
    started = time.perf_counter()
    runs = []
    identification: dict[str, Any]
    if config.env == "xor-bandit":
        identification = {
            "route": "pi-backdoor",
            "imitable": False,
            "reason": "U is a common parent of X and Y",
        }
    else:
        probe = make_env(
            config.env, horizon=config.horizon, backend="torch", seed=0, **config.env_kwargs
        )
        result = probe.identify()
        probe.close()
        identification = {
            "route": "pi-backdoor",
            "imitable": bool(result.imitable),
            "reason": result.reason,
        }
    for seed in config.seeds:
        runs.append(
            _seed_xor(config, seed) if config.env == "xor-bandit" else _seed_highway(config, seed)
        )
        if log is not None:
            cert = runs[-1]["certificate"]["verdict"]
            log(f"seed {seed}: done ({cert})")
    record = {
        "env": config.env,
        "horizon": config.horizon,
        "episodes": config.episodes,
        "eval_episodes": config.eval_episodes,
        "seeds": list(config.seeds),
        "eval_seeds": [r["eval_seed"] for r in runs],
        "identification": identification,
        "causal-bc": (
            "imitable: compare causal BC with cil-torchrl experiment"
            if identification["imitable"]
            else "does not exist: no π-backdoor set"
        ),
        "config": to_jsonable(
            dataclasses.asdict(config)
            | {
                "gammas": [_gamma_key(g) for g in config.gammas],
                "robust_gamma": _gamma_key(config.robust_gamma),
            }
        ),
        "gammas": [_gamma_key(g) for g in config.gammas],
        "summary": _aggregate(config, runs),
        "runs": runs,
        "wall_time_s": time.perf_counter() - started,
    }
    return record


def _shorten(text: str, width: int = 160) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


def summarise_bounds(record: Mapping[str, Any]) -> str:
    """The Markdown summary of a ``bounds.json`` record."""
    s = record["summary"]
    n = len(record["runs"])
    lines = [
        f"# Bounds: {record['env']}, H = {record['horizon']}",
        "",
        f"{record['episodes']} expert episodes per seed, {n} seeds, truth from "
        f"{record['eval_episodes']} held-out rollouts per policy and seed. Identification: "
        f"{'imitable' if record['identification']['imitable'] else 'not imitable'} "
        f"({_shorten(record['identification']['reason'])}). Causal BC: {record['causal-bc']}.",
        f"True Γ (from the latent tables): {s['true_gamma']} at most; per seed "
        f"{', '.join(r['true_gamma'] for r in record['runs'])}.",
        "",
        f"Coverage counts seeds whose truth lies in the plug-in bounds, and in parentheses in "
        f"the bounds widened to their {100 * record['config']['confidence']:g} % finite-sample "
        "intervals (trajectory: normal; DP: episode bootstrap, where run).",
        "",
        "| policy | truth | trajectory bounds (natural) | covered | DP natural | "
        "covered | DP at the true Γ | covered | DP Γ = 1 (plug-in) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def fmt(t):
        if isinstance(t, Mapping):
            lo, hi = t["ci95"]
            return f"{t['mean']:.2f} [{lo:.2f}, {hi:.2f}]" if lo is not None else f"{t['mean']:.2f}"
        return f"{t:.2f}"

    for name in POLICIES:
        e = s[name]
        if name == "expert":
            lines.append(
                f"| expert | {fmt(e['truth'])} | identified: {e['identified']:.2f} | | | | | | |"
            )
            continue
        tr, dn, d1 = e["trajectory"], e["dp"]["inf"], e["dp"].get("1")
        dp_ci = f" ({e['dp_ci_covered']['inf']}/{n})" if "dp_ci_covered" in e else ""
        at = e.get("dp_true_gamma")
        at_ci = (
            f" ({e['dp_ci_covered_at_true_gamma']}/{n})"
            if "dp_ci_covered_at_true_gamma" in e
            else ""
        )
        lines.append(
            f"| {name} | {fmt(e['truth'])} | [{tr[0]:.2f}, {tr[1]:.2f}] | "
            f"{e['trajectory_covered']}/{n} ({e['trajectory_ci_covered']}/{n}) | "
            f"[{dn[0]:.2f}, {dn[1]:.2f}] | "
            f"{e['dp_covered']['inf']}/{n}{dp_ci} | "
            + (f"[{at[0]:.2f}, {at[1]:.2f}]" if at is not None else "= natural")
            + f" | {e['dp_covered_at_true_gamma']}/{n}{at_ci} | "
            + (f"{d1[0]:.2f} |" if d1 is not None else "n/a |")
        )
    lines += ["", "Robust imitator's certificate per seed:", ""]
    lines += [f"- seed {r['seed']}: {r['certificate']['message']}" for r in record["runs"]]
    if s["gaps"]:
        lines += ["", "Paired gaps of the true returns (95 % intervals over seeds):", ""]
        for k, g in s["gaps"].items():
            lo, hi = g["ci95"]
            sig = "significant" if lo > 0 or hi < 0 else "not significant"
            lines.append(f"- {k}: {g['mean']:+.2f} [{lo:+.2f}, {hi:+.2f}] ({sig})")
    if n < 5:
        lines += ["", f"Only {n} seed(s): no claim (claims need at least 5)."]
    times = [r["bounds_time_s"] for r in record["runs"]]
    lines += ["", f"Bounds computed in {max(times):.2f} s per seed at most (shared machine)."]
    return "\n".join(lines) + "\n"


def write_bounds(record: Mapping[str, Any], out: str | Path) -> dict[str, Path]:
    """Write ``summary.md``, ``bounds.png`` and, last, ``bounds.json`` into ``out`` (an
    interrupted write leaves no ``bounds.json``: nothing looks finished)."""
    import json

    from cil_torchrl._io import atomic_write_text
    from cil_torchrl.evaluation.bounds_plot import plot_bounds

    record = to_jsonable(record)
    validate_bounds(record)  # before anything is written
    out = Path(out)
    paths = {
        "summary": atomic_write_text(out / "summary.md", summarise_bounds(record)),
        "plot": plot_bounds(record, out / "bounds.png"),
    }
    # bounds.json last: it marks the folder finished (a rerun refuses it without --force)
    paths["bounds"] = atomic_write_text(out / "bounds.json", json.dumps(record, indent=2) + "\n")
    return paths
