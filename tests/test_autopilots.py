"""The client-side autopilot profiles: one place for every ArduPilot/PX4 difference.

The numbers are checked against pymavlink's own tables (an independent
source), the packing against the simulated vehicle's, and the source tree
against any comparison of autopilot names outside the profile module.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mbpf_uav.autopilots import ARDUPILOT, GENERIC, KNOWN, PX4, profile_for
from mbpf_uav.items import MissionItemInt, MissionType

ROOT = Path(__file__).resolve().parents[1]
PROFILE_MODULES = {"mbpf_uav/autopilots.py"}
_NAME_COMPARED = re.compile(r"""(==|!=)\s*["'](ardupilot|px4)["']|["'](ardupilot|px4)["']\s*(==|!=)"""
                            r"""|in\s*\((None,\s*)?["']ardupilot["'],\s*["']px4["']\)""")


def test_no_module_compares_autopilot_names_outside_the_profile():
    offenders = []
    for path in sorted((ROOT / "mbpf_uav").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel in PROFILE_MODULES:
            continue
        for n, line in enumerate(path.read_text().splitlines(), start=1):
            if _NAME_COMPARED.search(line):
                offenders.append(f"{rel}:{n}: {line.strip()}")
    assert offenders == [], "\n".join(offenders)


def test_the_name_pattern_sees_a_comparison():  # guard: the scan above can fail
    for line in ('if autopilot == "ardupilot":', "x = a != 'px4'", 'if k in ("ardupilot", "px4"):'):
        assert _NAME_COMPARED.search(line), line
    assert not _NAME_COMPARED.search('name="ardupilot",')


def test_arducopter_modes_are_pymavlinks():
    from mbpf_uav.mavlink.link import mavutil  # MAVLINK20 set before pymavlink loads

    for name, numbers in ARDUPILOT.modes.items():
        assert mavutil.mode_mapping_acm[ARDUPILOT.custom_mode(name)] == name
        assert numbers == (ARDUPILOT.custom_mode(name),)


def test_px4_modes_are_pymavlinks_main_and_sub():
    from mbpf_uav.mavlink.link import mavutil  # MAVLINK20 set before pymavlink loads

    for name, numbers in PX4.modes.items():
        assert mavutil.px4_map[name][1:] == numbers, name
        main, sub = numbers
        assert PX4.custom_mode(name) == (main << 16) | (sub << 24)
        assert PX4.mode_name(PX4.custom_mode(name)) == name


def test_px4_packing_is_the_simulated_vehicles():
    modes = pytest.importorskip("sitl_fixtures.modes")
    for name in PX4.modes:
        assert modes.PX4_MODES[PX4.custom_mode(name)].name == name
    for name in ARDUPILOT.modes:
        assert modes.ARDUPILOT_MODES[ARDUPILOT.custom_mode(name)].name == name


def test_every_known_autopilot_flies_and_starts_missions():
    assert KNOWN == ("ardupilot", "px4")
    for name in KNOWN:
        prof = profile_for(name)
        assert prof.mission_mode in prof.modes and prof.offboard_mode in prof.modes
        assert prof.mission_start in ("command", "mode") and prof.hold in ("position_target", "hold_mode")
        assert prof.offboard_start in ("takeoff_first", "stream_first")
        assert prof.max_items and prof.rtl_alt_param and prof.default_rtl_alt_m
    assert profile_for("generic") is profile_for(None) is profile_for("betaflight") is GENERIC
    assert not GENERIC.known and GENERIC.offboard_mode is None and GENERIC.mission_mode is None


def test_the_operators_items_leave_out_ardupilots_home_only():
    items = [MissionItemInt(seq=i, frame=6, command=16) for i in range(3)]
    assert ARDUPILOT.body(items) == items[1:]
    assert ARDUPILOT.body(items, MissionType.FENCE) == items
    assert PX4.body(items) == items and GENERIC.body(items) == items


def test_unknown_mode_names_say_their_numbers():
    from mbpf_uav.mavlink.control import mode_name_of

    assert mode_name_of("px4", (7 << 16) | (1 << 24)) == "PX4(7,1)"
    assert mode_name_of("ardupilot", 99) == "MODE99"
    assert mode_name_of("ardupilot", 4) == "GUIDED" and mode_name_of("px4", 6 << 16) == "OFFBOARD"


def test_modes_we_never_command_have_their_names():
    """A failsafe's or a pilot's choice reads as a ground station shows it, not as numbers."""
    from mbpf_uav.mavlink.control import mode_name_of

    assert mode_name_of("px4", 2 << 16) == "ALTCTL" and mode_name_of("px4", 3 << 16) == "POSCTL"
    assert mode_name_of("px4", (4 << 16) | (4 << 24)) == "MISSION"
    assert mode_name_of("ardupilot", 2) == "ALT_HOLD" and mode_name_of("ardupilot", 21) == "SMART_RTL"


def test_the_other_mode_names_are_pymavlinks():
    from mbpf_uav.mavlink.link import mavutil  # MAVLINK20 set before pymavlink loads

    assert {name: n for name, (n,) in ARDUPILOT.other_modes.items()} == {
        name: n for n, name in mavutil.mode_mapping_acm.items()}
    assert {name: tuple(v) for name, v in PX4.other_modes.items()} == {
        name: (main, sub) for name, (_base, main, sub) in mavutil.px4_map.items()}
