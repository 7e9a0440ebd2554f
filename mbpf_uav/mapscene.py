"""What a map of a plan shows, as plain data: shared by the PNG (``plot.py``) and the map page (``mappage.py``).

Everything is in local ENU metres (x east, y north) with the mission's
records as the source of truth for what the vehicle gets: waypoints are the
mission items with a position, converted back from their degE7 latitude and
longitude, each labelled with the number QGroundControl shows for it (its
``doJumpId``: 1 for the first item after the planned home; so ArduPilot's
seq, and PX4's seq + 1); the fence and the rally points are the fence and
rally items (or, without a mission, the scenario's rally points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mbpf_uav.autopilots import profile_for
from mbpf_uav.geo import geodetic_to_enu
from mbpf_uav.items import Cmd

_POSITIONLESS = {int(Cmd.DO_CHANGE_SPEED), int(Cmd.NAV_RETURN_TO_LAUNCH)}
_NAMES = {int(c): c.name for c in Cmd}


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    """One mission item with a position, as a ground station lists it."""

    number: int  # what QGroundControl shows (doJumpId)
    seq: int  # MAVLink seq on the vehicle
    command: str  # e.g. NAV_WAYPOINT
    enu_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float


@dataclass(frozen=True, kw_only=True)
class FenceShape:
    inclusion: bool
    polygon_m: tuple[tuple[float, float], ...] = ()  # a polygon's vertices, or
    center_m: tuple[float, float] | None = None  # a circle's centre
    radius_m: float = 0.0


def _enu(origin, items) -> np.ndarray:
    if not items:
        return np.zeros((0, 3))
    lat = np.array([it.x / 1e7 for it in items])
    lon = np.array([it.y / 1e7 for it in items])
    return geodetic_to_enu(origin, lat, lon, np.array([float(it.z) for it in items]))


def waypoints(plan) -> list[Waypoint]:
    """The mission's positioned items, numbered as QGroundControl shows them (ArduPilot's home is not one)."""
    if plan is None:
        return []
    body = [it for it in plan.mission if not (profile_for(plan.autopilot).home_at_seq0 and it.seq == 0)]
    out = []
    for number, it in enumerate(body, start=1):
        if int(it.command) in _POSITIONLESS:
            continue
        p = _enu(plan.origin, [it])[0]
        out.append(Waypoint(number=number, seq=int(it.seq), command=_NAMES.get(int(it.command), str(it.command)),
                            enu_m=(float(p[0]), float(p[1]), float(p[2])), lat_deg=it.x / 1e7, lon_deg=it.y / 1e7))
    return out


def fence_shapes(plan) -> list[FenceShape]:
    """The fence items (mission_type 1) as polygons and circles, in ENU metres."""
    if plan is None or not plan.fence:
        return []
    items = list(plan.fence)
    out: list[FenceShape] = []
    i = 0
    while i < len(items):
        it = items[i]
        cmd = int(it.command)
        if cmd in (int(Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION), int(Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION)):
            n = max(int(round(it.param1)), 1)
            pts = _enu(plan.origin, items[i:i + n])
            out.append(FenceShape(inclusion=cmd == int(Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION),
                                  polygon_m=tuple((float(x), float(y)) for x, y, _ in pts)))
            i += n
        else:
            c = _enu(plan.origin, [it])[0]
            out.append(FenceShape(inclusion=cmd == int(Cmd.NAV_FENCE_CIRCLE_INCLUSION),
                                  center_m=(float(c[0]), float(c[1])), radius_m=float(it.param1)))
            i += 1
    return out


def rally_points(scenario, plan) -> np.ndarray:
    """Rally points (K, 3) ENU: the rally items when there is a mission, else the scenario's."""
    if plan is not None and plan.rally:
        return _enu(plan.origin, list(plan.rally))
    return np.asarray(scenario.rally, dtype=float).reshape(-1, 3)


def footprint(ob) -> dict:
    """An obstacle seen from above: ``{"polygon": [[x, y], ...]}`` or ``{"circle": [x, y, r]}``, with z range."""
    from mbpf_uav.world import Box, Cylinder, Prism, Sphere, YawedBox

    if isinstance(ob, Sphere):
        c = ob.center_m
        return {"circle": [c[0], c[1], ob.radius_m], "z": [c[2] - ob.radius_m, c[2] + ob.radius_m]}
    if isinstance(ob, Cylinder):
        return {"circle": [ob.center_m[0], ob.center_m[1], ob.radius_m], "z": [ob.z_min_m, ob.z_max_m]}
    if isinstance(ob, (Box, YawedBox, Prism)):
        return {"polygon": np.asarray(ob.footprint(), float).tolist(), "z": list(ob.z_range_m)}
    raise TypeError(f"unknown obstacle {ob!r}")


def geo_fit(origin, bounds) -> dict:
    """Quadratic fits ENU (x, y) -> latitude and longitude over the bounds' footprint (sub-millimetre there).

    The map page shows the latitude/longitude under the pointer with them
    (its script has no geodesy); coefficients are for ``1, x, y, x^2, x y, y^2``
    with x, y in kilometres.
    """
    from mbpf_uav.geo import enu_to_geodetic

    (x0, y0, _), (x1, y1, _) = bounds.min_m, bounds.max_m
    gx, gy = np.meshgrid(np.linspace(x0, x1, 9), np.linspace(y0, y1, 9))
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    lat, lon, _ = enu_to_geodetic(origin, pts)
    xk, yk = pts[:, 0] / 1e3, pts[:, 1] / 1e3
    design = np.column_stack([np.ones_like(xk), xk, yk, xk * xk, xk * yk, yk * yk])
    c_lat = np.linalg.lstsq(design, lat - origin.lat_deg, rcond=None)[0]
    c_lon = np.linalg.lstsq(design, lon - origin.lon_deg, rcond=None)[0]
    return {"lat0": origin.lat_deg, "lon0": origin.lon_deg, "lat": c_lat.tolist(), "lon": c_lon.tolist()}
