"""QGroundControl .plan: write -> read identical, QGC-written files load, bad input is named."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav.errors import FormatError
from mbpf_uav.formats import plan_text, read_mission_file, read_plan, write_plan, write_plan_items
from mbpf_uav.geo import GeoOrigin
from mbpf_uav.geofence import FenceOptions
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mission import mission_from_path
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, Cylinder, World

FIXTURES = Path(__file__).parent / "fixtures"
HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def plan(request):
    world = World(obstacles=[Box(min_m=(30.0, 10.0, 0.0), max_m=(40.0, 20.0, 30.0), no_fly=True),
                             Cylinder(center_m=(60.0, -20.0), radius_m=3.0, z_min_m=0.0, z_max_m=30.0, no_fly=True)],
                  bounds=Bounds(min_m=(-10.0, -40.0, 0.0), max_m=(110.0, 40.0, 50.0)), clearance_m=2.0)
    pts = np.array([[0.0, 0.0, 10.0], [50.0, 0.0, 12.0], [100.0, 5.0, 14.0]])
    return mission_from_path(pts, HOME, VehicleOptions(autopilot=request.param, cruise_speed_m_s=4.5), world=world,
                             fence=FenceOptions(), rally=[(0.0, 0.0, 25.0), (90.0, 30.0, 30.0)])


def test_round_trip_is_identical(plan, tmp_path):
    path = write_plan(plan, tmp_path / "m.plan")
    loaded = read_plan(path)
    assert loaded.mission == plan.mission
    assert loaded.fence == plan.fence and len(plan.fence) == 4 + 4 + 1
    assert loaded.rally == plan.rally and len(plan.rally) == 2
    assert loaded.autopilot == plan.autopilot
    assert loaded.home == HOME
    assert read_mission_file(path) == loaded


def test_layout_follows_qgroundcontrol(plan):
    doc = json.loads(plan_text(mission=plan.mission, fence=plan.fence, rally=plan.rally, autopilot=plan.autopilot,
                               home=plan.origin, cruise_speed_m_s=4.5))
    assert (doc["fileType"], doc["version"]) == ("Plan", 1)
    m = doc["mission"]
    assert m["version"] == 2 and m["firmwareType"] == {"ardupilot": 3, "px4": 12}[plan.autopilot]
    assert m["vehicleType"] == 2 and m["cruiseSpeed"] == 4.5
    assert m["plannedHomePosition"] == [HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m]
    body = plan.mission[1:] if plan.autopilot == "ardupilot" else plan.mission  # home is not an item
    assert len(m["items"]) == len(body)
    for k, (item, rec) in enumerate(zip(m["items"], body, strict=True)):
        assert item["type"] == "SimpleItem" and item["doJumpId"] == k + 1
        assert item["command"] == rec.command
        assert item["frame"] == (2 if rec.frame == Frame.MISSION else 3)  # QGC: relative, or MISSION
        assert len(item["params"]) == 7 and item["autoContinue"] is True
    takeoff = m["items"][0]
    assert takeoff["Altitude"] == 10.0 and takeoff["AltitudeMode"] == 1 and takeoff["AMSLAltAboveTerrain"] is None
    assert "Altitude" not in m["items"][1]  # DO_CHANGE_SPEED has no position
    gf = doc["geoFence"]
    assert gf["version"] == 2
    assert [p["inclusion"] for p in gf["polygons"]] == [True, False]
    assert [len(p["polygon"]) for p in gf["polygons"]] == [4, 4]
    assert gf["circles"][0]["inclusion"] is False and gf["circles"][0]["circle"]["radius"] == 3.0
    assert doc["rallyPoints"] == {"points": [[p.x / 1e7, p.y / 1e7, p.z] for p in plan.rally], "version": 2}


def test_nan_params_are_written_as_null_and_read_back_as_nan(tmp_path):
    items = (MissionItemInt(seq=0, frame=6, command=Cmd.NAV_TAKEOFF, current=1, param4=math.nan,
                            x=473977420, y=85455940, z=10.0),)
    text = plan_text(mission=items, autopilot="px4", home=HOME)
    assert json.loads(text)["mission"]["items"][0]["params"][3] is None
    p = tmp_path / "nan.plan"
    p.write_text(text)
    assert math.isnan(read_plan(p).mission[0].param4)


def test_file_written_by_qgroundcontrol_loads():
    loaded = read_plan(FIXTURES / "qgc_px4.plan")
    assert loaded.autopilot == "px4"
    assert loaded.home == GeoOrigin(lat_deg=47.3977419, lon_deg=8.5455938, alt_amsl_m=488.1)
    m = loaded.mission
    assert [it.command for it in m] == [22, 178, 16, 16, 20]
    assert [it.seq for it in m] == [0, 1, 2, 3, 4] and [it.current for it in m] == [1, 0, 0, 0, 0]
    assert [it.frame for it in m] == [6, 2, 6, 6, 2]
    assert math.isnan(m[0].param4) and (m[0].x, m[0].y, m[0].z) == (473977419, 85455938, 20.0)
    assert (m[1].param1, m[1].param2, m[1].param3) == (1.0, 6.0, -1.0)
    assert (m[3].param1, m[3].param2, m[3].z) == (2.0, 1.5, 30.5)
    assert [f.command for f in loaded.fence] == [5001] * 4 + [5004]
    assert all(f.mission_type == MissionType.FENCE for f in loaded.fence)
    assert loaded.fence[0].param1 == 4.0 and loaded.fence[-1].param1 == 12.5
    assert [(r.command, r.x, r.z) for r in loaded.rally] == [(5100, 473985000, 40.0)]
    # an ArduPilot upload gets the planned home as seq 0
    ap = loaded.mission_for("ardupilot")
    assert ap[0].frame == Frame.GLOBAL_INT and (ap[0].x, ap[0].z) == (473977419, 488.1)
    assert [it.seq for it in ap] == list(range(6))


def test_items_read_back_from_a_vehicle_can_be_written(tmp_path):
    loaded = read_plan(FIXTURES / "qgc_px4.plan")
    p = write_plan_items(tmp_path / "down.plan", mission=loaded.mission, fence=loaded.fence, rally=loaded.rally,
                         autopilot="px4", home=loaded.home)
    again = read_plan(p)
    assert again.mission == loaded.mission and again.fence == loaded.fence and again.rally == loaded.rally


def base_doc() -> dict:
    return json.loads((FIXTURES / "qgc_px4.plan").read_text())


def mutate(doc: dict, fn) -> dict:
    fn(doc)
    return doc


@pytest.mark.parametrize(("fn", "message"), [
    (lambda d: d.update(fileType="Mission"), r'fileType: expected "Plan" \(got "Mission"\)'),
    (lambda d: d["mission"].update(version=1), r"mission\.version: expected 2"),
    (lambda d: d["mission"]["items"][2].update(type="ComplexItem"), r"mission\.items\[2\]\.type: a ComplexItem .*convert it to waypoints"),
    (lambda d: d["mission"]["items"][2].update(command=999), r"mission\.items\[2\]: unknown command 999"),
    (lambda d: d["mission"]["items"][2].update(frame=1), r"mission\.items\[2\]: unknown frame 1"),
    (lambda d: d["mission"]["items"][2]["params"].pop(), r"mission\.items\[2\]\.params: expected 7 params, got 6"),
    (lambda d: d["mission"]["items"][2]["params"].__setitem__(1, None), r"mission\.items\[2\]: param2 is NaN"),
    (lambda d: d["mission"]["items"][2]["params"].__setitem__(4, 97.0), r"mission\.items\[2\]: latitude 97.0 out"),
    (lambda d: d["mission"]["items"][2]["params"].__setitem__(5, None), r"mission\.items\[2\]\.params: latitude, longitude or altitude is null"),
    (lambda d: d["mission"]["items"][3].pop("command"), r"mission\.items\[3\]\.command: is required"),
    (lambda d: d["mission"].update(plannedHomePosition=[47.0, 8.0]), r"mission\.plannedHomePosition: must be a list of 3"),
    (lambda d: d["geoFence"]["polygons"][0]["polygon"].__setitem__(1, [47.3, 200.0]),
     r"geoFence\.polygons\[0\]\.polygon\[1\]: longitude 200.0 out of range"),
    (lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=-1), r"geoFence\.circles\[0\]\.circle\.radius"),
    (lambda d: d["geoFence"].update(version=3), r"geoFence\.version: expected 2 \(got 3\)"),
    (lambda d: d["rallyPoints"].update(version=4), r"rallyPoints\.version: expected 2 or 3 \(got 4\)"),
    (lambda d: d["rallyPoints"]["points"].append([1.0, 2.0]), r"rallyPoints\.points\[1\]: must be a list of 3"),
])
def test_bad_input_is_named_by_item(tmp_path, fn, message):
    p = tmp_path / "bad.plan"
    p.write_text(json.dumps(mutate(base_doc(), fn)))
    with pytest.raises(FormatError, match=message) as info:
        read_plan(p)
    assert str(info.value).startswith(f"{p}: ")


def test_invalid_json_names_the_line(tmp_path):
    p = tmp_path / "broken.plan"
    p.write_text('{\n  "fileType": "Plan",\n  "version": 1,\n  oops\n}')
    with pytest.raises(FormatError, match=r"broken\.plan: line 4: invalid JSON"):
        read_plan(p)
