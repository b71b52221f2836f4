#!/usr/bin/env bash
# Print the interpreter the project's environment (.venv) is made from: $PYTHON if set; otherwise the distribution's
# /usr/bin/python3 when it is 3.11 or newer and can make a venv; else python3 on PATH. Debian's and Ubuntu's CPython
# are built with PGO and LTO and link libpython statically; a default pyenv build (this machine's python3 on PATH) is
# neither, and the lock-step loop ran 1.17 times as fast on the former (docs/performance.md, "2026-12-23 evening: the
# interpreter").
set -euo pipefail
SYSTEM="${CDPR_HIL_SYSTEM_PYTHON:-/usr/bin/python3}"      # the distribution's (a test points it elsewhere)
usable() { "$1" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1; }
if [ -n "${PYTHON:-}" ]; then
  echo "$PYTHON"
elif [ -x "$SYSTEM" ] && usable "$SYSTEM"; then
  echo "$SYSTEM"
else
  echo python3
fi
