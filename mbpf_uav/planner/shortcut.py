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

import numpy as np

from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import PlannerConfig
from mbpf_uav.planner.roadmap import detour_nodes, obstacles_near, shortest_detour
from mbpf_uav.world import World

_WINDOW = 48  # later chain nodes tried from each node in the first pass


def shortcut(points: np.ndarray, world: World, config: PlannerConfig) -> np.ndarray | None:
    """Greedy line-of-sight shortcut of a chain; None when no free path joins its ends."""
    pts = np.asarray(points, dtype=float)
    start, goal = pts[0], pts[-1]
    c, band = planning_limits(world, start, goal, config.margin_m)
    keep = world.points_free(pts, c)
    keep[0] = keep[-1] = True
    chain = pts[keep]
    out = [chain[0]]
    i = 0
    n = len(chain)
    for _ in range(2 * n + 2):
        if i == n - 1:
            break
        later = chain[i + 1 : i + 1 + _WINDOW]  # a second, unwindowed pass joins the windows
        free = world.segments_free(np.repeat(chain[i][None], len(later), 0), later, c, band_m=band)
        if np.any(free):
            i = i + 1 + int(np.flatnonzero(free)[-1])
            out.append(chain[i])
            continue
        bridge = _bridge(world, chain, i, c, band)
        if bridge is None:
            return None
        polyline, j = bridge
        out.extend(polyline[1:])
        i = j
    result = np.vstack(out)
    return _greedy(result, world, c, band)


def _greedy(pts: np.ndarray, world: World, c: float, band: float) -> np.ndarray:
    """Plain greedy shortcut of an already free polyline."""
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        later = pts[i + 1 :]
        free = world.segments_free(np.repeat(pts[i][None], len(later), 0), later, c, band_m=band)
        free[0] = True  # consecutive vertices of a free polyline stay joined
        i = i + 1 + int(np.flatnonzero(free)[-1])
        out.append(pts[i])
    return np.vstack(out)


def _targets_within(targets: np.ndarray, source: np.ndarray, radius_m: float, most: int = 64) -> np.ndarray:
    """Indices of the later chain nodes a detour in this region may aim for.

    Those within ``radius_m`` of the source (at most ``most``, spread along the
    chain, always including the furthest along), else the ten nearest: far
    targets only add long, mostly blocked edges to test.
    """
    near = np.flatnonzero(np.linalg.norm(targets - source, axis=1) <= radius_m)
    if len(near) == 0:
        return np.argsort(np.linalg.norm(targets - source, axis=1))[:10]
    if len(near) > most:
        near = near[np.unique(np.linspace(0, len(near) - 1, most).round().astype(int))]
    return near


def _bridge(world: World, chain: np.ndarray, i: int, c: float, band: float):
    """Shortest detour from chain[i] to a later chain node, searching a growing region."""
    source = chain[i]
    targets = chain[i + 1 :]
    remaining = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(targets, axis=0), axis=1))])
    target_cost = remaining[-1] - remaining  # chain length still to go from each target
    delta = c * 1.02 + 0.05
    diag = float(np.linalg.norm(np.subtract(world.bounds.max_m, world.bounds.min_m)))
    gap = float(np.linalg.norm(chain[i + 1] - source))
    reach = max(2.0 * gap, 4.0 * c, 10.0)
    z_levels = np.array([source[2], chain[-1][2]])
    seen: tuple = ()
    while True:
        centre = np.vstack([source, chain[i + 1]])
        near = obstacles_near(world, centre, reach)
        if tuple(near) != seen:
            seen = tuple(near)
            nodes = detour_nodes(world, near, delta, z_levels)
            nodes = nodes[world.points_free(nodes, c)] if len(nodes) else nodes
            pick = _targets_within(targets, source, 1.5 * reach)
            found = shortest_detour(world, source, targets[pick], target_cost[pick], nodes, c, band_m=band)
            if found is not None:
                polyline, k = found
                return polyline, i + 1 + int(pick[k])
        if reach >= diag:
            # Last resort before giving up: the complete (lazy) visibility graph.
            found = shortest_detour(world, source, targets, target_cost, nodes, c, band_m=band,
                                    neighbours=len(nodes) + 1)
            if found is None:
                return None
            polyline, k = found
            return polyline, i + 1 + int(k)
        reach = min(reach * 2.0, diag)

