#!/usr/bin/env bash
# Create or reuse the project's environment (.venv) and install the project into it.
# Sourced by tools/demo and tools/test; re-installs only when pyproject.toml changed.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
# The interpreter the environment is made from: $PYTHON if set; otherwise the distribution's /usr/bin/python3 when it
# is 3.11 or newer and can make a venv, else python3 on PATH. Debian's and Ubuntu's CPython are built with PGO and LTO
# and link libpython statically; a default pyenv build (this machine's python3 on PATH) is neither, and the loop's
# lock-step tick ran 1.2x faster on the former (docs/performance.md). An existing .venv is kept as it is.
usable() { "$1" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1; }
if [ -n "${PYTHON:-}" ]; then
  PY="$PYTHON"
elif [ -x /usr/bin/python3 ] && usable /usr/bin/python3; then
  PY=/usr/bin/python3
else
  PY=python3
fi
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
