"""Mission files -> Scenario: every shipped mission loads, JSON equals YAML, every bad input names file and key."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from mbpf_uav.errors import ScenarioError
from mbpf_uav.scenario import Scenario, load_scenario, scenario_from_mapping

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))
BAD = ROOT / "tests" / "fixtures" / "bad"

BASE: dict = {
    "name": "base",
    "home": {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0},
    "start": [0, 0, 10],
    "goal": [50, 0, 10],
    "bounds": {"min": [-20, -30, 0], "max": [80, 30, 40]},
    "clearance_m": 2.0,
    "obstacles": [
        {"type": "box", "min": [10, -5, 0], "max": [15, 5, 20]},
        {"type": "box", "center": [30, 15, 10], "size": [4, 4, 20], "yaw_deg": 30},
        {"type": "sphere", "center": [25, -15, 10], "radius_m": 3},
        {"type": "cylinder", "center": [40, 10], "radius_m": 2, "z_min_m": 0, "z_max_m": 30},
        {"type": "prism", "polygon": [[30, -5], [35, -5], [32, 0]], "z_min_m": 0, "z_max_m": 25},
    ],
    "planner": {"points": 60, "safe_zone": 0.05, "densify": {"sensitivity": 0.2},
                "snake": {"alpha": 1.0, "beta": 0.5}},
    "vehicle": {"autopilot": "ardupilot", "cruise_speed_m_s": 5.0},
}


def _write(tmp_path: Path, data, name: str = "x.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False) if not isinstance(data, str) else data, encoding="utf-8")
    return p


def _mutated(fn) -> dict:
    d = copy.deepcopy(BASE)
    fn(d)
    return d


def _one_error(path: Path) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{path}: "), msg
    assert msg.count(str(path)) == 1, msg
    # exactly one error: nothing chained behind it for the user to unpack
    assert info.value.__cause__ is None
    assert info.type is ScenarioError
    return msg[len(f"{path}: "):]


# --------------------------------------------------------------------------- good files


def test_the_base_mapping_is_valid(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, BASE))
    assert isinstance(sc, Scenario) and sc.name == "base"
    assert len(sc.world.obstacles) == 5


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_every_shipped_mission_loads(path: Path) -> None:
    sc = load_scenario(path)
    assert sc.source == str(path)
    assert sc.world.bounds.contains(np.stack([sc.start_m, sc.goal_m])).all()
    assert sc.world.points_free(np.stack([sc.start_m, sc.goal_m])).all()
    assert len(sc.world.obstacles) >= 1


def _same(a: Scenario, b: Scenario) -> None:
    assert a.name == b.name
    assert a.origin == b.origin
    assert a.world.obstacles == b.world.obstacles
    assert a.world.bounds == b.world.bounds
    assert a.world.clearance_m == b.world.clearance_m
    np.testing.assert_array_equal(a.start_m, b.start_m)
    np.testing.assert_array_equal(a.goal_m, b.goal_m)
    assert a.planner == b.planner
    assert a.vehicle == b.vehicle
    assert a.fence == b.fence
    assert a.rally == b.rally


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_json_with_the_same_keys_loads_identically(path: Path, tmp_path: Path) -> None:
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    j = tmp_path / f"{path.stem}.json"
    j.write_text(json.dumps(data), encoding="utf-8")
    _same(load_scenario(path), load_scenario(j))


def test_name_defaults_to_the_file_stem(tmp_path: Path) -> None:
    d = copy.deepcopy(BASE)
    del d["name"]
    assert load_scenario(_write(tmp_path, d, "harbour.yaml")).name == "harbour"


def test_scenario_from_mapping_uses_the_given_source() -> None:
    d = _mutated(lambda d: d["obstacles"][2].update(radius_m=-2))
    with pytest.raises(ScenarioError, match=r"^mem\.yaml: obstacles\[2\]\.radius_m: must be > 0 \(got -2\)$"):
        scenario_from_mapping(d, source="mem.yaml")


# --------------------------------------------------------------------------- bad mappings

CASES = [
    # unknown keys, at every level
    ("top_unknown", lambda d: d.update(colour="red"), r"colour: unknown key \(known: .*bounds.*\)"),
    ("obstacle_unknown", lambda d: d["obstacles"][3].update(height_m=3), r"obstacles\[3\]\.height_m: unknown key"),
    ("planner_unknown", lambda d: d["planner"].update(speed=1), r"planner\.speed: unknown key"),
    ("snake_unknown", lambda d: d["planner"]["snake"].update(delta=1), r"planner\.snake\.delta: unknown key"),
    ("densify_unknown", lambda d: d["planner"]["densify"].update(step=1), r"planner\.densify\.step: unknown key"),
    ("vehicle_unknown", lambda d: d["vehicle"].update(colour="red"), r"vehicle\.colour: unknown key"),
    ("home_unknown", lambda d: d["home"].update(alt_m=3), r"home\.alt_m: unknown key"),
    ("bounds_unknown", lambda d: d["bounds"].update(mid=[0, 0, 0]), r"bounds\.mid: unknown key"),
    # wrong types
    ("clearance_text", lambda d: d.update(clearance_m="2"), r"clearance_m: must be a number"),
    ("clearance_bool", lambda d: d.update(clearance_m=True), r"clearance_m: must be a number"),
    ("start_short", lambda d: d.update(start=[0, 0]), r"start: must be a list of 3 numbers"),
    ("start_text", lambda d: d.update(start=[0, "a", 10]), r"start\[1\]: must be a number"),
    ("goal_mapping", lambda d: d.update(goal={"x": 1}), r"goal.x: unknown key \(known: alt_m, lat_deg, lon_deg\)"),
    ("obstacles_mapping", lambda d: d.update(obstacles={"a": 1}), r"obstacles: must be a list"),
    ("obstacle_list", lambda d: d["obstacles"].append([1, 2]), r"obstacles\[5\]: must be a mapping"),
    ("obstacle_type", lambda d: d["obstacles"][1].update(type="cone"), r"obstacles\[1\]\.type: must be one of"),
    ("obstacle_center", lambda d: d["obstacles"][2].update(center="here"), r"obstacles\[2\]\.center: must be a list of 3"),
    ("cyl_center_3", lambda d: d["obstacles"][3].update(center=[1, 2, 3]), r"obstacles\[3\]\.center: must be a list of 2"),
    ("no_fly_text", lambda d: d["obstacles"][0].update(no_fly="yes"), r"obstacles\[0\]\.no_fly: must be true or false"),
    ("polygon_text", lambda d: d["obstacles"][4].update(polygon="square"), r"obstacles\[4\]\.polygon: must be a list"),
    ("polygon_vertex", lambda d: d["obstacles"][4]["polygon"].__setitem__(1, [1]), r"obstacles\[4\]\.polygon\[1\]: must be a list of 2"),
    ("points_float", lambda d: d["planner"].update(points=1.5), r"planner\.points: must be a whole number"),
    ("points_bool", lambda d: d["planner"].update(points=True), r"planner\.points: must be a whole number"),
    ("points_small", lambda d: d["planner"].update(points=1), r"planner\.points: must be >= 2"),
    ("shortcut_num", lambda d: d["planner"].update(shortcut=1), r"planner\.shortcut: must be true or false"),
    ("snake_alpha", lambda d: d["planner"]["snake"].update(alpha="x"), r"planner\.snake\.alpha: must be a number"),
    ("vehicle_autopilot", lambda d: d["vehicle"].update(autopilot="inav"), r"vehicle\.autopilot: must be"),
    ("vehicle_speed", lambda d: d["vehicle"].update(cruise_speed_m_s=-1), r"vehicle\.cruise_speed_m_s: must be > 0"),
    ("vehicle_text", lambda d: d.update(vehicle="fast"), r"vehicle: must be a mapping"),
    ("name_empty", lambda d: d.update(name=""), r"name: must be non-empty text"),
    ("fence_list", lambda d: d.update(fence=[1]), r"fence: must be a mapping"),
    ("home_missing", lambda d: d.pop("home"), r"home: is required"),
    ("bounds_missing", lambda d: d.pop("bounds"), r"bounds: is required"),
    ("lat_range", lambda d: d["home"].update(lat_deg=95), r"home\.lat_deg: must be within \[-90, 90\]"),
    # negative / zero sizes
    ("radius_negative", lambda d: d["obstacles"][3].update(radius_m=-2), r"obstacles\[3\]\.radius_m: must be > 0 \(got -2\)"),
    ("radius_zero", lambda d: d["obstacles"][2].update(radius_m=0), r"obstacles\[2\]\.radius_m: must be > 0 \(got 0\)"),
    ("size_negative", lambda d: d["obstacles"][1]["size"].__setitem__(1, -4), r"obstacles\[1\]\.size\[1\]: must be > 0"),
    ("box_inverted", lambda d: d["obstacles"][0].update(max=[15, -6, 20]), r"obstacles\[0\]\.max: y \(-6\.0\) must be greater than min y"),
    ("z_inverted", lambda d: d["obstacles"][3].update(z_max_m=0), r"obstacles\[3\]\.z_max_m: must be greater than z_min_m"),
    ("clearance_negative", lambda d: d.update(clearance_m=-1), r"clearance_m: must be >= 0"),
    # polygons
    ("polygon_degenerate", lambda d: d["obstacles"][4].update(polygon=[[30, -5], [32, -5], [34, -5]]),
     r"obstacles\[4\]\.polygon: is degenerate"),
    ("polygon_two", lambda d: d["obstacles"][4].update(polygon=[[30, -5], [32, -5]]),
     r"obstacles\[4\]\.polygon: needs at least 3"),
    ("polygon_self_intersecting", lambda d: d["obstacles"][4].update(
        polygon=[[30, -10], [34, -10], [34, -6], [31, -11], [30, -6]]), r"obstacles\[4\]\.polygon: intersects itself"),
    ("polygon_repeated", lambda d: d["obstacles"][4].update(polygon=[[30, -5], [35, -5], [35, -5], [32, 0]]),
     r"obstacles\[4\]\.polygon: has repeated consecutive vertices"),
    # start and goal
    ("start_outside", lambda d: d.update(start=[0, 0, 41]), r"start: \[0\.0, 0\.0, 41\.0\] is outside the bounds"),
    ("goal_outside", lambda d: d.update(goal=[81, 0, 10]), r"goal: \[81\.0, 0\.0, 10\.0\] is outside the bounds"),
    ("goal_inside", lambda d: d.update(goal=[25, -15, 10]), r"goal: \[25\.0, -15\.0, 10\.0\] is inside obstacles\[2\] \(sphere"),
    ("start_inflated", lambda d: d.update(start=[12.5, -6.5, 10]),
     r"start: .* is within the clearance \(2\.0 m\) of obstacles\[0\] \(box"),
    ("goal_inflated_prism", lambda d: d.update(goal=[32, 1, 10]), r"goal: .* obstacles\[4\] \(prism"),
    ("start_equals_goal", lambda d: d.update(goal=[0, 0, 10]), r"goal: equals the start"),
    # bounds
    ("bounds_flat", lambda d: d.update(bounds={"min": [0, 0, 0], "max": [0, 10, 10]}),
     r"bounds: max x \(0\.0\) must be greater than min x \(0\.0\)"),
    ("bounds_inverted", lambda d: d.update(bounds={"min": [-20, -30, 40], "max": [80, 30, 0]}),
     r"bounds: max z .* must be greater than min z"),
    # safe_zone
    ("safe_zone_half", lambda d: d["planner"].update(safe_zone=0.5), r"planner\.safe_zone: must be below 0\.5"),
    ("safe_zone_big", lambda d: d["planner"].update(safe_zone=0.9), r"planner\.safe_zone: must be below 0\.5"),
    ("safe_zone_zero", lambda d: d["planner"].update(safe_zone=0), r"planner\.safe_zone: must be > 0"),
    ("sensitivity", lambda d: d["planner"]["densify"].update(sensitivity=1.5), r"planner\.densify\.sensitivity: must be between 0 and 1"),
    ("variation", lambda d: d["planner"]["snake"].update(variation=1.0), r"planner\.snake\.variation: must be between 0 and 1"),
    ("rally_outside", lambda d: d.update(rally=[[0, 0, 10], [0, 0, 99]]), r"rally\[1\]: .* is outside the bounds"),
]


@pytest.mark.parametrize("name,mutate,pattern", CASES, ids=[c[0] for c in CASES])
def test_bad_mapping_gives_one_error_naming_file_and_key(name, mutate, pattern, tmp_path: Path) -> None:
    path = _write(tmp_path, _mutated(mutate), f"{name}.yaml")
    rest = _one_error(path)
    assert re.match(pattern, rest), rest
    # the same mapping as JSON gives the same message
    j = tmp_path / f"{name}.json"
    j.write_text(json.dumps(_mutated(mutate)), encoding="utf-8")
    assert _one_error(j) == rest


@pytest.mark.parametrize("text,pattern", [
    ("clearance_m: .nan", r"clearance_m: must be finite \(got nan\)"),
    ("clearance_m: .inf", r"clearance_m: must be finite \(got inf\)"),
    ("clearance_m: -.Inf", r"clearance_m: must be finite"),
    ("start: [0, .NaN, 10]", r"start\[1\]: must be finite"),
], ids=["nan", "inf", "minus_inf", "nan_in_vector"])
def test_nan_and_inf_in_yaml_are_refused(text: str, pattern: str, tmp_path: Path) -> None:
    d = copy.deepcopy(BASE)
    key = text.split(":")[0]
    del d[key]
    body = yaml.safe_dump(d, sort_keys=False) + text + "\n"
    rest = _one_error(_write(tmp_path, body))
    assert re.match(pattern, rest), rest


def test_nan_in_an_obstacle_names_its_index(tmp_path: Path) -> None:
    rest = _one_error(BAD / "nan_radius.yaml")
    assert rest == "obstacles[0].radius_m: must be finite (got nan)"


def test_invalid_yaml_names_the_line(tmp_path: Path) -> None:
    body = yaml.safe_dump(BASE, sort_keys=False).splitlines()
    body.insert(3, "goal: [50, 0, 10")  # unclosed flow sequence on line 4
    rest = _one_error(_write(tmp_path, "\n".join(body) + "\n"))
    m = re.match(r"line (\d+): invalid YAML \(.+\)$", rest)
    assert m, rest
    assert 4 <= int(m.group(1)) <= 6


def test_invalid_yaml_fixture_names_the_line() -> None:
    rest = _one_error(BAD / "invalid_syntax.yaml")
    m = re.match(r"line (\d+): invalid YAML", rest)
    assert m and int(m.group(1)) in (8, 9), rest  # the brace opens on 8, YAML notices on 9


def test_invalid_json_names_the_line(tmp_path: Path) -> None:
    p = tmp_path / "x.json"
    p.write_text('{\n  "name": "x",\n  "start": [0, 0\n}\n', encoding="utf-8")
    rest = _one_error(p)
    assert re.match(r"line [34]: invalid JSON", rest), rest


def test_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.yaml"
    assert _one_error(p) == "no such file"


@pytest.mark.parametrize("text", ["", "[1, 2]", "just text\n"], ids=["empty", "list", "text"])
def test_top_level_must_be_a_mapping(text: str, tmp_path: Path) -> None:
    assert _one_error(_write(tmp_path, text)).startswith("must be a mapping")


@pytest.mark.parametrize("fixture,want", [
    ("unknown_key.yaml", r"speed_m_s: unknown key"),
    ("negative_radius.yaml", r"obstacles\[3\]\.radius_m: must be > 0 \(got -2\)$"),
    ("self_intersecting.yaml", r"obstacles\[0\]\.polygon: intersects itself$"),
    ("start_in_obstacle.yaml", r"start: \[0\.0, 0\.0, 10\.0\] is inside obstacles\[1\] \(box"),
    ("nan_radius.yaml", r"obstacles\[0\]\.radius_m: must be finite"),
])
def test_bad_fixture_files(fixture: str, want: str) -> None:
    rest = _one_error(BAD / fixture)
    assert re.match(want, rest), rest


# --------------------------------------------------------------------------- bugs the loader lets through


def test_huge_integer_is_a_scenario_error() -> None:
    rest = _one_error(BAD / "huge_integer.yaml")
    assert rest.startswith("obstacles[0].radius_m: ")


def test_unhashable_obstacle_type_is_a_scenario_error() -> None:
    rest = _one_error(BAD / "unhashable_type.yaml")
    assert rest.startswith("obstacles[0].type: must be one of")


def test_out_of_bounds_message_prints_plain_numbers(tmp_path: Path) -> None:
    rest = _one_error(_write(tmp_path, _mutated(lambda d: d.update(start=[0, 0, 41]))))
    assert "np.float64" not in rest
    assert rest.endswith("outside the bounds [-20.0, -30.0, 0.0]..[80.0, 30.0, 40.0]"), rest


def test_huge_integer_in_vehicle_is_a_scenario_error(tmp_path: Path) -> None:
    body = yaml.safe_dump(_mutated(lambda d: d["vehicle"].pop("cruise_speed_m_s")), sort_keys=False)
    body = body.replace("vehicle:\n", "vehicle:\n  cruise_speed_m_s: 1" + "0" * 400 + "\n")
    rest = _one_error(_write(tmp_path, body))
    assert rest.startswith("vehicle.cruise_speed_m_s: ")
