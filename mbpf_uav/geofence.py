"""Geofence and rally points from the mission file, as MAVLink items (mission_type 1 and 2).

The ``fence:`` section of a mission file (optional; absent means no fence)::

    fence:
      inclusion: true           # an inclusion polygon: the footprint of `bounds`
      inclusion_margin_m: 0.0   # grow it outward (GPS noise at the edge of the bounds)
      no_fly: true              # an exclusion for every obstacle marked `no_fly: true`
      exclusion_margin_m: 0.0   # grow every exclusion outward

Boxes, yawed boxes and prisms become exclusion polygons (their footprint);
spheres and cylinders become exclusion circles. MAVLink fences are 2D: an
exclusion holds at every altitude, so a path that flies *over* a no-fly
obstacle would breach it; :func:`fence_crossings` finds such segments and the
mission builder refuses them. ArduPilot refuses to arm outside an inclusion
fence, so home must lie inside it.

Items: polygon vertices are ``NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION``
(5001/5002) with param1 the polygon's vertex count; circles are
``NAV_FENCE_CIRCLE_INCLUSION/EXCLUSION`` (5003/5004) with param1 the radius in
metres; rally points are ``NAV_RALLY_POINT`` (5100) at their height above
home. All in frame 6 (GLOBAL_RELATIVE_ALT_INT; fence altitudes are unused),
seq from 0 per list, ``current = 1`` on the first item only (MAVSDK checks
exactly one), ``autocontinue = 1``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mbpf_uav.checks import Reader
from mbpf_uav.geo import GeoOrigin, deg_to_e7, enu_to_geodetic
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.path import point_segment_distances
from mbpf_uav.world import Box, Cylinder, Prism, Sphere, YawedBox, offset_vertices, polygon_area


@dataclass(frozen=True, kw_only=True)
class FenceOptions:
    inclusion: bool = True  # inclusion polygon from the footprint of the bounds
    inclusion_margin_m: float = 0.0  # grow the inclusion polygon outward by this
    no_fly: bool = True  # exclusions for obstacles marked no_fly: true
    exclusion_margin_m: float = 0.0  # grow every exclusion outward by this

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, *, where: str = "fence",
                     reader: Reader | None = None) -> FenceOptions | None:
        """Validate a ``fence:`` mapping (None: no fence). Errors name the file, ``where`` and the key."""
        r = reader or Reader("<mission>")
        if data is None:
            return None
        r.mapping(data, where, {f.name for f in fields(cls)})
        out: dict[str, Any] = {}
        for key, value in data.items():
            if key in ("inclusion", "no_fly"):
                out[key] = r.boolean(value, f"{where}.{key}")
            else:
                out[key] = r.number(value, f"{where}.{key}", nonneg=True, maximum=1000.0)
        return cls(**out)


@dataclass(frozen=True, kw_only=True)
class FenceZone:
    """One fence shape in local ENU metres: a polygon (V, 2) or a circle (centre, radius)."""

    inclusion: bool
    polygon_m: np.ndarray | None = None  # (V, 2) east, north
    center_m: tuple[float, float] | None = None
    radius_m: float = 0.0
    source: str = ""  # "bounds" or "obstacles[i]", for messages


def fence_zones(world, options: FenceOptions) -> list[FenceZone]:
    """The fence's shapes for ``world`` (a ``World``): inclusion first, then exclusions."""
    zones: list[FenceZone] = []
    if options.inclusion:
        (x0, y0, _), (x1, y1, _) = world.bounds.min_m, world.bounds.max_m
        m = options.inclusion_margin_m
        poly = np.array([[x0 - m, y0 - m], [x1 + m, y0 - m], [x1 + m, y1 + m], [x0 - m, y1 + m]])
        zones.append(FenceZone(inclusion=True, polygon_m=poly, source="bounds"))
    if options.no_fly:
        m = options.exclusion_margin_m
        for i, ob in enumerate(world.obstacles):
            if not getattr(ob, "no_fly", False):
                continue
            where = f"obstacles[{i}]"
            if isinstance(ob, (Sphere, Cylinder)):
                c = (float(ob.center_m[0]), float(ob.center_m[1]))
                zones.append(FenceZone(inclusion=False, center_m=c, radius_m=float(ob.radius_m) + m, source=where))
            elif isinstance(ob, (Box, YawedBox, Prism)):
                poly = np.asarray(ob.footprint(), dtype=float)
                if m > 0:
                    poly = offset_vertices(poly, m)
                zones.append(FenceZone(inclusion=False, polygon_m=poly, source=where))
            else:  # pragma: no cover - World only holds the shapes above
                raise TypeError(f"unknown obstacle {ob!r}")
    return zones


