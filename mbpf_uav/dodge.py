"""Stepping aside: detours that leave a curve sideways or vertically and rejoin it.

A head-on intruder that flies down the path cannot be waited for (it flies
into the hover); it can be passed beside, above or below. A detour here is
the curve itself with a smooth offset added: ``q(s) = p(s) + w(s) d`` for a
fixed offset vector ``d`` (left or right of the path, horizontally, or up or
down), with ``w`` rising from 0 to 1 over a ramp, staying 1, and falling
back to 0 over a second ramp. The ramp is the quintic smoothstep
``10 x^3 - 15 x^4 + 6 x^5``, whose first and second derivatives vanish at
both ends, so the detour leaves and rejoins the curve with the same tangent
and curvature: position and velocity are continuous at both joins whatever
the speed. Its largest curvature is ``5.77 |d| / L^2`` for a ramp of length
``L``; :func:`ramp_for` chooses ``L`` so that the cruise speed turns within
the acceleration limit there.

Two users: the in-flight replan (``replan.py``: from the vehicle's current
state, when no re-timing of the current curve is clear) and the ground
planner's mending (``planner/spacetime.py``: beside the first space-time
conflict). Both prove the detour against the static world exactly
(``World.path_free``: every segment at the clearance, inside the bounds) and
against the moving obstacles with their own check. This module only builds
geometry: :func:`offsets` says how far each way is enough to clear the
intruders' shapes where they conflict, :func:`bump` makes the curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MARGIN_M = 1.0  # beyond the intruder's shape and the clearance
QUINTIC_CURVATURE = 10.0 / math.sqrt(3.0)  # max |w''| L^2 / |d| of the quintic smoothstep (5.77)
MIN_RAMP_M = 6.0
MAX_RAMP_M = 80.0


@dataclass(frozen=True, kw_only=True)
class Offset:
    """One way to step aside: ``name`` ("left", "right", "up", "down") and the vector added on the plateau."""

    name: str
    vector_m: np.ndarray  # (3,) ENU

    @property
    def size_m(self) -> float:
        return float(np.linalg.norm(self.vector_m))

    def describe(self) -> str:
        return f"{self.name} {self.size_m:.1f} m"


def smoothstep(x: np.ndarray) -> np.ndarray:
    """The quintic ramp from 0 (x <= 0) to 1 (x >= 1) with zero slope and curvature at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def ramp_for(size_m: float, speed_m_s: float, accel_m_s2: float) -> float:
    """The ramp length (m) whose largest turn at ``speed_m_s`` needs no more than ``accel_m_s2``."""
    need = speed_m_s * math.sqrt(QUINTIC_CURVATURE * max(size_m, 1e-6) / max(accel_m_s2, 1e-6))
    return float(min(max(need, MIN_RAMP_M), MAX_RAMP_M))


def bump(points: np.ndarray, s_m: np.ndarray, *, start_m: float, end_m: float, ramp_m: float,
         offset_m: np.ndarray, step_m: float, keep_vertices: bool = True) -> tuple[np.ndarray, np.ndarray] | None:
    """The polyline ``points`` (arc lengths ``s_m``) with the offset ``w(s) offset_m`` on [start_m, end_m].

    Returns ``(new points, their arc along the original)``: the original
    vertices before ``start_m`` and after ``end_m`` unchanged, and in
    between samples every ``step_m`` (and, with ``keep_vertices``, every
    original vertex: corners stay corners) moved by the offset, full on
    [start_m + ramp_m, end_m - ramp_m]. None when the span is too short for
    two ramps or leaves the polyline.
    """
    total = float(s_m[-1])
    if start_m < -1e-9 or end_m > total + 1e-9 or end_m - start_m < 2.0 * ramp_m - 1e-9:
        return None
    n = max(int(math.ceil((end_m - start_m) / step_m)), 2)
    mid = np.linspace(start_m, end_m, n + 1)
    if keep_vertices:
        mid = np.unique(np.concatenate([mid, s_m[(s_m > start_m + 1e-9) & (s_m < end_m - 1e-9)]]))
    pts = np.column_stack([np.interp(mid, s_m, points[:, i]) for i in range(3)])
    w = smoothstep((mid - start_m) / ramp_m) * smoothstep((end_m - mid) / ramp_m)
    pts = pts + w[:, None] * np.asarray(offset_m, float)[None]
    before = s_m < start_m - 1e-9
    after = s_m > end_m + 1e-9
    out = np.vstack([points[before], pts, points[after]])
    arc = np.concatenate([s_m[before], mid, s_m[after]])
    return out, arc


def offsets(path_m: np.ndarray, tangent: np.ndarray, mover_m: np.ndarray, *, kinds: list[str],
            radius_m: np.ndarray, half_height_m: np.ndarray, clearance_m: float,
            margin_m: float = MARGIN_M) -> list[Offset]:
    """How far left, right, up and down the path must move to clear every intruder where it conflicts.

    ``path_m`` (K, 3) are the vehicle's positions at the conflicting
    moments and ``mover_m`` (K, 3) the conflicting intruder's reference
    point then (``kinds``, ``radius_m``, ``half_height_m`` per row).
    Sideways is measured across ``tangent`` (the path's direction there,
    flattened); a sideways offset clears a cylinder by its radius and a
    sphere by its radius, a vertical one a cylinder by its half height and
    a sphere by its radius. Each size is the largest the rows need.
    """
    g = np.array([tangent[0], tangent[1], 0.0], dtype=float)
    if np.linalg.norm(g) < 1e-9:
        g = np.array([1.0, 0.0, 0.0])
    g /= np.linalg.norm(g)
    left = np.array([-g[1], g[0], 0.0])
    rel = mover_m - path_m  # from the vehicle to the intruder
    across = rel @ left
    up = rel[:, 2]
    sphere = np.array([k == "sphere" for k in kinds])
    vert_extent = np.where(sphere, radius_m, half_height_m)
    need = clearance_m + margin_m
    sizes = {
        "left": float(np.max(across + radius_m + need)),
        "right": float(np.max(-across + radius_m + need)),
        "up": float(np.max(up + vert_extent + need)),
        "down": float(np.max(-up + vert_extent + need)),
    }
    dirs = {"left": left, "right": -left, "up": np.array([0.0, 0.0, 1.0]), "down": np.array([0.0, 0.0, -1.0])}
    return [Offset(name=k, vector_m=dirs[k] * max(v, margin_m)) for k, v in sizes.items()]
