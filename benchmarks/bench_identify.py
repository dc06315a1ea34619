"""Speed of the identification algorithms (``cil_torchrl.identify``), with in-run baselines.

* Sequential π-backdoor on the unrolled sequential-highway diagram (reference-environments.md
  §2.3) for T = 10, 100, 1000, 3000, and on the racetrack diagram (§2.5) for T = 200; the growth
  exponent is the least-squares slope of log(time) against log(T) over T >= 100. Baseline, same
  run: the textbook Def. 2.3 check of the same sets with networkx (one graph copy and one
  ``is_d_separator`` per action, as in pi-backdoor.md §4), for the horizons where it finishes.
* Single-step π-backdoor with 10-40 candidate inputs: the polynomial search against the
  exhaustive subset search on the same diagrams (minimum valid set of size 4).

Writes ``benchmarks/results/identify.json`` and prints a table. Run:
``python benchmarks/bench_identify.py [--quick]``.
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import platform
import statistics
import time
from pathlib import Path

import networkx as nx

from cil_torchrl.identify import (
    CausalDiagram,
    Confounder,
    StepTemplate,
    find_pi_backdoor,
    find_sequential_pi_backdoor,
    unroll,
)

RESULTS = Path(__file__).resolve().parent / "results" / "identify.json"

HIGHWAY = StepTemplate(
    variables=["D", "L", "I", "A", "B", "W", "X"],
    edges=[("D", "X", 0), ("I", "X", 0), ("L", "X", 0), ("L", "A", 0), ("L", "B", 0), ("A", "X", 0), ("B", "X", 0),
           ("I", "W", 0), ("D", "D", 1), ("X", "D", 1), ("L", "L", 1), ("X", "L", 1), ("X", "X", 1), ("L", "X", 1)],
    latent=["I"],
    confounders=[Confounder("U", ("W", "L", "Y"), "per_step")],  # fog: W_t <-> Y, L_t <-> Y, L_t <-> W_t
    outcome="Y",
    outcome_parents=["D", "X", "A", "B"],
)
RACETRACK = StepTemplate(
    variables=["C", "H", "W", "X"],
    edges=[("C", "X", 0), ("H", "X", 0), ("X", "C", 1), ("H", "H", 1), ("X", "H", 1)],
    confounders=[Confounder("D", ("X", "W"), "episode"), Confounder("U", ("W", "Y"), "per_step")],
    outcome="Y",
    outcome_parents=["C", "H", "X"],
)
#: targets of the brief, on the 2-core development machine
TARGETS_S = {100: 0.050, 1000: 1.0}


def timed(fn, repeats: int) -> tuple[float, object]:
    """Median wall time of ``repeats`` calls and the last result."""
    times, out = [], None
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def networkx_check(g: CausalDiagram, actions: list[str], outcome: str, z_sets) -> bool:
    """Def. 2.3 by the book: per action, copy the graph, re-wire later actions, one d-separation test."""
    base = nx.DiGraph()
    base.add_nodes_from(g.nodes)
    base.add_edges_from(g.directed)
    for k, (a, b) in enumerate(g.bidirected):
        base.add_edges_from([(("U", k), a), (("U", k), b)])
    for i, x in enumerate(actions):
        gi = base.copy()
        for a in actions[i + 1:]:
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
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def bench_sequential(name: str, template: StepTemplate, horizon: int, repeats: int, baseline: bool) -> dict:
    t_build, g = timed(lambda: unroll(template, horizon), 1)
    actions = [f"X{t}" for t in range(horizon)]
    outcome = f"Y{horizon}"
    t_solve, r = timed(lambda: find_sequential_pi_backdoor(g, actions, outcome), repeats)
    assert r.imitable, r.reason
    row = {
        "diagram": name,
        "horizon": horizon,
        "nodes": len(g),
        "directed_edges": len(g.directed),
        "unroll_s": t_build,
        "solve_s": t_solve,
        "total_z_set_size": sum(len(r.z_sets.ordered(a)) for a in actions),
        "repeats": repeats,
    }
    if horizon <= 1000:  # explicit sets take Θ(T²) memory (gigabytes at T = 3000)
        row["materialise_z_sets_s"] = timed(lambda: [r.z_sets[a] for a in actions], 1)[0]
    if baseline:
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
    return {"candidates": k, "poly_s": t_poly, "exhaustive_s": t_exh, "exhaustive_over_poly": t_exh / t_poly}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip T = 3000 and the largest single-step case")
    args = parser.parse_args()
    horizons = [10, 100, 1000] + ([] if args.quick else [3000])
    repeats = {10: 20, 100: 10, 1000: 3, 3000: 2}
    sequential = [bench_sequential("highway", HIGHWAY, t, repeats[t], baseline=t <= 100) for t in horizons]
    sequential.append(bench_sequential("racetrack", RACETRACK, 200, 3, baseline=True))
    exponent = growth_exponent([(r["horizon"], r["solve_s"]) for r in sequential if r["diagram"] == "highway"
                                and r["horizon"] >= 100])
    single = [bench_single(k, 5) for k in ([10, 20, 30] + ([] if args.quick else [40]))]
    targets = {
        f"highway T={t} solve < {s * 1000:.0f} ms": next(r["solve_s"] for r in sequential if r["horizon"] == t) < s
        for t, s in TARGETS_S.items()
    }
    targets["growth <= ~quadratic"] = exponent <= 2.2
    doc = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "networkx": nx.__version__},
        "sequential": sequential,
        "highway_growth_exponent": exponent,
        "single_step": single,
        "targets_met": targets,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=2) + "\n")

    print(f"{'diagram':10s} {'T':>5s} {'nodes':>6s} {'unroll':>9s} {'solve':>9s} {'Z sets':>9s} {'nx check':>10s}")
    for r in sequential:
        nx_s = f"{r['networkx_def23_check_s'] * 1e3:8.1f}ms" if "networkx_def23_check_s" in r else f"{'-':>10s}"
        sets = f"{r['materialise_z_sets_s'] * 1e3:7.1f}ms" if "materialise_z_sets_s" in r else f"{'-':>9s}"
        print(f"{r['diagram']:10s} {r['horizon']:5d} {r['nodes']:6d} {r['unroll_s'] * 1e3:7.1f}ms "
              f"{r['solve_s'] * 1e3:7.1f}ms {sets} {nx_s}")
    print(f"highway growth exponent (T >= 100): {exponent:.2f}")
    print(f"{'candidates':>10s} {'poly':>9s} {'exhaustive':>11s} {'ratio':>8s}")
    for r in single:
        print(f"{r['candidates']:10d} {r['poly_s'] * 1e3:7.2f}ms {r['exhaustive_s'] * 1e3:9.1f}ms "
              f"{r['exhaustive_over_poly']:7.0f}x")
    for name, ok in targets.items():
        print(f"{'PASS' if ok else 'FAIL'}  {name}")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
