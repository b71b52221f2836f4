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


def pytest_addoption(parser):
    parser.addini("marker_budgets", "seconds of test time each marker may take, summed over the workers "
                  "('slow: 900'; 'unmarked' for the tests with neither marker)", type="linelist", default=[])


def pytest_collection_modifyitems(config, items):
    """The long runs (marker slow) first, each group in collection order: on two workers the suite then ends on short
    tests, not with one worker idle while the other finishes a minute-long run (tools/test's --dist worksteal
    shares out the rest)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


_SPENT: dict[str, list[tuple[float, str]]] = {}


def marker_group(keywords) -> str:
    """The budget a test's time counts against: realtime, else slow, else unmarked."""
    return "realtime" if "realtime" in keywords else "slow" if "slow" in keywords else "unmarked"


def pytest_runtest_logreport(report):
    """Each test's time (setup, call and teardown), by marker group; on the controller under xdist."""
    if report.when in ("setup", "call", "teardown"):
        _SPENT.setdefault(marker_group(report.keywords), []).append((report.duration, report.nodeid))


def budget_lines(spent: dict[str, list[tuple[float, str]]], budgets: dict[str, float]) -> list[str]:
    """What each marker group that ran took ({group: [(seconds, nodeid), ...]}) against its budget (s), and the
    three slowest tests of a group over it."""
    lines = []
    for group in sorted(spent):
        times = spent[group]
        total, budget = sum(t for t, _ in times), budgets.get(group)
        said = f"  {group:<9} {total:7.0f} s" + (f" of {budget:.0f} s" if budget is not None else " (no budget)")
        if budget is not None and total > budget:
            per_test: dict[str, float] = {}
            for t, node in times:
                per_test[node] = per_test.get(node, 0.0) + t
            slowest = sorted(per_test.items(), key=lambda kv: -kv[1])[:3]
            said += f": OVER by {total - budget:.0f} s; slowest " + ", ".join(f"{n} {t:.0f} s" for n, t in slowest)
        lines.append(said)
    return lines


def pytest_terminal_summary(terminalreporter, config):
    """Test time by marker against pyproject's marker_budgets: printed, never failed on (a busy host is slow)."""
    budgets = {}
    for line in config.getini("marker_budgets"):
        name, _, seconds = line.partition(":")
        budgets[name.strip()] = float(seconds)
    if _SPENT:
        terminalreporter.write_line("test time by marker, summed over the workers (pyproject's marker_budgets):")
        for line in budget_lines(_SPENT, budgets):
            terminalreporter.write_line(line)


@pytest.fixture(scope="session")
def cfg():
    return load_config(DEFAULT_CONFIG)


@pytest.fixture(scope="session")
def robot(cfg):
    return build_robot(cfg)


@pytest.fixture(scope="session")
def trajectory(cfg):
    return QuinticTrajectory.from_config(cfg.trajectory)
