import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))   # tools/ (the exact tension solver, benchmarks)

from hil.config import DEFAULT_CONFIG, load_config  # noqa: E402
from hil.runtime.model import build_robot  # noqa: E402
from hil.runtime.trajectory import QuinticTrajectory  # noqa: E402

STEAL_LIMIT = 0.10          # of the CPU time this VM asks for, taken by its host: over this, 1 kHz is not held


def stolen_share(seconds: float = 1.0) -> float | None:
    """The share of the CPU time this VM used and asked for that its host took (the steal column of /proc/stat)
    while this process spins for `seconds`; None where /proc/stat has no steal column (not Linux, an old kernel)."""
    import time

    def busy_and_steal() -> tuple[int, int] | None:
        try:
            fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
        except (OSError, ValueError):
            return None
        if len(fields) < 8:
            return None
        user, nice, system, _idle, _iowait, irq, softirq, steal = fields[:8]
        return user + nice + system + irq + softirq + steal, steal

    before = busy_and_steal()
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass
    after = busy_and_steal()
    if before is None or after is None or after[0] == before[0]:
        return None
    return (after[1] - before[1]) / (after[0] - before[0])


_STEAL: list[float | None] = []


@pytest.fixture(autouse=True)
def _a_host_that_gives_real_time(request):
    """A test marked realtime is skipped, with the figure, when the host takes over STEAL_LIMIT of the CPU this VM
    asks for (measured once a session): its figures would be the host's, not the code's."""
    if request.node.get_closest_marker("realtime") is None:
        return
    if not _STEAL:
        _STEAL.append(stolen_share())
    share = _STEAL[0]
    if share is not None and share > STEAL_LIMIT:
        pytest.skip(f"the host takes {100 * share:.0f} % of this VM's CPU now (steal over {100 * STEAL_LIMIT:.0f} %): "
                    "a real-time test cannot tell the code from the host")


@pytest.fixture(scope="session")
def cfg():
    return load_config(DEFAULT_CONFIG)


@pytest.fixture(scope="session")
def robot(cfg):
    return build_robot(cfg)


@pytest.fixture(scope="session")
def trajectory(cfg):
    return QuinticTrajectory.from_config(cfg.trajectory)
