"""mission.py and geofence.py: safe decimation, exact item fields, autopilot shapes, fences, rally."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mbpf_uav.errors import MissionBuildError, ScenarioError
from mbpf_uav.geo import GeoOrigin, geodetic_to_enu
from mbpf_uav.geofence import FenceOptions, fence_crossings, fence_zones
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mission import (
    MissionPlan,
    decimate,
    home_item,
    mission_for_scenario,
    mission_from_path,
    shape_for,
    to_mavlink_items,
)
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, Cylinder, Sphere, World

HOME = GeoOrigin(lat_deg=-35.3632617, lon_deg=149.1652374, alt_amsl_m=584.0)
BOUNDS = Bounds(min_m=(-20.0, -60.0, 0.0), max_m=(140.0, 60.0, 60.0))


def densify(corners, per_leg: int) -> np.ndarray:
    corners = np.asarray(corners, dtype=float)
    pts = [a + (b - a) * s for a, b in zip(corners[:-1], corners[1:]) for s in np.linspace(0, 1, per_leg, endpoint=False)]
    return np.vstack([*pts, corners[-1]])


def point_to_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point (M, 3) to the polyline (N, 3)."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    t = np.clip(np.einsum("mnk,nk->mn", p[:, None, :] - a[None], d) / np.maximum((d * d).sum(1), 1e-18), 0, 1)
    foot = a[None] + t[..., None] * d[None]
    return np.linalg.norm(p[:, None, :] - foot, axis=2).min(axis=1)


@pytest.fixture(scope="module")
def world() -> World:
    return World(
        obstacles=[
            Box(min_m=(20.0, -6.0, 0.0), max_m=(32.0, 6.0, 40.0), no_fly=True),
            Cylinder(center_m=(70.0, 12.0), radius_m=5.0, z_min_m=0.0, z_max_m=50.0),
            Sphere(center_m=(105.0, -4.0, 12.0), radius_m=4.0),
        ],
        bounds=BOUNDS,
        clearance_m=2.0,
    )


@pytest.fixture(scope="module")
def dense_path(world) -> np.ndarray:
    """A 255-point planned path around the three obstacles (every segment free)."""
    corners = [[0, 0, 10], [17, -9.5, 11], [35, -9.5, 12], [70, 2, 14], [100, 4.5, 12], [130, 0, 10]]
    base = densify(corners, 51)[:255]
    base[-1] = corners[-1]
    # a little wiggle like a snake-smoothed path, kept small enough to stay free
    wiggle = 0.15 * np.sin(np.linspace(0, 40, len(base)))
    base[1:-1, 1] += wiggle[1:-1]
    assert len(base) == 255 and world.path_free(base)
    return base


# --------------------------------------------------------------------------- decimation


def test_255_point_path_becomes_a_compact_safe_mission_on_the_path(world, dense_path):
    plan = mission_from_path(dense_path, HOME, VehicleOptions(), world=world)
    kept = plan.waypoints_enu
    assert len(kept) <= 12, len(kept)
    assert len(plan.mission) <= len(kept) + 4  # home, takeoff, speed, waypoints, end
    assert np.array_equal(kept[0], dense_path[0]) and np.array_equal(kept[-1], dense_path[-1])
    assert world.path_free(kept)  # exactly, not sampled
    # every exported waypoint, converted back to ENU, lies on the planned path within the tolerance
    wps = [it for it in plan.mission if it.command == Cmd.NAV_WAYPOINT and it.frame == Frame.GLOBAL_RELATIVE_ALT_INT]
    back = geodetic_to_enu(HOME, [w.lat_deg for w in wps], [w.lon_deg for w in wps], [w.z for w in wps])
    assert point_to_polyline(back, dense_path).max() <= 0.5
    assert point_to_polyline(back, dense_path).max() < 0.01  # they are path vertices, up to degE7
    # and the dropped vertices stay within the tolerance of the mission
    assert point_to_polyline(dense_path, kept).max() <= 0.5 + 1e-9


def test_decimation_never_cuts_a_corner_through_an_obstacle(world):
    # hugging the box at 3 m, with a tolerance so large that only safety decides
    path = densify([[0, 0, 10], [17, -9, 10], [35, -9, 10], [35, 9, 10], [45, 9, 10]], 30)
    assert world.path_free(path)
    kept = decimate(path, world, tolerance_m=100.0)
    assert world.path_free(kept)
    assert len(kept) >= 3
    assert not world.path_free(np.vstack([path[0], path[-1]]))  # the straight chord would collide


@pytest.mark.parametrize(("amplitude", "expect_two"), [(0.2, True), (1.5, False)])
def test_tolerance_decides_in_free_space(amplitude, expect_two):
    empty = World(obstacles=[], bounds=BOUNDS, clearance_m=2.0)
    x = np.linspace(0, 100, 101)
    path = np.column_stack([x, amplitude * np.sin(x / 5.0), np.full_like(x, 10.0)])
    kept = decimate(path, empty, tolerance_m=0.5)
    assert (len(kept) == 2) is expect_two
    assert point_to_polyline(path, kept).max() <= 0.5 + 1e-9


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 120), st.floats(-50, 50), st.floats(3, 55)), min_size=2, max_size=30),
       st.floats(0.05, 5.0))
def test_decimation_invariants_on_random_free_paths(world, corners, tol):
    path = np.asarray(corners, dtype=float)
    if not world.path_free(path):
        with pytest.raises(MissionBuildError, match="not collision-free"):
            decimate(path, world, tol)
        return
    kept = decimate(path, world, tol)
    assert np.array_equal(kept[0], path[0]) and np.array_equal(kept[-1], path[-1])
    # a subsequence of the path's vertices, in order
    pos = 0
    for k in kept:  # each kept vertex is found at or after the previous one
        while pos < len(path) and not np.array_equal(path[pos], k):
            pos += 1
        assert pos < len(path)
    assert world.path_free(kept)
    assert point_to_polyline(path, kept).max() <= tol + 1e-9


def test_unsafe_input_path_is_refused_naming_the_segment(world):
    with pytest.raises(MissionBuildError, match=r"path segment 0 .* not collision-free with the clearance 2 m"):
        decimate(np.array([[0.0, 0.0, 10.0], [50.0, 0.0, 10.0]]), world)


def test_a_world_is_required_to_decimate():
    with pytest.raises(MissionBuildError, match="world is needed"):
        mission_from_path(np.array([[0, 0, 10], [5, 0, 10], [10, 0, 10.0]]), HOME, VehicleOptions())
    plan = mission_from_path(np.array([[0, 0, 10], [10, 0, 10.0]]), HOME, VehicleOptions())
    assert len(plan.waypoints_enu) == 2


def test_too_many_items_is_refused_with_the_numbers(world):
    x = np.linspace(0, 15, 61)
    zigzag = np.column_stack([x, 5 * (np.arange(61) % 2) - 30, np.full_like(x, 10.0)])
    with pytest.raises(MissionBuildError, match=r"needs \d+ items .* vehicle\.max_items allows 20 for px4"):
        mission_from_path(zigzag, HOME, VehicleOptions(autopilot="px4", max_items=20), world=world)


# --------------------------------------------------------------------------- items


def check_mission_items(items: list[MissionItemInt], *, home: bool) -> None:
    assert [it.seq for it in items] == list(range(len(items)))
    assert sum(it.current == 1 for it in items) == 1
    assert items[1 if home else 0].current == 1
    for it in items:
        assert it.autocontinue == 1 and it.mission_type == MissionType.MISSION
        assert all(math.isfinite(v) for v in (it.param1, it.param2, it.param3, it.param4, it.z))
        assert isinstance(it.x, int) and isinstance(it.y, int)
        assert -900_000_000 <= it.x <= 900_000_000 and -1_800_000_000 <= it.y <= 1_800_000_000
    # Position items in frame 6; DO_CHANGE_SPEED and RTL in frame 2 (MAV_FRAME_MISSION): PX4 refuses
    # a command without a position in a global frame (MAV_MISSION_UNSUPPORTED, seen on the real one).
    positionless = (Cmd.DO_CHANGE_SPEED, Cmd.NAV_RETURN_TO_LAUNCH)
    body = items[1:] if home else items
    if home:
        assert items[0].frame == Frame.GLOBAL_INT
    assert {it.frame for it in body if it.command in positionless} == {Frame.MISSION}
    assert {it.frame for it in body if it.command not in positionless} == {Frame.GLOBAL_RELATIVE_ALT_INT}


def test_exact_fields_for_ardupilot(world, dense_path):
    opts = VehicleOptions(cruise_speed_m_s=7.5, acceptance_radius_m=1.5, hold_s=2.0, end="loiter")
    plan = mission_from_path(dense_path, HOME, opts, world=world)
    items = to_mavlink_items(plan)
    check_mission_items(items, home=True)
    h, takeoff, speed = items[0], items[1], items[2]
    assert h == home_item(HOME)
    assert (h.command, h.x, h.y, h.z) == (Cmd.NAV_WAYPOINT, -353632617, 1491652374, 584.0)
    assert takeoff.command == Cmd.NAV_TAKEOFF and takeoff.z == 10.0
    assert (takeoff.x, takeoff.y) == (h.x, h.y)  # the start is at home here
    assert (speed.command, speed.param1, speed.param2, speed.param3) == (Cmd.DO_CHANGE_SPEED, 1.0, 7.5, -1.0)
    wps = items[3:-1]
    assert all(w.command == Cmd.NAV_WAYPOINT and w.param1 == 2.0 and w.param2 == 1.5 and w.param4 == 0.0
               for w in wps)
    # the first vertex is the takeoff position, so the first waypoint is the second vertex
    assert len(wps) == len(plan.waypoints_enu) - 1
    assert items[-1].command == Cmd.NAV_LOITER_UNLIM  # the return home is blocked by the no-fly box
    assert plan.takeoff_alt_m == 10.0


def test_ardupilot_and_px4_differ_only_by_the_home_item(world, dense_path):
    ap = mission_from_path(dense_path, HOME, VehicleOptions(autopilot="ardupilot"), world=world)
    px = mission_from_path(dense_path, HOME, VehicleOptions(autopilot="px4"), world=world)
    a, p = to_mavlink_items(ap), to_mavlink_items(px)
    check_mission_items(p, home=False)
    assert len(a) == len(p) + 1
    from dataclasses import replace

    assert [replace(it, seq=it.seq - 1) for it in a[1:]] == p
    assert all(it.frame != Frame.GLOBAL_INT for it in p)


def test_takeoff_altitude_option_adds_the_start_as_first_waypoint(world, dense_path):
    plan = mission_from_path(dense_path, HOME, VehicleOptions(autopilot="px4", takeoff_alt_m=5.0), world=world)
    items = to_mavlink_items(plan)
    assert items[0].command == Cmd.NAV_TAKEOFF and items[0].z == 5.0
    first_wp = items[2]
    assert first_wp.command == Cmd.NAV_WAYPOINT and first_wp.z == pytest.approx(dense_path[0, 2])
    assert len([i for i in items if i.command == Cmd.NAV_WAYPOINT]) == len(plan.waypoints_enu)


def test_blocked_climb_after_takeoff_is_refused():
    roof = World(obstacles=[Box(min_m=(-5.0, -5.0, 20.0), max_m=(5.0, 5.0, 22.0))], bounds=BOUNDS, clearance_m=1.0)
    path = np.array([[0.0, 0.0, 30.0], [40.0, 0.0, 30.0]])
    with pytest.raises(MissionBuildError, match="climb from the takeoff position"):
        mission_from_path(path, HOME, VehicleOptions(takeoff_alt_m=10.0), world=roof)


def test_takeoff_must_be_above_home():
    with pytest.raises(MissionBuildError, match="takeoff altitude must be above home"):
        mission_from_path(np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]), HOME, VehicleOptions())


@pytest.mark.parametrize("end", ["rtl", "land", "loiter"])
def test_end_actions(end):
    path = np.array([[0.0, 0.0, 10.0], [30.0, 40.0, 15.0]])
    items = to_mavlink_items(mission_from_path(path, HOME, VehicleOptions(end=end, autopilot="px4")))
    last, goal = items[-1], items[-2]
    assert goal.command == Cmd.NAV_WAYPOINT and goal.z == 15.0
    if end == "rtl":
        assert (last.command, last.x, last.y) == (Cmd.NAV_RETURN_TO_LAUNCH, 0, 0)
    elif end == "land":
        assert (last.command, last.x, last.y, last.z) == (Cmd.NAV_LAND, goal.x, goal.y, 0.0)
    else:
        assert (last.command, last.x, last.y, last.z) == (Cmd.NAV_LOITER_UNLIM, goal.x, goal.y, 15.0)


def test_shape_for_moves_between_autopilots_and_keeps_one_current():
    body = [MissionItemInt(seq=i, frame=6, command=16, current=0, x=1, y=2, z=3.0) for i in range(3)]
    ap = shape_for(body, "ardupilot", HOME)
    assert [i.seq for i in ap] == [0, 1, 2, 3] and [i.current for i in ap] == [0, 1, 0, 0]
    px = shape_for(ap, "px4", None, has_home=True)
    assert [i.seq for i in px] == [0, 1, 2] and [i.current for i in px] == [1, 0, 0]
    with pytest.raises(MissionBuildError, match="unknown autopilot"):
        shape_for(body, "inav", HOME)


# --------------------------------------------------------------------------- fence and rally


def test_fence_and_rally_items(world, dense_path):
    plan = mission_from_path(dense_path, HOME, VehicleOptions(), world=world, fence=FenceOptions(),
                             rally=[(0.0, 0.0, 30.0), (120.0, 40.0, 25.0)])
    fence = to_mavlink_items(plan, MissionType.FENCE)
    assert [it.seq for it in fence] == list(range(len(fence)))
    assert sum(it.current for it in fence) == 1 and fence[0].current == 1
    assert all(it.mission_type == MissionType.FENCE for it in fence)
    cmds = [it.command for it in fence]
    assert cmds == [Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + [Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION] * 4
    assert all(it.param1 == 4.0 for it in fence)
    back = geodetic_to_enu(HOME, [f.lat_deg for f in fence[:4]], [f.lon_deg for f in fence[:4]], [0] * 4)
    assert np.allclose(back[:, :2], [[-20, -60], [140, -60], [140, 60], [-20, 60]], atol=0.01)
    rally = to_mavlink_items(plan, MissionType.RALLY)
    assert [(r.seq, r.command, r.mission_type, r.z) for r in rally] == [
        (0, Cmd.NAV_RALLY_POINT, MissionType.RALLY, 30.0), (1, Cmd.NAV_RALLY_POINT, MissionType.RALLY, 25.0)]
    assert rally[0].current == 1 and rally[1].current == 0


def test_no_fly_circles_and_margins():
    w = World(obstacles=[Cylinder(center_m=(50.0, 30.0), radius_m=5.0, z_min_m=0, z_max_m=30, no_fly=True),
                         Sphere(center_m=(80.0, -30.0, 10.0), radius_m=3.0, no_fly=True),
                         Sphere(center_m=(80.0, 30.0, 10.0), radius_m=3.0)],
              bounds=BOUNDS, clearance_m=1.0)
    zones = fence_zones(w, FenceOptions(inclusion=False, exclusion_margin_m=2.0))
    assert [(z.inclusion, z.center_m, z.radius_m, z.source) for z in zones] == [
        (False, (50.0, 30.0), 7.0, "obstacles[0]"), (False, (80.0, -30.0), 5.0, "obstacles[1]")]
    plan = mission_from_path(np.array([[0.0, 0, 10], [120.0, 0, 10]]), HOME, VehicleOptions(), world=w,
                             fence=FenceOptions(inclusion=False))
    assert [(f.command, f.param1) for f in plan.fence] == [(Cmd.NAV_FENCE_CIRCLE_EXCLUSION, 5.0),
                                                         (Cmd.NAV_FENCE_CIRCLE_EXCLUSION, 3.0)]


def test_a_path_over_a_no_fly_obstacle_is_refused():
    low = World(obstacles=[Box(min_m=(40.0, -5.0, 0.0), max_m=(50.0, 5.0, 8.0), no_fly=True)], bounds=BOUNDS,
                clearance_m=2.0)
    over = np.array([[0.0, 0.0, 20.0], [100.0, 0.0, 20.0]])
    # Fences are 2D, so the world plans around a no-fly obstacle at every altitude,
    # and a path over it is refused before any fence is built.
    assert not low.path_free(over)
    with pytest.raises(MissionBuildError):
        mission_from_path(over, HOME, VehicleOptions(end="land"), world=low, fence=FenceOptions())
    around = np.array([[0.0, 0.0, 20.0], [45.0, 10.0, 20.0], [100.0, 0.0, 20.0]])
    assert low.path_free(around)
    plan = mission_from_path(around, HOME, VehicleOptions(end="land"), world=low, fence=FenceOptions())
    assert len(plan.fence) == 4 + 4  # the inclusion polygon and the obstacle's exclusion polygon


def test_rtl_end_is_refused_when_the_straight_return_home_collides():
    wall = World(obstacles=[Box(min_m=(40.0, -30.0, 0.0), max_m=(42.0, 30.0, 30.0))], bounds=BOUNDS,
                 clearance_m=2.0)
    path = np.array([[0.0, 0.0, 40.0], [100.0, 0.0, 40.0], [100.0, 0.0, 10.0]])
    assert wall.path_free(path)
    with pytest.raises(MissionBuildError, match=r"vehicle.end: rtl: .* straight line at 15 m above home"):
        mission_from_path(path, HOME, VehicleOptions(end="rtl"), world=wall)
    assert mission_from_path(path, HOME, VehicleOptions(end="land"), world=wall)
    assert mission_from_path(path, HOME, VehicleOptions(end="rtl", rtl_alt_m=35.0), world=wall)
    with pytest.raises(MissionBuildError, match=r"straight line at 30 m above home"):  # PX4 multicopter default
        mission_from_path(path, HOME, VehicleOptions(end="rtl", autopilot="px4"), world=wall)
    assert mission_from_path(path, HOME, VehicleOptions(end="rtl", autopilot="px4", rtl_alt_m=35.0), world=wall)


def test_home_outside_the_inclusion_fence_is_refused():
    w = World(obstacles=[], bounds=Bounds(min_m=(10.0, 10.0, 0.0), max_m=(90.0, 90.0, 50.0)), clearance_m=1.0)
    path = np.array([[20.0, 20.0, 10.0], [80.0, 80.0, 10.0]])
    with pytest.raises(MissionBuildError, match="home .* outside the inclusion fence"):
        mission_from_path(path, HOME, VehicleOptions(), world=w, fence=FenceOptions())
    assert mission_from_path(path, HOME, VehicleOptions(), world=w, fence=FenceOptions(inclusion_margin_m=15.0))


def test_fence_crossings_in_plan_view():
    zones = fence_zones(World(obstacles=[Box(min_m=(10.0, -1.0, 0.0), max_m=(12.0, 1.0, 5.0), no_fly=True)],
                              bounds=BOUNDS, clearance_m=0.0), FenceOptions())
    ok = np.array([[0.0, 5.0, 10.0], [30.0, 5.0, 10.0]])
    through = np.array([[0.0, 0.0, 10.0], [30.0, 0.0, 10.0]])  # both ends outside, the leg crosses
    out = np.array([[0.0, 0.0, 10.0], [0.0, 200.0, 10.0]])
    assert fence_crossings(ok, zones) == []
    assert [(k, z.source) for k, z in fence_crossings(through, zones)] == [(0, "obstacles[0]")]
    assert [(k, z.source) for k, z in fence_crossings(out, zones)] == [(0, "bounds")]


def test_a_leg_across_the_notch_of_a_concave_inclusion_fence_leaves_it():
    """Both ends inside a U-shaped inclusion fence, the leg between them across the notch: outside."""
    from mbpf_uav.geofence import FenceZone

    u = FenceZone(inclusion=True, polygon_m=np.array([[0, 0], [30, 0], [30, 30], [20, 30], [20, 10], [10, 10],
                                                      [10, 30], [0, 30]], dtype=float), source="its fence item 0")
    across = np.array([[5.0, 25.0, 10.0], [25.0, 25.0, 10.0]])  # from the left arm to the right one
    along = np.array([[5.0, 25.0, 10.0], [5.0, 5.0, 10.0], [25.0, 5.0, 10.0], [25.0, 25.0, 10.0]])
    assert [(k, z.source) for k, z in fence_crossings(across, [u])] == [(0, "its fence item 0")]
    assert fence_crossings(along, [u]) == []


# --------------------------------------------------------------------------- scenario


def scenario_mapping(**extra):
    data = {
        "name": "unit",
        "home": {"lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg, "alt_amsl_m": HOME.alt_amsl_m},
        "bounds": {"min": [-20, -60, 0], "max": [140, 60, 60]},
        "clearance_m": 2.0,
        "start": [0, 0, 10],
        "goal": [120, 0, 10],
        "obstacles": [{"type": "box", "min": [40, 20, 0], "max": [50, 30, 30], "no_fly": True}],
        "vehicle": {"autopilot": "px4", "cruise_speed_m_s": 6.0},
    }
    data.update(extra)
    return data


def test_mission_for_scenario_uses_vehicle_fence_and_rally():
    sc = scenario_from_mapping(scenario_mapping(fence={"inclusion": True}, rally=[[0, 0, 30]]), source="m.yaml")
    plan = mission_for_scenario(sc, np.array([sc.start_m, sc.goal_m]))
    assert isinstance(plan, MissionPlan) and plan.autopilot == "px4"
    assert plan.mission[1].param2 == 6.0
    assert len(plan.fence) == 8 and len(plan.rally) == 1
    none = mission_for_scenario(scenario_from_mapping(scenario_mapping()), np.array([sc.start_m, sc.goal_m]))
    assert none.fence == () and none.rally == ()


@pytest.mark.parametrize(("fence", "message"), [
    ({"inclusion": "yes"}, r"m\.yaml: fence\.inclusion: must be true or false"),
    ({"exclusion_margin_m": -1}, r"m\.yaml: fence\.exclusion_margin_m: must be >= 0"),
    ({"polygon": []}, r"m\.yaml: fence\.polygon: unknown key"),
])
def test_bad_fence_section_names_the_file_and_key(fence, message):
    # the fence is validated with the rest of the file, when it is loaded (not at export time)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_mapping(scenario_mapping(fence=fence), source="m.yaml")
