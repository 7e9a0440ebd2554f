"""GeoJSON (RFC 7946) of a plan, for any map viewer: path, waypoints, obstacles, bounds, fence, rally.

Coordinates are ``[lon, lat, alt]`` (RFC 7946 order), rounded to 1e-7 degree
(1.1 cm) and millimetres. The third value is the altitude above mean sea
level (home's AMSL altitude plus the height above home), not the WGS84
ellipsoid height RFC 7946 means: ``altitude_datum`` says so in the
collection's and in every 3D feature's properties, and every feature also
states ``rel_alt_m`` or its height range. Features carry simplestyle
properties (``stroke``, ``stroke-width``, ``fill``, ``fill-opacity``,
``marker-color``, ``marker-symbol``) so that geojson.io, GitHub and other
common viewers draw the path, waypoints, obstacles, bounds, fence and rally
points distinctly. Features carry ``kind``: ``path`` (LineString with altitudes),
``waypoint`` / ``home`` (Points, with ``seq`` and ``command``), ``obstacle``
(Polygon footprint, ``z_min_m``/``z_max_m``/``height_m``, ``shape``,
``no_fly``), ``bounds``, ``fence`` (Polygon, ``inclusion``) and ``rally``.
Circles (cylinders, spheres, fence circles) are drawn as 64-gons; the exact
centre and radius are in the properties.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from mbpf_uav.autopilots import profile_for
from mbpf_uav.formats import atomic_write_text, command_name, has_position
from mbpf_uav.geo import GeoOrigin, enu_to_geodetic
from mbpf_uav.items import Cmd, Frame
from mbpf_uav.world import Box, Cylinder, Prism, Sphere, YawedBox

_CIRCLE_VERTICES = 64
ALTITUDE_DATUM = "AMSL: home alt_amsl_m + height above home (not the WGS84 ellipsoid height)"
_DEG_DECIMALS = 7  # 1.1 cm
_M_DECIMALS = 3  # mm

# simplestyle-spec 1.1.0 properties, one look per kind
STYLE: dict[str, dict[str, Any]] = {
    "path": {"stroke": "#1f77b4", "stroke-width": 3, "stroke-opacity": 1.0},
    "waypoint": {"marker-color": "#2ca02c", "marker-size": "small", "marker-symbol": "circle"},
    "home": {"marker-color": "#000000", "marker-size": "medium", "marker-symbol": "building"},
    "obstacle": {"stroke": "#d62728", "stroke-width": 1, "fill": "#d62728", "fill-opacity": 0.45},
    "no_fly": {"stroke": "#7f0000", "stroke-width": 2, "fill": "#7f0000", "fill-opacity": 0.6},
    "bounds": {"stroke": "#7f7f7f", "stroke-width": 1, "fill": "#7f7f7f", "fill-opacity": 0.0},
    "fence_inclusion": {"stroke": "#ff7f0e", "stroke-width": 2, "fill": "#ff7f0e", "fill-opacity": 0.05},
    "fence_exclusion": {"stroke": "#ff7f0e", "stroke-width": 2, "fill": "#ff7f0e", "fill-opacity": 0.4},
    "rally": {"marker-color": "#9467bd", "marker-size": "small", "marker-symbol": "r"},
}


def _lonlat(lon: float, lat: float) -> list[float]:
    return [round(float(lon), _DEG_DECIMALS), round(float(lat), _DEG_DECIMALS)]


def _mm(v: float) -> float:
    return round(float(v), _M_DECIMALS) + 0.0  # + 0.0: never -0.0


def _ring(origin: GeoOrigin, xy: np.ndarray) -> list[list[float]]:
    xy = np.asarray(xy, dtype=float)
    lat, lon, _ = enu_to_geodetic(origin, np.column_stack([xy, np.zeros(len(xy))]))
    ring = [_lonlat(b, a) for a, b in zip(lat, lon, strict=True)]
    return ring + ring[:1]  # closed, as RFC 7946 wants


def _circle(cx: float, cy: float, r: float) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, _CIRCLE_VERTICES, endpoint=False)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


def _polygon(origin: GeoOrigin, xy: np.ndarray, props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [_ring(origin, xy)]},
            "properties": props}


def _obstacle_feature(origin: GeoOrigin, i: int, ob) -> dict[str, Any]:
    if isinstance(ob, Sphere):
        cx, cy, cz = ob.center_m
        xy, z0, z1 = _circle(cx, cy, ob.radius_m), cz - ob.radius_m, cz + ob.radius_m
        extra = {"center_m": [cx, cy, cz], "radius_m": ob.radius_m}
    elif isinstance(ob, Cylinder):
        cx, cy = ob.center_m
        xy, z0, z1 = _circle(cx, cy, ob.radius_m), ob.z_min_m, ob.z_max_m
        extra = {"center_m": [cx, cy], "radius_m": ob.radius_m}
    elif isinstance(ob, (Box, YawedBox, Prism)):
        xy = ob.footprint()
        z0, z1 = ob.z_range_m
        extra = {"yaw_deg": ob.yaw_deg} if isinstance(ob, YawedBox) else {}
    else:  # pragma: no cover
        raise TypeError(f"unknown obstacle {ob!r}")
    props = {"kind": "obstacle", "index": i, "shape": type(ob).__name__.lower(), "no_fly": bool(ob.no_fly),
             "z_min_m": float(z0), "z_max_m": float(z1), "height_m": float(z1 - z0), **extra,
             **STYLE["no_fly" if ob.no_fly else "obstacle"]}
    return _polygon(origin, xy, props)


def geojson_text(plan, path_points, world) -> str:
    """The GeoJSON FeatureCollection of a MissionPlan, its planned path (N, 3) and its World."""
    origin: GeoOrigin = plan.origin
    features: list[dict[str, Any]] = []
    pts = np.asarray(path_points, dtype=float).reshape(-1, 3)
    if len(pts):
        lat, lon, rel = enu_to_geodetic(origin, pts)
        coords = [[*_lonlat(b, a), _mm(float(h) + origin.alt_amsl_m)] for a, b, h in zip(lat, lon, rel, strict=True)]
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0
        features.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                         "properties": {"kind": "path", "points": len(pts), "length_m": _mm(length),
                                        "altitude_datum": ALTITUDE_DATUM,
                                        "rel_alt_m": [_mm(h) for h in rel], **STYLE["path"]}})
    for it in plan.mission:
        if not has_position(it.command) or (it.x == 0 and it.y == 0):
            continue
        is_home = it.frame == Frame.GLOBAL_INT and it.seq == 0 and profile_for(plan.autopilot).home_at_seq0
        rel_alt = float(it.z) - origin.alt_amsl_m if it.frame in (Frame.GLOBAL_INT, Frame.GLOBAL) else float(it.z)
        kind = "home" if is_home else "waypoint"
        features.append({"type": "Feature",
                         "geometry": {"type": "Point", "coordinates": [*_lonlat(it.y / 1e7, it.x / 1e7),
                                                                       _mm(rel_alt + origin.alt_amsl_m)]},
                         "properties": {"kind": kind, "seq": it.seq, "command": int(it.command),
                                        "name": command_name(it.command), "rel_alt_m": _mm(rel_alt),
                                        "altitude_datum": ALTITUDE_DATUM, **STYLE[kind]}})
    for i, ob in enumerate(world.obstacles):
        features.append(_obstacle_feature(origin, i, ob))
    (x0, y0, z0), (x1, y1, z1) = world.bounds.min_m, world.bounds.max_m
    features.append(_polygon(origin, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]),
                             {"kind": "bounds", "z_min_m": z0, "z_max_m": z1, **STYLE["bounds"]}))
    features.extend(_fence_features(origin, plan.fence))
    for r in plan.rally:
        features.append({"type": "Feature",
                         "geometry": {"type": "Point", "coordinates": [*_lonlat(r.y / 1e7, r.x / 1e7),
                                                                       _mm(float(r.z) + origin.alt_amsl_m)]},
                         "properties": {"kind": "rally", "seq": r.seq, "rel_alt_m": _mm(r.z),
                                        "altitude_datum": ALTITUDE_DATUM, **STYLE["rally"]}})
    doc = {"type": "FeatureCollection", "features": features,
           "properties": {"home": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                                   "alt_amsl_m": origin.alt_amsl_m}, "autopilot": plan.autopilot,
                          "altitude_datum": ALTITUDE_DATUM}}
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def _fence_features(origin: GeoOrigin, fence) -> list[dict[str, Any]]:
    from mbpf_uav.geo import geodetic_to_enu

    out: list[dict[str, Any]] = []
    k = 0
    while k < len(fence):
        it = fence[k]
        if it.command in (Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = max(int(it.param1), 1)
            group = fence[k : k + n]
            ring = [_lonlat(g.y / 1e7, g.x / 1e7) for g in group]
            inclusion = it.command == Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION
            out.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]},
                        "properties": {"kind": "fence", "inclusion": inclusion,
                                       **STYLE["fence_inclusion" if inclusion else "fence_exclusion"]}})
            k += n
        else:
            c = geodetic_to_enu(origin, [it.x / 1e7], [it.y / 1e7], [0.0])[0]
            inclusion = it.command == Cmd.NAV_FENCE_CIRCLE_INCLUSION
            out.append(_polygon(origin, _circle(c[0], c[1], it.param1),
                                {"kind": "fence", "inclusion": inclusion, "center": _lonlat(it.y / 1e7, it.x / 1e7),
                                 "radius_m": float(it.param1),
                                 **STYLE["fence_inclusion" if inclusion else "fence_exclusion"]}))
            k += 1
    return out


def write_geojson(plan, path, path_points, world, *, force: bool = False):
    """Write the GeoJSON of a plan (atomically)."""
    return atomic_write_text(path, geojson_text(plan, path_points, world), force=force)
