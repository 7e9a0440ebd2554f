"""Map imports: GeoJSON, KML and OpenStreetMap footprints become prisms; heights by the documented rules.

The hand-made fixtures (tests/fixtures/maps) hold a courtyard, a building with
levels, one with a floor above the ground, a self-intersecting ring, a
zero-area ring, an open ring, a point and a far-away feature; every case is
checked by what it becomes in the world.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from mbpf_uav.errors import ScenarioError
from mbpf_uav.importers.footprints import simple_parts
from mbpf_uav.importers.heights import building_extent, length_m
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario
from mbpf_uav.world import Prism

MAPS = Path(__file__).resolve().parent / "fixtures" / "maps"
MISSION = yaml.safe_load((MAPS / "mission.yaml").read_text())


def _scenario(tmp_path: Path, **changes):
    data = copy.deepcopy(MISSION)
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    for imp in data.get("imports", []):
        if isinstance(imp, dict) and "file" in imp and not Path(imp["file"]).is_absolute():
            imp["file"] = str(MAPS / imp["file"])
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p, load_scenario(p)


def _union(prisms) -> shapely.Geometry:
    return unary_union([Polygon(p.polygon_m) for p in prisms])


def _at(prisms, x: float, y: float) -> list[Prism]:
    pt = shapely.Point(x, y)
    return [p for p in prisms if Polygon(p.polygon_m).contains(pt)]


# --------------------------------------------------------------------------- heights


@pytest.mark.parametrize(("text", "metres"), [
    ("12", 12.0), ("12 m", 12.0), ("12.5m", 12.5), (" 7 metres ", 7.0), ("40 ft", 12.192), (9, 9.0),
    ("tall", None), ("", None), (True, None), ("nan", None), (float("inf"), None),
])
def test_length_reads_numbers_and_units(text, metres) -> None:
    got = length_m(text)
    assert (got is None) if metres is None else got == pytest.approx(metres)


def test_height_rules_in_order() -> None:
    def ext(tags, kml=None):
        return building_extent(tags, kml_top_m=kml, default_height_m=10.0, level_height_m=3.0)

    assert (ext({"height": "18 m", "building:levels": "9"}).z_max_m, ext({"height": "18 m"}).rule) == (18.0, "height")
    assert (ext({"building:levels": "4"}).z_max_m, ext({"building:levels": "4"}).rule) == (12.0, "levels")
    assert (ext({"height": "unknown", "building:levels": "2"}).rule) == "levels"  # unreadable: next rule
    assert (ext({}, kml=25.0).z_max_m, ext({}, kml=25.0).rule) == (25.0, "kml_altitude")
    assert (ext({}).z_max_m, ext({}).rule) == (10.0, "default")
    floating = ext({"min_height": "8", "height": 14})
    assert (floating.z_min_m, floating.z_max_m) == (8.0, 14.0)
    assert ext({"building:min_level": "2", "building:levels": "5"}).z_min_m == 6.0
    assert (ext({"min_height": 18}).z_min_m, ext({"min_height": 18}).z_max_m) == (18.0, 28.0)  # default above floor
    contradictory = ext({"min_height": 20, "height": 15})
    assert (contradictory.z_min_m, contradictory.z_max_m) == (0.0, 15.0)  # the safe reading


# --------------------------------------------------------------------------- footprints


def test_courtyard_becomes_hole_free_pieces_whose_union_is_exactly_the_footprint() -> None:
    outer, hole = box(0, 0, 40, 40), box(12, 12, 28, 28)
    poly = outer.difference(hole)
    parts, counts = simple_parts([poly], max_vertices=100)
    pieces = [Polygon(p) for p in parts]
    assert all(not q.interiors and q.is_valid and q.exterior.is_simple for q in pieces)
    assert unary_union(pieces).symmetric_difference(poly).area < 1e-9
    assert sum(q.area for q in pieces) == pytest.approx(poly.area)  # no overlaps
    assert counts.get("cut") == 1


def test_two_courtyards_and_a_large_ring_fit_the_vertex_limit() -> None:
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ring = np.column_stack([100 * np.cos(t), 100 * np.sin(t) * (1 + 0.05 * np.sin(7 * t))])
    poly = Polygon(ring, [box(-60, -10, -40, 10).exterior.coords, box(30, -10, 50, 10).exterior.coords])
    parts, _ = simple_parts([poly], max_vertices=20)
    pieces = [Polygon(p) for p in parts]
    assert max(len(p) for p in parts) <= 20
    assert all(not q.interiors for q in pieces)
    u = unary_union(pieces)
    assert poly.difference(u).area < 1e-6  # never smaller than the footprint (cuts agree to rounding)
    assert u.difference(poly).area <= poly.length * 0.4  # grown by at most 2 x the 0.2 m tolerance


# --------------------------------------------------------------------------- GeoJSON


def test_geojson_fixture_loads_with_rules_and_counts(tmp_path: Path) -> None:
    _, sc = _scenario(tmp_path)
    (rep,) = sc.imports
    assert (rep.features, rep.loaded, rep.outside) == (9, 6, 1)
    assert dict(rep.skipped) == {"not a polygon (Point)": 1, "zero area": 1}
    assert rep.repaired == 2  # the bow-tie (make_valid) and the open ring (closed)
    assert dict(rep.rules) == {"height": 3, "levels": 1, "default": 2}
    prisms = list(sc.world.obstacles)
    assert rep.first_obstacle == 0 and rep.obstacles == len(prisms) == 9
    # the courtyard: 18 m around an open hole
    assert {p.z_max_m for p in _at(prisms, 25, 25)} == {18.0}
    assert _at(prisms, 40, 40) == []
    # four storeys of 3 m; the skybridge floats from 8 to 14 m
    assert [(p.z_min_m, p.z_max_m) for p in _at(prisms, 90, 15)] == [(0.0, 12.0)]
    assert [(p.z_min_m, p.z_max_m) for p in _at(prisms, 20, -40)] == [(8.0, 14.0)]
    # the bow-tie becomes its two triangles, its crossing point open on both sides
    assert len(_at(prisms, 112, 50)) == 1 and len(_at(prisms, 128, 50)) == 1 and _at(prisms, 120, 42) == []
    assert "6 of 9 features loaded as 9 obstacles" in rep.summary()


def test_plan_flies_down_into_the_courtyard_and_under_nothing(tmp_path: Path) -> None:
    _, sc = _scenario(tmp_path)
    result = plan_scenario(sc)
    assert result.ok, result.message
    pts = result.final.points
    assert np.allclose(pts[-1], [40, 40, 6])
    assert sc.world.path_free(pts)
    # independent of world.py: no segment part within a prism's height range crosses its footprint
    _assert_no_segment_enters(pts, sc.world.obstacles)


def _assert_no_segment_enters(pts: np.ndarray, prisms) -> None:
    for a, b in zip(pts[:-1], pts[1:]):
        for p in prisms:
            z0, z1 = (p.z_min_m, p.z_max_m)
            lo, hi = sorted((a[2], b[2]))
            if hi < z0 or lo > z1:
                continue
            if abs(b[2] - a[2]) < 1e-12:
                t0, t1 = 0.0, 1.0
            else:
                ta, tb = (z0 - a[2]) / (b[2] - a[2]), (z1 - a[2]) / (b[2] - a[2])
                t0, t1 = max(0.0, min(ta, tb)), min(1.0, max(ta, tb))
            seg = shapely.LineString([a[:2] + t0 * (b[:2] - a[:2]), a[:2] + t1 * (b[:2] - a[:2])]) \
                if t1 > t0 else shapely.Point(a[:2] + t0 * (b[:2] - a[:2]))
            assert not Polygon(p.polygon_m).intersection(seg).length > 1e-9 and not (
                seg.geom_type == "Point" and Polygon(p.polygon_m).contains(seg)), (a, b, p)


def test_no_fly_import_spans_ground_to_ceiling_and_becomes_fence_exclusions(tmp_path: Path) -> None:
    from mbpf_uav.mission import mission_for_scenario

    _, sc = _scenario(tmp_path, imports=[{"file": "buildings.geojson"}, {"file": "zones.kml", "kind": "no_fly"}],
                      goal=[-10, 60, 20])
    b, z = sc.imports
    assert z.kind == "no_fly" and z.first_obstacle == b.obstacles and dict(z.rules) == {"no_fly": z.loaded}
    zones = sc.world.obstacles[z.first_obstacle:]
    assert all(p.no_fly and (p.z_min_m, p.z_max_m) == (0.0, 40.0) for p in zones)
    result = plan_scenario(sc)
    assert result.ok, result.message
    plan = mission_for_scenario(sc, result.final)
    exclusions = [it for it in plan.fence if it.command == 5002]
    assert len(exclusions) == sum(len(p.polygon_m) for p in zones)  # one exclusion polygon per no-fly prism


# --------------------------------------------------------------------------- KML


def test_kml_fixture_polygons_heights_and_skips(tmp_path: Path) -> None:
    _, sc = _scenario(tmp_path, imports=[{"file": "zones.kml", "default_height_m": 7}], goal=[-10, 60, 20])
    (rep,) = sc.imports
    # 5 placemarks with polygons (one MultiGeometry of two) + a point placemark; a 2-point ring
    assert dict(rep.skipped) == {"not a polygon": 1, "invalid geometry (no area after repair)": 1}
    assert rep.loaded == 6 and rep.repaired == 1
    prisms = list(sc.world.obstacles)
    assert {p.z_max_m for p in _at(prisms, 25, 25)} == {25.0}  # extruded, relativeToGround
    assert _at(prisms, 40, 40) == []  # its courtyard is open
    assert [p.z_max_m for p in _at(prisms, -35, 25)] == [pytest.approx(12.0)]  # absolute 22 m - home 10 m
    assert [p.z_max_m for p in _at(prisms, -35, 5)] == [7.0]  # not extruded: the default
    assert [p.z_max_m for p in _at(prisms, 90, 15)] == [30.0]  # ExtendedData height "30 m"
    assert dict(rep.rules) == {"height": 1, "kml_altitude": 2, "default": 3}


@pytest.mark.parametrize(("text", "needle"), [
    ("<kml><Document>", "invalid XML"),
    ('<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY a "aaaa">]><kml>&a;</kml>', "DTD or entities"),
    ("<gpx></gpx>", "not kml"),
])
def test_unreadable_kml_is_one_line_naming_the_file(tmp_path: Path, text: str, needle: str) -> None:
    bad = tmp_path / "bad.kml"
    bad.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        _scenario(tmp_path, imports=[{"file": str(bad)}])
    msg = str(info.value)
    assert msg.startswith(f"{bad}: ") and needle in msg and "\n" not in msg


@pytest.mark.parametrize(("name", "text", "needle"), [
    ("bad.geojson", "{not json", "invalid JSON"),
    ("bad.geojson", '{"type": "Topology"}', "not a GeoJSON FeatureCollection"),
    ("bad.json", '{"type": "FeatureCollection", "features": 3}', "features must be a list"),
    ("crs.geojson", '{"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:3067"}},'
                    ' "features": []}', "only WGS84"),
    ("bad.osm.pbf", "not a pbf at all", "cannot read OpenStreetMap data"),
    ("bad.osm", "<osm><node", "cannot read OpenStreetMap data"),
])
def test_unreadable_map_files_are_one_line_naming_the_file(tmp_path: Path, name: str, text: str, needle: str) -> None:
    bad = tmp_path / name
    bad.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        _scenario(tmp_path, imports=[{"file": str(bad)}])
    msg = str(info.value)
    assert msg.startswith(f"{bad}: ") and needle in msg and "\n" not in msg, msg


# --------------------------------------------------------------------------- the mission file's new keys


@pytest.mark.parametrize(("changes", "where"), [
    ({"imports": [{"file": "buildings.geojson", "knd": "buildings"}]}, "imports[0].knd: unknown key"),
    ({"imports": [{"file": "buildings.geojson", "kind": "trees"}]}, "imports[0].kind: must be one of"),
    ({"imports": [{"file": "buildings.shp"}]}, "buildings.shp': unknown format (the name must end in .geojson, .json, .kml, .osm, .osm.pbf)"),
    ({"imports": [{"file": "nowhere.geojson"}]}, "imports[0].file: "),
    ({"imports": [{"file": "buildings.geojson", "default_height_m": -1}]}, "imports[0].default_height_m: must be > 0"),
    ({"imports": [{"file": "buildings.geojson", "level_height_m": "3"}]}, "imports[0].level_height_m: must be a number"),
    ({"imports": "buildings.geojson"}, "imports: must be a list"),
    ({"start": {"lat_deg": 60.1697, "lon_deg": 24.9392}}, "start.alt_m: is required"),
    ({"start": {"lat_deg": 60.1697, "lon_deg": 24.9392, "alt_m": 20, "alt": 3}}, "start.alt: unknown key"),
    ({"goal": {"lat_deg": 95, "lon_deg": 24.9392, "alt_m": 20}}, "goal.lat_deg: must be within [-90, 90]"),
    ({"goal": {"lat_deg": 61.0, "lon_deg": 24.94, "alt_m": 20}}, "limit extent_m"),
    ({"rally": [{"lat_deg": 60.17, "lon_deg": "x", "alt_m": 20}]}, "rally[0].lon_deg: must be a number"),
    ({"bounds_margin_m": 50}, "bounds_margin_m: sets the bounds that imports make"),
    ({"bounds": None, "max_alt_m": 0}, "max_alt_m: must be > 0"),
    ({"imports": None, "bounds": None}, "bounds: is required (or give imports"),
])
def test_every_new_key_is_checked_by_the_reader(tmp_path: Path, changes: dict, where: str) -> None:
    with pytest.raises(ScenarioError) as info:
        _scenario(tmp_path, **changes)
    msg = str(info.value)
    assert msg.startswith(str(tmp_path / "m.yaml") + ": ") and where in msg and "\n" not in msg, msg


def test_latlon_endpoints_and_rally_convert_to_enu(tmp_path: Path) -> None:
    from mbpf_uav.geo import enu_to_geodetic

    _, sc = _scenario(tmp_path)
    lat, lon, alt = enu_to_geodetic(sc.origin, np.vstack([sc.start_m, sc.rally[0]]))
    assert lat == pytest.approx([60.1697, 60.1699], abs=1e-9) and lon == pytest.approx([24.9392, 24.9398], abs=1e-9)
    assert alt.tolist() == [20.0, 25.0]
    assert sc.rally[1] == (-10.0, 60.0, 20.0)  # [x, y, z] still accepted


def test_bounds_from_start_goal_and_margin(tmp_path: Path) -> None:
    _, sc = _scenario(tmp_path, bounds=None, bounds_margin_m=30, max_alt_m=50)
    s, g = sc.start_m, sc.goal_m
    lo, hi = np.minimum(s, g), np.maximum(s, g)
    assert sc.world.bounds.min_m == pytest.approx((lo[0] - 30, lo[1] - 30, 0.0))
    assert sc.world.bounds.max_m == pytest.approx((hi[0] + 30, hi[1] + 30, 50.0))
    (rep,) = sc.imports
    # only what reaches into that box is loaded: not the four storeys (x 80..100), the bow-tie, the zero-area
    # ring (y 80) or the far-away one
    assert rep.outside == 4 and rep.loaded == 4


def test_imported_features_limit_names_the_limit(tmp_path: Path) -> None:
    from dataclasses import replace

    from mbpf_uav.limits import LIMITS
    from mbpf_uav.scenario import read_mapping, scenario_from_mapping

    p, _ = _scenario(tmp_path)
    source, data = read_mapping(p)
    with pytest.raises(ScenarioError, match="the mission file limit imported_features is 3"):
        scenario_from_mapping(data, source=source, limits=replace(LIMITS, imported_features=3))
