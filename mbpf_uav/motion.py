"""Obstacles that move, and the exact check of a timed flight against them.

A moving obstacle is a sphere or a vertical cylinder whose reference point
(the sphere's centre; the cylinder's axis at mid-height) moves with a
constant velocity from t = 0, or along a piecewise-linear track
``[[t_s, x, y(, z)], ...]`` and then holds. Before t = 0 (and before a
track's first time) it stands where the mission file puts it. t = 0 is the
moment the vehicle leaves the start along the path. Moving obstacles are a
separate list: the static ``World`` never sees them.

The check of a flight (``clearance_along``) is exact up to a stated bound.
The flight is sampled at times ``t_k`` (every ``step_s``, plus every time
at which a track bends), so between two samples each obstacle moves on a
straight line at constant speed. The vehicle's chord between the same two
samples is also linear in time, so their difference, the vehicle relative
to the obstacle, is one segment: its distance to the obstacle's shape
(standing still at the origin) is computed exactly: closed form for a
sphere, the exact convex search of ``World`` for a cylinder. The vehicle
itself is within ``a_max h^2 / 8`` of its chord (h the sample interval,
a_max the bound on its acceleration), so each interval's distance minus that
sag is a proven lower bound of the true distance at every instant of the
interval. With h = 0.05 s and a_max = 2 m/s^2 the sag is 0.6 mm.

After the flight the vehicle hovers at the goal for ever: ``hold_clearance``
covers [t_end, inf) exactly (the relative motion is then the obstacle's own
track, and a constant-velocity obstacle is followed until it has left the
bounds for good). Legs whose timing we do not control (the climb, which
happens before t = 0 with every obstacle at its start; an end action's
descent or return) are judged by ``swept_clearance``: against every place
the obstacle will ever occupy, conservatively.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SPHERE, CYLINDER = "sphere", "cylinder"


@dataclass(frozen=True, kw_only=True, eq=False)
class MovingObstacle:
    """A sphere or vertical cylinder that moves.

    Attributes
    ----------
    kind : "sphere" or "cylinder"
    radius_m : float
    half_height_m : float
        Cylinder: half of ``z_max_m - z_min_m``; sphere: 0.
    start_m : ndarray (3,)
        Where it stands at t = 0 (cylinder: the axis at mid-height).
    velocity_m_s : ndarray (3,) or None
        Constant velocity from t = 0; None for a track.
    track_t_s, track_m : ndarray (K,), (K, 3)
        The track's times (increasing, >= 0) and positions; with a velocity, empty.
    index : int
        The obstacle's place in the mission file's ``obstacles`` list (for messages).
    """

    kind: str
    radius_m: float
    half_height_m: float
    start_m: np.ndarray
    velocity_m_s: np.ndarray | None = None
    track_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    track_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    index: int = -1

    @property
    def label(self) -> str:
        return f"obstacles[{self.index}] (moving {self.kind})"

    def positions_at(self, t_s) -> np.ndarray:
        """Reference points (M, 3) at times ``t_s`` (M,)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if self.velocity_m_s is not None:
            return self.start_m + np.maximum(t, 0.0)[:, None] * self.velocity_m_s
        if len(self.track_t_s) == 0:
            return np.repeat(self.start_m[None], len(t), axis=0)
        return np.column_stack([np.interp(t, self.track_t_s, self.track_m[:, i]) for i in range(3)])

    def knots_s(self, t0_s: float, t1_s: float) -> np.ndarray:
        """Times in (t0, t1) where the motion bends (the track's times)."""
        k = self.track_t_s
        return k[(k > t0_s) & (k < t1_s)]

    @property
    def max_speed_m_s(self) -> float:
        if self.velocity_m_s is not None:
            return float(np.linalg.norm(self.velocity_m_s))
        if len(self.track_t_s) < 2:
            return 0.0
        d = np.linalg.norm(np.diff(self.track_m, axis=0), axis=1)
        return float(np.max(d / np.diff(self.track_t_s)))

    @property
    def extent_m(self) -> float:
        """Radius of a sphere round the reference point that holds the whole shape."""
        return math.hypot(self.radius_m, self.half_height_m)

    def signed_distance(self, points: np.ndarray, t_s) -> np.ndarray:
        """Exact signed distance (m) from ``points`` (M, 3) to the obstacle at times ``t_s`` (M,)."""
        return shape_distance(self, np.atleast_2d(points) - self.positions_at(t_s))

    def future_path(self, t_from_s: float, lo: np.ndarray, hi: np.ndarray, reach_m: float) -> np.ndarray:
        """Reference points (P, 3) whose polyline holds every place it occupies from ``t_from_s`` on.

        A constant-velocity obstacle is followed until it is ``reach_m`` outside the
        box ``lo``..``hi`` for good (a straight line leaves a box once).
        """
        p0 = self.positions_at([t_from_s])[0]
        if self.velocity_m_s is not None:
            t_exit = ray_exit_s(p0, self.velocity_m_s, lo - reach_m, hi + reach_m)
            return np.vstack([p0, p0 + self.velocity_m_s * t_exit])
        later = self.track_t_s > t_from_s
        return np.vstack([p0, self.track_m[later]]) if np.any(later) else p0[None]

    @functools.cached_property
    def _shape_world(self):
        from mbpf_uav.world import Bounds, Cylinder, World

        big = 1.0e6
        cyl = Cylinder(center_m=(0.0, 0.0), radius_m=self.radius_m, z_min_m=-self.half_height_m,
                       z_max_m=self.half_height_m)
        return World(obstacles=[cyl], bounds=Bounds(min_m=(-big,) * 3, max_m=(big,) * 3), clearance_m=0.0)


