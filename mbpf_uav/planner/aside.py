"""The chains beside the straight line: two more initial chains for MBPF (our addition, ``chains: [..., left, right]``).

MBPF's points leave an obstacle by the nearest way out, so a chain started on
the straight line takes its topology from where that line meets each
obstacle. Where the line runs through the middle of a row of blocks (a street
grid crossed corner to corner: the line meets every block near its centre),
the points of one block leave by one side and those of the next by the
other, and the path weaves from street to street: 1.02-1.065x the reference
on the city family. A chain started a little to one side meets the same
blocks off centre and leaves every one by the same side: it runs down one
street. These chains start from the start, across to a line parallel to the
straight one, ``SIDE_FRACTION`` of the start-goal distance to its left (or
right), along it, and back to the goal; MBPF, its mend rounds and its
crossings take them round what is in their way, as they take the plain
chain. They are horizontal offsets, so they serve 2-D mode too.
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.field import Field
from mbpf_uav.path import points_along
from mbpf_uav.planner.exits import CROSS_ALONG, run_faces

SIDE_FRACTION = 0.03  # of the horizontal start-goal distance: how far beside the straight line the chain runs
SIDE_LEAVE = 0.25  # fraction of the way along the line where the chain is fully beside it (and again before the end)
SIDES = {"left": 1.0, "right": -1.0}  # chain name -> sign of the offset (left of the travel direction: +)
BOUNDS_PAD_M = 0.5  # m the offset line keeps inside the bounds
# the chains beside the line are built only where the straight line meets at least SIDE_MIN_TIES obstacles whose
# ways round on the left and on the right differ in length by less than twice the chains' offset (a chain that
# far to one side may leave such an obstacle by the other side); like every later chain, only while the path kept
# so far is more than ``chain_slack`` over the straight line
SIDE_MIN_TIES = 2
# fraction over the straight line: a path within ``chain_slack`` of it that weaves round the line's obstacles
# (``weaves``) still gets the chains beside the line, one after the other until the shortest path does not weave,
# if it is longer than this (below it the benchmark's side chains gained 0.3 % at most, above it 1-2.4 %)
WEAVE_SLACK = 0.025


def aside_points(line: np.ndarray, field: Field, n: int, side: str, *, planar: bool,
                 ties: int | None = None) -> np.ndarray | None:
    """``n`` points from the start to the goal of the straight chain ``line`` by a line beside it (``side``: "left"
    or "right"); None when the line meets fewer than ``SIDE_MIN_TIES`` obstacles near their middle
    (``side_ties``, or ``ties`` when the caller counted them already), or the start and the goal are (nearly) one
    above the other: there is no side."""
    start, goal = np.asarray(line[0], float), np.asarray(line[-1], float)
    way = goal - start
    if float(np.hypot(way[0], way[1])) < 1e-6:
        return None
    if (len(side_ties(line, field, planar=planar)) if ties is None else ties) < SIDE_MIN_TIES:
        return None
    across = np.array([-way[1], way[0], 0.0]) * SIDES[side] * SIDE_FRACTION  # |across| = SIDE_FRACTION * run
    bend = np.array([start + t * way + across for t in (SIDE_LEAVE, 1.0 - SIDE_LEAVE)])
    lo = np.asarray(field.world.bounds.min_m, float)[:2] + BOUNDS_PAD_M
    hi = np.asarray(field.world.bounds.max_m, float)[:2] - BOUNDS_PAD_M
    bend[:, :2] = np.clip(bend[:, :2], lo, hi)  # across only: the heights stay the straight line's (2-D mode)
    return points_along(np.vstack([start, bend, goal]), n)


def side_ties(points: np.ndarray, field: Field, *, planar: bool) -> np.ndarray:
    """The runs of the straight chain ``points`` (in a collision zone) that can leave by the left or by the right
    for lengths closer than twice the side chains' offset: where the line meets an obstacle near its middle, and a
    chain beside it may take the other side. One point per run, the run's middle point: (K, 3)."""
    return np.array([tie for tie, _ in _tie_runs(points, field, planar=planar)]).reshape(-1, 3)


def first_side(points: np.ndarray, field: Field, *, planar: bool) -> str:
    """The side chain to build first: the side whose ways round the line's tie obstacles (``side_ties``) are the
    shorter in all. A chain beside the line leaves every one of them by its own side, so that sum is what its
    detours cost; "left" on a tie."""
    total = {1.0: 0.0, -1.0: 0.0}
    for _, best in _tie_runs(points, field, planar=planar):
        for side in total:
            total[side] += best[side]
    return "right" if total[-1.0] < total[1.0] else "left"


def _tie_runs(points: np.ndarray, field: Field, *, planar: bool) -> list[tuple[np.ndarray, dict[float, float]]]:
    """Per tie run of the straight chain (``side_ties``): its middle point and its shortest way round on each
    side, ``{1.0: left m, -1.0: right m}``."""
    pts = np.asarray(points, dtype=float)
    frame = _horizontal_frame(pts)
    if frame is None:
        return []
    run, way, _, left = frame
    ties = []
    for i0, i1, faces in run_faces(pts, field, planar=planar, bounds_margin_m=BOUNDS_PAD_M):
        best = {1.0: np.inf, -1.0: np.inf}  # side -> shortest way round on that side
        for (axis, _), ((_, length), moved) in faces.items():
            if axis < 2 and abs(way[axis]) < CROSS_ALONG * run:  # a face across the travel, not in front
                side = float(np.sign(np.mean((moved - pts[i0 : i1 + 1]) @ left)))
                if side:
                    best[side] = min(best[side], length)
        short, long_ = sorted(best.values())
        if np.isfinite(long_) and long_ - short <= 2.0 * SIDE_FRACTION * run:
            ties.append((pts[(i0 + i1) // 2], best))
    return ties


def weaves(path: np.ndarray, ties: np.ndarray) -> bool:
    """Whether ``path`` passes the tie points (``side_ties``) of its straight line on different sides: it goes
    round one obstacle on the line by the left and another by the right, and a chain beside the line, which
    leaves every one of them by the same side, may be shorter (the street grid)."""
    pts = np.asarray(path, dtype=float)
    frame = _horizontal_frame(pts)
    if len(ties) < SIDE_MIN_TIES or frame is None:
        return False
    _, _, along_dir, left = frame
    along = (pts - pts[0]) @ along_dir
    across = (pts - pts[0]) @ left
    order = np.argsort(along, kind="stable")
    at = np.interp((np.asarray(ties) - pts[0]) @ along_dir, along[order], across[order])
    sides = np.sign(at[np.abs(at) > 1e-6])
    return bool(len(sides)) and bool(np.any(sides != sides[0]))


def _horizontal_frame(pts: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray] | None:
    """``(run, way, along, left)`` of the polyline's first-to-last line: its horizontal length, the vector, and
    the horizontal unit vectors along it and to its left; None when the ends are (nearly) one above the other."""
    way = pts[-1] - pts[0]
    run = float(np.hypot(way[0], way[1]))
    if run < 1e-6:
        return None
    return run, way, np.array([way[0], way[1], 0.0]) / run, np.array([-way[1], way[0], 0.0]) / run
