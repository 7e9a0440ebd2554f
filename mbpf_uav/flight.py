"""The whole flight, proven: the climb from the launch point, the path, and the end action.

The planner's gate proves the path from the start to the goal; the vehicle
flies more than that:

1. the **climb**: straight up from the ground below the launch point (by
   default the start's x, y) to the takeoff altitude (``vehicle.takeoff_alt_m``,
   by default the path's first altitude), then, when that is not the path's
   first vertex, the straight leg to it;
2. the **path**, vertex to vertex;
3. the **end action**: ``land`` descends vertically at the goal to the ground;
   ``rtl`` climbs at the goal to max(goal altitude, the vehicle's RTL
   altitude), flies straight home at that altitude and descends there. Both
   autopilots set their home where the vehicle arms, so "home" for RTL is the
   launch point, not the mission file's ``home`` (the origin of the
   coordinates) when ``vehicle.launch`` puts it elsewhere;
   ``loiter`` holds at the goal (no leg).

:func:`check_flight` joins these into one polyline and asks the same exact
segment test as the path gate (``World.segments_free``: the clearance, and
inside the bounds; no sampling). The ground is at z = 0 (home's altitude,
the reference of every altitude in a mission); it is not an obstacle, so a
leg may end on it, but obstacles standing on it and the bounds (their floor
must reach the ground) count as everywhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GROUND_Z_M = 0.0  # the ground below the launch point and at a touchdown: home's altitude
_SAME_POINT_M = 1e-6  # closer than this, two vertices of the flight are one


@dataclass(frozen=True, kw_only=True)
class FlightCheck:
    """The verdict on a whole flight.

    Attributes
    ----------
    ok : bool
        Every leg keeps more than the clearance from every obstacle and stays inside the bounds.
    reason : str
        ``""`` when ok; else which leg and which obstacle (or the bounds).
    min_clearance_m : float
        Smallest exact distance from the whole flight to any obstacle; inf with no obstacles.
    legs : ndarray (K, 3)
        ENU vertices of the whole flown polyline, the launch ground point first.
    """

    ok: bool
    reason: str
    min_clearance_m: float
    legs: np.ndarray


def takeoff_altitude_m(path_points: np.ndarray, options) -> float:
    """The NAV_TAKEOFF altitude above home: ``vehicle.takeoff_alt_m``, else the path's first altitude."""
    return float(options.takeoff_alt_m) if options.takeoff_alt_m is not None else float(path_points[0, 2])


def flown_polyline(path, options, *, launch_xy=None) -> tuple[np.ndarray, list[str]]:
    """The whole flight as (vertices (K, 3), one label per leg (K - 1)).

    Consecutive vertices closer than 1 um are merged (their leg is dropped).
    """
    pts = np.asarray(getattr(path, "points", path), dtype=float).reshape(-1, 3)
    lx, ly = (float(pts[0, 0]), float(pts[0, 1])) if launch_xy is None else map(float, launch_xy)
    alt = takeoff_altitude_m(pts, options)
    launch = f"({_num(lx)}, {_num(ly)})"
    verts = [np.array([lx, ly, GROUND_Z_M]), np.array([lx, ly, alt])]
    labels = [f"the climb from the launch point at {launch}"]
    verts.append(pts[0])
    labels.append(f"the climb from the takeoff position {_fmt(verts[1])} to the path's start {_fmt(pts[0])}")
    for k in range(1, len(pts)):
        verts.append(pts[k])
        labels.append(f"path segment {k - 1} ({_fmt(pts[k - 1])} -> {_fmt(pts[k])})")
    goal = pts[-1]
    g = f"({_num(goal[0])}, {_num(goal[1])})"
    if options.end == "land":
        verts.append(np.array([goal[0], goal[1], GROUND_Z_M]))
        labels.append(f"vehicle.end: land: the descent at the goal {g}")
    elif options.end == "rtl":
        z = max(float(goal[2]), float(options.rtl_altitude_m))
        for xyz, label in (((goal[0], goal[1], z), f"vehicle.end: rtl: the climb at the goal {g} to {_num(z)} m"),
                         ((lx, ly, z), f"vehicle.end: rtl: the return home in a straight line at {_num(z)} m above "
                                       f"home to the launch point {launch}"),
                         ((lx, ly, GROUND_Z_M), f"vehicle.end: rtl: the descent at the launch point {launch}")):
            verts.append(np.array(xyz, dtype=float))
            labels.append(label)
    out_v, out_l = [verts[0]], []
    for v, label in zip(verts[1:], labels, strict=True):
        if np.linalg.norm(v - out_v[-1]) >= _SAME_POINT_M:
            out_v.append(v)
            out_l.append(label)
    return np.vstack(out_v), out_l