def fence_items(zones: Sequence[FenceZone], origin: GeoOrigin) -> tuple[MissionItemInt, ...]:
    """MISSION_ITEM_INT records (mission_type 1) for ``zones``: polygons, then circles."""
    items: list[MissionItemInt] = []
    # polygons first, then circles: the order a QGroundControl .plan keeps them in
    for z in sorted(zones, key=lambda zone: zone.polygon_m is None):
        if z.polygon_m is not None:
            poly = np.asarray(z.polygon_m, dtype=float)
            lat, lon, _ = enu_to_geodetic(origin, np.column_stack([poly, np.zeros(len(poly))]))
            cmd = Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION if z.inclusion else Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            for la, lo in zip(lat, lon, strict=True):
                items.append(_item(len(items), cmd, param1=float(len(poly)), lat=la, lon=lo, z=0.0,
                                   mission_type=MissionType.FENCE))
        else:
            assert z.center_m is not None
            lat, lon, _ = enu_to_geodetic(origin, np.array([[z.center_m[0], z.center_m[1], 0.0]]))
            cmd = Cmd.NAV_FENCE_CIRCLE_INCLUSION if z.inclusion else Cmd.NAV_FENCE_CIRCLE_EXCLUSION
            items.append(_item(len(items), cmd, param1=float(z.radius_m), lat=lat[0], lon=lon[0], z=0.0,
                               mission_type=MissionType.FENCE))
    return tuple(items)


def rally_items(points_enu, origin: GeoOrigin) -> tuple[MissionItemInt, ...]:
    """MISSION_ITEM_INT records (mission_type 2) for rally points given in ENU metres."""
    pts = np.asarray(points_enu, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return ()
    lat, lon, alt = enu_to_geodetic(origin, pts)
    return tuple(
        _item(i, Cmd.NAV_RALLY_POINT, lat=lat[i], lon=lon[i], z=float(alt[i]), mission_type=MissionType.RALLY)
        for i in range(len(pts))
    )


def _item(seq: int, cmd: int, *, lat: float, lon: float, z: float, mission_type: int,
          param1: float = 0.0) -> MissionItemInt:
    return MissionItemInt(
        seq=seq, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=int(cmd), current=1 if seq == 0 else 0,
        autocontinue=1, param1=param1, x=deg_to_e7(lat), y=deg_to_e7(lon), z=z, mission_type=int(mission_type),
    )


# --------------------------------------------------------------------------- 2D checks


def _inside_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number test: True where a 2D point is strictly inside ``poly``."""
    a, b = poly, np.roll(poly, -1, axis=0)
    px, py = pts[:, 0][:, None], pts[:, 1][:, None]
    straddle = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (np.sum(straddle & (px < xint), axis=1) % 2) == 1


def _segments_intersect(a, b, c, d) -> np.ndarray:
    """Do 2D segments a[i]-b[i] and c[j]-d[j] intersect (touching counts)? -> (I, J)."""

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    A, B = a[:, None, :], b[:, None, :]
    C, D = c[None, :, :], d[None, :, :]
    d1, d2 = orient(C, D, A), orient(C, D, B)
    d3, d4 = orient(A, B, C), orient(A, B, D)
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0) & (d3 == 0) & (d4 == 0))


def fence_crossings(points_enu, zones: Sequence[FenceZone]) -> list[tuple[int, FenceZone]]:
    """Segments of the polyline that breach a zone in plan view: (segment index, zone) pairs.

    A segment breaches an exclusion when it enters it, and an inclusion when
    it leaves it. Only the horizontal position counts: fences hold at every
    altitude.
    """
    pts = np.asarray(points_enu, dtype=float).reshape(-1, 3)[:, :2]
    if len(pts) < 2:
        pts = np.vstack([pts, pts])
    a, b = pts[:-1], pts[1:]
    out: list[tuple[int, FenceZone]] = []
    for z in zones:
        if z.polygon_m is not None:
            poly = np.asarray(z.polygon_m, dtype=float)
            ins_a, ins_b = _inside_polygon(a, poly), _inside_polygon(b, poly)
            cross = _segments_intersect(a, b, poly, np.roll(poly, -1, axis=0)).any(axis=1)
            # inclusion: both ends inside and no edge crossed (a concave fence can be left and
            # re-entered between two points inside it); exclusion: an end inside or an edge crossed
            bad = (~ins_a | ~ins_b | cross) if z.inclusion else (ins_a | ins_b | cross)
        else:
            c = np.broadcast_to(np.asarray(z.center_m, dtype=float), a.shape)
            if z.inclusion:
                bad = (np.linalg.norm(a - c, axis=1) > z.radius_m) | (np.linalg.norm(b - c, axis=1) > z.radius_m)
            else:
                bad = point_segment_distances(c, a, b) <= z.radius_m
        out.extend((int(k), z) for k in np.flatnonzero(bad))
    out.sort(key=lambda kz: kz[0])
    return out


def point_inside(zone: FenceZone, point_xy) -> bool:
    """Is the 2D point inside the zone's shape (boundary excluded)?"""
    p = np.asarray(point_xy, dtype=float).reshape(1, 2)
    if zone.polygon_m is not None:
        return bool(_inside_polygon(p, np.asarray(zone.polygon_m, dtype=float))[0])
    return bool(np.linalg.norm(p[0] - np.asarray(zone.center_m)) < zone.radius_m)


def zone_area_m2(zone: FenceZone) -> float:
    """Area of the zone in plan view (m^2), for sanity checks and pictures."""
    if zone.polygon_m is not None:
        return abs(polygon_area(np.asarray(zone.polygon_m, dtype=float)))
    return math.pi * zone.radius_m**2
