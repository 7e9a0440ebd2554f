"""Missions on the real PX4 SITL (SIH quadrotor): upload/download/clear of every shipped mission as a
PX4 mission with fence and rally, RTL checked with the vehicle's RTL_RETURN_ALT, Ctrl-C mid-upload,
and a MISSION-mode flight of case 2. Skipped with a reason without MBPF_SITL_TOOLS. PX4's SIH has
no speed-up: the flight runs in real time (about a minute)."""

from __future__ import annotations

import pytest
import real_mission_cases as cases

pytestmark = pytest.mark.px4_sitl


def test_every_shipped_mission_uploads_verifies_downloads_and_clears(px4_sitl, tmp_path):
    cases.upload_download_clear_shipped(px4_sitl.connect, "px4", tmp_path)


def test_rtl_uses_the_vehicles_rtl_return_alt(px4_sitl, tmp_path):
    cases.rtl_with_the_vehicles_altitude(px4_sitl.connect, "px4", tmp_path)


@pytest.mark.parametrize("after_s", [1.2, 1.8])  # mid-upload; about when it ends or after it
def test_ctrl_c_mid_upload_reports_what_a_download_shows(px4_sitl, tmp_path, after_s):
    cases.ctrl_c_mid_upload(px4_sitl.connect, "px4", tmp_path, n=500, after_s=after_s)


def test_mission_flight_of_case2_keeps_half_the_clearance(px4_sitl, tmp_path):
    cases.auto_flight_keeps_half_the_clearance(px4_sitl.connect, "px4", tmp_path, timeout_s=150.0)
