"""Detour search: a visibility graph over points just outside the inflated obstacles.

Used where a chain of mobile points cannot be joined by line of sight (our
local repair, docs/method.md, improvement 2) and, over the whole
world, as the near-shortest reference of the benchmarks. Nodes sit just
outside each obstacle inflated by the clearance: the vertical edges of boxes
and prisms (their convex corners pushed out to the miter point), a
circumscribed polygon around cylinders, a circumscribed cloud around spheres,
at the heights of the endpoints, on a height grid, and just above the tops,
where extra nodes along the top edges of boxes and prisms let a detour cross
a roof (2-D mode: only at the planning height).
Edges are decided by the exact ``World.segments_free`` lazily: a shortest path
on the complete graph is computed with Euclidean costs; when one of its edges
is blocked, every edge out of that edge's first node is tested in one batch
and the search runs again. Each node's edges are tested at most once.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from mbpf_uav.planner.deadline import NEVER, Deadline
from mbpf_uav.world import (
    Box,
    Cylinder,
    Prism,
    Sphere,
    World,
    YawedBox,
    convex_vertices,
    offset_vertices,
)

ROOF_CLEAR_M = 0.5  # m: roof nodes only where they sit at least this far below the bounds' top
CYLINDER_SIDES = 8  # sides of the polygon circumscribed round a cylinder (or a sphere's slice in 2-D)


def detour_nodes(world: World, obstacles: list[int], delta_m: float, z_levels: np.ndarray,
                 spacing_m: float = 6.0, *, roof_spacing_m: float | None = None,
                 planar_z_m: float | None = None) -> np.ndarray:
    """Candidate nodes around the given obstacles, ``delta_m`` outside their surface.

    ``roof_spacing_m``: also nodes along the top edges of boxes and prisms at
    this spacing, just above them (roofs: crossing over a wide low block).
    ``planar_z_m``: 2-D mode, only nodes at that height, round what reaches it.
    """
    lo, hi = np.asarray(world.bounds.min_m), np.asarray(world.bounds.max_m)
    out: list[np.ndarray] = []
    outlines = _OUTLINES.setdefault(world, {})
    for i in obstacles:
        ob = world.solids[i]
        if isinstance(ob, Sphere) and planar_z_m is None:
            out.append(_sphere_nodes(np.asarray(ob.center_m), ob.radius_m + delta_m))
            continue
        roof = None
        if isinstance(ob, (Cylinder, Sphere)):
            if isinstance(ob, Sphere):
                assert planar_z_m is not None  # 3-D spheres took the branch above
                dz = planar_z_m - ob.center_m[2]
                rr = (ob.radius_m + delta_m) ** 2 - dz * dz
                if rr <= 0:
                    continue
                radius, z0, z1 = math.sqrt(rr), planar_z_m, planar_z_m
            else:
                radius, z0, z1 = ob.radius_m + delta_m, ob.z_min_m - delta_m, ob.z_max_m + delta_m
            n = CYLINDER_SIDES
            r = radius / math.cos(math.pi / n)
            ang = np.arange(n) * 2 * math.pi / n
            xy = np.asarray(ob.center_m[:2]) + r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        else:
            assert isinstance(ob, (Box, YawedBox, Prism))
            key = (i, delta_m)
            if key not in outlines:
                outlines[key] = _outline(ob, delta_m)
            xy, grown = outlines[key]
            z0, z1 = ob.z_range_m
            z0, z1 = z0 - delta_m, z1 + delta_m
            if roof_spacing_m is not None and planar_z_m is None and z1 < hi[2] - ROOF_CLEAR_M:
                roof = _edge_points(grown, roof_spacing_m, z1)
        if planar_z_m is not None:
            if not z0 <= planar_z_m <= z1:
                continue
            zs = np.array([planar_z_m])
        else:
            zs = _levels(z0, z1, z_levels, spacing_m)
        out.append(np.column_stack([np.repeat(xy, len(zs), axis=0), np.tile(zs, len(xy))]))
        if roof is not None and len(roof):
            out.append(roof)
    if not out:
        return np.zeros((0, 3))
    nodes = np.vstack(out)
    inside = np.all((nodes > lo + 1e-6) & (nodes < hi - 1e-6), axis=1)
    return nodes[inside]


# Per world, per (obstacle index, offset m): a box's or prism's node footprint (convex corners at the
# miter points) and its whole grown outline; the detour search asks for the same obstacles again
# and again as its regions grow and overlap.
_OUTLINES: weakref.WeakKeyDictionary[World, dict[tuple[int, float], tuple[np.ndarray, np.ndarray]]] = (
    weakref.WeakKeyDictionary())


def _outline(ob, delta_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``(node footprint (K, 2), grown outline (V, 2))`` of a box, yawed box or prism."""
    poly = ob.footprint()
    grown = offset_vertices(poly, delta_m)
    return grown[convex_vertices(poly)], grown


