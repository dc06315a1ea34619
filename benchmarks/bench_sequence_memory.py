"""Memory of offline BC fitting against the horizon: full-history MLP vs sequence imitator.

The same number of expert steps (``--steps``, split into ``steps / T`` episodes of highway's
variables, random values) is fitted for one epoch at each horizon ``T``, by

- the **MLP** on the exact full-history view
  (:class:`~cil_torchrl.transforms.AdjustmentSetTransform` with the naive "all observed" sets):
  :func:`~cil_torchrl.transforms.learner_steps` materialises ``[N, F]`` with ``F`` growing linearly
  in ``T``;
- the **GRU** and the **causal transformer** on the step view of the same sets
  (:class:`~cil_torchrl.transforms.StepSlotTransform`,
  :func:`~cil_torchrl.transforms.learner_episodes`): ``[E, T, F_step]``, ``F_step`` fixed, in
  minibatches of ``max(1, 1600 // T)`` whole episodes (about 1600 steps whatever ``T``; the
  transformer's attention adds ``[B, heads, T, T]`` per layer, i.e. ``1600 T`` scores).

Each (imitator, T) runs in a fresh process. After the raw episodes are built the peak resident
set is reset (``/proc/self/clear_refs``, Linux) and the peak of *view + one epoch of fitting*
above the resident set at that moment is read from ``VmHWM``: the extra memory offline fitting
needs, the raw episodes (identical for both) excluded. With ``--device cuda`` the episodes and
the imitators live on the GPU and the extra peak is the CUDA allocator's
(``torch.cuda.max_memory_allocated`` above its value before the view). Writes
``benchmarks/results/sequence_memory.json`` and prints a table. Run:
``python benchmarks/bench_sequence_memory.py [--steps 10000] [--horizons 25,50,100,200]
[--device cpu]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from _common import add_device_argument, device_of

from cil_torchrl.policies import IMITATORS

RESULTS = Path(__file__).resolve().parent / "results" / "sequence_memory.json"
STEPS_PER_BATCH = 1600


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def measure(imitator: str, horizon: int, steps: int, device: str = "cpu") -> dict:
    """One measurement, in this process: the extra peak memory of view + one fitting epoch."""
    import gc

    import torch
    from tensordict import TensorDict

    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.policies import fit_bc, fit_sequence_bc, make_bc_actor, make_sequence_actor
    from cil_torchrl.transforms import (
        AdjustmentSetTransform,
        StepSlotTransform,
        learner_episodes,
        learner_steps,
    )

    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = HighwayEnv(horizon=horizon, batch_size=[1], seed=0, backend="torch")
    view = AdjustmentSetTransform.naive(env)
    n = steps // horizon
    data = {}
    for var in (*env.variables, env.action):
        if var.kind == "discrete":
            value = torch.randint(0, var.n, (n, horizon, *var.shape))
        elif var.low is not None and var.high is not None:
            value = torch.rand(n, horizon, *var.shape) * (var.high - var.low) + var.low
        else:
            value = torch.randn(n, horizon, *var.shape)
        data[
            "action" if var is env.action else ("observed" if var.observed else "latent", var.name)
        ] = value
    data["step_count"] = torch.arange(horizon).expand(n, horizon).unsqueeze(-1).clone()
    data[("collector", "mask")] = torch.ones(n, horizon, dtype=torch.bool)
    episodes = TensorDict(data, [n, horizon]).to(device)
    cuda = episodes.device.type == "cuda"
    raw_mb = sum(t.numel() * t.element_size() for t in episodes.values(True, True)) / 2**20
    gc.collect()
    Path("/proc/self/clear_refs").write_text("5")  # reset the peak resident set (VmHWM)
    before = _status_kb("VmRSS")
    if cuda:
        torch.cuda.reset_peak_memory_stats(episodes.device)
        before = torch.cuda.memory_allocated(episodes.device) / 1024
    if imitator == "mlp":
        inputs = learner_steps(view, episodes)
        size = view.observation_size
        actor = make_bc_actor(size, env.action, horizon, hidden=(128, 128)).to(device)
        fit_bc(actor, inputs, epochs=1, batch_size=256, val_fraction=0.0, progress=False)
    else:
        step_view = StepSlotTransform.from_view(view)
        inputs = learner_episodes(step_view, episodes)
        size = step_view.observation_size
        actor = make_sequence_actor(
            size, env.action, horizon, cell=imitator, recurrent_size=128, hidden=(128,)
        ).to(device)
        fit_sequence_bc(
            actor,
            inputs,
            epochs=1,
            batch_size=max(1, STEPS_PER_BATCH // horizon),
            val_fraction=0.0,
            progress=False,
        )
    peak = torch.cuda.max_memory_allocated(episodes.device) / 1024 if cuda else _status_kb("VmHWM")
    return {
        "imitator": imitator,
        "horizon": horizon,
        "steps": n * horizon,
        "episodes": n,
        "features": size,
        "device": str(episodes.device),
        "raw_episodes_mb": raw_mb,
        "extra_peak_mb": (peak - before) / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000, help="expert steps at every horizon")
    parser.add_argument("--horizons", default="25,50,100,200", help="comma list of horizons")
    parser.add_argument("--one", nargs=2, metavar=("IMITATOR", "T"), help=argparse.SUPPRESS)
    add_device_argument(parser, "the episodes and the imitators")
    args = parser.parse_args()
    device_of(parser, args.device)
    if args.one:
        print(json.dumps(measure(args.one[0], int(args.one[1]), args.steps, args.device)))
        return
    rows = []
    for horizon in (int(h) for h in args.horizons.split(",")):
        for imitator in IMITATORS:
            cmd = [
                sys.executable,
                __file__,
                "--steps",
                str(args.steps),
                "--device",
                args.device,
                "--one",
                imitator,
                str(horizon),
            ]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            r = rows[-1]
            print(
                f"T={horizon:4d} {imitator:4s} F={r['features']:6d} extra peak "
                f"{r['extra_peak_mb']:8.1f} MB",
                flush=True,
            )
    by = {(r["imitator"], r["horizon"]): r for r in rows}
    horizons = sorted({r["horizon"] for r in rows})
    for h in horizons:
        for im in IMITATORS[1:]:
            by[(im, h)]["ratio_to_mlp"] = (
                by[(im, h)]["extra_peak_mb"] / by[("mlp", h)]["extra_peak_mb"]
            )
    growth = {
        im: by[(im, horizons[-1])]["extra_peak_mb"] / by[(im, horizons[0])]["extra_peak_mb"]
        for im in IMITATORS
    }
    record = {
        "command": "python " + " ".join(["benchmarks/bench_sequence_memory.py", *sys.argv[1:]]),
        "steps": args.steps,
        "rows": rows,
        f"growth_T{horizons[0]}_to_T{horizons[-1]}": growth,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(record, indent=2) + "\n")
    print(f"\n{'T':>5} " + " ".join(f"{im + ' MB':>15}" for im in IMITATORS))
    for h in horizons:
        print(f"{h:5d} " + " ".join(f"{by[(im, h)]['extra_peak_mb']:15.1f}" for im in IMITATORS))
    print(
        f"growth from T={horizons[0]} to T={horizons[-1]}: "
        + ", ".join(f"{im} x{growth[im]:.2f}" for im in IMITATORS)
    )
    print(f"written {RESULTS}")


if __name__ == "__main__":
    main()
