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
