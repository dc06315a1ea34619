"""Environment throughput: expert frames per second, each next to its baseline measured in the same
run.

Rows are named; every run merges its rows into ``benchmarks/results/envs.json`` (a row with the
same name is replaced), so other benchmarks add theirs with :func:`record_rows`. A row reports
``frames_per_s`` and, where it has one, ``baseline`` (the name of the row it is compared with)
and ``overhead`` (``baseline fps / fps - 1``: the fraction of extra time per frame). Highway rows
also give ``overhead_in_run``: time outside highway-env's own ``reset``/``step`` over time inside
them, measured within the same rollout, which the load of a shared machine cannot skew.

The ``--torch`` rows put ``HighwayEnv(backend="torch")`` at ``N = 1, 64, 1024, 4096`` (and each
torch thread count asked for) next to ``HighwayEnv`` on the highway-env backend, all stepping
the expert in the same run, and report ``ratio`` = torch frames/s over highway-env frames/s.

    python benchmarks/bench_envs.py --highway --vehicles 50 --frames 30
    python benchmarks/bench_envs.py --torch --threads 1 2
    python benchmarks/bench_envs.py --racetrack --mnist tests/data/mnist
    python benchmarks/bench_envs.py --lander --repeats 3
    python benchmarks/bench_envs.py --roads --frames 400 --repeats 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import torch
from _common import add_device_argument, device_of

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

RESULTS = Path(__file__).resolve().parent / "results" / "envs.json"

__all__ = [
    "measure_fps",
    "expert_fps",
    "best_of_rounds",
    "record_rows",
    "highway_rows",
    "torch_rows",
    "racetrack_rows",
    "lander_rows",
    "road_rows",
    "mnist_rows",
    "RESULTS",
]


def measure_fps(run: Callable[[], int]) -> float:
    """Frames per second of one call of ``run`` (which returns how many frames it produced)."""
    start = time.perf_counter()
    frames = run()
    return frames / (time.perf_counter() - start)


def expert_fps(env, frames: int, repeats: int = 1) -> float:
    """Frames per second of expert rollouts of ``env`` (all batch entries counted)."""
    run = _expert_run(env, frames)
    return max(measure_fps(run) for _ in range(repeats))


def best_of_rounds(runs: dict[str, Callable[[], int]], repeats: int) -> dict[str, float]:
    """Best frames per second of each run over ``repeats`` rounds, the runs interleaved within
    each round, so a noisy, shared machine biases every run alike."""
    best = dict.fromkeys(runs, 0.0)
    for _ in range(repeats):
        for name, run in runs.items():
            best[name] = max(best[name], measure_fps(run))
    return best


def _with_threads(threads: int, run: Callable[[], int]) -> Callable[[], int]:
    """``run`` under ``torch.set_num_threads(threads)``."""

    def threaded() -> int:
        torch.set_num_threads(threads)
        return run()

    return threaded


def record_rows(rows: list[dict], path: Path = RESULTS) -> dict:
    """Merges ``rows`` (each with a unique ``"name"``) into the JSON results file and returns it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = json.loads(path.read_text()) if path.exists() else {"rows": []}
    names = {r["name"] for r in rows}
    data["rows"] = [r for r in data["rows"] if r["name"] not in names] + rows
    data["machine"] = {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }
    path.write_text(json.dumps(data, indent=2) + "\n")
    return data


