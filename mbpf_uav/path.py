"""A frozen path (N x 3 local ENU metres) with the metrics every stage reports.

``PlannedPath``, not ``Path``: modules that also write files use :class:`pathlib.Path`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np


@dataclass(frozen=True, kw_only=True)
class PlannedPath:
    """One stage's path and its metrics.

    Attributes
    ----------
    stage : str
        Name of the stage that produced it (``densify``, ``mbpf``, ``shortcut``, ``snake``...).
    points : ndarray (N, 3)
        Vertices in local ENU metres, start first and goal last. Read-only.
    length_m, min_clearance_m, max_turn_deg : float
        Polyline length, exact smallest distance to any obstacle, largest
        heading change at an interior vertex.
    collision_free : bool
        The exact segment test with the world's clearance, bounds included.
    time_s : float
        Wall time the stage took.
    bridges : int or None
        The shortcut stage only: how many gaps of the chain the detour search bridged.
    world : World
        What ``min_clearance_m`` and ``collision_free`` are measured against.
        They are measured when first read, not when the stage ends: they
        report on a stage, the planner itself never needs them (its gate runs
        its own exact test), so the planning time does not include them.
    clearance_cap_m : float
        A lower minimum clearance found otherwise (moving obstacles: the
        space-time check); ``min_clearance_m`` is the smaller of the two.
    """

    stage: str
    points: np.ndarray
    length_m: float
    max_turn_deg: float
    time_s: float
    bridges: int | None = None  # shortcut stage: gaps of the chain the detour search bridged
    world: Any = field(default=None, repr=False, compare=False)  # what the lazy metrics are measured against
    clearance_cap_m: float = math.inf  # a lower minimum found otherwise (moving obstacles, space-time)

    @cached_property
    def min_clearance_m(self) -> float:
        static = float(self.world.path_min_clearance(self.points)) if self.world is not None else math.nan
        return min(static, self.clearance_cap_m)

    @cached_property
    def collision_free(self) -> bool:
        return bool(self.world.path_free(self.points)) if self.world is not None else False

    @property
    def n_points(self) -> int:
        return len(self.points)

    def summary(self) -> dict:
        """The stage's metrics as the CLI's ``--json`` reports them."""
        clear = self.min_clearance_m
        return {
            "name": self.stage,
            "length_m": round(self.length_m, 3),
            "points": self.n_points,
            "collision_free": self.collision_free,
            "min_clearance_m": round(clear, 3) if math.isfinite(clear) else None,
            "max_turn_deg": round(self.max_turn_deg, 2),
            "time_s": round(self.time_s, 4),
            **({} if self.bridges is None else {"bridges": self.bridges}),
        }


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """Arc length (m) from the first vertex to each vertex of a polyline: (N,), starting at 0."""
    pts = np.asarray(points, dtype=float)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def points_along(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced by arc length along a polyline, its first and last vertex exactly."""
    pts = np.asarray(points, dtype=float)
    arc = arc_lengths(pts)
    at = np.linspace(0.0, arc[-1], max(int(n), 2))
    out = np.column_stack([np.interp(at, arc, pts[:, k]) for k in range(pts.shape[1])])
    out[0], out[-1] = pts[0], pts[-1]
    return out


def point_segment_distances(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (M,) from each point ``p[i]`` to the segment ``a[i]``-``b[i]`` (rows of any dimension)."""
    d = b - a
    t = np.clip(np.sum((p - a) * d, axis=1) / np.maximum(np.sum(d * d, axis=1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


def polyline_gap_m(a: np.ndarray, b: np.ndarray, spacing_m: float = 0.5) -> float:
    """The Hausdorff distance (m) between two polylines, each sampled every ``spacing_m`` (so within half of it).

    Two free paths closer than the clearance pass the same side of every obstacle: an obstacle grown by the
    clearance is at least twice the clearance across, so it cannot lie between them.
    """
    from scipy.spatial.distance import directed_hausdorff

    pa, pb = (points_along(p, int(polyline_length(p) / spacing_m) + 2) for p in (a, b))
    return float(max(directed_hausdorff(pa, pb)[0], directed_hausdorff(pb, pa)[0]))


def polyline_length(points: np.ndarray) -> float:
    pts = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0


def turn_angles_deg(points: np.ndarray) -> np.ndarray:
    """Heading change (deg) at every interior vertex; zero-length legs count as no turn."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 3:
        return np.zeros(0)
    d = np.diff(pts, axis=0)
    n = np.linalg.norm(d, axis=1)
    u = d / np.maximum(n, 1e-12)[:, None]
    cos = np.clip(np.sum(u[:-1] * u[1:], axis=1), -1.0, 1.0)
    ang = np.degrees(np.arccos(cos))
    ang[(n[:-1] < 1e-9) | (n[1:] < 1e-9)] = 0.0
    return ang


def make_path(stage: str, points: np.ndarray, world, time_s: float, *, bridges: int | None = None) -> PlannedPath:
    """Freeze ``points`` into a PlannedPath, measuring it against ``world`` (a ``World``)."""
    pts = np.array(points, dtype=float, copy=True)
    pts.setflags(write=False)
    turns = turn_angles_deg(pts)
    return PlannedPath(
        stage=stage,
        points=pts,
        length_m=polyline_length(pts),
        max_turn_deg=float(turns.max()) if len(turns) else 0.0,
        time_s=float(time_s),
        bridges=bridges,
        world=world,
    )
