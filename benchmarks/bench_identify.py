"""Speed of the identification algorithms (``cil_torchrl.identify``) on the envs' own diagrams.

* Sequential π-backdoor (``find_sequential_pi_backdoor``) on
  ``HighwayEnv(brake_light="exogenous").causal_diagram()`` (9 nodes per step: the latent traffic
  state ``S_t``, the brake light ``I_t`` and the fog ``U_t`` explicit) for T = 10 ... 10,000, and on
  ``RacetrackEnv().causal_diagram()`` (an episode-long drunk driver) for T = 50 ... 400; the
  growth exponent is the least-squares slope of log(time) against log(T) over T >= 100.
* ``shrink_z_sets`` (minimal valid sets, what the experiment pipeline hands the causal learner)
  on the same diagrams, T <= 3000 (highway) and <= 400 (racetrack; its sets cannot shrink, the
  drunk driver is episode-long, so their total size, the output, grows as T^2).
* The other sequential envs' diagrams (``highway-mdp``, ``copycat``, the lunar landers) for
  T = 100 ... 1000: find, and shrink where imitable.
* Baseline, same run: the textbook Def. 2.3 check of the same sets with networkx (one graph copy
  and one ``is_d_separator`` per action, pi-backdoor.md §4), where it finishes (T <= 100).
* Single-step π-backdoor with 10-40 candidate inputs: the polynomial search against the
  exhaustive subset search on the same diagrams (minimum valid set of size 4).

Every time is the best of several rounds (the machine is shared; the load average at the start
and end of the run is recorded). Writes ``benchmarks/results/identify.json`` and prints a table.
Run: ``python benchmarks/bench_identify.py [--quick] [--out PATH]`` (``--quick``: T <= 1000,
racetrack <= 200, the other envs T <= 300; ``--out``: where the JSON goes, e.g. a scratch file).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import networkx as nx
from _common import add_device_argument, device_of

from cil_torchrl.envs import HighwayEnv, RacetrackEnv, make_env
from cil_torchrl.identify import (
    CausalDiagram,
    find_pi_backdoor,
    find_sequential_pi_backdoor,
    shrink_z_sets,
)

RESULTS = Path(__file__).resolve().parent / "results" / "identify.json"

#: the envs' own diagrams, by horizon
DIAGRAMS = {
    "highway": lambda horizon: HighwayEnv(
        horizon=horizon, backend="torch", seed=0, brake_light="exogenous"
    ),
    "racetrack": lambda horizon: RacetrackEnv(horizon=horizon, seed=0),
    "highway-mdp": lambda horizon: make_env("highway-mdp", horizon=horizon, backend="torch"),
    "copycat": lambda horizon: make_env("copycat", horizon=horizon, backend="torch"),
    "lunar-lander": lambda horizon: make_env("lunar-lander", horizon=horizon),
    "lunar-lander-continuous": lambda horizon: make_env("lunar-lander-continuous", horizon=horizon),
}
#: targets of issue 12 on the 2-core development machine (seconds)
TARGETS_S = {
    ("highway", "solve", 1000): 0.1,
    ("highway", "solve", 10000): 1.0,
    ("highway", "shrink", 1000): 1.0,
    ("racetrack", "shrink", 200): 1.0,
}


#: best process CPU time of the last :func:`timed` call (less inflated by other jobs than wall time)
LAST_CPU_S = [0.0]


def timed(fn, repeats: int) -> tuple[float, object]:
    """Best wall time of ``repeats`` calls (the least disturbed by other load), last result; the
    best CPU time of the same calls goes to ``LAST_CPU_S[0]``."""
    times, cpu, out = [], [], None
    for _ in range(repeats):
        gc.collect()
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    LAST_CPU_S[0] = min(cpu)
    return min(times), out


def networkx_check(g: CausalDiagram, actions: list[str], outcome: str, z_sets) -> bool:
    """Def. 2.3 by the book: per action, copy the graph, re-wire later actions, one d-separation
    test."""
    base = nx.DiGraph()
    base.add_nodes_from(g.nodes)
    base.add_edges_from(g.directed)
    for k, (a, b) in enumerate(g.bidirected):
        base.add_edges_from([(("U", k), a), (("U", k), b)])
    for i, x in enumerate(actions):
        gi = base.copy()
        for a in actions[i + 1 :]:
            gi.remove_edges_from(list(gi.in_edges(a)))
            gi.add_edges_from((v, a) for v in z_sets[a])
        if not nx.has_path(gi, x, outcome):
            continue
        gi.remove_edges_from(list(gi.out_edges(x)))
        if not nx.is_d_separator(gi, {x}, {outcome}, set(z_sets[x])):
            return False
    return True


def growth_exponent(points: list[tuple[int, float]]) -> float:
    xs = [math.log(t) for t, _ in points]
    ys = [math.log(s) for _, s in points]
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum(
        (x - mx) ** 2 for x in xs
    )


def bench_sequential(
    name: str, horizon: int, repeats: int, *, shrink: bool, baseline: bool
) -> dict:
    env = DIAGRAMS[name](horizon)
    t_build, g = timed(env.causal_diagram, 1)
    actions, outcome = env.action_nodes(), env.outcome_node()
    t_solve, r = timed(lambda: find_sequential_pi_backdoor(g, actions, outcome), repeats)
    row = {
        "diagram": name,
        "horizon": horizon,
        "nodes": len(g),
        "directed_edges": len(g.directed),
        "diagram_s": t_build,
        "solve_s": t_solve,
        "solve_cpu_s": LAST_CPU_S[0],
        "imitable": r.imitable,
        "total_z_set_size": sum(len(r.z_sets.ordered(a)) for a in actions) if r.imitable else 0,
        "repeats": repeats,
    }
    if shrink and r.imitable:
        t_shrink, z = timed(lambda: shrink_z_sets(g, actions, outcome, r.z_sets), min(repeats, 3))
        row["shrink_s"] = t_shrink
        row["shrink_cpu_s"] = LAST_CPU_S[0]
        row["minimal_z_set_size"] = sum(len(s) for s in z.values())
    if baseline and r.imitable:
        t_nx, ok = timed(lambda: networkx_check(g, actions, outcome, r.z_sets), 1)
        assert ok
        row["networkx_def23_check_s"] = t_nx
        row["networkx_check_over_solve"] = t_nx / t_solve
    return row


def single_step_diagram(k: int) -> CausalDiagram:
    """``k`` observed pre-action covariates; four confound X and Y (two through latents)."""
    c = [f"C{i}" for i in range(k)]
    directed = [(v, "X") for v in c] + [("X", "Y"), (c[0], "Y"), (c[1], "Y")]
    directed += [("L", c[2]), ("L", "Y"), ("M", c[3]), ("M", "Y")]
    directed += [(c[i], c[i + 1]) for i in range(4, k - 1)]  # a chain of irrelevant covariates
    return CausalDiagram(directed, latent=["L", "M", "Y"])


def bench_single(k: int, repeats: int) -> dict:
    g = single_step_diagram(k)
    t_poly, poly = timed(lambda: find_pi_backdoor(g, "X", "Y"), repeats)
    t_exh, exh = timed(lambda: find_pi_backdoor(g, "X", "Y", method="exhaustive"), 1)
    assert poly.z_sets["X"] == exh.z_sets["X"] == {"C0", "C1", "C2", "C3"}
    return {
        "candidates": k,
        "poly_s": t_poly,
        "exhaustive_s": t_exh,
        "exhaustive_over_poly": t_exh / t_poly,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help="highway T <= 1000, racetrack T <= 200, fewer single-step cases",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=RESULTS,
        help=f"the JSON written (default: {RESULTS.relative_to(RESULTS.parents[2])})",
    )
    add_device_argument(parser, "identification (graphs only: no tensors)")
    args = parser.parse_args()
    device_of(parser, args.device, cpu_only="identification works on graphs and uses no tensors")
    load_start = os.getloadavg()
    plan = [("highway", t) for t in ([10, 100, 300, 1000] + ([] if args.quick else [3000, 10000]))]
    plan += [("racetrack", t) for t in ([50, 100, 200] + ([] if args.quick else [400]))]
    others = [n for n in DIAGRAMS if n not in ("highway", "racetrack")]
    plan += [(n, t) for n in others for t in ([100, 300] + ([] if args.quick else [1000]))]
    repeats = {10: 10, 50: 5, 100: 5, 200: 5, 300: 5, 400: 3, 1000: 3, 3000: 2, 10000: 2}
    sequential = [
        bench_sequential(
            name,
            t,
            repeats[t] if name in ("highway", "racetrack") or t < 1000 else 1,
            shrink=t <= (3000 if name == "highway" else 400 if name == "racetrack" else 300),
            baseline=t <= 100 and name in ("highway", "racetrack"),
        )
        for name, t in plan
    ]
    growth = {}
    for name in DIAGRAMS:
        for key in ("solve_s", "shrink_s"):
            points = [
                (r["horizon"], r[key])
                for r in sequential
                if r["diagram"] == name and r["horizon"] >= 100 and key in r
            ]
            if len(points) >= 2:
                growth[f"{name} {key[:-2]}"] = growth_exponent(points)
    single = [bench_single(k, 5) for k in ([10, 20, 30] + ([] if args.quick else [40]))]
    targets, targets_cpu = {}, {}
    for (name, what, t), limit in TARGETS_S.items():
        row = next(
            (
                r
                for r in sequential
                if r["diagram"] == name and r["horizon"] == t and f"{what}_s" in r
            ),
            None,
        )
        if row is not None:
            targets[f"{name} T={t} {what} < {limit:g} s"] = row[f"{what}_s"] < limit
            targets_cpu[f"{name} T={t} {what} < {limit:g} s"] = row[f"{what}_cpu_s"] < limit
    doc = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor() or platform.machine(),
            "networkx": nx.__version__,
            "cpus": os.cpu_count(),
            "load_average_1_5_15_min_at_start": load_start,
            "load_average_1_5_15_min_at_end": os.getloadavg(),
        },
        "sequential": sequential,
        "growth_exponents": growth,
        "single_step": single,
        "targets_met": targets,
        "targets_met_by_cpu_time": targets_cpu,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")

    print(
        f"{'diagram':24s} {'T':>6s} {'nodes':>7s} {'diagram':>9s} {'solve':>9s} {'shrink':>9s} "
        f"{'nx check':>10s}"
    )
    for r in sequential:
        nx_s = (
            f"{r['networkx_def23_check_s'] * 1e3:8.1f}ms"
            if "networkx_def23_check_s" in r
            else f"{'-':>10s}"
        )
        shrunk = f"{r['shrink_s'] * 1e3:7.1f}ms" if "shrink_s" in r else f"{'-':>9s}"
        print(
            f"{r['diagram']:24s} {r['horizon']:6d} {r['nodes']:7d} {r['diagram_s'] * 1e3:7.1f}ms "
            f"{r['solve_s'] * 1e3:7.1f}ms {shrunk} {nx_s}"
        )
    for name, value in growth.items():
        print(f"growth exponent, {name} (T >= 100): {value:.2f}")
    print(f"{'candidates':>10s} {'poly':>9s} {'exhaustive':>11s} {'ratio':>8s}")
    for r in single:
        print(
            f"{r['candidates']:10d} {r['poly_s'] * 1e3:7.2f}ms {r['exhaustive_s'] * 1e3:9.1f}ms "
            f"{r['exhaustive_over_poly']:7.0f}x"
        )
    for name, ok in targets.items():
        print(f"{'PASS' if ok else 'FAIL'}  {name} (wall; by CPU time: {targets_cpu[name]})")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
