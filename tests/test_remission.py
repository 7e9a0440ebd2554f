"""The operator's own mission made safe (``--from FILE --world WORLD``): what is kept, what is inserted, the gate."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import survey_missions as sv
import yaml

from mbpf_uav.cli import main
from mbpf_uav.errors import FormatError, UnsafePathError
from mbpf_uav.formats import (
    plan_text,
    read_mission_file,
    read_plan,
    read_waypoints,
    waypoints_text,
)
from mbpf_uav.geo import geodetic_to_enu
from mbpf_uav.items import Cmd, Frame
from mbpf_uav.remission import make_safe, mission_latlon
from mbpf_uav.scenario import load_world

POSITION = (Cmd.NAV_WAYPOINT, Cmd.NAV_TAKEOFF)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("survey")
    items = sv.survey_items()
    return {"plan": sv.write_qgc_plan(d / "survey.plan", items),
            "waypoints": sv.write_mp_waypoints(d / "survey.waypoints", items),
            "world": sv.write_world(d / "world.yaml"), "dir": d}


@pytest.fixture(scope="module", params=["plan", "waypoints"])
def made(request, files):
    loaded = read_mission_file(files[request.param])
    world = load_world(files["world"], span_latlon=mission_latlon(loaded))
    return loaded, world, make_safe(loaded, world)


def _enu(world, it) -> np.ndarray:
    z = it.z - world.origin.alt_amsl_m if it.frame in (Frame.GLOBAL, Frame.GLOBAL_INT) else it.z
    return geodetic_to_enu(world.origin, [it.x / 1e7], [it.y / 1e7], [z])[0]


def _same(a, b) -> bool:
    """Equal but for the seq (and a DO_JUMP's target, which moves with the items)."""
    return replace(a, seq=0, param1=0.0 if a.command == Cmd.DO_JUMP else a.param1) == \
        replace(b, seq=0, param1=0.0 if b.command == Cmd.DO_JUMP else b.param1)


def test_the_survey_is_a_real_one(files) -> None:
    loaded = read_mission_file(files["plan"])
    commands = [it.command for it in loaded.mission[1:]]
    assert len(loaded.mission) >= 100
    for c in (206, 203, 205, 115, 178, 177, 20):
        assert c in commands, c
    assert commands.count(206) == 2 * sv.LINES  # on and off for every line


def test_every_non_position_item_survives_in_order_and_in_place(made) -> None:
    loaded, _, safe = made
    out = safe.lists.mission
    kept = set(safe.new_seq.values())
    originals = [it for it in out if it.seq in kept]
    assert len(originals) == len(loaded.mission)
    assert all(_same(a, b) for a, b in zip(originals, loaded.mission, strict=True))
    inserted = [it for it in out if it.seq not in kept]
    assert len(inserted) == safe.waypoints_added > 0
    assert all(it.command == Cmd.NAV_WAYPOINT and it.frame == Frame.GLOBAL_RELATIVE_ALT_INT and it.param2 == 2.0
               for it in inserted)  # the frame of the leg's end item, the world's acceptance radius
    for k, it in enumerate(out):  # each inserted run sits right before a waypoint, after the leg's DO items
        if it.seq not in kept:
            nxt = next(o for o in out[k:] if o.seq in kept)
            assert nxt.command == Cmd.NAV_WAYPOINT


def test_blocked_legs_got_waypoints_and_free_ones_none(made) -> None:
    loaded, world, safe = made
    body = loaded.mission[1:]
    pos = [it for it in body if it.command in POSITION]
    kept = set(safe.new_seq.values())
    blocked = 0
    for a, b in zip(pos[:-1], pos[1:], strict=True):
        pa, pb = _enu(world, a), _enu(world, b)
        if a.command == Cmd.NAV_TAKEOFF:
            pa = np.array([0.0, 0.0, a.z])  # ArduCopter climbs where it stands (home)
        free = bool(world.world.segments_free(pa[None], pb[None])[0])
        between = [it for it in safe.lists.mission[safe.new_seq[a.seq] + 1: safe.new_seq[b.seq]] if it.seq not in kept]
        assert (len(between) == 0) == free, (a.seq, b.seq)
        blocked += not free
    assert blocked == sv.BLOCKED_LEGS
    assert len(safe.replanned) == sv.BLOCKED_LEGS


def test_every_leg_of_the_new_flight_is_exactly_clear(made) -> None:
    """Rebuilt here from the items alone, and judged by the World's exact segment test."""
    _, world, safe = made
    body = safe.lists.mission[1:]
    w = world.world
    takeoff = next(it for it in body if it.command == Cmd.NAV_TAKEOFF)
    pts = [np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, takeoff.z])]
    jump_from = None
    for it in body:
        if it.command == Cmd.NAV_WAYPOINT:
            pts.append(_enu(world, it))
        if it.command == Cmd.DO_JUMP:
            jump_from = pts[-1]
    a, b = np.array(pts[:-1]), np.array(pts[1:])
    assert np.all(w.segments_free(a, b))
    jump = next(it for it in body if it.command == Cmd.DO_JUMP)
    target = next(it for it in safe.lists.mission[int(jump.param1):] if it.command == Cmd.NAV_WAYPOINT)
    last = pts[-1]
    home_top = np.array([0.0, 0.0, max(last[2], 15.0)])
    extra_a = np.array([jump_from, last, [last[0], last[1], home_top[2]], home_top])
    extra_b = np.array([_enu(world, target), [last[0], last[1], home_top[2]], home_top, [0.0, 0.0, 0.0]])
    assert np.all(w.segments_free(extra_a, extra_b))  # the jump back, RTL's climb, return and descent
    assert w.path_min_clearance(np.array(pts)) > w.clearance_m
    assert safe.min_clearance_m > w.clearance_m


