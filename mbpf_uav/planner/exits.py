"""Coherent exits and corner mending for the MBPF chain (our addition to MBPF, docs/method.md).

Plain MBPF moves every point on its own, so the points inside one obstacle
leave it through different faces (the front, the back and a side of a
block; both faces of a thin wall), and the segments between them cut through
the obstacle. Before the descent, ``leave_together`` takes every run of
consecutive chain points in the collision zone of the obstacles (one
obstacle, or several close ones whose zones touch) and moves the whole run
onto one face of the box that bounds those obstacles grown by the safe
distance: the face (sides and roof included, never outside the bounds) that
leaves the chain, entry point -> run -> exit point, with the fewest colliding
segments and then the shortest. After the descent, ``mend_corners`` inserts
points on every segment that still cuts a corner and lets them descend too.
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.field import Field
from mbpf_uav.path import polyline_length
from mbpf_uav.world import Box, Cylinder, Prism, Sphere, World, YawedBox

EXIT_PAD_M = 0.05  # m beyond the safe distance where a run is placed on its face
MEND_POINTS = 3  # points inserted on a segment that still cuts a corner, per round


def solid_box(ob) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box ``(lo (3,), hi (3,))`` of a solid (m)."""
    if isinstance(ob, Sphere):
        c = np.asarray(ob.center_m, float)
        return c - ob.radius_m, c + ob.radius_m
    if isinstance(ob, Cylinder):
        c = np.asarray(ob.center_m, float)
        return (np.array([c[0] - ob.radius_m, c[1] - ob.radius_m, ob.z_min_m]),
                np.array([c[0] + ob.radius_m, c[1] + ob.radius_m, ob.z_max_m]))
    if isinstance(ob, Box):
        return np.asarray(ob.min_m, float), np.asarray(ob.max_m, float)
    assert isinstance(ob, (YawedBox, Prism))
    fp = ob.footprint()
    z0, z1 = ob.z_range_m
    return np.array([*fp.min(axis=0), z0]), np.array([*fp.max(axis=0), z1])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` index of every run of consecutive True values."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def leave_together(points: np.ndarray, field: Field, *, planar: bool = False,
                   bounds_margin_m: float = 0.5) -> tuple[np.ndarray, int]:
    """Move every run of chain points in an obstacle's collision zone onto one face; ``(points, runs moved)``."""
    world: World = field.world
    pts = np.array(points, dtype=float, copy=True)
    if len(pts) < 3 or not world.obstacles:
        return pts, 0
    reach = field.safe_distance_m + 1.0
    d, _, owner = world.nearest(pts, reach)
    zone = (d - world.clearance_m <= field.e_safe) & (owner >= 0)
    zone[0] = zone[-1] = False
    lo_b = np.asarray(world.bounds.min_m, float) + bounds_margin_m
    hi_b = np.asarray(world.bounds.max_m, float) - bounds_margin_m
    grow = field.safe_distance_m + EXIT_PAD_M
    axes = (0, 1) if planar else (0, 1, 2)
    moved = 0
    for i0, i1 in _runs(zone):
        boxes = [solid_box(world.solids[o]) for o in np.unique(owner[i0 : i1 + 1])]
        lo = np.min([b[0] for b in boxes], axis=0) - grow
        hi = np.max([b[1] for b in boxes], axis=0) + grow
        run = pts[i0 : i1 + 1]
        best = None
        for axis in axes:
            for face in (lo[axis], hi[axis]):
                if not lo_b[axis] <= face <= hi_b[axis]:
                    continue
                q = run.copy()
                q[:, axis] = face
                chain = np.vstack([pts[i0 - 1 : i0], q, pts[i1 + 1 : i1 + 2]])
                hits = int(np.count_nonzero(~world.segments_free(chain[:-1], chain[1:])))
                key = (hits, polyline_length(chain))
                if best is None or key < best[0]:
                    best = (key, q)
        if best is not None:
            pts[i0 : i1 + 1] = best[1]
            moved += 1
    return pts, moved


def mend_corners(points: np.ndarray, world: World, clearance_m: float, *, band_m: float = 0.0):
    """Indices of the segments that still collide with ``clearance_m``, and the chain with points inserted on them.

    Returns ``(points, inserted mask)``: ``MEND_POINTS`` evenly spaced points on
    every colliding segment, marked so the caller lets only them descend.
    """
    pts = np.asarray(points, dtype=float)
    free = world.segments_free(pts[:-1], pts[1:], clearance_m, band_m=band_m)
    if np.all(free):
        return pts, np.zeros(len(pts), dtype=bool)
    t = np.arange(1, MEND_POINTS + 1)[:, None] / (MEND_POINTS + 1)
    rows, new = [pts[:1]], [np.zeros(1, dtype=bool)]
    for k in range(len(pts) - 1):
        if not free[k]:
            rows.append(pts[k] + t * (pts[k + 1] - pts[k]))
            new.append(np.ones(MEND_POINTS, dtype=bool))
        rows.append(pts[k + 1 : k + 2])
        new.append(np.zeros(1, dtype=bool))
    return np.vstack(rows), np.concatenate(new)
