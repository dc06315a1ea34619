# Sourced by the set-up scripts: creates ./.venv once and installs the package into it.
# Usage: source scripts/_venv.sh EXTRAS   ("test", or "none" for the package alone). The argument
# is required: a sourced script without one would see its caller's arguments instead.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${CIL_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
extras="${1:?usage: source scripts/_venv.sh EXTRAS (test|none)}"
spec="$ROOT"
[ "$extras" != "none" ] && spec="$ROOT[$extras]"
stamp="$VENV/.installed-$(cat "$ROOT/pyproject.toml" "$ROOT/constraints.txt" | sha1sum | cut -c1-12)-${extras}"
if [ ! -f "$stamp" ]; then
    echo "installing cil-torchrl into $VENV (first run: a few minutes; log: $VENV/install.log)" >&2
    if ! { "$VENV/bin/python" -m pip install --upgrade pip &&
           "$VENV/bin/python" -m pip install -c "$ROOT/constraints.txt" -e "$spec"; } > "$VENV/install.log" 2>&1; then
        tail -n 40 "$VENV/install.log" >&2
        echo "installation failed; full log: $VENV/install.log" >&2
        exit 1
    fi
    touch "$stamp"
fi
export PATH="$VENV/bin:$PATH"
export SDL_VIDEODRIVER="${SDL_VIDEODRIVER:-dummy}"
export WANDB_MODE="${WANDB_MODE:-offline}"
export WANDB_SILENT="${WANDB_SILENT:-true}"
export RL_WARNINGS="${RL_WARNINGS:-0}"
export RL_LOGGING_LEVEL="${RL_LOGGING_LEVEL:-WARNING}"
