"""Adam implementations for BC fitting: for-loop, ``foreach`` and ``fused``, same run.

:func:`cil_torchrl.policies.fit_bc` uses ``torch.optim.Adam`` with its defaults (on the CPU the
for-loop implementation; on CUDA torch picks ``foreach`` itself). This benchmark fits the same
BC actor (:func:`~cil_torchrl.policies.make_bc_actor`, :class:`BehaviourCloningLoss`) on the
same random expert steps with each implementation, rounds interleaved (best of ``--rounds``),
and reports the time of the optimiser steps, the time of the whole epochs, and whether the final
parameters equal the for-loop ones bit for bit (which decides whether an implementation could
replace the default without changing any result).

Usage::

    python benchmarks/bench_fit.py [--steps 20000] [--batch-size 256] [--epochs 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from _common import REPO, RESULTS, add_device_argument, device_of

IMPLEMENTATIONS = {
    "for-loop": {"foreach": False},
    "foreach": {"foreach": True},
    "fused": {"fused": True},
}


def _data(steps: int, features: int, actions: int, device: torch.device):
    from tensordict import TensorDict

    gen = torch.Generator().manual_seed(0)
    x = torch.randint(0, actions, (steps,), generator=gen)
    noise = torch.randn(steps, features, generator=gen)
    obs = noise + torch.nn.functional.one_hot(x, actions).float().repeat(1, features // actions)
    return TensorDict(
        {
            "observation": obs,
            "observation_mask": torch.ones(steps, features, dtype=torch.bool),
            "step_count": torch.zeros(steps, 1, dtype=torch.int64),
            "action": x,
        },
        [steps],
    ).to(device)


def fit(data, options: dict, epochs: int, batch_size: int, features: int, actions: int):
    """``epochs`` of minibatch Adam on ``data``: (parameters, optimiser seconds, total seconds)."""
    from cil_torchrl.policies import make_bc_actor
    from cil_torchrl.policies.losses import BehaviourCloningLoss
    from cil_torchrl.variables import Variable

    torch.manual_seed(0)
    actor = make_bc_actor(
        features, Variable("X", "discrete", observed=True, n=actions), horizon=1
    ).to(data.device)
    loss_module = BehaviourCloningLoss(actor)
    optimiser = torch.optim.Adam(loss_module.parameters(), lr=1e-3, **options)
    gen = torch.Generator().manual_seed(0)
    opt_s, start = 0.0, time.perf_counter()
    for _ in range(epochs):
        for idx in torch.randperm(data.batch_size[0], generator=gen).split(batch_size):
            loss = loss_module(data[idx.to(data.device)])["loss_bc"]
            optimiser.zero_grad()
            loss.backward()
            t = time.perf_counter()
            optimiser.step()
            opt_s += time.perf_counter() - t
    return (
        [p.detach().clone() for p in loss_module.parameters()],
        opt_s,
        time.perf_counter() - start,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="expert steps")
    parser.add_argument("--features", type=int, default=40)
    parser.add_argument("--actions", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    add_device_argument(parser, "the data and the actor")
    parser.add_argument("--out", type=Path, default=RESULTS / "bench_fit.json")
    args = parser.parse_args()
    device = device_of(parser, args.device)
    torch.set_num_threads(args.threads)
    data = _data(args.steps, args.features, args.actions, device)
    best = {name: [float("inf"), float("inf")] for name in IMPLEMENTATIONS}
    params = {}
    for _ in range(args.rounds):
        for name, options in IMPLEMENTATIONS.items():
            p, opt_s, total_s = fit(
                data, options, args.epochs, args.batch_size, args.features, args.actions
            )
            params[name] = p
            best[name] = [min(best[name][0], opt_s), min(best[name][1], total_s)]
    reference = params["for-loop"]
    rows = {}
    for name in IMPLEMENTATIONS:
        same = all(torch.equal(a, b) for a, b in zip(reference, params[name], strict=True))
        diff = max(float((a - b).abs().max()) for a, b in zip(reference, params[name], strict=True))
        rows[name] = {
            "optimiser_s": best[name][0],
            "total_s": best[name][1],
            "optimiser_speedup_vs_for_loop": best["for-loop"][0] / best[name][0],
            "total_speedup_vs_for_loop": best["for-loop"][1] / best[name][1],
            "bit_identical_to_for_loop": same,
            "max_parameter_difference": diff,
        }
        print(
            f"{name:9s} optimiser {best[name][0]:.3f} s, total {best[name][1]:.3f} s "
            f"({rows[name]['total_speedup_vs_for_loop']:.2f}x), bit-identical {same} "
            f"(max difference {diff:.2e})"
        )
    record = {
        # relative to the repository, like run.json's command: a reader's machine has no /work
        "settings": vars(args) | {"out": os.path.relpath(args.out, REPO), "device": str(device)},
        "rows": rows,
        "load_average_at_end": os.getloadavg(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
