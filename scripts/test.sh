#!/usr/bin/env bash
# Runs the test suite in ./.venv (created and filled on first use).
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow`.
set -euo pipefail
source "$(dirname "$0")/_venv.sh" test
cd "$ROOT"
exec python -m pytest -n 2 "$@"
