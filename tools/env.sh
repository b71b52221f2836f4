#!/usr/bin/env bash
# Create or reuse the project's environment (.venv) and install the project into it.
# Sourced by tools/demo and tools/test; re-installs only when pyproject.toml changed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="$("$ROOT/tools/python.sh")"                # the interpreter .venv is made from (an existing .venv is kept)
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
fi
STAMP="$VENV/.cdpr-hil-installed"
HASH="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$HASH" ]; then
  "$VENV/bin/python" -m pip install --quiet -e "$ROOT[dev]"
  "$VENV/bin/rerun" analytics disable >/dev/null 2>&1 || true   # no usage data leaves this machine
  echo "$HASH" > "$STAMP"
fi
export PATH="$VENV/bin:$PATH"
# The project's own bytecode, written once: where PYTHONDONTWRITEBYTECODE is set (this build machine), every process
# would compile the project's modules from source again, 0.6-0.8 s of each `hil run`'s start-up. compileall skips
# what is up to date, and Python reads .pyc files whatever that variable says.
"$VENV/bin/python" -m compileall -q -j 0 "$ROOT/hil" "$ROOT/drivers" "$ROOT/safety" "$ROOT/config" >/dev/null ||
  echo "note: the project's bytecode was not all written (compileall failed): processes start slower" >&2
