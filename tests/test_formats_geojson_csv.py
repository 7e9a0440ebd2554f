"""GeoJSON and CSV exports, and atomic writes."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from mbpf_uav.errors import FormatError
from mbpf_uav.formats import atomic_write_text, read_csv, write_csv, write_geojson
from mbpf_uav.geo import GeoOrigin, geodetic_to_enu
from mbpf_uav.geofence import FenceOptions
from mbpf_uav.mission import mission_from_path
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, Cylinder, Prism, Sphere, World

HOME = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_amsl_m=488.0)


@pytest.fixture(scope="module")
def world():
    return World(obstacles=[Box(min_m=(30.0, 10.0, 0.0), max_m=(40.0, 20.0, 30.0), no_fly=True),
                            Cylinder(center_m=(60.0, -20.0), radius_m=3.0, z_min_m=0.0, z_max_m=25.0),
                            Sphere(center_m=(80.0, 20.0, 15.0), radius_m=4.0),
                            Prism(polygon_m=((10.0, -30.0), (20.0, -30.0), (15.0, -20.0)), z_min_m=0.0, z_max_m=12.0)],
                 bounds=Bounds(min_m=(-10.0, -40.0, 0.0), max_m=(110.0, 40.0, 50.0)), clearance_m=2.0)


@pytest.fixture(scope="module")
def path_points():
    return np.array([[0.0, 0.0, 10.0], [50.0, 0.0, 12.0], [100.0, 5.0, 14.0]])


@pytest.fixture(scope="module")
def plan(world, path_points):
    return mission_from_path(path_points, HOME, VehicleOptions(), world=world, fence=FenceOptions(),
                             rally=[(0.0, 0.0, 25.0)])


def test_geojson_shows_path_waypoints_obstacles_fence(tmp_path, plan, world, path_points):
    doc = json.loads(write_geojson(plan, tmp_path / "m.geojson", path_points, world).read_text())
    assert doc["type"] == "FeatureCollection"
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert kinds.count("path") == 1 and kinds.count("home") == 1 and kinds.count("obstacle") == 4
    assert kinds.count("bounds") == 1 and kinds.count("fence") == 2 and kinds.count("rally") == 1
    line = next(f for f in doc["features"] if f["properties"]["kind"] == "path")
    assert line["geometry"]["type"] == "LineString"
    coords = np.array(line["geometry"]["coordinates"])
    assert coords.shape == (3, 3)
    back = geodetic_to_enu(HOME, coords[:, 1], coords[:, 0], coords[:, 2] - HOME.alt_amsl_m)  # lon, lat, AMSL
    assert np.allclose(back, path_points, atol=0.01)
    wps = [f for f in doc["features"] if f["properties"]["kind"] == "waypoint"]
    assert [f["properties"]["name"] for f in wps] == ["NAV_TAKEOFF", "NAV_WAYPOINT", "NAV_WAYPOINT", "NAV_LOITER_UNLIM"]
    assert all(f["geometry"]["type"] == "Point" for f in wps)
    obstacles = [f for f in doc["features"] if f["properties"]["kind"] == "obstacle"]
    box = obstacles[0]
    assert box["geometry"]["type"] == "Polygon" and box["properties"]["no_fly"] is True
    assert (box["properties"]["z_min_m"], box["properties"]["z_max_m"], box["properties"]["height_m"]) == (0, 30, 30)
    ring = box["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == 5
    assert obstacles[1]["properties"]["shape"] == "cylinder" and obstacles[1]["properties"]["radius_m"] == 3.0
    assert obstacles[2]["properties"]["z_min_m"] == 11.0 and obstacles[3]["properties"]["height_m"] == 12.0


def test_csv_rows_match_the_items_and_enu(tmp_path, plan, path_points):
    rows = read_csv(write_csv(plan, tmp_path / "m.csv"))
    assert list(rows[0]) == ["seq", "command", "lat_deg", "lon_deg", "rel_alt_m", "east_m", "north_m", "up_m",
                             "name", "speed_m_s", "frame", "param1", "param2", "param3", "param4"]
    assert [int(r["seq"]) for r in rows] == [it.seq for it in plan.mission]
    assert [int(r["command"]) for r in rows] == [it.command for it in plan.mission]
    assert rows[0]["name"] == "HOME" and float(rows[0]["rel_alt_m"]) == 0.0
    speed = rows[2]
    assert speed["name"] == "DO_CHANGE_SPEED" and speed["lat_deg"] == "" and speed["east_m"] == ""
    assert speed["speed_m_s"] == f"{plan.mission[2].param2:.3f}" and float(speed["speed_m_s"]) > 0
    assert all(r["speed_m_s"] == "" for r in rows if r["name"] != "DO_CHANGE_SPEED")
    wps = [r for r in rows if r["name"] == "NAV_WAYPOINT"]
    enu = np.array([[float(r["east_m"]), float(r["north_m"]), float(r["up_m"])] for r in wps])
    assert np.allclose(enu, path_points[1:], atol=0.01)
    for r, it in zip(rows, plan.mission, strict=True):
        if r["lat_deg"]:
            assert round(float(r["lat_deg"]) * 1e7) == it.x and len(r["lat_deg"].split(".")[1]) == 7


def test_bad_csv_header_is_named(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(FormatError, match=r"x\.csv: line 1: expected the header"):
        read_csv(p)


def test_atomic_write_never_replaces_without_force(tmp_path):
    p = tmp_path / "out.txt"
    atomic_write_text(p, "first\n", force=False)
    with pytest.raises(FormatError, match=r"out\.txt: already exists \(use --force"):
        atomic_write_text(p, "second\n", force=False)
    assert p.read_text() == "first\n"
    atomic_write_text(p, "second\n", force=True)
    assert p.read_text() == "second\n"
    assert sorted(os.listdir(tmp_path)) == ["out.txt"]  # no temporary file left behind


def test_atomic_write_into_a_missing_directory_is_a_clear_error(tmp_path):
    with pytest.raises(FormatError, match="does not exist"):
        atomic_write_text(tmp_path / "nope" / "out.txt", "x", force=True)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    p = tmp_path / "keep.txt"
    p.write_text("old\n")

    def boom(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(FormatError, match=r"keep\.txt: cannot write \(No space left on device\)"):
        atomic_write_text(p, "new\n", force=True)
    assert p.read_text() == "old\n" and sorted(os.listdir(tmp_path)) == ["keep.txt"]
