"""A near-shortest reference path for the planner benchmark.

Method: a visibility graph over points just outside the obstacles inflated by
the clearance (``roadmap.detour_nodes``: box corners pushed out to the miter
point, polygons around cylinders, clouds around spheres, on a fine height
grid and at the start and goal heights, and along the top edges of boxes and
prisms so that a path may cross a roof), edges decided lazily by the exact
``World.segments_free`` with the world's clearance (no margin, no band), and
Dijkstra over the k-nearest graph (``roadmap.shortest_detour`` with many
neighbours). The graph path is then made tighter than any graph path can be:

1. a greedy line-of-sight pass (string pulling);
2. subdivision to short segments and vertex tightening: every interior
   vertex moves towards the midpoint of its neighbours as far as the exact
   test allows (halving the step on a collision), in two interleaved halves,
   until nothing moves; this pulls corners from the node offset
   (``1.02 c + 5 cm``) onto the clearance surface and wraps round cylinders
   and spheres instead of cutting polygons around them;
3. a final string pull.

Every step keeps the path exactly collision-free with the world's clearance,
so the reference is a valid path, an upper bound on the true shortest
length, and (validated against the planner on small worlds, see
``tests/test_bench_smoke.py``) within a few percent of it.

Large worlds: only obstacles near the straight start-goal line give nodes.
The corridor starts ``corridor_m`` wide (each side) and is doubled until a
path is found, then doubled once more and the shorter path is kept; edges are
still tested against every obstacle of the world, so the result is valid,
only possibly a little longer than a whole-world graph would give.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mbpf_uav.planner.roadmap import detour_nodes, obstacles_near, shortest_detour
from mbpf_uav.world import World


@dataclass(frozen=True, kw_only=True)
class ReferenceConfig:
    spacing_m: float = 10.0  # height spacing of nodes on vertical edges (measured: 10 m with k=150 beats 3.5 m with k=80)
    neighbours: int = 150  # k of the k-nearest visibility graph
    corridor_m: float = 60.0  # first half-width of the node corridor round the start-goal line
    subdivide_m: float = 1.0  # segment length before vertex tightening
    tighten_sweeps: int = 200  # bound on tightening sweeps
    roof_spacing_m: float = 5.0  # nodes along the top edges of boxes and prisms (paths over roofs)


def reference_length(world: World, start, goal, config: ReferenceConfig | None = None):
    """``(length_m, polyline (K, 3))`` of a near-shortest free path, or None when none was found."""
    cfg = config or ReferenceConfig()
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    c = world.clearance_m
    if world.path_free(np.vstack([start, goal])):
        line = np.vstack([start, goal])
        return float(np.linalg.norm(goal - start)), line
    diag = float(np.linalg.norm(np.subtract(world.bounds.max_m, world.bounds.min_m)))
    width = cfg.corridor_m
    best = None
    extra_round = False
    seen: tuple = ()
    while True:
        near = _corridor(world, start, goal, width)
        if tuple(near) != seen:
            seen = tuple(near)
            found = _graph_path(world, start, goal, near, c, cfg)
            if found is not None and (best is None or _length(found) < _length(best)):
                best = found
        if best is not None and extra_round:
            break
        if best is not None:
            extra_round = True
        if width >= diag:
            break
        width = min(2.0 * width, diag)
    if best is None:
        return None
    path = _string_pull(world, best, c)
    path = _tighten(world, _subdivide(path, cfg.subdivide_m), c, cfg.tighten_sweeps)
    path = _string_pull(world, path, c)
    assert world.path_free(path), "the reference must be exactly collision-free"
    return _length(path), path


def _corridor(world: World, start: np.ndarray, goal: np.ndarray, width_m: float) -> list[int]:
    """Obstacles whose bounding column comes within ``width_m`` of the start-goal segment."""
    n = max(2, int(np.ceil(np.linalg.norm(goal - start) / max(width_m, 1.0))) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    samples = start + t * (goal - start)
    # A sample spacing <= width means every point of the segment is within width/2 of a sample.
    return obstacles_near(world, samples, 1.5 * width_m)


def _graph_path(world, start, goal, obstacles, c, cfg):
    delta = c * 1.02 + 0.05
    nodes = detour_nodes(world, obstacles, delta, np.array([start[2], goal[2]]), spacing_m=cfg.spacing_m,
                         roof_spacing_m=cfg.roof_spacing_m)
    if len(nodes):
        nodes = nodes[world.points_free(nodes, c)]
    found = shortest_detour(world, start, goal[None], np.zeros(1), nodes, c, neighbours=cfg.neighbours)
    return None if found is None else found[0]


def _length(pts: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def _string_pull(world: World, pts: np.ndarray, c: float) -> np.ndarray:
    """Greedy line of sight: from each kept vertex, jump to the furthest later vertex it sees."""
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        later = pts[i + 1 :]
        free = world.segments_free(np.repeat(pts[i][None], len(later), 0), later, c)
        free[0] = True  # consecutive vertices of a free polyline stay joined
        i = i + 1 + int(np.flatnonzero(free)[-1])
        out.append(pts[i])
    return np.vstack(out)


def _subdivide(pts: np.ndarray, step_m: float) -> np.ndarray:
    rows = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        rows.append(a + (np.arange(1, k + 1)[:, None] / k) * (b - a))
    return np.vstack(rows)


def _tighten(world: World, v: np.ndarray, c: float, sweeps: int, push_m: float = 0.03) -> np.ndarray:
    """Elastic-band tightening: move interior vertices towards their neighbours' midpoint.

    A candidate that comes closer than ``c + push_m`` to its nearest obstacle
    is pushed back out along that obstacle's normal (so vertices slide along
    the clearance surface instead of stopping at first contact); a move is
    kept only when it shortens the two segments at the vertex and both stay
    exactly free.
    """
    v = v.copy()
    if len(v) < 3:
        return v
    halves = (np.arange(1, len(v) - 1, 2), np.arange(2, len(v) - 1, 2))
    total = _length(v)
    for _ in range(sweeps):
        for idx in halves:
            if len(idx) == 0:
                continue
            target = 0.5 * (v[idx - 1] + v[idx + 1])
            todo = np.arange(len(idx))
            for frac in (1.0, 0.5, 0.25, 0.1):
                if len(todo) == 0:
                    break
                j = idx[todo]
                cand = v[j] + frac * (target[todo] - v[j])
                d, cp, _ = world.nearest(cand, c + push_m)
                near = np.isfinite(d) & (d < c + push_m) & (d > 1e-9)
                out = cand[near] - cp[near]
                cand[near] = cp[near] + (c + push_m) * out / np.linalg.norm(out, axis=1)[:, None]
                old = np.linalg.norm(v[j] - v[j - 1], axis=1) + np.linalg.norm(v[j + 1] - v[j], axis=1)
                new = np.linalg.norm(cand - v[j - 1], axis=1) + np.linalg.norm(v[j + 1] - cand, axis=1)
                gain = (new < old - 1e-6) & (d > 1e-9)
                m = len(j)
                both = world.segments_free(np.vstack([v[j - 1], cand]), np.vstack([cand, v[j + 1]]), c)
                ok = gain & both[:m] & both[m:]
                v[j[ok]] = cand[ok]
                todo = todo[~ok]
        now = _length(v)
        if total - now < 1e-5 * now:
            break
        total = now
    return v
