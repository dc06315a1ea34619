"""Why the whole physics tick is not compiled: its three CPU paths, same simulations, same run.

The torch traffic backend's tick compacts the few vehicles that act in it (MOBIL deciders,
lane changers, collision candidates) with ``nonzero``, whose sizes depend on the data. This
benchmark measures, in decisions per CPU-second of ``N`` simulations (the expert's random
meta-actions; two warm-up decisions first, then rounds interleaved path by path, best round kept;
CPU time, so a shared machine's load moves it less):

* ``dynamic``: the CPU path as it runs (eager, data-dependent compactions; the reference);
* ``static``: the accelerators' path run on the CPU (``nonzero_static`` with fixed budgets,
  a quarter of all vehicles), the form a single compiled graph needs. It must give the same
  states bit for bit, and the script checks this;
* ``compiled`` (``--compile``): ``torch.compile`` of the dynamic tick with dynamo capturing
  ``nonzero``'s data-dependent sizes (graph breaks allowed); its warm-up decisions' wall times
  (compilation, or the inductor cache's look-up) are recorded.

Every rate is also given as a ratio to ``dynamic`` of the same run. Results go to ``--out``
(``benchmarks/results/tick_paths/``: ``tick_paths.json`` and ``run.json``). The comparison is
the CPU's: off the CPU the dynamic path does not run (it would synchronise with the device).

Usage::

    python benchmarks/bench_tick_paths.py [--num-envs 1024] [--decisions 4] [--rounds 3] [--compile]
"""

from __future__ import annotations

import argparse
import contextlib
import time
from pathlib import Path

from _common import RESULTS, add_device_argument, device_of, setup, write_json, write_run_record

STATE = ("x", "y", "speed", "lane", "target_lane", "crashed")


def _simulations(n: int, seed: int):
    import torch

    from cil_torchrl.envs.backends import TrafficConfig, make_backend

    sim = make_backend("torch", n, TrafficConfig())
    sim.reset(torch.ones(n, dtype=torch.bool), torch.arange(seed, seed + n))
    return sim


@contextlib.contextmanager
def _path(static: bool):
    """Runs the enclosed steps on the fixed-budget path (``static``) or the CPU's own."""
    from cil_torchrl.envs.backends import _torch_road

    original = _torch_road.static_shapes
    _torch_road.static_shapes = lambda t: static
    try:
        yield
    finally:
        _torch_road.static_shapes = original


def measure(n: int, decisions: int, rounds: int, compile_tick: bool) -> dict:
    """Every path's best rate over ``rounds`` interleaved rounds on the same ``n`` simulations
    and actions (two warm-up decisions first: the compiled path compiles in them)."""
    import torch

    gen = torch.Generator().manual_seed(0)
    actions = [torch.randint(0, 5, (n,), generator=gen) for _ in range(2 + decisions * rounds)]
    paths = {"dynamic": False, "static": True} | ({"compiled": False} if compile_tick else {})
    sims, rates, rows = {}, {path: [] for path in paths}, {path: {} for path in paths}
    if compile_tick:
        import torch._dynamo

        torch._dynamo.config.capture_dynamic_output_shape_ops = True
    for path, static in paths.items():
        sims[path] = _simulations(n, 0)
        if path == "compiled":
            sims[path]._tick = torch.compile(sims[path]._tick)
        walls = []
        with _path(static):
            for action in actions[:2]:
                start = time.perf_counter()
                sims[path].step(action)
                walls.append(time.perf_counter() - start)
        rows[path]["warm_up_decisions_wall_s"] = walls
    for r in range(rounds):
        chunk = actions[2 + r * decisions : 2 + (r + 1) * decisions]
        for path, static in paths.items():
            with _path(static):
                start = time.process_time()
                for action in chunk:
                    sims[path].step(action)
                rates[path].append(n * decisions / (time.process_time() - start))
    for path in paths:
        rows[path] |= {"decisions_per_cpu_s": max(rates[path]), "rounds": rates[path]}
        differences = {
            k: float(
                (getattr(sims[path], k).double() - getattr(sims["dynamic"], k).double()).abs().max()
            )
            for k in STATE
        }
        rows[path]["same_states_as_dynamic"] = not any(differences.values())
        rows[path]["max_difference_from_dynamic"] = differences
        rows[path]["ratio_to_dynamic"] = rows[path]["decisions_per_cpu_s"] / max(rates["dynamic"])
    if compile_tick:
        rows["compiled"]["graphs"] = torch._dynamo.utils.counters["stats"]["unique_graphs"]
        rows["compiled"]["graph_breaks"] = sum(torch._dynamo.utils.counters["graph_break"].values())
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--num-envs", type=int, default=1024, help="simulations N")
    parser.add_argument("--decisions", type=int, default=4, help="timed decisions per round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (best kept)")
    parser.add_argument("--compile", action="store_true", help="also the compiled tick (minutes)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, default=RESULTS / "tick_paths", help="folder")
    add_device_argument(parser, "the simulations")
    args = parser.parse_args()
    device_of(parser, args.device, cpu_only="the data-dependent path is the CPU's own")
    if min(args.num_envs, args.decisions, args.rounds) < 1:
        parser.error("--num-envs, --decisions and --rounds must be >= 1")
    setup(args.threads)
    start = time.perf_counter()
    rows = measure(args.num_envs, args.decisions, args.rounds, args.compile)
    for path, row in rows.items():
        print(
            f"{path:9s} {row['decisions_per_cpu_s']:9.0f} decisions/cpu-s "
            f"({row['ratio_to_dynamic']:.3f}x dynamic)"
        )
    settings = {k: v for k, v in vars(args).items() if k != "out"}
    write_json(args.out / "tick_paths.json", {"settings": settings, "rows": rows})
    write_run_record(args.out, "default", time.perf_counter() - start, settings)
    print(f"wrote {args.out / 'tick_paths.json'}")


if __name__ == "__main__":
    main()
