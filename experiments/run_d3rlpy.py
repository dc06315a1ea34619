"""d3rlpy's DiscreteBC on the Minari exports against the library's own BC: the causal - naive gap
of each, paired over training seeds, with 95 % t intervals.

Each seed collects expert episodes of the confounded highway (benchmark regime, ``H = 10``),
exports each view to Minari, trains d3rlpy's ``DiscreteBC`` (``beta = 0``) on the export and the
library's BC on the same data, and evaluates both by sampling their policies on 256 episodes
(``tests/interop/test_d3rlpy.py::returns``, whose single-seed ordering is the suite's test).
Writes ``experiments/results/d3rlpy.json``.

    python experiments/run_d3rlpy.py --seeds 5
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy import stats

REPO = Path(__file__).resolve().parent.parent
#: outside the tracked tree; the record docs/interop.md cites is experiments/results/d3rlpy.json
OUT = REPO / "outputs" / "experiments" / "d3rlpy.json"

__all__ = ["interval", "main"]


def interval(gaps: list[float]) -> dict[str, float]:
    """Mean and 95 % t interval of paired gaps."""
    mean = float(np.mean(gaps))
    half = float(stats.t.ppf(0.975, len(gaps) - 1) * stats.sem(gaps))
    return {"mean": round(mean, 2), "low": round(mean - half, 2), "high": round(mean + half, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    sys.path.insert(0, str(REPO))
    os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp(prefix="cil-d3rlpy-")
    import torch

    from tests.interop.test_d3rlpy import KWARGS, returns

    torch.set_num_threads(1)
    rows = []
    for seed in range(args.seeds):
        d3, library = returns(seed)
        rows.append({"seed": seed, "d3rlpy": d3, "library": library})
        print(rows[-1], flush=True)
    out = {
        "command": "python experiments/run_d3rlpy.py --seeds " + str(args.seeds),
        "env": "highway",
        "env_kwargs": KWARGS,
        "seeds": rows,
        "gap": {
            who: interval([r[who]["causal"] - r[who]["naive"] for r in rows])
            for who in ("d3rlpy", "library")
        },
    }
    print(out["gap"])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
