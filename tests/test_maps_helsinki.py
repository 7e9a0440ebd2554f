"""Real OpenStreetMap data: central Helsinki (tests/fixtures/Helsinki.osm.pbf, 446 building areas).

Plans across it south-west to north-east in 3-D and checks the final path
exactly against the imported prisms, twice: with the world's exact test, and
with an independent shapely test that no part of a segment within a prism's
height range crosses its footprint; and the same in 2-D at 20 m
(``planner: {mode: 2d, altitude_m: 20}``), where the path must go around
every building that reaches 20 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon
from shapely.ops import unary_union

from mbpf_uav.importers.osm import read_osm
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario
from mbpf_uav.world import World

FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture(scope="module")
def helsinki():
    return load_scenario(FIXTURES / "maps" / "helsinki.yaml")


def test_every_building_area_is_read(helsinki) -> None:
    raw = read_osm(str(FIXTURES / "Helsinki.osm.pbf"), most_bytes=1 << 30)
    assert len(raw) == 446 and all(f.geometry is not None for f in raw)
    assert sum("building:levels" in f.tags for f in raw) == 149
    assert sum("height" in f.tags for f in raw) == 16
    (rep,) = helsinki.imports
    assert (rep.features, rep.loaded, rep.outside, rep.skipped) == (446, 446, 0, ())
    assert dict(rep.rules) == {"height": 16, "levels": 138, "default": 292}
    assert rep.obstacles == len(helsinki.world.obstacles) > 446  # courtyards cut into pieces


def test_prisms_cover_exactly_the_osm_footprints(helsinki) -> None:
    from mbpf_uav.importers import _to_enu

    raw = read_osm(str(FIXTURES / "Helsinki.osm.pbf"), most_bytes=1 << 30)
    enu = _to_enu(np.array([f.geometry for f in raw], dtype=object), helsinki.origin)
    footprints = unary_union([shapely.make_valid(g) for g in enu])
    prisms = unary_union([Polygon(p.polygon_m) for p in helsinki.world.obstacles])
    assert footprints.difference(prisms).area < 1e-3  # nothing lost
    # nothing added beyond the documented simplification growth (2 x 0.2 m; one building has 110 vertices)
    assert prisms.difference(footprints.buffer(0.4 + 1e-6, join_style="mitre")).area < 1e-6
    assert all(len(p.polygon_m) <= 100 for p in helsinki.world.obstacles)


def test_plan_across_helsinki_in_3d_is_exactly_clear(helsinki) -> None:
    result = plan_scenario(helsinki)
    assert result.ok, result.message
    pts = result.final.points
    assert np.allclose(pts[0], helsinki.start_m) and np.allclose(pts[-1], helsinki.goal_m)
    world = helsinki.world
    fresh = World(obstacles=world.obstacles, bounds=world.bounds, clearance_m=world.clearance_m)
    assert fresh.path_free(pts)
    assert fresh.path_min_clearance(pts) > world.clearance_m
    _assert_no_segment_enters(pts, world.obstacles)
    # it had to deal with buildings: the straight line at 20 m runs through some
    straight = np.array([helsinki.start_m, helsinki.goal_m])
    assert not fresh.path_free(straight)


def test_plan_across_helsinki_in_2d_at_20_m_goes_around_the_tall_buildings(helsinki) -> None:
    from mbpf_uav.scenario import read_mapping, scenario_from_mapping

    source, data = read_mapping(FIXTURES / "maps" / "helsinki.yaml")
    data["planner"] = {"mode": "2d", "altitude_m": 20}
    flat = scenario_from_mapping(data, source=source)
    result = plan_scenario(flat)
    assert result.ok, result.message
    pts = result.final.points
    assert np.all(pts[:, 2] == 20.0)
    world = flat.world
    fresh = World(obstacles=world.obstacles, bounds=world.bounds, clearance_m=world.clearance_m)
    assert fresh.path_free(pts) and fresh.path_min_clearance(pts) > world.clearance_m
    _assert_no_segment_enters(pts, world.obstacles)
    tall = [p for p in world.obstacles if p.z_min_m < 20 + world.clearance_m and p.z_max_m > 20 - world.clearance_m]
    assert len(tall) > 50  # there was something to go around


def _assert_no_segment_enters(pts: np.ndarray, prisms) -> None:
    footprints = [Polygon(p.polygon_m) for p in prisms]
    tree = shapely.STRtree(footprints)
    for a, b in zip(pts[:-1], pts[1:]):
        line = shapely.LineString([a[:2], b[:2]]) if np.linalg.norm(b[:2] - a[:2]) > 1e-9 else shapely.Point(a[:2])
        for k in tree.query(line):
            p = prisms[int(k)]
            lo, hi = sorted((a[2], b[2]))
            if hi < p.z_min_m or lo > p.z_max_m:
                continue
            if abs(b[2] - a[2]) < 1e-12:
                t0, t1 = 0.0, 1.0
            else:
                ta, tb = (p.z_min_m - a[2]) / (b[2] - a[2]), (p.z_max_m - a[2]) / (b[2] - a[2])
                t0, t1 = max(0.0, min(ta, tb)), min(1.0, max(ta, tb))
            part = shapely.LineString([a[:2] + t0 * (b[:2] - a[:2]), a[:2] + t1 * (b[:2] - a[:2])])
            assert not footprints[int(k)].intersects(part), (a, b, int(k))