def test_the_do_jump_still_jumps_to_the_same_item(made) -> None:
    loaded, _, safe = made
    old = next(it for it in loaded.mission if it.command == Cmd.DO_JUMP)
    new = next(it for it in safe.lists.mission if it.command == Cmd.DO_JUMP)
    assert new.param1 != old.param1  # waypoints were inserted before it
    assert new.param1 == safe.new_seq[int(old.param1)]
    assert _same(safe.lists.mission[int(new.param1)], loaded.mission[int(old.param1)])
    assert loaded.mission[int(old.param1)].command == sv.CONDITION_YAW


def test_the_result_round_trips_through_plan_and_waypoints(made, tmp_path) -> None:
    _, _, safe = made
    lists = safe.lists
    p = tmp_path / "safe.plan"
    p.write_text(plan_text(mission=lists.mission, fence=lists.fence, rally=lists.rally, autopilot=lists.autopilot,
                           home=lists.home))
    w = tmp_path / "safe.waypoints"
    w.write_text(waypoints_text(lists.mission, autopilot=lists.autopilot, home=lists.home))
    assert read_plan(p).mission[1:] == lists.mission[1:]  # the home item is the plan's plannedHomePosition
    assert read_waypoints(w).mission[1:] == lists.mission[1:]


def test_a_mission_that_is_already_clear_comes_back_unchanged(files, tmp_path) -> None:
    loaded = read_mission_file(files["plan"])
    world = load_world(sv.write_world(tmp_path / "empty.yaml", obstacles=[]))
    safe = make_safe(loaded, world)
    assert safe.lists.mission == loaded.mission and safe.waypoints_added == 0


def test_px4_from_the_world_file_shapes_the_result_and_its_jump(files, tmp_path) -> None:
    loaded = read_mission_file(files["waypoints"])
    world = load_world(sv.write_world(tmp_path / "px4.yaml", vehicle={"autopilot": "px4"}))
    safe = make_safe(loaded, world)
    assert safe.lists.autopilot == "px4" and safe.lists.mission[0].command == Cmd.NAV_TAKEOFF
    jump = next(it for it in safe.lists.mission if it.command == Cmd.DO_JUMP)
    target = int(sv.JUMP_SEQ)  # in the file's ArduPilot numbering
    for k in (0, 1):  # line 4's CONDITION_YAW and its first waypoint, now in PX4's numbering (no home)
        assert _same(safe.lists.mission[int(jump.param1) + k], loaded.mission[target + k])
    assert int(jump.param1) == safe.new_seq[target]


def test_an_amsl_leg_gets_amsl_waypoints(files, tmp_path) -> None:
    items = sv.survey_items()[:12]  # takeoff ... line 1's start: line 0 is clear, line 1 too; add a mast
    for it in items:
        if it["command"] == sv.NAV_WAYPOINT:
            it["frame"], it["params"][6] = 0, sv.HOME.alt_amsl_m + sv.ALT_M
    loaded = read_mission_file(sv.write_mp_waypoints(tmp_path / "amsl.waypoints", items))
    mast = {"type": "cylinder", "center": [170, 20], "radius_m": 3, "z_min_m": 0, "z_max_m": 60}
    world = load_world(sv.write_world(tmp_path / "w.yaml", obstacles=[mast]))
    safe = make_safe(loaded, world)
    kept = set(safe.new_seq.values())
    inserted = [it for it in safe.lists.mission if it.seq not in kept]
    assert inserted and all(it.frame == Frame.GLOBAL_INT and abs(it.z - (584.0 + 30.0)) < 0.01 for it in inserted)


# ---------------------------------------------------------------------------- the command line


