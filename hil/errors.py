"""The program's errors, one hierarchy: what the CLI turns into one line and an exit code.

    HilError                   base of everything below
    ├── ConfigError            a config or scenario file: `FILE: KEY: REASON`, exit 2
    ├── OptionError            a command-line option: `--OPTION: REASON`, exit 2
    ├── RealtimeError          real time asked for and not permitted here (what is missing), exit 2
    └── RunError               a run that cannot go on: one line of why, exit 1
    DriverError (hil.drivers)  a DBC layout (LayoutError) or a bus load (BusLoadError): `FILE: KEY: REASON`, exit 2

The drivers stand alone (they import nothing of hil), so their errors have their own base;
`INPUT_ERRORS` names every class that means "bad input".
"""

from __future__ import annotations

from pathlib import Path

from hil.drivers.errors import BusLoadError, DriverError, LayoutError


class HilError(Exception):
    """Base of the program's own errors."""


class ConfigError(HilError):
    """A configuration or scenario that cannot be used: `file: key: reason`."""

    def __init__(self, file: str | Path, key: str, reason: str):
        self.file, self.key, self.reason = str(file), key, reason
        super().__init__(f"{file}: {key}: {reason}")


class OptionError(HilError):
    """A command-line option that cannot be used: `--option: reason`."""

    def __init__(self, option: str, reason: str):
        self.option, self.reason = option, reason
        super().__init__(f"{option}: {reason}")


class RealtimeError(HilError):
    """Real-time scheduling asked for and refused: the one line says what is missing and the fix."""


class RunError(HilError):
    """A run that cannot start or go on, with the one-line reason."""


INPUT_ERRORS: tuple[type[Exception], ...] = (ConfigError, OptionError, DriverError, RealtimeError)

__all__ = ["INPUT_ERRORS", "BusLoadError", "ConfigError", "DriverError", "HilError", "LayoutError", "OptionError",
           "RealtimeError", "RunError"]