def airborne_points(path, options, *, launch_xy=None) -> np.ndarray:
    """What an offboard flight streams: from the top of the checked climb through the path to the goal.

    The vehicle's own takeoff (or a vertical climb) takes it from the ground
    below the launch point to the first of these points; the rest are the
    checked legs of :func:`flown_polyline` up to the goal (the end action is
    the autopilot's).
    """
    pts = np.asarray(getattr(path, "points", path), dtype=float).reshape(-1, 3)
    lx, ly = (float(pts[0, 0]), float(pts[0, 1])) if launch_xy is None else map(float, launch_xy)
    out = [np.array([lx, ly, takeoff_altitude_m(pts, options)])]
    for p in pts:
        if np.linalg.norm(p - out[-1]) >= _SAME_POINT_M:
            out.append(p)
    return np.vstack(out)


def check_flight(world, path, options, *, launch_xy=None) -> FlightCheck:
    """Prove the whole flight of ``path`` (climb, path, end action) with the exact segment test.

    Parameters
    ----------
    world : World
        The judge: ``segments_free`` with the world's clearance, inside the bounds.
    path : PlannedPath or array (N, 3)
        The planned path, ENU metres, start first and goal last.
    options : VehicleOptions
        ``takeoff_alt_m``, ``end`` and the RTL altitude decide the climb and the end legs.
    launch_xy : (x, y), optional
        Where the vehicle stands before the climb (ENU metres); default the path's first x, y.

    Returns
    -------
    FlightCheck
    """
    pts = np.asarray(getattr(path, "points", path), dtype=float).reshape(-1, 3)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        return FlightCheck(ok=False, reason="the path is empty or has a non-finite coordinate",
                           min_clearance_m=0.0, legs=np.zeros((0, 3)))
    legs, labels = flown_polyline(pts, options, launch_xy=launch_xy)
    legs.setflags(write=False)
    alt = takeoff_altitude_m(pts, options)
    if not alt > GROUND_Z_M:
        return FlightCheck(ok=False, min_clearance_m=_min_clearance(world, legs), legs=legs,
                           reason=f"the takeoff altitude must be above home (got {alt:g} m; set "
                                  "vehicle.takeoff_alt_m or start the path above the ground)")
    a, b = legs[:-1], legs[1:]
    free = world.segments_free(a, b) if len(a) else np.ones(0, dtype=bool)
    clearance = _min_clearance(world, legs)
    if np.all(free):
        return FlightCheck(ok=True, reason="", min_clearance_m=clearance, legs=legs)
    k = int(np.argmin(free))
    return FlightCheck(ok=False, reason=_why(world, a[k], b[k], labels[k]), min_clearance_m=clearance, legs=legs)


def _why(world, a: np.ndarray, b: np.ndarray, label: str) -> str:
    if not (world.bounds.contains(a[None])[0] and world.bounds.contains(b[None])[0]):
        lo = [float(x) for x in world.bounds.min_m]
        hi = [float(x) for x in world.bounds.max_m]
        return f"{label} leaves the bounds {lo}..{hi}"
    d, owner = world.segment_nearest(a[None], b[None], world.clearance_m + 1.0)
    dist = max(0.0, float(d[0]))
    return (f"{label} passes within {math.floor(dist * 100) / 100:.2f} m of obstacles[{int(owner[0])}] "
            f"(clearance {world.clearance_m:g} m)")


def _min_clearance(world, legs: np.ndarray) -> float:
    if not world.obstacles:
        return math.inf
    return float(world.path_min_clearance(legs))


def _num(v: float) -> str:
    return f"{round(float(v), 2):g}"


def _fmt(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in p) + "]"