def test_plan_from_prints_the_summary_and_json(files, capsys) -> None:
    assert main(["plan", "--from", str(files["plan"]), "--world", str(files["world"])]) == 0
    out = capsys.readouterr().out
    assert f"{sv.BLOCKED_LEGS} replanned" in out and "status: ok" in out
    assert main(["plan", "--from", str(files["plan"]), "--world", str(files["world"]), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "ok" and doc["legs_replanned"] == sv.BLOCKED_LEGS
    assert doc["waypoints_added"] == sum(g["inserted"] for g in doc["legs"]) > 0
    assert doc["items_out"] == doc["items_in"] + doc["waypoints_added"] and doc["length_added_m"] > 0


def test_export_from_writes_the_safe_files_and_never_over_the_operators(files, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    argv = ["export", "--from", str(files["plan"]), "--world", str(files["world"]), "-o", str(out),
            "-f", "plan", "-f", "waypoints"]
    assert main(argv) == 0
    assert sorted(p.name for p in out.iterdir()) == ["survey-safe.plan", "survey-safe.waypoints"]
    back = read_plan(out / "survey-safe.plan")
    assert len(back.mission) > len(read_mission_file(files["plan"]).mission)  # the inserted waypoints
    assert main(argv) == 1  # exists: not replaced without --force
    assert "exists" in capsys.readouterr().err
    same_dir = ["export", "--from", str(files["plan"]), "--world", str(files["world"]), "-o",
                str(files["dir"]), "--name", "survey", "-f", "plan"]
    before = files["plan"].read_bytes()
    assert main(same_dir) == 1 and files["plan"].read_bytes() == before


def test_usage_errors_are_one_line_and_exit_1(files, capsys) -> None:
    assert main(["plan", "--world", str(files["world"])]) == 1
    assert "--world WORLD needs --from" in capsys.readouterr().err
    assert main(["export", "missions/case2.yaml", "--from", str(files["plan"]), "--world", str(files["world"])]) == 1
    err = capsys.readouterr().err
    assert "not both" in err and len(err.strip().splitlines()) == 1
    assert main(["plan", "--from", str(files["plan"])]) == 1
    assert "needs --world" in capsys.readouterr().err
    assert main(["upload", "--world", str(files["world"]), "--connect", "udpout:127.0.0.1:9"]) == 1


def _export(files, world: Path, out: Path, source: Path | None = None) -> int:
    return main(["export", "--from", str(source or files["plan"]), "--world", str(world), "-o", str(out)])


def test_a_leg_that_cannot_be_made_safe_is_named_and_nothing_is_written(files, tmp_path, capsys) -> None:
    wall = {"type": "box", "min": [-30, 88, 0], "max": [260, 92, 80]}  # across the whole world
    out = tmp_path / "out"
    assert _export(files, sv.write_world(tmp_path / "wall.yaml", obstacles=[wall]), out) == 2
    err = capsys.readouterr().err
    assert "UnsafePathError" in err and "seq 33" in err and "obstacles[0]" in err and "nothing was written" in err
    assert not out.exists() or list(out.iterdir()) == []


def test_a_blocked_jump_back_is_named(files, tmp_path, capsys) -> None:
    post = {"type": "cylinder", "center": [20, 150], "radius_m": 3, "z_min_m": 0, "z_max_m": 60}
    assert _export(files, sv.write_world(tmp_path / "post.yaml", obstacles=[post]), tmp_path / "o") == 2
    err = capsys.readouterr().err
    assert "the jump of seq 102 (DO_JUMP" in err and "cannot be replaced" in err


def test_a_waypoint_inside_an_obstacle_is_named(files, tmp_path, capsys) -> None:
    (x, y), _, _ = sv.line_points(3)
    box = {"type": "box", "min": [x - 3, y - 3, 0], "max": [x + 3, y + 3, 40]}
    assert _export(files, sv.write_world(tmp_path / "box.yaml", obstacles=[box]), tmp_path / "o") == 2
    err = capsys.readouterr().err
    assert "seq 26 (NAV_WAYPOINT, QGroundControl item 26)" in err and "inside obstacles[0]" in err


def test_a_terrain_frame_is_refused_naming_the_seq(files, tmp_path, capsys) -> None:
    items = sv.survey_items()
    items[8]["frame"] = 10  # line 0's end, above terrain
    src = sv.write_qgc_plan(tmp_path / "terrain.plan", items)
    assert _export(files, files["world"], tmp_path / "o", source=src) == 1
    err = capsys.readouterr().err
    assert "seq 9 (NAV_WAYPOINT" in err and "terrain" in err


def test_a_world_file_error_names_the_key(files, tmp_path, capsys) -> None:
    bad = sv.write_world(tmp_path / "bad.yaml", obstacles=[{"type": "sphere", "center": [5, 5, 5], "radius_m": -2}])
    assert _export(files, bad, tmp_path / "o") == 1
    assert "obstacles[0].radius_m: must be > 0" in capsys.readouterr().err
    data = yaml.safe_load(files["world"].read_text())
    data["vehicle"]["acceptance_radiuss_m"] = 1
    typo = tmp_path / "typo.yaml"
    typo.write_text(yaml.safe_dump(data))
    assert _export(files, typo, tmp_path / "o") == 1
    assert "vehicle.acceptance_radiuss_m: unknown key" in capsys.readouterr().err


def test_missing_files_exit_1(files, tmp_path, capsys) -> None:
    assert _export(files, tmp_path / "nope.yaml", tmp_path / "o") == 1
    assert "nope.yaml: no such file" in capsys.readouterr().err
    assert _export(files, files["world"], tmp_path / "o", source=tmp_path / "nope.plan") == 1
    assert "nope.plan: no such file" in capsys.readouterr().err


def test_unsupported_items_are_refused_not_guessed(files, tmp_path) -> None:
    items = sv.survey_items()
    items[4]["command"] = 82  # line 0's start as a spline waypoint: the curve is the autopilot's
    loaded = read_mission_file(sv.write_qgc_plan(tmp_path / "spline.plan", items))
    with pytest.raises(FormatError, match=r"seq 5 \(NAV_SPLINE_WAYPOINT.*not supported"):
        make_safe(loaded, load_world(files["world"]))
    items = sv.survey_items()
    items[7] = {"command": 179, "frame": 3, "params": [0, 0, 0, 0, *items[7]["params"][4:]]}  # DO_SET_HOME
    loaded = read_mission_file(sv.write_qgc_plan(tmp_path / "home.plan", items))
    with pytest.raises(FormatError, match="DO_SET_HOME.*RTL"):
        make_safe(loaded, load_world(files["world"]))


def test_an_rtl_return_through_an_obstacle_is_unsafe(files, tmp_path) -> None:
    tower = {"type": "cylinder", "center": [10, 140], "radius_m": 3, "z_min_m": 0, "z_max_m": 80}
    loaded = read_mission_file(files["plan"])
    with pytest.raises(UnsafePathError, match="straight return home of seq 104"):
        make_safe(loaded, load_world(sv.write_world(tmp_path / "t.yaml", obstacles=[tower])))


@pytest.mark.slow  # the CLI against the simulated vehicle
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_from_world_to_the_simulated_vehicle_reads_back_equal(files, autopilot, capsys) -> None:
    sitl = pytest.importorskip("sitl_fixtures")
    plan = files["plan"] if autopilot == "ardupilot" else sv.write_qgc_plan(
        files["dir"] / "survey-px4.plan", sv.survey_items(px4=True), firmware="px4")
    loaded = read_mission_file(plan)
    expected = make_safe(loaded, load_world(files["world"])).lists.mission_for(autopilot)
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim:
        code = main(["upload", "--from", str(plan), "--world", str(files["world"]),
                     "--connect", f"udpout:127.0.0.1:{sim.port}", "--json"])
        out = capsys.readouterr()
        assert code == 0, out.err
        doc = json.loads(out.out.strip().splitlines()[-1])
        assert doc["ok"] and doc["transfers"][0]["verified"] and doc["rtl"]["checked"]
        stored = sim.stored_items(mission_type=0)
    assert len(stored) == len(expected) > len(loaded.mission) - 1
    first = 1 if autopilot == "ardupilot" else 0  # ArduPilot's seq 0 is its own home
    assert [s["command"] for s in stored[first:]] == [int(it.command) for it in expected[first:]]
    assert [(s["x"], s["y"]) for s in stored[first:]] == [(it.x, it.y) for it in expected[first:]]
    jump = next(s for s in stored if s["command"] == Cmd.DO_JUMP)
    assert stored[int(jump["param1"])]["command"] == (sv.CONDITION_YAW if autopilot == "ardupilot"
                                                       else sv.DO_MOUNT_CONTROL)  # line 4's turn


@pytest.mark.slow
def test_upload_from_without_world_still_sends_the_file_unchanged(files, capsys) -> None:
    sitl = pytest.importorskip("sitl_fixtures")
    loaded = read_mission_file(files["plan"])
    with sitl.SimVehicle(autopilot="ardupilot", port=0) as sim:
        assert main(["upload", "--from", str(files["plan"]), "--connect", f"udpout:127.0.0.1:{sim.port}",
                     "--quiet"]) == 0, capsys.readouterr().err
        assert len(sim.stored_items(mission_type=0)) == len(loaded.mission)