def _edge_points(poly: np.ndarray, spacing_m: float, z_m: float) -> np.ndarray:
    """Points strictly inside every edge of ``poly`` at about ``spacing_m``, at height ``z_m``."""
    rows = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        k = int(np.ceil(np.linalg.norm(b - a) / spacing_m))
        if k >= 2:
            t = np.arange(1, k)[:, None] / k
            rows.append(a + t * (b - a))
    if not rows:
        return np.zeros((0, 3))
    xy = np.vstack(rows)
    return np.column_stack([xy, np.full(len(xy), z_m)])


def _levels(z_lo: float, z_hi: float, z_levels: np.ndarray, spacing_m: float) -> np.ndarray:
    grid = np.arange(math.ceil(z_lo / spacing_m) * spacing_m, z_hi, spacing_m)
    extra = z_levels[(z_levels > z_lo) & (z_levels < z_hi)]
    return np.unique(np.concatenate([[z_lo, z_hi], grid, extra]))


SPHERE_NODES = 26  # points of the cloud round a sphere
SPHERE_HULL = 0.82  # the cloud's radius is r / this, so its hull encloses the sphere


def _sphere_nodes(center: np.ndarray, r: float, n: int = SPHERE_NODES) -> np.ndarray:
    """A Fibonacci cloud whose hull encloses the sphere of radius ``r``."""
    k = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * k / n)
    theta = math.pi * (1 + 5**0.5) * k
    dirs = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)
    return center + (r / SPHERE_HULL) * dirs


def obstacles_near(world: World, points: np.ndarray, reach_m: float) -> list[int]:
    """Indices of obstacles whose bounding column lies within ``reach_m`` of any point."""
    return world.obstacles_near(points, reach_m)


