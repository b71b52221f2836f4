import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))   # tools/ (the exact tension solver, benchmarks)

from hil.config import DEFAULT_CONFIG, load_config  # noqa: E402
from hil.runtime.model import build_robot  # noqa: E402
from hil.runtime.trajectory import QuinticTrajectory  # noqa: E402


@pytest.fixture(scope="session")
def cfg():
    return load_config(DEFAULT_CONFIG)


@pytest.fixture(scope="session")
def robot(cfg):
    return build_robot(cfg)


@pytest.fixture(scope="session")
def trajectory(cfg):
    return QuinticTrajectory.from_config(cfg.trajectory)