def shape_distance(ob: MovingObstacle, rel: np.ndarray) -> np.ndarray:
    """Signed distance of points ``rel`` (relative to the reference point) to the shape."""
    if ob.kind == SPHERE:
        return np.linalg.norm(rel, axis=1) - ob.radius_m
    dr = np.hypot(rel[:, 0], rel[:, 1]) - ob.radius_m
    dz = np.abs(rel[:, 2]) - ob.half_height_m
    outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
    return np.where((dr < 0) & (dz < 0), np.maximum(dr, dz), outside)


def segment_shape_distance(ob: MovingObstacle, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact distance (m, 0 when it enters) from segments a[i]-b[i] (relative to the reference point) to the shape."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    if ob.kind == SPHERE:
        d = b - a
        dd = np.sum(d * d, axis=1)
        t = np.clip(-np.sum(a * d, axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        return np.maximum(np.linalg.norm(a + t[:, None] * d, axis=1) - ob.radius_m, 0.0)
    if len(a) == 0:
        return np.zeros(0)
    return ob._shape_world.segment_distances(a, b, reach_m=1.0e7)


def ray_exit_s(p0: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Time after which ``p0 + v t`` (t >= 0) is outside the box ``lo``..``hi`` for good (slab method)."""
    t_in, t_out = 0.0, math.inf
    for i in range(3):
        if abs(v[i]) < 1e-12:
            if not lo[i] <= p0[i] <= hi[i]:
                return 0.0  # never inside
            continue
        t1, t2 = sorted(((lo[i] - p0[i]) / v[i], (hi[i] - p0[i]) / v[i]))
        t_in, t_out = max(t_in, t1), min(t_out, t2)
    if t_out < t_in or not math.isfinite(t_out):
        return 0.0  # never inside again, or not moving
    return max(t_out, 0.0)


@dataclass(frozen=True, kw_only=True)
class Conflict:
    """The first moment a flight comes within the clearance of a moving obstacle."""

    t_s: float  # start of the first interval that is too close (inf: after arrival, on the hold)
    obstacle: int  # index into the movers list
    point_m: tuple[float, float, float]  # where the vehicle is then
    distance_m: float  # the proved lower bound of the distance there


@dataclass(frozen=True, kw_only=True)
class SpaceTimeCheck:
    ok: bool
    min_clearance_m: float  # proved lower bound of the distance to any moving obstacle, whole flight (inf: none)
    conflict: Conflict | None
    sag_m: float  # the bound used between samples


def clearance_along(movers, states_at: Callable[[np.ndarray], np.ndarray], duration_s: float, *,
                    clearance_m: float, accel_m_s2: float, step_s: float = 0.05) -> SpaceTimeCheck:
    """Check a timed flight ``states_at(t) -> positions (M, 3)`` over [0, duration_s] against ``movers``.

    Returns the proved lower bound of the distance to every mover at every
    instant, and the first interval where it is not more than ``clearance_m``.
    """
    if not movers:
        return SpaceTimeCheck(ok=True, min_clearance_m=math.inf, conflict=None, sag_m=0.0)
    n = max(int(math.ceil(duration_s / step_s)), 1)
    t = np.linspace(0.0, duration_s, n + 1)
    knots = np.concatenate([m.knots_s(0.0, duration_s) for m in movers])
    if len(knots):
        t = np.unique(np.concatenate([t, knots]))
    p = states_at(t)
    h = float(np.max(np.diff(t))) if len(t) > 1 else 0.0
    sag = accel_m_s2 * h * h / 8.0
    best, first = math.inf, None
    for j, m in enumerate(movers):
        rel = p - m.positions_at(t)
        d = (segment_shape_distance(m, rel[:-1], rel[1:]) if len(t) > 1
             else shape_distance(m, rel)) - sag
        best = min(best, float(d.min()))
        bad = np.flatnonzero(d <= clearance_m)
        if len(bad) and (first is None or t[bad[0]] < first.t_s):
            k = int(bad[0])
            first = Conflict(t_s=float(t[k]), obstacle=j, point_m=(float(p[k][0]), float(p[k][1]), float(p[k][2])),
                             distance_m=float(d[k]))
    return SpaceTimeCheck(ok=first is None, min_clearance_m=best, conflict=first, sag_m=sag)


def hold_clearance(mover: MovingObstacle, point: np.ndarray, t_from_s: float, lo: np.ndarray,
                   hi: np.ndarray, clearance_m: float) -> float:
    """Exact distance from a vehicle hovering at ``point`` from ``t_from_s`` on (for ever) to ``mover``."""
    path = mover.future_path(t_from_s, np.asarray(lo, float), np.asarray(hi, float), clearance_m + mover.extent_m + 1.0)
    rel = np.asarray(point, float)[None] - path
    if len(rel) == 1:
        return float(shape_distance(mover, rel)[0])
    return float(segment_shape_distance(mover, rel[:-1], rel[1:]).min())


def swept_clearance(mover: MovingObstacle, a: np.ndarray, b: np.ndarray, t_from_s: float, lo: np.ndarray,
                    hi: np.ndarray, clearance_m: float) -> float:
    """A lower bound of the distance from segment a-b to every place ``mover`` occupies from ``t_from_s`` on.

    For legs whose timing is the autopilot's: the bound holds whenever the leg is flown.
    Sphere: segment-to-polyline distance minus the radius. Cylinder: the larger of the
    horizontal such distance minus the radius and the vertical gap to the heights it sweeps.
    """
    path = mover.future_path(t_from_s, np.asarray(lo, float), np.asarray(hi, float), clearance_m + mover.extent_m + 1.0)
    segs = [(path[i], path[i + 1]) for i in range(len(path) - 1)] or [(path[0], path[0])]
    a, b = np.asarray(a, float), np.asarray(b, float)
    if mover.kind == SPHERE:
        return min(segment_segment_distance(a, b, p, q) for p, q in segs) - mover.radius_m
    flat = np.array([1.0, 1.0, 0.0])
    horiz = min(segment_segment_distance(a * flat, b * flat, p * flat, q * flat) for p, q in segs) - mover.radius_m
    z_lo, z_hi = float(path[:, 2].min()) - mover.half_height_m, float(path[:, 2].max()) + mover.half_height_m
    leg_lo, leg_hi = min(a[2], b[2]), max(a[2], b[2])
    vertical = max(z_lo - leg_hi, leg_lo - z_hi, 0.0)
    return max(horiz, vertical)


def segment_segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Exact distance between segments p1-q1 and p2-q2 (3D; degenerate segments allowed)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    eps = 1e-18
    if a <= eps and e <= eps:
        return float(np.linalg.norm(r))
    if a <= eps:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e <= eps:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return float(np.linalg.norm((p1 + d1 * s) - (p2 + d2 * t)))


# --------------------------------------------------------------------------- the mission file

MOTION_KEYS = ("velocity_m_s", "track")


def read_motion(r, ob, where: str, shape, index: int, *, most_track_points: int, extent_m: float):
    """The motion of a ``sphere`` or ``cylinder`` entry as a MovingObstacle (None when it does not move).

    ``r`` is the mission file's ``checks.Reader``; ``shape`` the already
    validated static Sphere or Cylinder. Errors name the key.
    """
    given = [k for k in MOTION_KEYS if k in ob]
    if not given:
        return None
    if len(given) == 2:
        raise r.fail(where, "give velocity_m_s or track, not both")
    if shape.no_fly:
        raise r.fail(f"{where}.no_fly", "a moving obstacle cannot be no_fly (a geofence does not move)")
    if hasattr(shape, "z_min_m"):  # cylinder
        hh = (shape.z_max_m - shape.z_min_m) / 2.0
        start = np.array([shape.center_m[0], shape.center_m[1], shape.z_min_m + hh], dtype=float)
        kind = CYLINDER
    else:
        hh, start, kind = 0.0, np.array(shape.center_m, dtype=float), SPHERE
    common: dict[str, Any] = {"kind": kind, "radius_m": float(shape.radius_m), "half_height_m": float(hh), "start_m": start,
              "index": index}
    if "velocity_m_s" in ob:
        v = r.vector(ob["velocity_m_s"], f"{where}.velocity_m_s", 3)
        for i, x in enumerate(v):
            if abs(x) > extent_m:
                raise r.fail(f"{where}.velocity_m_s[{i}]", f"{x:g} m/s is faster than the mission file allows "
                                                           f"({extent_m:g})")
        return MovingObstacle(velocity_m_s=v, **common)
    key = f"{where}.track"
    raw = r.items(ob["track"], key, what="[t_s, x, y] or [t_s, x, y, z] entries", most=most_track_points,
                  limit_name="track_points")
    if not raw:
        raise r.fail(key, "must have at least one [t_s, x, y(, z)] entry")
    times: list[float] = []
    pts: list[np.ndarray] = []
    for i, entry in enumerate(raw):
        w = f"{key}[{i}]"
        if not isinstance(entry, (list, tuple)) or len(entry) not in (3, 4):
            raise r.fail(w, f"must be [t_s, x, y] or [t_s, x, y, z] (got {entry!r:.60})")
        vals = [r.number(x, f"{w}[{j}]", minimum=-extent_m, maximum=extent_m) for j, x in enumerate(entry)]
        if vals[0] < 0:
            raise r.fail(f"{w}[0]", f"t_s must be >= 0 (t = 0 is when the vehicle leaves the start; got {vals[0]:g})")
        if times and vals[0] <= times[-1]:
            raise r.fail(f"{w}[0]", f"t_s must increase along the track ({vals[0]:g} after {times[-1]:g})")
        p = start.copy()
        p[:2] = vals[1:3]
        if len(vals) == 4:  # a sphere's centre height; a cylinder's base (z_min_m) at that time
            p[2] = vals[3] + (hh if kind == CYLINDER else 0.0)
        times.append(vals[0])
        pts.append(p)
    if np.linalg.norm(pts[0] - start) > 1e-6:
        what = "center" if kind == SPHERE else "center and z_min_m"
        raise r.fail(f"{key}[0]", f"must start where the obstacle stands (its {what}): "
                                  f"{np.round(start, 3).tolist()} (got {np.round(pts[0], 3).tolist()})")
    return MovingObstacle(track_t_s=np.array(times), track_m=np.vstack(pts), **common)
