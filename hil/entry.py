"""The `hil` console script: the operator's reset signal made harmless first, then the command line (hil.cli).

SIGUSR1 is the operator's reset during a run; arriving while the program is still starting (importing,
building), it is ignored with a line instead of killing the process. hil.run installs the run's own
handlers once it starts.
"""

from __future__ import annotations

import signal
import sys


def reset_before_the_loop(_signum: int | None = None, _frame: object = None) -> None:
    """SIGUSR1's handler while no loop runs: one line on stderr, nothing else."""
    print("SIGUSR1 while no loop runs: ignored (the reset is for a protective stop or a fault during a run)",
          file=sys.stderr, flush=True)


def main() -> int:
    signal.signal(signal.SIGUSR1, reset_before_the_loop)
    from hil.cli import main as cli_main  # the heavy imports, after the handler

    return cli_main()


if __name__ == "__main__":
    sys.exit(main())
