"""Shared fixtures: the real autopilots, one of each per test session (see ``real_sitl``)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import real_sitl

# Home of the shipped missions (case1, case2, ...): the SITLs start there.
MISSION_HOME = (-35.363261, 149.165230, 584.0)


@pytest.fixture(scope="session")
def arducopter_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[real_sitl.RealSitl]:
    """A real ArduCopter SITL at the missions' home, speed-up 1 (tests that need it faster
    start their own). Skipped with a reason when it is not installed."""
    why = real_sitl.missing_reason("arducopter")
    if why:
        pytest.skip(why)
    sitl = real_sitl.start_arducopter(tmp_path_factory.mktemp("arducopter"), home=MISSION_HOME)
    try:
        yield sitl
    finally:
        sitl.stop()


@pytest.fixture(scope="session")
def px4_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[real_sitl.RealSitl]:
    """A real PX4 SITL (SIH quadrotor) at the missions' home. Skipped with a reason when it
    is not installed."""
    why = real_sitl.missing_reason("px4")
    if why:
        pytest.skip(why)
    sitl = real_sitl.start_px4(tmp_path_factory.mktemp("px4"), home=MISSION_HOME)
    try:
        yield sitl
    finally:
        sitl.stop()


# ---- running in parallel (pytest-xdist, `make test` runs three workers) ---------------------------

REAL_SITL_GROUP = "real_sitl"
_REAL_MARKERS = ("ardupilot_sitl", "px4_sitl")


def _uses_real_sitl(item: pytest.Item) -> bool:
    """A test that flies a real SITL, or sits in a module that starts one (a module importing
    one of the ``tests/real_*.py`` helpers: their fixed instances and ports, PX4's ground link
    to UDP 14550, and the session fixtures above are not to be shared between two processes)."""
    if any(item.get_closest_marker(m) for m in _REAL_MARKERS):
        return True
    module = getattr(item, "module", None)
    return any(getattr(v, "__name__", "").startswith("real_") and type(v) is type(pytest)
               for v in vars(module).values()) if module is not None else False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put every real-SITL test in one xdist group, so that with ``-n 2 --dist loadgroup`` they
    run one after another in one worker while the other worker takes the rest of the suite.
    They are also moved to the front (a stable sort, the same on every worker), so the longest
    unit of work starts first instead of last."""
    for item in items:
        if _uses_real_sitl(item):
            item.add_marker(pytest.mark.xdist_group(REAL_SITL_GROUP))
    items.sort(key=lambda item: item.get_closest_marker("xdist_group") is None)
