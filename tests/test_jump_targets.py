"""A DO_JUMP names its target by seq: every reader, writer and reshaping keeps it on the same item."""

from __future__ import annotations

import json

import pytest

from mbpf_uav.formats import plan_text, read_plan, read_waypoints, waypoints_text
from mbpf_uav.geo import GeoOrigin
from mbpf_uav.items import Cmd, Frame, MissionItemInt
from mbpf_uav.mission import shape_for

HOME = GeoOrigin(lat_deg=-35.363261, lon_deg=149.165230, alt_amsl_m=584.0)
REL = Frame.GLOBAL_RELATIVE_ALT_INT


def _px4_list() -> tuple[MissionItemInt, ...]:
    """PX4 numbering (no home): the DO_JUMP at seq 4 goes back to the waypoint at seq 2."""
    wp = [MissionItemInt(seq=k, frame=REL, command=Cmd.NAV_WAYPOINT, x=-353632610 + 1000 * k, y=1491652300,
                         z=20.0) for k in range(6)]
    items = [MissionItemInt(seq=0, frame=REL, command=Cmd.NAV_TAKEOFF, current=1, x=-353632610, y=1491652300,
                            z=20.0), wp[1], wp[2], wp[3],
             MissionItemInt(seq=4, frame=Frame.MISSION, command=Cmd.DO_JUMP, param1=2.0, param2=3.0), wp[5]]
    return tuple(items)


def _target(items, jump_seq: int) -> MissionItemInt:
    jump = items[jump_seq]
    assert jump.command == Cmd.DO_JUMP
    return items[int(jump.param1)]


def test_shaping_for_another_autopilot_moves_the_jump_target_with_the_items() -> None:
    px4 = _px4_list()
    ardupilot = shape_for(px4, "ardupilot", HOME)
    assert ardupilot[5].command == Cmd.DO_JUMP and ardupilot[5].param1 == 3.0
    assert _target(ardupilot, 5).x == _target(px4, 4).x  # the same waypoint
    back = shape_for(ardupilot, "px4", HOME, has_home=True)
    assert back == px4


def test_a_px4_waypoints_file_counts_its_home_line_in_the_jump_target(tmp_path) -> None:
    px4 = _px4_list()
    p = tmp_path / "m.waypoints"
    p.write_text(waypoints_text(px4, autopilot="px4", home=HOME))
    line = p.read_text().splitlines()[1 + 5]  # header, home line 0, then the DO_JUMP at line 5
    assert line.split("\t")[3] == "177" and float(line.split("\t")[4]) == 3.0  # Mission Planner's numbering
    loaded = read_waypoints(p)
    assert _target(loaded.mission, 5).x == _target(px4, 4).x
    assert loaded.mission_for("px4") == px4


def test_a_px4_plan_holds_the_targets_doJumpId_as_qgroundcontrol_writes_it(tmp_path) -> None:
    px4 = _px4_list()
    text = plan_text(mission=px4, autopilot="px4", home=HOME)
    items = json.loads(text)["mission"]["items"]
    jump = items[4]
    target = next(it for it in items if it["doJumpId"] == jump["params"][0])
    assert target is items[2]  # QGroundControl finds the target by doJumpId (index + 1)
    p = tmp_path / "m.plan"
    p.write_text(text)
    assert read_plan(p).mission == px4


def test_a_plan_from_qgroundcontrol_with_its_own_doJumpIds_is_read_by_them(tmp_path) -> None:
    doc = json.loads(plan_text(mission=_px4_list(), autopilot="px4", home=HOME))
    for k, it in enumerate(doc["mission"]["items"]):
        it["doJumpId"] = 10 + k  # any distinct numbers: QGroundControl matches them, not the index
    doc["mission"]["items"][4]["params"][0] = 12  # the item at index 2
    p = tmp_path / "ids.plan"
    p.write_text(json.dumps(doc))
    assert read_plan(p).mission[4].param1 == 2.0
    doc["mission"]["items"][4]["params"][0] = 99
    p.write_text(json.dumps(doc))
    with pytest.raises(Exception, match=r"items\[4\].*doJumpId 99"):
        read_plan(p)
