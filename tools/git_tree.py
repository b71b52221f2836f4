"""A commit's files from git, for the benchmarks that run it beside this checkout (bench_pair, bench_frames)."""

from __future__ import annotations

import subprocess
import tarfile
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def unpack(rev: str, into: Path, *paths: str) -> Path:
    """REV's tree (or only `paths` of it) from `git archive`, unpacked into `into`; `into`. CalledProcessError for a
    revision git does not know. Tar's "data" filter where this Python has it (3.11.4+): the archive is git's own."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *paths], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(tar)) as t:
        if hasattr(tarfile, "data_filter"):
            t.extractall(into, filter="data")
        else:
            t.extractall(into)        # git's archive of this repository
    return into
