"""The drivers' errors: a frame layout (DBC) that cannot be used, a bus that cannot carry it.

Both carry `file`, `key` and `reason`, so that a caller prints the one line `FILE: KEY: REASON`;
hil.errors puts them into the program's one hierarchy.
"""

from __future__ import annotations

from pathlib import Path


class DriverError(Exception):
    """Base of the drivers' errors: `file: key: reason`."""

    def __init__(self, file: str | Path, key: str, reason: str):
        self.file, self.key, self.reason = str(file), key, reason
        super().__init__(f"{file}: {key}: {reason}")


class LayoutError(DriverError):
    """A DBC that is missing, unreadable, or does not give the messages and signals the channels need."""


class BusLoadError(DriverError):
    """A channel asked to carry more than its bitrate allows at the loop rate."""
