"""QGC WPL 110 .waypoints: pymavlink's loader agrees, Mission Planner/MAVProxy files load, bad input is named."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav import cli
from mbpf_uav.errors import FormatError
from mbpf_uav.formats import (
    RECORD_FRAME,
    read_mission_file,
    read_waypoints,
    waypoints_text,
    write_waypoints,
)
from mbpf_uav.geo import GeoOrigin
from mbpf_uav.items import Frame
from mbpf_uav.mission import mission_from_path
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, World

FIXTURES = Path(__file__).parent / "fixtures"
HOME = GeoOrigin(lat_deg=-35.3632617, lon_deg=149.1652374, alt_amsl_m=584.0)


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def plan(request):
    world = World(obstacles=[Box(min_m=(30.0, -5.0, 0.0), max_m=(40.0, 5.0, 30.0))],
                  bounds=Bounds(min_m=(-10.0, -40.0, 0.0), max_m=(110.0, 40.0, 50.0)), clearance_m=2.0)
    corners = np.array([[0, 0, 10], [28, -8, 12], [42, -8, 12], [100, 3.3, 15.25]], dtype=float)
    pts = np.vstack([a + (b - a) * s for a, b in zip(corners[:-1], corners[1:]) for s in np.linspace(0, 1, 40)])
    return mission_from_path(pts, HOME, VehicleOptions(autopilot=request.param, hold_s=1.0, end="land"),
                             world=world)


def test_round_trip_is_identical(plan, tmp_path):
    path = write_waypoints(plan, tmp_path / "m.waypoints")
    loaded = read_waypoints(path)
    # every file has the home line 0, PX4's too (Mission Planner and QGC take line 0 as home)
    assert loaded.autopilot == "ardupilot" and loaded.home == HOME
    assert loaded.mission_for(plan.autopilot) == plan.mission
    if plan.autopilot == "ardupilot":
        assert loaded.mission == plan.mission
    else:
        assert len(loaded.mission) == len(plan.mission) + 1
    assert read_mission_file(path) == loaded


def test_pymavlink_mavwp_loads_the_same_items(plan, tmp_path):
    from pymavlink import mavwp

    path = write_waypoints(plan, tmp_path / "m.waypoints")
    loader = mavwp.MAVWPLoader()
    ours = read_waypoints(path).mission  # with the home line
    assert loader.load(str(path)) == len(ours) == len(plan.mission) + (plan.autopilot == "px4")
    for k, it in enumerate(ours):
        w = loader.wp(k)
        assert (w.seq, w.current, w.command, w.autocontinue) == (it.seq, it.current, it.command, it.autocontinue)
        assert RECORD_FRAME[w.frame] == it.frame  # the file's 3/0 are the records' 6/5
        assert (w.param1, w.param2, w.param3, w.param4) == (it.param1, it.param2, it.param3, it.param4)
        assert round(w.x * 1e7) == it.x and round(w.y * 1e7) == it.y
        assert w.z == it.z


def test_lat_lon_have_seven_exact_decimals(plan):
    text = waypoints_text(plan.mission, autopilot=plan.autopilot, home=plan.origin)
    assert text.startswith("QGC WPL 110\n") and "\r" not in text  # LF: MAVSDK 4.1 fails on CRLF
    lines = text.splitlines()[1:]
    assert lines[0].split("\t")[:4] == ["0", "0", "0", "16"]  # the home line, for PX4 too
    body = lines[1:] if plan.autopilot == "px4" else lines
    for line, it in zip(body, plan.mission, strict=True):
        f = line.split("\t")
        assert len(f) == 12
        assert len(f[8].split(".")[1]) == 7 and len(f[9].split(".")[1]) == 7
        assert round(float(f[8]) * 1e7) == it.x


def test_mission_planner_file_with_its_home_line():
    loaded = read_waypoints(FIXTURES / "mission_planner.waypoints")
    assert loaded.autopilot == "ardupilot"
    assert loaded.home == GeoOrigin(lat_deg=-35.363262, lon_deg=149.165237, alt_amsl_m=584.09)
    m = loaded.mission
    assert [it.seq for it in m] == list(range(6))
    assert [it.command for it in m] == [16, 22, 178, 16, 16, 21]
    assert [it.frame for it in m] == [Frame.GLOBAL_INT] + [Frame.GLOBAL_RELATIVE_ALT_INT] * 5
    assert [it.current for it in m] == [0, 1, 0, 0, 0, 0]  # Mission Planner's current home: the item after
    assert (m[1].x, m[1].y, m[1].z) == (-353632617, 1491652367, 20.0)
    assert (m[2].param1, m[2].param2, m[2].param3) == (1.0, 8.0, -1.0)
    assert (m[3].param1, m[3].param2) == (3.0, 2.0)
    # for PX4 the home line goes and the first item becomes current
    px4 = loaded.mission_for("px4")
    assert [it.command for it in px4] == [22, 178, 16, 16, 21]
    assert [it.seq for it in px4] == list(range(5)) and [it.current for it in px4] == [1, 0, 0, 0, 0]
    assert loaded.mission_for("ardupilot") == m


def test_mavproxy_file_with_six_decimals():
    loaded = read_waypoints(FIXTURES / "mavproxy.waypoints")
    assert [it.command for it in loaded.mission] == [16, 22, 16, 20]
    assert loaded.mission[2].x == -353621790 and loaded.mission[1].current == 1


def write(tmp_path, body: str, header: str = "QGC WPL 110") -> Path:
    p = tmp_path / "bad.waypoints"
    p.write_text(header + "\n" + body, encoding="utf-8")
    return p


GOOD = "0\t0\t0\t16\t0\t0\t0\t0\t-35.3\t149.1\t584\t1\n1\t1\t3\t22\t0\t0\t0\t0\t-35.3\t149.1\t10\t1\n"


@pytest.mark.parametrize(("body", "header", "message"), [
    (GOOD, "QGC WPL 100", r"line 1: expected the header 'QGC WPL 110' \(got 'QGC WPL 100'\)"),
    (GOOD, "", r"line 1: expected the header"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\t0\t-35.3\t149.1\t10\n", None, r"line 4: expected 12 fields separated by tabs or spaces, got 11"),
    (GOOD + "2,0,3,16,0,0,0,0,-35.3,149.1,10,1\n", None, r"line 4: expected 12 fields separated by tabs or spaces, got 1"),
    (GOOD + "2\t0\t1\t16\t0\t0\t0\t0\t1\t2\t10\t1\n", None, r"line 4: unknown frame 1"),
    (GOOD + "2\t0\t3\t999\t0\t0\t0\t0\t-35.3\t149.1\t10\t1\n", None, r"line 4: unknown command 999 \(not a MAV_CMD"),
    (GOOD + "2\t0\t3\t16\t0\tnan\t0\t0\t-35.3\t149.1\t10\t1\n", None, r"line 4: param2 is NaN"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\tinf\t-35.3\t149.1\t10\t1\n", None, r"line 4: param4 is infinite"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\t0\t-95.3\t149.1\t10\t1\n", None, r"line 4: latitude -95.3 out of range"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\t0\t-35.3\t189.1\t10\t1\n", None, r"line 4: longitude 189.1 out of range"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\t0\tnan\t149.1\t10\t1\n", None, r"line 4: latitude nan out of range"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\t0\t-35.3\t149.1\tnan\t1\n", None, r"line 4: altitude nan is not finite"),
    (GOOD + "3\t0\t3\t16\t0\t0\t0\t0\t-35.3\t149.1\t10\t1\n", None, r"line 4: index 3 out of order \(expected 2\)"),
    (GOOD + "2\t1\t3\t16\t0\t0\t0\t0\t-35.3\t149.1\t10\t1\n", None, r"line 4: a second item marked current .*line 3"),
    (GOOD + "2\t0\t3\tsixteen\t0\t0\t0\t0\t-35.3\t149.1\t10\t1\n", None, r"line 4: command must be a whole number"),
    (GOOD + "2\t0\t3\t16\t0\t0\t0\t0\t-35.3\tx\t10\t1\n", None, r"line 4: longitude must be a number"),
    (GOOD + "2\t0\t3\t5001\t4\t0\t0\t0\t-35.3\t149.1\t0\t1\n", None, r"line 4: command 5001 \S+ is a fence or rally"),
])
def test_bad_input_is_named_by_line(tmp_path, body, header, message):
    p = write(tmp_path, body, "QGC WPL 110" if header is None else header)
    with pytest.raises(FormatError, match=message) as info:
        read_waypoints(p)
    assert str(info.value).startswith(f"{p}: ")
    assert info.value.exit_code == 1


def test_nan_yaw_is_allowed_where_ardupilot_allows_it(tmp_path):
    p = write(tmp_path, GOOD + "2\t0\t3\t16\t0\t0\t0\tnan\t-35.3\t149.1\t10\t1\n")
    assert math.isnan(read_waypoints(p).mission[2].param4)


def test_bad_file_through_the_cli_exits_1_naming_the_line(tmp_path, capsys):
    p = write(tmp_path, GOOD + "2\t0\t3\t16\t0\t0\t0\t0\t-35.3\t149.1\t10\n")
    assert cli.main(["upload", "--from", str(p), "--connect", "udpout:127.0.0.1:9"]) == 1
    err = capsys.readouterr().err
    assert f"FormatError: {p}: line 4: expected 12 fields separated by tabs or spaces, got 11" in err
    assert len(err.strip().splitlines()) == 1


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(FormatError, match=r"unknown mission file type '\.kml'"):
        read_mission_file(tmp_path / "m.kml")
    with pytest.raises(FormatError, match="no such file"):
        read_mission_file(tmp_path / "missing.waypoints")

