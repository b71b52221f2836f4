"""cdpr-hil: a hardware-in-the-loop supervisor for cable robots (human-cable collision safety over CAN)."""

from importlib import metadata

try:
    __version__ = metadata.version("cdpr-hil")
except metadata.PackageNotFoundError:      # a checkout that was never installed
    __version__ = "0+unknown"