def shortest_detour(world: World, source: np.ndarray, targets: np.ndarray, target_cost: np.ndarray,
                    nodes: np.ndarray, clearance_m: float, *, neighbours: int = 24, band_m: float = 0.0,
                    max_batches: int = 2000, deadline: Deadline = NEVER):
    """Shortest free polyline from ``source`` to one of ``targets`` through ``nodes``.

    Each point is joined to its ``neighbours`` nearest points (a k-nearest
    visibility graph); reaching target ``t`` costs ``target_cost[t]`` more.
    Edges are decided lazily with the exact test, all unknown edges of a node
    in one batch, only when a tentative shortest path uses one of them.
    Returns ``(polyline (K, 3) from source to the chosen target, target index)``
    or None when no free connection exists.
    """
    pts = np.vstack([source[None], nodes, targets])
    n = len(pts)
    first_target = 1 + len(nodes)
    # k-nearest edges among source and nodes, and from every target to its k
    # nearest non-targets (targets crowd each other out of a joint k-nearest list).
    free_pts = pts[:first_target]
    tree = cKDTree(free_pts)
    k = min(neighbours + 1, first_target)
    _, nn = tree.query(free_pts, k=k)
    nn = np.asarray(nn).reshape(first_target, k)
    kt = min(neighbours, first_target)
    _, tn = tree.query(pts[first_target:], k=kt)
    tn = np.asarray(tn).reshape(n - first_target, kt)
    u = np.concatenate([np.repeat(np.arange(first_target), k), np.repeat(np.arange(first_target, n), kt)])
    v = np.concatenate([nn.ravel(), tn.ravel()])
    keys = np.unique(np.minimum(u, v).astype(np.int64) * n + np.maximum(u, v))  # undirected, sorted
    pairs = np.stack([keys // n, keys % n], axis=1)
    keep = pairs[:, 0] != pairs[:, 1]
    pairs, keys = pairs[keep], keys[keep]
    # Directed edges: both ways between non-targets, only into targets (they are sinks).
    a, b = pairs[:, 0], pairs[:, 1]
    fwd = a < first_target
    back = b < first_target
    src = np.concatenate([a[fwd], b[back]])
    dst = np.concatenate([b[fwd], a[back]])
    undirected = np.concatenate([np.flatnonzero(fwd), np.flatnonzero(back)])  # edge -> pair index
    state = np.zeros(len(pairs), dtype=np.int8)  # per pair: 0 unknown, 1 free, -1 blocked
    length = np.linalg.norm(pts[pairs[:, 1]] - pts[pairs[:, 0]], axis=1)
    sink = n
    t_idx = np.arange(first_target, n)
    t_w = np.asarray(target_cost, dtype=float) + 1e-9
    tested = np.zeros(n, dtype=bool)
    # The graph is built once; a blocked edge gets an infinite weight in place (Dijkstra never takes it).
    rows = np.concatenate([src, t_idx])
    cols = np.concatenate([dst, np.full(len(t_idx), sink)])
    w = np.concatenate([np.maximum(length[undirected], 1e-9), t_w])
    order = np.lexsort((cols, rows))  # CSR order; the directed edges are distinct, so nothing is summed
    graph = csr_matrix((w[order], cols[order], np.searchsorted(rows[order], np.arange(n + 2))),
                       shape=(n + 1, n + 1))
    slot = np.empty(len(order), dtype=np.int64)
    slot[order] = np.arange(len(order))  # directed edge k sits at graph.data[slot[k]]
    n_fwd = int(np.count_nonzero(fwd))
    pair_slots = np.full((len(pairs), 2), -1, dtype=np.int64)  # each pair's directed edges (-1: none)
    pair_slots[undirected[:n_fwd], 0] = slot[:n_fwd]
    pair_slots[undirected[n_fwd:], 1] = slot[n_fwd : len(src)]
    in_path = np.zeros(n, dtype=bool)
    for _ in range(max_batches):
        deadline.check()
        dist, pred = dijkstra(graph, directed=True, indices=0, return_predecessors=True)
        if not np.isfinite(dist[sink]):
            return None
        path = [int(pred[sink])]
        while path[-1] != 0:
            path.append(int(pred[path[-1]]))
        path = path[::-1]
        hops = np.array(path)
        x, y = hops[:-1], hops[1:]
        edge = np.searchsorted(keys, np.minimum(x, y).astype(np.int64) * n + np.maximum(x, y))
        unknown = state[edge] == 0
        if not unknown.any():
            return pts[path], path[-1] - first_target
        # every unknown edge of every node that the tentative path leaves through untested edges,
        # decided in one exact batch
        nodes_x = np.unique(x[unknown & ~tested[x]])
        in_path[:] = False
        in_path[nodes_x] = True
        mine = np.flatnonzero((in_path[pairs[:, 0]] | in_path[pairs[:, 1]]) & (state == 0))
        if len(mine):
            free = world.segments_free(pts[pairs[mine, 0]], pts[pairs[mine, 1]], clearance_m, band_m=band_m)
            state[mine] = np.where(free, 1, -1)
            blocked = pair_slots[mine[~free]].ravel()
            graph.data[blocked[blocked >= 0]] = np.inf
        tested[nodes_x] = True
    return None
