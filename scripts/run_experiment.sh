#!/usr/bin/env bash
# The main job: a small causal-vs-naive experiment on sequential highway (vectorised torch
# traffic backend), in ./.venv (created and filled on first use). Finishes in a few minutes on
# 2 CPU cores and prints the comparison table; outputs go to outputs/quickstart/.
# Extra arguments go to `cil-torchrl experiment`, e.g. `bash scripts/run_experiment.sh --seeds 8`.
set -euo pipefail
source "$(dirname "$0")/_venv.sh" none
cd "$ROOT"
exec cil-torchrl experiment highway \
    --horizon 10 --episodes 256 --eval-episodes 256 --seeds 5 \
    --num-envs 256 --epochs 60 --out outputs/quickstart "$@"
