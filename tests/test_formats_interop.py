"""Files other tools write load as they load them; files we write load in those tools' readers.

The readers' rules come from the tools' own source: pymavlink's ``mavwp``
(installed), Mission Planner's ``MissionFile.cs`` / ``WaypointFile`` (Json.NET
ints, whitespace/comment leniency) and QGroundControl's ``MissionItem::load``
(item forms 1-3), ``GeoFenceController`` / ``RallyPointController`` (old
versions ignored). The ``real/`` fixtures are copies of files from
QGroundControl's repository (tests/fixtures/README.md).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav import cli
from mbpf_uav.errors import FormatError
from mbpf_uav.formats import read_plan, read_waypoints, waypoints_text
from mbpf_uav.formats.csv import csv_text
from mbpf_uav.formats.geojson import ALTITUDE_DATUM, geojson_text
from mbpf_uav.formats.qgc_plan import plan_text
from mbpf_uav.geo import GeoOrigin
from mbpf_uav.items import Cmd, Frame, MissionItemInt
from mbpf_uav.mission import mission_from_path
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, Cylinder, World

REAL = Path(__file__).parent / "fixtures" / "real"
HOME = GeoOrigin(lat_deg=-35.3632617, lon_deg=149.1652374, alt_amsl_m=584.0)

# Every field Mission Planner's MissionFile.cs declares `int` (Json.NET refuses 5.0 for an int).
_MP_INT_FIELDS = {(): ("version",), ("mission",): ("cruiseSpeed", "firmwareType", "hoverSpeed", "vehicleType",
                                                   "version"),
                  ("geoFence",): ("version",), ("rallyPoints",): ("version",)}
_MP_ITEM_INT_FIELDS = ("command", "doJumpId", "frame")


def _plan(autopilot: str, speed_m_s: float = 5.0):
    world = World(obstacles=[Box(min_m=(30.0, -5.0, 0.0), max_m=(40.0, 5.0, 30.0)),
                             Cylinder(center_m=(70.0, 20.0), radius_m=4.0, z_min_m=0.0, z_max_m=40.0)],
                  bounds=Bounds(min_m=(-10.0, -40.0, 0.0), max_m=(110.0, 40.0, 50.0)), clearance_m=2.0)
    corners = np.array([[0, 0, 10], [28, -8, 12], [42, -8, 12], [100, 0, 15]], dtype=float)
    pts = np.vstack([a + (b - a) * s for a, b in zip(corners[:-1], corners[1:]) for s in np.linspace(0, 1, 20)])
    opts = VehicleOptions(autopilot=autopilot, end="land", cruise_speed_m_s=speed_m_s)
    return mission_from_path(pts, HOME, opts, world=world), pts, world


# ---------------------------------------------------------------- files we write


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
@pytest.mark.parametrize("speed", [5.0, 4.5])
def test_plan_numbers_are_ints_where_mission_planner_wants_ints(autopilot, speed):
    plan, _, _ = _plan(autopilot, speed)
    doc = json.loads(plan_text(mission=plan.mission, autopilot=plan.autopilot, home=plan.origin,
                               cruise_speed_m_s=speed))
    for path, keys in _MP_INT_FIELDS.items():
        obj = doc
        for k in path:
            obj = obj[k]
        for key in keys:
            if key in ("cruiseSpeed", "hoverSpeed") and not speed.is_integer():
                assert obj[key] == speed  # not whole: no int can hold it (QGC reads it as a double)
                continue
            assert type(obj[key]) is int, (path, key, obj[key])
    for item in doc["mission"]["items"]:
        assert all(type(item[k]) is int for k in _MP_ITEM_INT_FIELDS)
        assert all(p is None or isinstance(p, (int, float)) for p in item["params"])  # List<double?>
    assert all(type(x) is float or type(x) is int for x in doc["mission"]["plannedHomePosition"])  # no null


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_waypoints_lf_with_a_home_line_that_every_reader_takes_as_home(autopilot, tmp_path):
    from pymavlink import mavwp

    plan, _, _ = _plan(autopilot)
    text = waypoints_text(plan.mission, autopilot=plan.autopilot, home=plan.origin)
    assert "\r" not in text
    p = tmp_path / "m.waypoints"
    p.write_text(text)
    loader = mavwp.MAVWPLoader()
    loader.load(str(p))
    home = loader.wp(0)
    assert (home.seq, home.frame, home.command) == (0, 0, 16)
    assert (round(home.x * 1e7), round(home.y * 1e7), home.z) == (-353632617, 1491652374, 584.0)
    assert loader.wp(1).command == Cmd.NAV_TAKEOFF  # PX4's takeoff is line 1, not eaten as home
    assert read_waypoints(p).mission_for(autopilot) == plan.mission


def test_waypoints_for_px4_without_a_home_is_refused():
    plan, _, _ = _plan("px4")
    with pytest.raises(FormatError, match="needs a home position for line 0"):
        waypoints_text(plan.mission, autopilot="px4", home=None)


def test_geojson_datum_style_and_rounding():
    plan, pts, world = _plan("ardupilot")
    doc = json.loads(geojson_text(plan, pts, world))
    assert doc["properties"]["altitude_datum"] == ALTITUDE_DATUM and "AMSL" in ALTITUDE_DATUM
    by_kind: dict[str, list] = {}
    for f in doc["features"]:
        by_kind.setdefault(f["properties"]["kind"], []).append(f)
    looks = {}
    for kind, feats in by_kind.items():
        props = feats[0]["properties"]
        style = {k: v for k, v in props.items() if k in ("stroke", "fill", "marker-color")}
        assert style, kind
        looks[kind] = tuple(sorted(style.items()))
    assert len(set(looks.values())) == len(looks)  # path, waypoint, home, obstacle, bounds: all distinct
    assert by_kind["path"][0]["properties"]["altitude_datum"] == ALTITUDE_DATUM

    def coords(g):
        if g["type"] == "Point":
            yield g["coordinates"]
        elif g["type"] == "LineString":
            yield from g["coordinates"]
        else:
            for ring in g["coordinates"]:
                yield from ring

    n = 0
    for f in doc["features"]:
        for c in coords(f["geometry"]):
            n += 1
            assert all(round(v, 7) == v for v in c[:2]), c
            assert len(c) == 2 or round(c[2], 3) == c[2]
            assert all(not (v == 0 and math.copysign(1, v) < 0) for v in c)
    assert n > 100


def test_csv_never_writes_minus_zero_and_keeps_its_precision():
    items = (MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, x=-353632617, y=1491652374,
                            z=584.0),
             MissionItemInt(seq=1, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF, x=-353632617,
                            y=1491652374, z=-0.0001, param4=-0.0),
             MissionItemInt(seq=2, frame=2, command=Cmd.DO_CHANGE_SPEED, param1=1.0, param2=7.25, param3=-1.0))
    text = csv_text(items, HOME)
    assert "-0.000" not in text
    rows = [r.split(",") for r in text.splitlines()]
    assert rows[2][4] == "0.000"  # rel_alt_m of the take-off, -0.1 mm
    assert rows[3][9] == "7.250" and rows[3][11:15] == ["1.000000", "7.250000", "-1.000000", "0.000000"]


# ---------------------------------------------------------------- files we read


def test_mission_planner_leniency(tmp_path):
    p = tmp_path / "mp.waypoints"
    p.write_bytes(b"QGC WPL 110\r\n"
                  b"# written by hand\r\n"
                  b"0 1 0 0 0 0 0 0 -35.363262 149.165237 584.09 1\r\n"  # command 0 home, current 1, spaces
                  b"\r\n"
                  b"1\t0\t3  22\t0 0 0 0\t-35.3632617 149.1652367 20 1\r\n"  # tabs and spaces mixed
                  b"   # an indented comment\r\n"
                  b"2\t0\t3\t16\t0\t0\t0\t0\t-35.3621788\t149.1650336\t25\t1\r\n")
    loaded = read_waypoints(p)
    assert loaded.home == GeoOrigin(lat_deg=-35.363262, lon_deg=149.165237, alt_amsl_m=584.09)
    assert [(it.seq, it.command, it.frame, it.current) for it in loaded.mission] == [
        (0, 16, Frame.GLOBAL_INT, 0), (1, 22, Frame.GLOBAL_RELATIVE_ALT_INT, 1), (2, 16, Frame.GLOBAL_RELATIVE_ALT_INT, 0)]
    assert [it.command for it in loaded.mission_for("px4")] == [22, 16]


# commands a survey/inspection mission carries, with values ArduCopter stores as sent (it keeps no
# acceptance radius or yaw for NAV_WAYPOINT, a 0/1 flag in NAV_LOITER_TIME's param3, and DO_MOUNT_CONTROL's
# param7 is the mount mode: 2 MAVLINK_TARGETING)
PASS_THROUGH = [
    (Cmd.NAV_WAYPOINT, 3, (2.0, 0.0, 0.0, 0.0), True),
    (19, 3, (30.0, 0.0, 1.0, 1.0), True),  # NAV_LOITER_TIME
    (93, 2, (10.0, -1.0, -1.0, -1.0), False),  # NAV_DELAY
    (201, 3, (0.0, 0.0, 0.0, 0.0), True),  # DO_SET_ROI
    (205, 2, (-45.0, 0.0, 30.0, 0.0), False, 2.0),  # DO_MOUNT_CONTROL
    (206, 2, (25.0, 0.0, 1.0, 0.0), False),  # DO_SET_CAM_TRIGG_DIST
    (115, 2, (90.0, 20.0, 1.0, 0.0), False),  # CONDITION_YAW
    (203, 2, (0.0, 0.0, 0.0, 0.0), False),  # DO_DIGICAM_CONTROL
    (177, 2, (2.0, 3.0, 0.0, 0.0), False),  # DO_JUMP
    (2000, 2, (0.0, 2.0, 10.0, 0.0), False),  # IMAGE_START_CAPTURE
    (82, 3, (0.0, 0.0, 0.0, 0.0), True),  # NAV_SPLINE_WAYPOINT
    (Cmd.NAV_RETURN_TO_LAUNCH, 2, (0.0, 0.0, 0.0, 0.0), False),
]


def _pass_through_items():
    out = [MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, x=-353632617, y=1491652374,
                          z=584.0),
           MissionItemInt(seq=1, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF, current=1,
                          x=-353632617, y=1491652374, z=20.0)]
    for k, (cmd, frame_file, params, located, *param7) in enumerate(PASS_THROUGH):
        frame = {3: Frame.GLOBAL_RELATIVE_ALT_INT, 2: 2}[frame_file]
        pos = dict(x=-353632617 + 1000 * k, y=1491652374 + 700 * k, z=25.0 + k) if located else {}
        if param7:
            pos = dict(z=param7[0])
        out.append(MissionItemInt(seq=len(out), frame=frame, command=int(cmd), param1=params[0], param2=params[1],
                                  param3=params[2], param4=params[3], **pos))
    return tuple(out)


def test_every_mission_command_passes_through_waypoints_unchanged(tmp_path):
    items = _pass_through_items()
    p = tmp_path / "all.waypoints"
    p.write_text(waypoints_text(items, autopilot="ardupilot"))
    assert read_waypoints(p).mission == items


def test_every_mission_command_passes_through_plan_unchanged(tmp_path):
    items = _pass_through_items()
    p = tmp_path / "all.plan"
    p.write_text(plan_text(mission=items, autopilot="ardupilot"))
    assert read_plan(p).mission[1:] == items[1:]


def _doc(items, **extra):
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
                        "plannedHomePosition": [47.3977, 8.5456, 488.0], "items": items}, **extra}


def test_qgc_older_item_forms_convert_as_qgroundcontrol_does(tmp_path):
    v3 = {"type": "SimpleItem", "autoContinue": True, "command": 22, "frame": 3, "doJumpId": 1,
          "params": [0, 0, 0, None, 47.3977, 8.5456, 20]}
    v2 = {"type": "SimpleItem", "autoContinue": True, "command": 22, "frame": 3, "doJumpId": 1,
          "params": [0, 0, 0, None], "coordinate": [47.3977, 8.5456, 20]}
    v1 = {"type": "missionItem", "autoContinue": True, "command": 22, "frame": 3, "doJumpId": 1,
          "param1": 0, "param2": 0, "param3": 0, "param4": 0, "coordinate": [47.3977, 8.5456, 20]}
    got = []
    for k, item in enumerate((v3, v2, v1)):
        p = tmp_path / f"v{k}.plan"
        p.write_text(json.dumps(_doc([item])))
        got.append(read_plan(p).mission[0])
    assert got[0] == got[1]
    assert (got[2].x, got[2].y, got[2].z, got[2].param4) == (got[0].x, got[0].y, 20.0, 0.0)
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(_doc([{**v2, "coordinate": [47.3977, 8.5456]}])))
    with pytest.raises(FormatError, match=r"mission\.items\[0\]\.coordinate: must be \[lat, lon, alt\]"):
        read_plan(bad)


def test_qgc_complex_item_is_refused_clearly(tmp_path):
    p = tmp_path / "survey.plan"
    p.write_text(json.dumps(_doc([{"type": "ComplexItem", "complexItemType": "survey", "version": 5}])))
    with pytest.raises(FormatError, match=r"items\[0\]\.type: a ComplexItem \(survey\) is not supported"):
        read_plan(p)


def test_geofence_version_1_is_ignored_with_a_warning_and_rally_3_loads(tmp_path, capsys):
    item = {"type": "SimpleItem", "autoContinue": True, "command": 22, "frame": 3,
            "params": [0, 0, 0, None, 47.3977, 8.5456, 20]}
    p = tmp_path / "old.plan"
    p.write_text(json.dumps(_doc([item], geoFence={"version": 1, "polygon": [[47.39, 8.54]]},
                                 rallyPoints={"version": 3, "points": [[47.398, 8.546, 30.0]]})))
    loaded = read_plan(p)
    assert loaded.fence == () and len(loaded.rally) == 1 and loaded.rally[0].z == 30.0
    assert len(loaded.warnings) == 1 and "geoFence: version 1" in loaded.warnings[0]
    # upload shows it on stderr (the link then fails: nothing listens on port 9)
    assert cli.main(["upload", "--from", str(p), "--connect", "udpout:127.0.0.1:9", "--heartbeat-timeout",
                     "0.2", "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "mbpf-uav: warning: " in err and "geoFence: version 1" in err


# ---------------------------------------------------------------- real files from the tools' repositories


def test_real_mission_planner_file_from_qgroundcontrols_test_data():
    loaded = read_waypoints(REAL / "MissionPlanner.waypoints")
    assert loaded.home == GeoOrigin(lat_deg=47.660459, lon_deg=-122.103167, alt_amsl_m=5.21)
    body = loaded.mission_for("px4")
    assert [it.command for it in body] == [16] * 5 and [it.z for it in body] == [100.0] * 5
    assert (body[0].x, body[0].y) == (476612980, -1221032740) and body[0].current == 1


def test_real_qgroundcontrol_px4_plan():
    loaded = read_plan(REAL / "simple_square.plan")
    assert loaded.autopilot == "px4" and loaded.home == GeoOrigin(lat_deg=47.397742, lon_deg=8.545594,
                                                                    alt_amsl_m=488.0)
    assert [it.command for it in loaded.mission] == [22, 16, 16, 16, 16]
    assert math.isnan(loaded.mission[0].param4) and loaded.mission[3].x == 473967420


def test_real_qgroundcontrol_arducopter_plan_names_its_uncalculated_terrain_altitude(tmp_path):
    src = REAL / "ArduPilotSITL-ArduCopter.plan"
    with pytest.raises(FormatError, match=r"mission\.items\[5\]\.params: .*null \(AltitudeMode 3"):
        read_plan(src)
    # the same file with that one item given an altitude: every other command loads as written
    doc = json.loads(src.read_text())
    doc["mission"]["items"][5]["params"][6] = 80
    p = tmp_path / "fixed.plan"
    p.write_text(json.dumps(doc))
    loaded = read_plan(p)
    body = loaded.mission[1:]
    assert [it.command for it in body] == [22, 16, 178, 16, 201, 16, 19, 16, 82, 16, 21]
    assert [it.frame for it in body] == [6, 6, 2, 5, 6, 5, 6, 11, 6, 6, 6]
    assert (body[2].param1, body[2].param2, body[2].param3) == (1.0, 10.0, -1.0)
    assert (body[6].param1, body[6].param3) == (30.0, 50.0)
    assert loaded.home == GeoOrigin(lat_deg=-35.363261, lon_deg=149.16523, alt_amsl_m=584.0)


def test_verify_ignores_the_frame_only_where_arducopter_keeps_none():
    from dataclasses import replace

    from mbpf_uav.mavlink.verify import compare_item

    speed = MissionItemInt(seq=1, frame=2, command=Cmd.DO_CHANGE_SPEED, param1=1.0, param2=5.0, param3=-1.0)
    assert compare_item(speed, replace(speed, frame=0), "ardupilot") == []
    assert [m.field for m in compare_item(speed, replace(speed, frame=0), "px4")] == ["frame"]
    wp = MissionItemInt(seq=2, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT, x=1, y=2, z=10.0)
    assert [m.field for m in compare_item(wp, replace(wp, frame=0), "ardupilot")] == ["frame"]  # AMSL != relative


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_params_5_and_6_of_a_command_without_a_position_are_plain_numbers(tmp_path, suffix):
    """DO_DIGICAM_CONTROL's shoot command (param5) 1 is x = 1 on the wire, as QGroundControl sends it
    and ArduPilot stores it, not 1e7 as if it were a latitude; and it reads back as 1 from the file."""
    shoot = MissionItemInt(seq=2, frame=2, command=203, param1=0.0, x=1, y=0, z=0.0)
    items = (*_pass_through_items()[:2], shoot)
    p = tmp_path / f"cam{suffix}"
    p.write_text(plan_text(mission=items, autopilot="ardupilot") if suffix == ".plan"
                 else waypoints_text(items, autopilot="ardupilot"))
    if suffix == ".plan":
        assert json.loads(p.read_text())["mission"]["items"][-1]["params"][4] == 1.0
    else:
        assert p.read_text().splitlines()[-1].split("\t")[8] == "1.0000000"
    loaded = read_plan(p) if suffix == ".plan" else read_waypoints(p)
    assert loaded.mission[-1].x == 1 and loaded.mission[-1].y == 0


def test_a_fraction_in_param5_of_a_command_without_a_position_is_refused(tmp_path):
    p = tmp_path / "frac.waypoints"
    p.write_text("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t-35.3632617\t149.1652374\t584\t1\n"
                 "1\t0\t2\t203\t0\t0\t0\t0\t0.5\t0\t0\t1\n")
    with pytest.raises(FormatError, match=r"frac.waypoints: line 3: param5 of DO_DIGICAM_CONTROL must be a whole number"):
        read_waypoints(p)
