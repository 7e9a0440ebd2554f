"""Missions on the real ArduCopter SITL: upload/download/clear of every shipped mission with fence and
rally, RTL checked with the vehicle's RTL_ALT, Ctrl-C mid-upload, and an AUTO flight of case 2.

Skipped with a reason without MBPF_SITL_TOOLS. One SITL for the module, at speed-up 5 (the flight
needs it; the protocol tests do not mind), on its own instance so that it never meets the
session's ``arducopter_sitl`` (instance 0).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import real_mission_cases as cases
import real_sitl
from conftest import MISSION_HOME

pytestmark = pytest.mark.ardupilot_sitl

INSTANCE = 4  # tcp 127.0.0.1:5800
SPEEDUP = 5.0


@pytest.fixture(scope="module")
def arducopter_fast(tmp_path_factory) -> Iterator[real_sitl.RealSitl]:
    why = real_sitl.missing_reason("arducopter")
    if why:
        pytest.skip(why)
    sitl = real_sitl.start_arducopter(tmp_path_factory.mktemp("arducopter-fast"), home=MISSION_HOME,
                                      speedup=SPEEDUP, instance=INSTANCE)
    try:
        yield sitl
    finally:
        sitl.stop()


def test_every_shipped_mission_uploads_verifies_downloads_and_clears(arducopter_fast, tmp_path):
    cases.upload_download_clear_shipped(arducopter_fast.connect, "ardupilot", tmp_path)


def test_rtl_uses_the_vehicles_rtl_alt_and_the_fence_switch_is_reported(arducopter_fast, tmp_path):
    cases.rtl_with_the_vehicles_altitude(arducopter_fast.connect, "ardupilot", tmp_path)


@pytest.mark.parametrize("after_s", [1.2, 1.8])  # mid-upload; about when it ends or after it
def test_ctrl_c_mid_upload_reports_what_a_download_shows(arducopter_fast, tmp_path, after_s):
    cases.ctrl_c_mid_upload(arducopter_fast.connect, "ardupilot", tmp_path, n=600, after_s=after_s)  # this ArduCopter build says "Only 650 items are supported"


def test_auto_flight_of_case2_keeps_half_the_clearance(arducopter_fast, tmp_path):
    """And a clear on the second link while the mission flies is refused and said (the vehicle still holds it)."""
    assert arducopter_fast.api_connect is not None
    cases.auto_flight_keeps_half_the_clearance(arducopter_fast.connect, "ardupilot", tmp_path, timeout_s=120.0,
                                               clear_from=arducopter_fast.api_connect)
