"""Adversarial mission files: the whole flight is proven, and any mission file costs bounded work.

Each test is a reproduction of a way a mission file once broke the planner's
promises (a colliding takeoff climb reported clear, a valid start refused,
unbounded reading or planning, silently accepted duplicate keys), run
through the CLI in-process (``cli.main``) as a user would meet it.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from mbpf_uav.cli import main
from mbpf_uav.errors import MissionBuildError, ScenarioError
from mbpf_uav.flight import check_flight, flown_polyline
from mbpf_uav.limits import LIMITS
from mbpf_uav.mission import mission_from_path
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario, scenario_from_mapping
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, Sphere, World

HOME = {"lat_deg": -35.363261, "lon_deg": 149.165230, "alt_amsl_m": 584.0}
BASE = {
    "home": HOME,
    "start": [0, 0, 10],
    "goal": [60, 0, 15],
    "bounds": {"min": [-10, -30, 0], "max": [80, 30, 40]},
    "clearance_m": 2.0,
    "obstacles": [],
    "planner": {"points": 60, "densify": False},
    "vehicle": {"autopilot": "ardupilot", "end": "land"},
}


def _mission(tmp_path: Path, name: str = "m.yaml", **changes) -> Path:
    d = copy.deepcopy(BASE)
    d.update(changes)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    return p


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- the whole flight


def test_a_sphere_under_the_start_fails_the_climb(tmp_path, capsys) -> None:
    p = _mission(tmp_path, obstacles=[{"type": "sphere", "center": [0, 0, 5], "radius_m": 2}])
    code, out, err = _cli(capsys, "plan", str(p))
    assert code == 2, out + err
    assert "the climb from the launch point at (0, 0) passes within 0.00 m of obstacles[0]" in err
    assert "exactly clear" not in out


def test_a_box_from_the_ground_under_the_start_fails_the_climb_in_every_command(tmp_path, capsys) -> None:
    p = _mission(tmp_path, obstacles=[{"type": "box", "min": [-1, -1, 0], "max": [1, 1, 7]}])
    code, _, err = _cli(capsys, "plan", str(p), "--json")
    assert code == 2 and "the climb from the launch point" in err
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code, _, err = _cli(capsys, "export", str(p), "--format", "all", "-o", str(out_dir))
    assert code == 2 and "the climb from the launch point" in err
    assert list(out_dir.iterdir()) == []  # nothing written
    csv = tmp_path / "sp.csv"
    code, _, err = _cli(capsys, "offboard", str(p), "--dry-run", str(csv))
    assert code == 2 and not csv.exists()


def test_json_reports_the_flights_clearance_not_only_the_paths(tmp_path, capsys) -> None:
    # the path at 10-15 m is 3+ m from a box under the launch point; the climb from the ground is 2.5 m away
    p = _mission(tmp_path, obstacles=[{"type": "box", "min": [-10, 4.5, 0], "max": [-5, 10, 5]}])
    code, out, _ = _cli(capsys, "plan", str(p), "--json")
    doc = json.loads(out)
    assert code == 0 and doc["flight"]["ok"] is True
    path_clear = min(s["min_clearance_m"] for s in doc["stages"][-1:])
    assert doc["flight"]["min_clearance_m"] <= path_clear


def test_no_obstacles_reads_no_obstacles(tmp_path, capsys) -> None:
    code, out, _ = _cli(capsys, "plan", str(_mission(tmp_path)))
    assert code == 0 and "no obstacles" in out and "inf" not in out
    code, out, _ = _cli(capsys, "plan", str(_mission(tmp_path)), "--json")
    assert json.loads(out)["flight"] == {"min_clearance_m": None, "ok": True, "reason": ""}


def test_the_landing_descent_and_the_rtl_legs_are_checked() -> None:
    world = World(obstacles=[Box(min_m=(58, -1, 0), max_m=(62, 1, 5))],
                  bounds=Bounds(min_m=(-10, -30, 0), max_m=(80, 30, 40)), clearance_m=2.0)
    path = np.array([[0.0, 0.0, 10.0], [60.0, 0.0, 10.0]])
    land = check_flight(world, path, VehicleOptions(end="land"))
    assert not land.ok and "vehicle.end: land: the descent at the goal (60, 0)" in land.reason
    assert check_flight(world, path, VehicleOptions(end="loiter")).ok
    tower = World(obstacles=[Box(min_m=(28, -3, 0), max_m=(32, 15, 30))], bounds=world.bounds, clearance_m=2.0)
    above = np.array([[0.0, 0.0, 35.0], [60.0, 0.0, 35.0]])
    rtl = check_flight(tower, above, VehicleOptions(end="rtl", rtl_alt_m=15.0))
    assert rtl.ok  # climbs to max(35, 15) = 35 m and returns over the tower
    low = check_flight(tower, np.array([[0.0, 0.0, 10.0], [0.0, 20.0, 10.0], [60.0, 20.0, 10.0]]),
                       VehicleOptions(end="rtl", rtl_alt_m=15.0))
    assert not low.ok and "return home in a straight line at 15 m" in low.reason
    np.testing.assert_array_equal(low.legs[0], [0, 0, 0])  # the launch ground point first
    np.testing.assert_array_equal(low.legs[-1], [0, 0, 0])  # and the RTL touchdown last


def test_rtl_returns_to_the_launch_point_where_the_vehicle_armed() -> None:
    """Both autopilots set home where they arm: RTL flies back to the launch point, not the origin."""
    wall = World(obstacles=[Box(min_m=(27, 5, 0), max_m=(33, 12, 30))],
                 bounds=Bounds(min_m=(-10, -30, 0), max_m=(80, 30, 40)), clearance_m=2.0)
    path = np.array([[0.0, 20.0, 10.0], [60.0, 20.0, 10.0]])  # launch at (0, 20), 8 m north of the wall
    back = check_flight(wall, path, VehicleOptions(end="rtl", rtl_alt_m=15.0))
    assert back.ok, back.reason  # the return to (0, 20) at 15 m runs along y = 20; (0, 0) would cross the wall
    np.testing.assert_array_equal(back.legs[-1], [0, 20, 0])
    low = np.array([[0.0, 0.0, 10.0], [0.0, 20.0, 10.0], [60.0, 20.0, 10.0]])  # launch at the origin
    crossing = check_flight(wall, low, VehicleOptions(end="rtl", rtl_alt_m=15.0))
    assert not crossing.ok and "to the launch point (0, 0)" in crossing.reason


def test_mission_from_path_refuses_a_flight_check_flight_refuses() -> None:
    world = World(obstacles=[Sphere(center_m=(0, 0, 5), radius_m=2)],
                  bounds=Bounds(min_m=(-10, -30, 0), max_m=(80, 30, 40)), clearance_m=2.0)
    from mbpf_uav.geo import GeoOrigin

    origin = GeoOrigin(**HOME)
    with pytest.raises(MissionBuildError, match=r"the climb from the launch point at \(0, 0\)"):
        mission_from_path(np.array([[0.0, 0.0, 10.0], [60.0, 0.0, 15.0]]), origin, VehicleOptions(), world=world)


def test_a_launch_point_elsewhere_plans_the_first_leg_from_above_it(tmp_path, capsys) -> None:
    # a sphere under the start: launching 20 m west of it is safe, and the path starts above the launch point
    obstacles = [{"type": "sphere", "center": [0, 0, 5], "radius_m": 2}]
    p = _mission(tmp_path, obstacles=obstacles, vehicle={"end": "loiter", "launch": [-5, 20]})
    sc = load_scenario(p)
    res = plan_scenario(sc)
    assert res.ok, res.message
    np.testing.assert_allclose(res.final.points[0], [-5, 20, 10])
    np.testing.assert_allclose(res.final.points[-1], sc.goal_m)
    assert res.flight.ok and res.flight.legs[0].tolist() == [-5, 20, 0]
    # lat/lon form: the same point
    from mbpf_uav.geo import GeoOrigin, enu_to_geodetic

    lat, lon, _ = enu_to_geodetic(GeoOrigin(**HOME), np.array([[-5.0, 20.0, 0.0]]))
    q = _mission(tmp_path, "ll.yaml", obstacles=obstacles,
                 vehicle={"launch": {"lat_deg": float(lat[0]), "lon_deg": float(lon[0])}})
    np.testing.assert_allclose(load_scenario(q).vehicle.launch, (-5, 20), atol=1e-6)


def test_offboard_streams_exactly_the_checked_climb(tmp_path, capsys) -> None:
    # takeoff_alt_m above the path's first altitude: the mission climbs to 20 m, then descends to 10 m
    p = _mission(tmp_path, vehicle={"takeoff_alt_m": 20, "end": "loiter"})
    csv = tmp_path / "sp.csv"
    code, _, err = _cli(capsys, "offboard", str(p), "--dry-run", str(csv))
    assert code == 0, err
    first = csv.read_text().splitlines()[1].split(",")
    assert float(first[1]) == pytest.approx(0) and float(first[2]) == pytest.approx(0)
    assert float(first[3]) == pytest.approx(-20.0)  # NED down: the top of the checked climb


# --------------------------------------------------------------------------- the endpoint rule


@pytest.mark.parametrize("gap_m", [2.0000001, 2.001, 2.01])
def test_a_start_just_beyond_the_clearance_plans(tmp_path, capsys, gap_m) -> None:
    p = _mission(tmp_path, start=[0, 0, 10], goal=[60, 0, 10],
                 obstacles=[{"type": "sphere", "center": [0, 2 + gap_m, 10], "radius_m": 2}],
                 vehicle={"end": "loiter"})
    code, out, err = _cli(capsys, "plan", str(p))
    assert code == 0, out + err


def test_a_start_exactly_at_the_clearance_names_the_rule(tmp_path, capsys) -> None:
    p = _mission(tmp_path, obstacles=[{"type": "sphere", "center": [0, 4, 10], "radius_m": 2}])
    code, _, err = _cli(capsys, "plan", str(p))
    assert code == 1 and "start" in err and "must be more than clearance_m away" in err


# --------------------------------------------------------------------------- bounded work


def _one_line_error(capsys, path: Path, *expected: str) -> str:
    code, _, err = _cli(capsys, "plan", str(path))
    assert code == 1, err
    assert err.count("\n") == 1 and len(err) < 400, err
    for e in expected:
        assert e in err, err
    return err


def test_a_yaml_alias_bomb_is_refused_without_expanding_it(tmp_path, capsys) -> None:
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines) + "\nhome: *a9\n", encoding="utf-8")
    _one_line_error(capsys, p, "aliases (*name) are not allowed")


def test_a_5000_vertex_prism_names_the_limit(tmp_path, capsys) -> None:
    t = np.linspace(0, 2 * np.pi, 5000, endpoint=False)
    poly = np.column_stack([30 + 5 * np.cos(t), 5 * np.sin(t)]).round(4).tolist()
    p = _mission(tmp_path, obstacles=[{"type": "prism", "polygon": poly, "z_min_m": 0, "z_max_m": 20}])
    _one_line_error(capsys, p, "obstacles[0].polygon", "polygon_vertices is 100")


def test_an_11_mb_file_is_refused_before_it_is_parsed(tmp_path, capsys) -> None:
    p = tmp_path / "big.yaml"
    body = "".join(f"  - {{type: sphere, center: [{i % 400}, {i // 400}, 5], radius_m: 0.1}}\n" for i in range(200_000))
    p.write_text(yaml.safe_dump(BASE).replace("obstacles: []\n", "") + "obstacles:\n" + body, encoding="utf-8")
    assert p.stat().st_size > 10_000_000
    _one_line_error(capsys, p, "the mission file limit file_bytes")


def test_too_many_obstacles_names_the_limit(tmp_path, capsys) -> None:
    obs = [{"type": "sphere", "center": [30, 0, 30], "radius_m": 1} for _ in range(LIMITS.obstacles + 1)]
    _one_line_error(capsys, _mission(tmp_path, obstacles=obs), "obstacles: has 5001 entries", "limit obstacles")


def test_a_goal_9000_km_away_names_the_limit(tmp_path, capsys) -> None:
    p = _mission(tmp_path, goal=[9_000_000, 0, 15], bounds={"min": [-10, -30, 0], "max": [9_000_010, 30, 40]})
    _one_line_error(capsys, p, "goal[0]", "extent_m")


@pytest.mark.parametrize(("planner", "expected"), [
    ({"points": 100_000_000_000}, "planner.points: must be <= 10000"),
    ({"snake": {"spacing_m": 0.0001}}, "planner.snake.spacing_m: must be within [0.1, "),
    ({"points": 10_000, "densify": {"sensitivity": 0.001}}, "densified_points"),
    ({"max_iterations": 10**9}, "planner.max_iterations: must be <= 1000"),
])
def test_planner_settings_past_the_limits_are_refused(tmp_path, capsys, planner, expected) -> None:
    _one_line_error(capsys, _mission(tmp_path, planner=planner), expected)


@pytest.mark.parametrize("kind", ["dev_zero", "fifo", "directory"])
def test_a_mission_path_that_is_not_a_regular_file_never_blocks(tmp_path, capsys, kind) -> None:
    if kind == "dev_zero":
        p = Path("/dev/zero")
    elif kind == "fifo":
        p = tmp_path / "pipe.yaml"
        os.mkfifo(p)  # nobody writes to it: opening it to read would block forever
    else:
        p = tmp_path / "dir.yaml"
        p.mkdir()
    _one_line_error(capsys, p, "not a regular file")


# --------------------------------------------------------------------------- keys and numbers


def test_duplicate_yaml_keys_are_an_error_naming_the_key(tmp_path, capsys) -> None:
    p = tmp_path / "dup.yaml"
    p.write_text(yaml.safe_dump(BASE) + "clearance_m: 0.1\n", encoding="utf-8")
    _one_line_error(capsys, p, "duplicate key 'clearance_m'")
    q = tmp_path / "nested.yaml"
    q.write_text(yaml.safe_dump(BASE).replace("end: land", "end: land\n  end: rtl"), encoding="utf-8")
    _one_line_error(capsys, q, "duplicate key 'end'")


def test_duplicate_json_keys_are_an_error_naming_the_key(tmp_path, capsys) -> None:
    p = tmp_path / "dup.json"
    text = json.dumps(BASE)
    p.write_text(text[:-1] + ', "clearance_m": 0.1}', encoding="utf-8")
    _one_line_error(capsys, p, "duplicate key 'clearance_m'")


def test_yaml_1_2_exponent_numbers_are_numbers(tmp_path) -> None:
    p = tmp_path / "exp.yaml"
    p.write_text(yaml.safe_dump(BASE).replace("clearance_m: 2.0", "clearance_m: 2e0")
                 .replace("points: 60", "points: 60"), encoding="utf-8")
    assert load_scenario(p).world.clearance_m == 2.0
    d = copy.deepcopy(BASE)
    text = yaml.safe_dump(d).replace("clearance_m: 2.0", "clearance_m: 1.5e+0")
    p.write_text(text, encoding="utf-8")
    assert load_scenario(p).world.clearance_m == 1.5


def test_a_misspelt_fence_key_fails_plan(tmp_path, capsys) -> None:
    p = _mission(tmp_path, fence={"inclusoin": True})
    _one_line_error(capsys, p, "fence.inclusoin: unknown key")


def test_every_section_is_validated_at_load() -> None:
    for section, bad, expected in (("vehicle", {"end": "crash"}, "vehicle.end"),
                                   ("vehicle", {"launch": [0]}, "vehicle.launch"),
                                   ("fence", {"no_fly": "yes"}, "fence.no_fly"),
                                   ("rally", [[0, 0]], "rally[0]")):
        d = copy.deepcopy(BASE)
        d[section] = bad
        with pytest.raises(ScenarioError, match="^" + re.escape(f"m.yaml: {expected}")):
            scenario_from_mapping(d, source="m.yaml")


# --------------------------------------------------------------------------- property: every ok flight is safe


def _dense_distance(obstacles, points: np.ndarray) -> np.ndarray:
    """Independent distance from points to spheres and boxes, analytically (no World)."""
    best = np.full(len(points), np.inf)
    for ob in obstacles:
        if ob["type"] == "sphere":
            d = np.linalg.norm(points - np.asarray(ob["center"], float), axis=1) - ob["radius_m"]
        else:
            lo, hi = np.asarray(ob["min"], float), np.asarray(ob["max"], float)
            if lo[2] <= 0:  # a box on the ground goes on below it (as World extends it)
                lo[2] = -1e4
            q = np.maximum(np.maximum(lo - points, points - hi), 0.0)
            d = np.linalg.norm(q, axis=1)
        best = np.minimum(best, d)
    return best


def _dense_samples(legs: np.ndarray, step_m: float = 0.05) -> np.ndarray:
    out = [legs[:1]]
    for a, b in zip(legs[:-1], legs[1:], strict=True):
        k = max(1, math.ceil(np.linalg.norm(b - a) / step_m))
        out.append(a + (np.arange(1, k + 1)[:, None] / k) * (b - a))
    return np.vstack(out)


_sphere = st.builds(lambda x, y, z, r: {"type": "sphere", "center": [x, y, z], "radius_m": r},
                    st.floats(-5, 55), st.floats(-15, 15), st.floats(0, 25), st.floats(0.5, 6))
_box = st.builds(lambda x, y, w, h: {"type": "box", "min": [x, y, 0], "max": [x + w, y + w, h]},
                 st.floats(-5, 50), st.floats(-15, 10), st.floats(1, 8), st.floats(2, 30))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(obstacles=st.lists(st.one_of(_sphere, _box), max_size=4),
       start_z=st.floats(3, 20), goal_z=st.floats(3, 20), end=st.sampled_from(["land", "rtl", "loiter"]),
       takeoff=st.one_of(st.none(), st.floats(2, 25)), rtl_alt=st.floats(5, 38))
def test_every_ok_flight_is_clear_by_a_dense_independent_check(tmp_path_factory, capsys, obstacles, start_z,
                                                               goal_z, end, takeoff, rtl_alt) -> None:
    d = copy.deepcopy(BASE)
    d.update(start=[0, 0, start_z], goal=[50, 0, goal_z], obstacles=obstacles,
             bounds={"min": [-10, -20, 0], "max": [60, 20, 40]}, planner={"points": 40, "densify": False})
    d["vehicle"] = {"end": end, "rtl_alt_m": rtl_alt, **({"takeoff_alt_m": takeoff} if takeoff else {})}
    p = tmp_path_factory.mktemp("prop") / "m.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    code, out, err = _cli(capsys, "plan", str(p), "--json")
    assert code in (0, 1, 2), err
    event(f"exit {code}")
    if code != 0:
        return
    sc = load_scenario(p)
    path = plan_scenario(sc).final.points
    np.testing.assert_allclose(np.asarray(json.loads(out)["path"], dtype=float), path, atol=1e-3)
    # The flight as written down here, independently of flight.py: straight up from the ground
    # below the start to the takeoff altitude, the path, then the end action.
    up = takeoff if takeoff else path[0, 2]
    legs = [[path[0, 0], path[0, 1], 0.0], [path[0, 0], path[0, 1], up], *path.tolist()]
    gx, gy, gz = path[-1]
    if end == "land":
        legs.append([gx, gy, 0.0])
    elif end == "rtl":
        z = max(gz, rtl_alt)
        legs += [[gx, gy, z], [path[0, 0], path[0, 1], z], [path[0, 0], path[0, 1], 0.0]]
    legs = np.asarray(legs, dtype=float)
    np.testing.assert_allclose(flown_polyline(path, sc.vehicle)[0][[0, -1]], legs[[0, -1]], atol=1e-9)
    samples = _dense_samples(legs)
    lo, hi = np.array([-10, -20, 0]) - 1e-9, np.array([60, 20, 40]) + 1e-9
    assert np.all((samples >= lo) & (samples <= hi))
    if obstacles:
        assert float(_dense_distance(obstacles, samples).min()) > 2.0 - 1e-9
