"""Visibility-Maps shortcutting of the MBPF chain (docs/method.md, improvement 2), with local repair.

From the current node, join it directly to the furthest later node that it
sees, drop the nodes between, and continue from the node reached. The paper
walks each candidate segment by sampling the field; we ask the exact
``World.segments_free`` with the clearance plus the planning margin, so a
shortcut never creates a colliding segment, and every later node is tested
in one batch.

Beyond the paper: chain nodes that did not settle into a free position are
dropped first, and where the current node sees no later node at all (a
segment of the raw chain that cuts a corner or crosses a wall, docs/method.md,
improvement 2) the gap is bridged by the shortest detour through a
visibility graph around the obstacles near that gap (``roadmap``), choosing
the later node that minimises detour plus remaining chain. The region grows
until it covers the world; only then is there no safe path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mbpf_uav.path import arc_lengths
from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import PlannerConfig
from mbpf_uav.planner.deadline import NEVER, Deadline
from mbpf_uav.planner.roadmap import detour_nodes, obstacles_near, shortest_detour
from mbpf_uav.world import World

FALLBACK_TARGETS = 10  # nearest later nodes a detour aims for when none lies in its region
TARGET_REACH = 1.5  # a detour aims for later nodes within this many times the region's reach
PULL_PAIRS = 2000  # about this many vertex pairs in pull_string's one batch (on 1000 obstacles 5000 took twice the time, same paths)


@dataclass(frozen=True, kw_only=True)
class ShortcutResult:
    points: np.ndarray  # (K, 3) the shortcut path
    bridges: int  # gaps of the chain the detour search bridged


def shortcut(points: np.ndarray, world: World, config: PlannerConfig, *, margin_m: float | None = None,
             deadline: Deadline = NEVER) -> ShortcutResult | None:
    """Greedy line-of-sight shortcut of a chain; None when no free path joins its ends.

    ``margin_m`` overrides ``config.margin_m`` (the pipeline shrinks it when no
    path keeps it).
    """
    pts = np.asarray(points, dtype=float)
    start, goal = pts[0], pts[-1]
    margin = config.margin_m if margin_m is None else margin_m
    c, band = planning_limits(world, start, goal, margin)
    keep = world.points_free(pts, c)
    keep[0] = keep[-1] = True
    chain = pts[keep]
    out = [chain[0]]
    i = 0
    n = len(chain)
    bridges = 0
    for _ in range(2 * n + 2):
        if i == n - 1:
            break
        deadline.check()
        later = chain[i + 1 : i + 1 + config.window]  # a second, unwindowed pass joins the windows
        free = world.segments_free(np.repeat(chain[i][None], len(later), 0), later, c, band_m=band)
        if np.any(free):
            i = i + 1 + int(np.flatnonzero(free)[-1])
            out.append(chain[i])
            continue
        bridge = _bridge(world, chain, i, c, band, config, deadline)
        if bridge is None:
            return None
        bridges += 1
        polyline, j = bridge
        out.extend(polyline[1:])
        i = j
    result = np.vstack(out)
    return ShortcutResult(points=pull_string(result, world, c, band), bridges=bridges)


def pull_string(pts: np.ndarray, world: World, c: float, band: float, *, most_reach: int | None = None) -> np.ndarray:
    """The shortest sub-polyline of an already free polyline whose segments are free (clearance ``c``, band
    ``band`` of the exact test).

    Every pair of vertices at most ``reach = PULL_PAIRS / n`` apart along it (of ``n``; every pair up to
    about 45 vertices), and at most ``most_reach`` apart when given, is tested in one batch, and the
    shortest chain of free segments through that visibility is kept (ends fixed, order kept).
    """
    n = len(pts)
    if n <= 2:
        return pts
    reach = max(2, min(n - 1, PULL_PAIRS // n, n if most_reach is None else most_reach))
    steps = np.arange(2, reach + 1)
    i = np.concatenate([np.arange(n - d) for d in steps])
    d = np.repeat(steps, n - steps)
    free = world.segments_free(pts[i], pts[i + d], c, band_m=band)
    sees = np.zeros((n, reach + 1), dtype=bool)  # sees[k, d]: vertex k - d sees vertex k
    sees[1:, 1] = True  # consecutive vertices of a free polyline stay joined
    sees[(i + d)[free], d[free]] = True
    cost = np.full(n, np.inf)
    cost[0] = 0.0
    before = np.zeros(n, dtype=int)
    for k in range(1, n):
        src = k - (np.flatnonzero(sees[k, 1 : min(k, reach) + 1])[::-1] + 1)  # ascending, as the vertices run
        total = cost[src] + np.linalg.norm(pts[src] - pts[k], axis=1)
        best = int(np.argmin(total))
        cost[k], before[k] = total[best], src[best]
    keep = [n - 1]
    while keep[-1] != 0:
        keep.append(int(before[keep[-1]]))
    return pts[keep[::-1]]


def _targets_within(targets: np.ndarray, source: np.ndarray, radius_m: float, most: int) -> np.ndarray:
    """Indices of the later chain nodes a detour in this region may aim for.

    Those within ``radius_m`` of the source (at most ``most``, spread along the
    chain, always including the furthest along), else the ``FALLBACK_TARGETS``
    nearest: far targets only add long, mostly blocked edges to test.
    """
    near = np.flatnonzero(np.linalg.norm(targets - source, axis=1) <= radius_m)
    if len(near) == 0:
        return np.argsort(np.linalg.norm(targets - source, axis=1))[:FALLBACK_TARGETS]
    if len(near) > most:
        near = near[np.unique(np.linspace(0, len(near) - 1, most).round().astype(int))]
    return near


def _bridge(world: World, chain: np.ndarray, i: int, c: float, band: float, config: PlannerConfig,
            deadline: Deadline):
    """Shortest detour from chain[i] to a later chain node, searching a growing region."""
    dc = config.detour
    source = chain[i]
    targets = chain[i + 1 :]
    remaining = arc_lengths(targets)
    target_cost = remaining[-1] - remaining  # chain length still to go from each target
    delta = c * dc.offset_factor + dc.offset_m
    diag = float(np.linalg.norm(np.subtract(world.bounds.max_m, world.bounds.min_m)))
    gap = float(np.linalg.norm(chain[i + 1] - source))
    reach = max(2.0 * gap, 4.0 * c, dc.first_reach_m)
    z_levels = np.array([source[2], chain[-1][2]])
    planar_z = float(source[2]) if config.planar else None
    seen: tuple = ()
    nodes = np.zeros((0, 3))
    while True:
        deadline.check()
        centre = np.vstack([source, chain[i + 1]])
        near = obstacles_near(world, centre, reach)
        if tuple(near) != seen:
            seen = tuple(near)
            nodes = detour_nodes(world, near, delta, z_levels, dc.height_spacing_m,
                                 roof_spacing_m=dc.roof_spacing_m, planar_z_m=planar_z)
            nodes = nodes[world.points_free(nodes, c)] if len(nodes) else nodes
            pick = _targets_within(targets, source, TARGET_REACH * reach, dc.targets)
            found = shortest_detour(world, source, targets[pick], target_cost[pick], nodes, c, band_m=band,
                                    neighbours=dc.neighbours, deadline=deadline)
            if found is not None:
                polyline, k = found
                return polyline, i + 1 + int(pick[k])
        if reach >= diag:
            # Last resort before giving up: the complete (lazy) visibility graph.
            deadline.check()
            found = shortest_detour(world, source, targets, target_cost, nodes, c, band_m=band,
                                    neighbours=len(nodes) + 1, deadline=deadline)
            if found is None:
                return None
            polyline, k = found
            return polyline, i + 1 + int(k)
        reach = min(reach * dc.growth, diag)