def _raw_highway_run(config, frames: int, resets_per_frame: bool) -> Callable[[], int]:
    """Raw ``highway-v0`` (gymnasium, same configuration) stepping a constant FASTER action."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    from cil_torchrl.envs.backends.highway_env import highway_env_config

    env = gym.make("highway-v0", config=highway_env_config(config))
    env.reset(seed=0)
    seed = [0]

    def run() -> int:
        for _ in range(frames):
            if resets_per_frame:
                seed[0] += 1
                env.reset(seed=seed[0])
            _, _, terminated, _, _ = env.step(3)
            if terminated and not resets_per_frame:
                seed[0] += 1
                env.reset(seed=seed[0])
        return frames

    return run


def _time_inside_simulator(sims, run: Callable[[], int]) -> tuple[float, float]:
    """``(total, inside)``: wall time of ``run`` and the part spent inside the simulators' own
    ``reset`` / ``step`` (``sims``: highway-env or gymnasium envs, timed by wrapping those
    methods), so the overhead is measured within one run."""
    inside = [0.0]

    def timed(fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                inside[0] += time.perf_counter() - start

        return wrapper

    for sim in sims:
        sim.step, sim.reset = timed(sim.step), timed(sim.reset)
    start = time.perf_counter()
    run()
    total = time.perf_counter() - start
    for sim in sims:
        del sim.step, sim.reset
    return total, inside[0]


def _expert_run(env, frames: int) -> Callable[[], int]:
    steps = max(frames // max(env.batch_size.numel(), 1), 1)
    policy = env.expert_policy()
    env.rollout(1, policy, break_when_any_done=False)  # warm-up
    return lambda: env.rollout(steps, policy, break_when_any_done=False).numel()


def highway_rows(vehicles: int, frames: int, repeats: int) -> list[dict]:
    """The three highway envs on the highway-env backend next to raw ``highway-v0``.

    The runs are interleaved round by round and each row keeps its best round, so a noisy,
    shared machine biases every row alike."""
    from cil_torchrl.envs import HighwayEnv, HighwayMDPEnv, SingleStepHighwayEnv
    from cil_torchrl.envs.backends import TrafficConfig

    config = TrafficConfig(vehicles_count=vehicles)
    tag = f"vehicles={vehicles}"
    raw_seq, raw_single = f"highway-v0 raw step ({tag})", f"highway-v0 raw reset+step ({tag})"
    envs = {
        f"HighwayEnv highway-env N=1 ({tag})": (
            HighwayEnv(horizon=100, traffic_config=config, seed=0),
            raw_seq,
        ),
        f"HighwayMDPEnv highway-env N=1 ({tag})": (
            HighwayMDPEnv(horizon=100, traffic_config=config, seed=0),
            raw_seq,
        ),
        f"SingleStepHighwayEnv highway-env N=1 ({tag})": (
            SingleStepHighwayEnv(traffic_config=config, seed=0),
            raw_single,
        ),
    }
    runs = {
        raw_seq: _raw_highway_run(config, frames, False),
        raw_single: _raw_highway_run(config, frames, True),
    }
    runs.update({name: _expert_run(env, frames) for name, (env, _) in envs.items()})
    best = best_of_rounds(runs, repeats)
    rows = [
        {"name": raw_seq, "frames_per_s": best[raw_seq]},
        {"name": raw_single, "frames_per_s": best[raw_single]},
    ]
    for name, (env, baseline) in envs.items():
        fps = best[name]
        total, inside = _time_inside_simulator(env.backend.simulations, runs[name])
        rows.append(
            {
                "name": name,
                "frames_per_s": fps,
                "baseline": baseline,
                "overhead": best[baseline] / fps - 1.0,
                "overhead_in_run": total / inside - 1.0,
            }
        )
        env.close()
    return rows


def torch_rows(
    vehicles: int,
    sizes: list[int],
    threads: list[int],
    frames: int,
    repeats: int,
    device: torch.device | str = "cpu",
) -> list[dict]:
    """``HighwayEnv`` on the torch backend (each ``N`` in ``sizes``, each torch thread count in
    ``threads``) next to ``HighwayEnv`` on the highway-env backend, expert rollouts, interleaved
    round by round (best round kept, as in :func:`highway_rows`).

    ``frames`` is the highway-env row's frame count; a torch run of ``N`` simulations steps
    ``max(3, min(40, 8192 // N))`` times (several resets of crashed simulations included).
    The torch rows' simulations live on ``device`` (named in the row unless it is the CPU)."""
    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.envs.backends import TrafficConfig

    config = TrafficConfig(vehicles_count=vehicles)
    device = torch.device(device)
    tag = f"vehicles={vehicles}"
    torch_tag = tag + ("" if device.type == "cpu" else f", device={device}")
    baseline = f"HighwayEnv highway-env N=1 ({tag}, torch comparison)"
    envs = {baseline: (HighwayEnv(horizon=100, traffic_config=config, seed=0), 1)}
    for n in sizes:
        for t in threads:
            env = HighwayEnv(
                horizon=100,
                batch_size=[n],
                traffic_config=config,
                backend="torch",
                seed=0,
                device=device,
            )
            envs[f"HighwayEnv torch N={n} threads={t} ({torch_tag})"] = (env, t)
    runs = {}
    for name, (env, t) in envs.items():
        torch.set_num_threads(t)
        n = env.batch_size.numel()
        runs[name] = _with_threads(
            t, _expert_run(env, frames if name == baseline else n * max(3, min(40, 8192 // n)))
        )
    best = best_of_rounds(runs, repeats)
    rows = [{"name": baseline, "frames_per_s": best[baseline]}]
    for name, (env, t) in envs.items():
        if name != baseline:
            rows.append(
                {
                    "name": name,
                    "frames_per_s": best[name],
                    "baseline": baseline,
                    "baseline_frames_per_s": best[baseline],
                    "torch_threads": t,
                    "ratio": best[name] / best[baseline],
                }
            )
        env.close()
    return rows


def _raw_racetrack_run(sim_config: dict, frames: int) -> Callable[[], int]:
    """Raw ``racetrack-v0`` (same simulator configuration) steering straight ahead."""
    import gymnasium as gym
    import highway_env  # noqa: F401
    import numpy as np

    env = gym.make("racetrack-v0", config=sim_config)
    env.reset(seed=0)
    seed = [0]
    action = np.zeros(env.action_space.shape, dtype=np.float32)

    def run() -> int:
        for _ in range(frames):
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                seed[0] += 1
                env.reset(seed=seed[0])
        return frames

    return run


def racetrack_rows(frames: int, repeats: int) -> list[dict]:
    """RacetrackEnv (N = 1 and 8 simulations) next to raw ``racetrack-v0`` stepping."""
    from cil_torchrl.envs import RacetrackEnv

    probe = RacetrackEnv(horizon=100, seed=0)
    raw = "racetrack-v0 raw step"
    runs = {raw: _raw_racetrack_run(probe.sim_config, frames)}
    probe.close()
    envs = {
        f"RacetrackEnv N={n}": RacetrackEnv(horizon=100, batch_size=[n], seed=0) for n in (1, 8)
    }
    runs.update({name: _expert_run(env, frames) for name, env in envs.items()})
    best = best_of_rounds(runs, repeats)
    rows = [{"name": raw, "frames_per_s": best[raw]}]
    for name, env in envs.items():
        rows.append(
            {
                "name": name,
                "frames_per_s": best[name],
                "baseline": raw,
                "overhead": best[raw] / best[name] - 1.0,
            }
        )
        env.close()
    return rows


def _raw_lander_run(n: int, continuous: bool, frames: int) -> Callable[[], int]:
    """``n`` raw gymnasium ``LunarLander-v3`` simulators stepped in turn by gymnasium's own
    heuristic (the expert's rule without the hold call), each reset when its episode ends."""
    from gymnasium.envs.box2d.lunar_lander import LunarLander, heuristic

    sims = [
        LunarLander(continuous=continuous, enable_wind=True, wind_power=0.0, turbulence_power=0.0)
        for _ in range(n)
    ]
    obs = [sim.reset(seed=i)[0] for i, sim in enumerate(sims)]
    seed = [n]

    def run() -> int:
        for _ in range(max(frames // n, 1)):
            for i, sim in enumerate(sims):
                obs[i], _, terminated, _, _ = sim.step(heuristic(sim, obs[i]))
                if terminated:
                    seed[0] += 1
                    obs[i], _ = sim.reset(seed=seed[0])
        return max(frames // n, 1) * n

    return run


def _overhead_rows(envs: dict, runs: dict, best: dict) -> list[dict]:
    """Each env's row next to its raw simulator's: ``overhead`` from the best frames/s of the
    interleaved rounds, ``overhead_in_run`` from one more timed rollout (the envs are closed)."""
    rows = []
    for name, (env, raw) in envs.items():
        total, inside = _time_inside_simulator(env.simulators, runs[name])
        rows.append({"name": raw, "frames_per_s": best[raw]})
        rows.append(
            {
                "name": name,
                "frames_per_s": best[name],
                "baseline": raw,
                "overhead": best[raw] / best[name] - 1.0,
                "overhead_in_run": total / inside - 1.0,
            }
        )
        env.close()
    return rows


def _null_env_run(like, frames: int) -> Callable[[], int]:
    """``EnvBase.rollout`` of a TorchRL env that simulates nothing but has the specs of ``like``
    (same batch, same nested observed / latent keys, action, reward and done): the least time
    per frame that TorchRL's stepping of these specs adds, whatever the simulator."""
    from torchrl.envs import EnvBase

    class NullEnv(EnvBase):
        def __init__(self) -> None:
            super().__init__(batch_size=like.batch_size)
            self.full_observation_spec = like.full_observation_spec.clone()
            self.full_action_spec = like.full_action_spec.clone()
            self.full_reward_spec = like.full_reward_spec.clone()
            self.full_done_spec = like.full_done_spec.clone()
            self._obs = self.full_observation_spec.zero()
            self._next = self._obs.update(self.full_reward_spec.zero()).update(
                self.full_done_spec.zero()
            )

        def _reset(self, tensordict):
            return self._obs.clone()

        def _step(self, tensordict):
            return self._next.clone()

        def _set_seed(self, seed):
            return seed

    env = NullEnv()
    steps = max(frames // max(env.batch_size.numel(), 1), 1)
    action = like.full_action_spec.zero()
    return lambda: env.rollout(
        steps, lambda td: td.update(action), break_when_any_done=False
    ).numel()


def _minimal_specs(batch_size: torch.Size):
    """The specs of the smallest lander-like env: one 8-float ``observation``, a 4-way action,
    reward and done (gymnasium's own ``LunarLander-v3`` interface, nothing more)."""
    from types import SimpleNamespace

    from torchrl.data import Categorical, Composite, Unbounded

    shape = tuple(batch_size)
    done = Composite(
        done=Categorical(2, (*shape, 1), dtype=torch.bool),
        terminated=Categorical(2, (*shape, 1), dtype=torch.bool),
        truncated=Categorical(2, (*shape, 1), dtype=torch.bool),
        shape=shape,
    )
    return SimpleNamespace(
        batch_size=batch_size,
        full_observation_spec=Composite(observation=Unbounded((*shape, 8)), shape=shape),
        full_action_spec=Composite(action=Categorical(4, shape), shape=shape),
        full_reward_spec=Composite(reward=Unbounded((*shape, 1)), shape=shape),
        full_done_spec=done,
    )


def lander_rows(n: int, frames: int, repeats: int) -> list[dict]:
    """The lunar landers (``N = n`` simulators) next to ``n`` raw gymnasium landers, same run.

    ``overhead`` compares frames/s with the raw loop (interleaved rounds, best of each);
    ``overhead_in_run`` is the time outside gymnasium's ``reset`` / ``step`` over the time inside
    them, within the env's own rollout (insensitive to the load of a shared machine). The
    ``TorchRL floor`` row is an env with the lander's specs that simulates nothing
    (:func:`_null_env_run`), in the same rounds; its ``floor_overhead`` (its time per frame over
    the raw loop's) is the overhead that no env publishing these keys through TorchRL's
    ``EnvBase`` can go below at this ``N``. The ``minimal`` floor row does the same with
    gymnasium's own interface (one observation tensor, :func:`_minimal_specs`): the least any
    TorchRL env of ``n`` landers adds, whatever keys it publishes."""
    from cil_torchrl.envs import LunarLanderContinuousEnv, LunarLanderEnv

    floor = f"TorchRL floor: a do-nothing EnvBase with LunarLanderEnv's specs N={n}"
    minimal = f"TorchRL floor, minimal: a do-nothing EnvBase with one observation tensor N={n}"
    envs, runs = {}, {}
    for cls in (LunarLanderEnv, LunarLanderContinuousEnv):
        raw = f"LunarLander-v3 raw step + heuristic N={n}{' continuous' if cls.continuous else ''}"
        env = cls(horizon=1000, batch_size=[n], seed=0)
        envs[f"{cls.__name__} N={n}"] = (env, raw)
        runs[raw] = _raw_lander_run(n, cls.continuous, frames)
        runs[f"{cls.__name__} N={n}"] = _expert_run(env, frames)
        if not cls.continuous:
            runs[floor], floor_baseline = _null_env_run(env, frames), raw
            runs[minimal] = _null_env_run(_minimal_specs(env.batch_size), frames)
    best = best_of_rounds(runs, repeats)
    rows = _overhead_rows(envs, runs, best)
    rows += [
        {
            "name": name,
            "frames_per_s": best[name],
            "baseline": floor_baseline,
            "floor_overhead": best[floor_baseline] / best[name],
        }
        for name in (floor, minimal)
    ]
    return rows


def _raw_road_run(task: str, n: int, frames: int) -> Callable[[], int]:
    """``n`` raw highway-env ``task`` simulators (the envs' configuration) stepped in turn with
    IDLE, each reset when highway-env ends its episode."""
    from cil_torchrl.envs._highway_sims import build_simulators

    sims = build_simulators(task, {}, n)
    for i, sim in enumerate(sims):
        sim.reset(seed=i)
    seed = [n]

    def run() -> int:
        for _ in range(max(frames // n, 1)):
            for sim in sims:
                _, _, terminated, _, _ = sim.step(1)
                if terminated:
                    seed[0] += 1
                    sim.reset(seed=seed[0])
        return max(frames // n, 1) * n

    return run


def road_rows(n: int, frames: int, repeats: int) -> list[dict]:
    """MergeEnv and RoundaboutEnv (``N = n`` simulators, the expert acting) next to ``n`` raw
    highway-env simulators of the same task, interleaved in the same run; ``overhead_in_run`` is
    the time outside highway-env's ``reset`` / ``step`` over the time inside them, within the
    env's own rollout (insensitive to the load of a shared machine)."""
    from cil_torchrl.envs import MergeEnv, RoundaboutEnv

    envs, runs = {}, {}
    for cls in (MergeEnv, RoundaboutEnv):
        raw = f"{cls.task} raw step (highway-env, IDLE) N={n}"
        env = cls(batch_size=[n], seed=0)
        envs[f"{cls.__name__} N={n}"] = (env, raw)
        runs[raw] = _raw_road_run(cls.task, n, frames)
        runs[f"{cls.__name__} N={n}"] = _expert_run(env, frames)
    best = best_of_rounds(runs, repeats)
    return _overhead_rows(envs, runs, best)


def mnist_rows(root: str, episodes: int, repeats: int) -> list[dict]:
    """MNISTDigitsEnv: expert episodes per second in one batch (one step each)."""
    from cil_torchrl.envs import MNISTDigitsEnv

    env = MNISTDigitsEnv(root, batch_size=[episodes], seed=0)
    return [
        {"name": f"MNISTDigitsEnv N={episodes}", "frames_per_s": expert_fps(env, episodes, repeats)}
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--highway", action="store_true", help="benchmark the highway envs (highway-env backend)"
    )
    parser.add_argument(
        "--torch",
        action="store_true",
        help="HighwayEnv on the torch backend at --sizes next to the highway-env backend",
    )
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096], help="batch sizes of --torch"
    )
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[1], help="torch thread counts of --torch"
    )
    parser.add_argument(
        "--racetrack", action="store_true", help="benchmark the racetrack env (highway-env)"
    )
    parser.add_argument(
        "--lander", action="store_true", help="benchmark the lunar landers (N=--lander-n, Box2D)"
    )
    parser.add_argument("--lander-n", type=int, default=8)
    parser.add_argument(
        "--roads", action="store_true", help="benchmark merge and roundabout (N=--roads-n)"
    )
    parser.add_argument("--roads-n", type=int, default=8)
    parser.add_argument(
        "--mnist",
        default=None,
        metavar="ROOT",
        help="benchmark MNIST digits with the IDX files in ROOT",
    )
    parser.add_argument("--vehicles", type=int, default=50)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=2)
    add_device_argument(parser, "the --torch rows' simulations (the other rows run on the CPU)")
    args = parser.parse_args()
    device = device_of(parser, args.device)
    others = ("highway", "racetrack", "lander", "roads", "mnist")
    if device.type != "cpu" and any(getattr(args, name) for name in others):
        parser.error(f"--device {args.device} applies to the --torch rows only")
    rows: list[dict] = []
    if args.highway:
        rows += highway_rows(args.vehicles, args.frames, args.repeats)
    if args.torch:
        rows += torch_rows(
            args.vehicles, args.sizes, args.threads, args.frames, args.repeats, device
        )
    if args.racetrack:
        rows += racetrack_rows(max(args.frames, 200), args.repeats)
    if args.lander:
        rows += lander_rows(args.lander_n, max(args.frames, 2000), args.repeats)
    if args.roads:
        rows += road_rows(args.roads_n, args.frames, args.repeats)
    if args.mnist:
        rows += mnist_rows(args.mnist, 20_000, args.repeats)
    if not rows:
        parser.error(
            "choose at least one group of rows (--highway, --torch, --racetrack, --lander, "
            "--roads, --mnist ROOT)"
        )
    record_rows(rows)
    for r in rows:
        extra = (
            f"  overhead {100 * r['overhead']:+.1f}% vs {r['baseline']}" if "overhead" in r else ""
        )
        if "ratio" in r:
            extra = f"  {r['ratio']:8.1f}x {r['baseline']}"
        if "floor_overhead" in r:
            extra = f"  floor {100 * r['floor_overhead']:+.1f}% over {r['baseline']}"
        if "overhead_in_run" in r:
            extra += f" (in-run {100 * r['overhead_in_run']:+.1f}%)"
        print(f"{r['name']:<55} {r['frames_per_s']:8.2f} frames/s{extra}")


if __name__ == "__main__":
    main()
