"""What is solid: obstacle shapes and the ``World`` that judges safety.

``World`` is the only judge of safety in mbpf-uav (OMPL's validity checker and
motion validator in one object). It answers, for arrays of points and
segments in local ENU metres:

* ``signed_distance(points)``: distance to the nearest obstacle surface,
  negative inside (exact for every shape, vectorised over points);
* ``segments_free(a, b)``: whether each segment keeps at least the clearance
  from every obstacle, decided **exactly**, not by sampling.

The exact segment test works on convex pieces: a box, a yawed box, a sphere,
a vertical cylinder, and a vertical prism whose footprint is cut into
triangles (ear clipping). For a convex solid ``C`` the distance
``f(t) = dist(a + t (b - a), C)`` is a convex function of ``t`` on [0, 1], so
``line_search.segment_minima`` proves its minimum from tangent lines: a thin
wall between two samples cannot be missed, because there are no samples. A
segment collides when that minimum is below the inflation.

Only nearby obstacles are evaluated: a ``scipy.spatial.cKDTree`` over the
pieces' bounding columns gives the candidate (point, piece) pairs, so cost
follows the path, not points x obstacles.

Obstacles that touch a side of the bounds (the ground, most often) are
extended through it, which changes nothing inside the bounds but means that
nothing ever "escapes" an obstacle through the ground.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from mbpf_uav.line_search import row_norms, segment_minima

_BIG = 1.0e4  # metres an obstacle is extended through a bounds face it touches
# Bounding columns (the spatial index) cover only the part of a piece within this
# pad of the bounds: for a point inside the bounds, the nearest point of a piece
# extended through a bounds face lies in that part (the extension is straight out).
_COLUMN_PAD_M = 1.0
BOUNDS_TOL_M = 1e-9  # m: a point this far outside the bounds still counts as inside (rounding)
# m: candidate filters keep a pair this much beyond the reach, so rounding never drops a needed one
_FILTER_SLACK_M = 1e-6
# The sampling pre-filter of segments_free: one coarse pass, samples this many base steps apart, at most
# _SAMPLE_MOST per segment, on segments longer than two of those steps. A second, finer pass (1 base step,
# 64 samples) cost more in its broad phase than it spared the exact search (instructions over one world of
# each hard family: -0.7 % without it; CPU on 10,000 obstacles and the 2 km corridor: -8 %).
_SAMPLE_STEPS = 4.0
_SAMPLE_MOST = 16
# Points above which the spatial index answers with one tree-against-tree query (building a tree of the
# points first) rather than a ball query per point; measured crossover on 1000 obstacles: about 250
_TREE_QUERY_POINTS = 256
# points x pieces: at most this many pairs are tested all at once, without the KD-trees (a few obstacles:
# the trees' per-call cost is most of the query)
_BRUTE_PAIRS = 1024
# m: the spatial index's smallest size class holds every column up to this radius (one tree query per
# class and call: the calls are many and small, so fewer classes save more than tighter widening costs)
_SMALLEST_CLASS_M = 16.0


# --------------------------------------------------------------------------- shapes


@dataclass(frozen=True, kw_only=True)
class Box:
    """Axis-aligned box from ``min_m`` to ``max_m`` (ENU metres)."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    no_fly: bool = False

    def footprint(self) -> np.ndarray:
        (x0, y0, _), (x1, y1, _) = self.min_m, self.max_m
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)

    @property
    def z_range_m(self) -> tuple[float, float]:
        return self.min_m[2], self.max_m[2]


@dataclass(frozen=True, kw_only=True)
class YawedBox:
    """Box of ``size_m`` centred at ``center_m``, turned ``yaw_deg`` about up (counter-clockwise)."""

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    yaw_deg: float = 0.0
    no_fly: bool = False

    def footprint(self) -> np.ndarray:
        hx, hy = self.size_m[0] / 2.0, self.size_m[1] / 2.0
        corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        rot = np.array([[c, -s], [s, c]])
        return corners @ rot.T + np.asarray(self.center_m[:2])

    @property
    def z_range_m(self) -> tuple[float, float]:
        return self.center_m[2] - self.size_m[2] / 2.0, self.center_m[2] + self.size_m[2] / 2.0


@dataclass(frozen=True, kw_only=True)
class Sphere:
    center_m: tuple[float, float, float]
    radius_m: float
    no_fly: bool = False

    @property
    def z_range_m(self) -> tuple[float, float]:
        return self.center_m[2] - self.radius_m, self.center_m[2] + self.radius_m


@dataclass(frozen=True, kw_only=True)
class Cylinder:
    """Vertical cylinder: circle at ``center_m`` (x, y) from ``z_min_m`` to ``z_max_m``."""

    center_m: tuple[float, float]
    radius_m: float
    z_min_m: float
    z_max_m: float
    no_fly: bool = False

    @property
    def z_range_m(self) -> tuple[float, float]:
        return self.z_min_m, self.z_max_m


@dataclass(frozen=True, kw_only=True)
class Prism:
    """Vertical prism: a simple polygon footprint (x, y) from ``z_min_m`` to ``z_max_m``."""

    polygon_m: tuple[tuple[float, float], ...]
    z_min_m: float
    z_max_m: float
    no_fly: bool = False

    def footprint(self) -> np.ndarray:
        return np.asarray(self.polygon_m, dtype=float)

    @property
    def z_range_m(self) -> tuple[float, float]:
        return self.z_min_m, self.z_max_m


Obstacle = Box | YawedBox | Sphere | Cylinder | Prism


# --------------------------------------------------------------------------- polygons


def polygon_area(poly: np.ndarray) -> float:
    """Signed area (m^2) of a 2D polygon; positive when counter-clockwise."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _orient(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a, b, p, eps: float = 1e-12) -> bool:
    """p is collinear with a-b (already known) and lies within its extent."""
    return (min(a[0], b[0]) - eps <= p[0] <= max(a[0], b[0]) + eps
            and min(a[1], b[1]) - eps <= p[1] <= max(a[1], b[1]) + eps)


def _segments_touch(p1, p2, p3, p4, eps: float = 1e-12) -> bool:
    """Closed segments p1-p2 and p3-p4 share at least one point (crossing, touching or overlapping)."""
    d1, d2 = _orient(p3, p4, p1), _orient(p3, p4, p2)
    d3, d4 = _orient(p1, p2, p3), _orient(p1, p2, p4)
    if ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)) and ((d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps)):
        return True
    return ((abs(d1) <= eps and _on_segment(p3, p4, p1)) or (abs(d2) <= eps and _on_segment(p3, p4, p2))
            or (abs(d3) <= eps and _on_segment(p1, p2, p3)) or (abs(d4) <= eps and _on_segment(p1, p2, p4)))


def polygon_problem(poly: np.ndarray) -> str | None:
    """Why ``poly`` is not a usable footprint, or None when it is fine."""
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        return "needs at least 3 [x, y] vertices"
    if not np.all(np.isfinite(poly)):
        return "has a non-finite coordinate"
    if abs(polygon_area(poly)) < 1e-6:
        return "is degenerate (zero area)"
    n = len(poly)
    if np.any(np.linalg.norm(poly - np.roll(poly, -1, axis=0), axis=1) < 1e-9):
        return "has repeated consecutive vertices"
    for i in range(n):
        a, b, c = poly[i], poly[(i + 1) % n], poly[(i + 2) % n]
        # consecutive edges that fold back on each other
        if abs(_orient(a, b, c)) <= 1e-12 and np.dot(b - a, c - b) < 0:
            return "intersects itself (an edge runs back along the previous one)"
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_touch(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]):
                return "intersects itself"
    return None


def triangulate(poly: np.ndarray) -> list[np.ndarray]:
    """Ear-clipping triangulation of a simple polygon; triangles are CCW."""
    pts = np.asarray(poly, dtype=float)
    if polygon_area(pts) < 0:
        pts = pts[::-1]
    idx = list(range(len(pts)))
    tris: list[np.ndarray] = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    guard = 0
    while len(idx) > 3 and guard < 10 * len(pts) ** 2:
        guard += 1
        n = len(idx)
        for k in range(n):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % n]
            a, b, c = pts[i0], pts[i1], pts[i2]
            if cross(a, b, c) <= 1e-12:
                continue
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = pts[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append(np.array([a, b, c]))
                idx.pop(k)
                break
    tris.append(pts[idx])
    return tris


def convex_vertices(poly: np.ndarray) -> np.ndarray:
    """Boolean mask of the convex (outward-pointing) vertices of a simple polygon."""
    pts = np.asarray(poly, dtype=float)
    sign = 1.0 if polygon_area(pts) > 0 else -1.0
    prev, nxt = np.roll(pts, 1, axis=0), np.roll(pts, -1, axis=0)
    cross = (pts[:, 0] - prev[:, 0]) * (nxt[:, 1] - pts[:, 1]) - (pts[:, 1] - prev[:, 1]) * (
        nxt[:, 0] - pts[:, 0]
    )
    return sign * cross > 0


def offset_vertices(poly: np.ndarray, delta_m: float) -> np.ndarray:
    """Each vertex pushed outward to the miter point at ``delta_m`` from both adjacent edges."""
    pts = np.asarray(poly, dtype=float)
    sign = -1.0 if polygon_area(pts) < 0 else 1.0
    nxt = np.roll(pts, -1, axis=0)
    edge = nxt - pts
    edge /= np.linalg.norm(edge, axis=1, keepdims=True)
    normal = sign * np.stack([edge[:, 1], -edge[:, 0]], axis=1)  # outward for CCW
    n_in, n_out = np.roll(normal, 1, axis=0), normal
    denom = 1.0 + np.sum(n_in * n_out, axis=1)
    denom = np.maximum(denom, 0.05)  # cap the miter of very sharp corners
    return pts + delta_m * (n_in + n_out) / denom[:, None]


# --------------------------------------------------------------------------- convex kinds
#
# Each kind stores its pieces' parameters in arrays and answers, for pairs
# (piece index, point), the closest point on the piece's surface and whether
# the point is inside. Signed distance, gradient and segment distance all
# derive from that one function.


def _box_frame(d: np.ndarray, cs: np.ndarray, sn: np.ndarray) -> np.ndarray:
    """Offsets ``d`` (N, 3) from a turned box's centre, in the box's own frame (turned back by its yaw)."""
    q = np.empty_like(d)  # column by column: np.stack costs more than the arithmetic on these small arrays
    q[:, 0] = cs * d[:, 0] + sn * d[:, 1]
    q[:, 1] = cs * d[:, 1] - sn * d[:, 0]
    q[:, 2] = d[:, 2]
    return q


def _closest_obb(params: dict, idx: np.ndarray, p: np.ndarray):
    c, h, cs, sn = params["center"][idx], params["half"][idx], params["cos"][idx], params["sin"][idx]
    q = _box_frame(p - c, cs, sn)
    inside = (np.abs(q) < h).all(axis=1)
    clamped = np.minimum(np.maximum(q, -h), h)  # np.clip, without its dispatch
    if np.any(inside):
        qi, hi = q[inside], h[inside]
        gap = hi - np.abs(qi)
        ax = np.argmin(gap, axis=1)
        rows = np.arange(len(qi))
        proj = qi.copy()
        sgn = np.where(qi[rows, ax] >= 0, 1.0, -1.0)
        proj[rows, ax] = sgn * hi[rows, ax]
        clamped[inside] = proj
    x, y = clamped[:, 0], clamped[:, 1]
    world = np.empty_like(clamped)
    world[:, 0] = cs * x - sn * y + c[:, 0]
    world[:, 1] = sn * x + cs * y + c[:, 1]
    world[:, 2] = clamped[:, 2] + c[:, 2]
    return world, inside


def _closest_sphere(params: dict, idx: np.ndarray, p: np.ndarray):
    c, r = params["center"][idx], params["radius"][idx]
    d = p - c
    n = row_norms(d)
    unit = np.where(n[:, None] > 1e-12, d / np.maximum(n, 1e-12)[:, None], np.array([0.0, 0.0, 1.0]))
    return c + r[:, None] * unit, n < r


def _closest_cylinder(params: dict, idx: np.ndarray, p: np.ndarray):
    cxy, r = params["center"][idx], params["radius"][idx]
    z0, z1 = params["z_min"][idx], params["z_max"][idx]
    dx, dy = p[:, 0] - cxy[:, 0], p[:, 1] - cxy[:, 1]
    rho = np.sqrt(dx * dx + dy * dy)
    axial = rho <= 1e-12  # on the axis: leave along +x
    div = np.where(axial, 1.0, rho)
    ux, uy = np.where(axial, 1.0, dx / div), np.where(axial, 0.0, dy / div)
    z = p[:, 2]
    inside = (rho < r) & (z > z0) & (z < z1)
    # outside: clamp radially and vertically (column by column: np.column_stack costs more than the arithmetic)
    rad = np.minimum(rho, r)
    res = np.empty_like(p)
    res[:, 0] = cxy[:, 0] + ux * rad
    res[:, 1] = cxy[:, 1] + uy * rad
    res[:, 2] = np.minimum(np.maximum(z, z0), z1)
    if np.any(inside):  # inside: to the nearest of the side, the top and the bottom
        i = np.flatnonzero(inside)
        ri, zi = r[i], z[i]
        choice = np.argmin(np.stack([ri - rho[i], z1[i] - zi, zi - z0[i]], axis=1), axis=1)
        side, top = choice == 0, choice == 1
        res[i, 0] = np.where(side, cxy[i, 0] + ux[i] * ri, p[i, 0])
        res[i, 1] = np.where(side, cxy[i, 1] + uy[i] * ri, p[i, 1])
        res[i, 2] = np.where(side, zi, np.where(top, z1[i], z0[i]))
    return res, inside


def _closest_poly(params: dict, idx: np.ndarray, p: np.ndarray):
    a = params["verts"][idx]  # (P, V, 2), padded by repeating the last vertex
    b = params["next"][idx]  # each edge's end: the vertices rolled by one
    ab = b - a
    denom = params["edge2"][idx]  # |ab|^2, at least 1e-18
    z0, z1 = params["z_min"][idx], params["z_max"][idx]
    xy = p[:, :2]
    ap = xy[:, None, :] - a
    t = np.minimum(np.maximum(np.sum(ap * ab, axis=2) / denom, 0.0), 1.0)
    foot = a + t[:, :, None] * ab
    d2 = np.sum((xy[:, None, :] - foot) ** 2, axis=2)
    k = np.argmin(d2, axis=1)
    rows = np.arange(len(p))
    edge_pt = foot[rows, k]
    # crossing-number point-in-polygon (degenerate padding edges never cross)
    ay, by = a[:, :, 1], b[:, :, 1]
    py = xy[:, 1][:, None]
    px = xy[:, 0][:, None]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[:, :, 0] + (py - ay) * ab[:, :, 0] / (by - ay)
    in2d = (np.count_nonzero(straddle & (px < xint), axis=1) % 2) == 1
    z = p[:, 2]
    inside = in2d & (z > z0) & (z < z1)
    res = np.empty_like(p)  # column by column: np.column_stack costs more than the arithmetic
    res[:, :2] = np.where(in2d[:, None], xy, edge_pt)
    res[:, 2] = np.minimum(np.maximum(z, z0), z1)
    if np.any(inside):  # inside: to the nearest of the side, the top and the bottom
        i = np.flatnonzero(inside)
        zi = z[i]
        choice = np.argmin(np.stack([np.sqrt(d2[i, k[i]]), z1[i] - zi, zi - z0[i]], axis=1), axis=1)
        side = choice == 0
        res[i, :2] = np.where(side[:, None], edge_pt[i], xy[i])
        res[i, 2] = np.where(side, zi, np.where(choice == 1, z1[i], z0[i]))
    return res, inside


_CLOSEST = {"obb": _closest_obb, "sphere": _closest_sphere, "cyl": _closest_cylinder, "poly": _closest_poly}


# Separation: True where segment a[i]-b[i] lies wholly beyond one face of piece idx[i] pushed out by r (both
# ends past the same plane), so every point of it is farther than r from the piece. A cheap proof for the
# candidate pairs the bounding columns let through: a turned box's column is far wider than the box.


def _separated_obb(params: dict, idx: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    c, h, cs, sn = params["center"][idx], params["half"][idx], params["cos"][idx], params["sin"][idx]
    qa, qb = _box_frame(a - c, cs, sn), _box_frame(b - c, cs, sn)
    hr = h + r
    return np.any((np.minimum(qa, qb) > hr) | (np.maximum(qa, qb) < -hr), axis=1)


def _separated_poly(params: dict, idx: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    n, off = params["normal"][idx], params["offset"][idx]  # (P, V, 2) outward unit normals, (P, V) n . vertex
    sa = np.einsum("pvk,pk->pv", n, a[:, :2]) - off
    sb = np.einsum("pvk,pk->pv", n, b[:, :2]) - off
    return np.any(np.minimum(sa, sb) > r, axis=1)  # the sides only: the column test has judged the z range


_SEPARATED = {"obb": _separated_obb, "poly": _separated_poly}  # spheres and cylinders: their column is tight


@dataclass
class _Kind:
    """Pieces of one kind, with the owning obstacle of each piece."""

    name: str
    params: dict
    owner: np.ndarray  # (P,) obstacle index


@dataclass
class _PieceSet:
    """A set of solids of several kinds, indexed by KD-trees over bounding columns.

    A piece's bounding column is the vertical cylinder around it (axis, radius,
    z range). Obstacles here are mostly tall and thin (buildings, trunks,
    poles), which a column fits far more tightly than a sphere does, so fewer
    far-away pieces reach the exact tests.
    """

    kinds: list[_Kind]
    axis_xy: np.ndarray  # (P, 2) bounding-column axes, all kinds concatenated
    radius_xy: np.ndarray  # (P,) bounding-column radii
    z_lo: np.ndarray  # (P,) bounding-column bottoms
    z_hi: np.ndarray  # (P,) bounding-column tops
    kind_of: np.ndarray  # (P,) index into kinds
    local: np.ndarray  # (P,) index within its kind
    # One 2-D KD-tree over the axes per size class (column radius up to _SMALLEST_CLASS_M, then doubling),
    # so that a query widens its radius by its class's widest piece, not the world's.
    trees: list = field(default_factory=list, repr=False)

    def closest(self, piece: np.ndarray, pts: np.ndarray):
        """Closest surface point of ``piece[i]`` to ``pts[i]``, and inside flags."""
        if len(self.kinds) == 1:  # one kind (all boxes, all cylinders...): no split and merge
            kind = self.kinds[0]
            return _CLOSEST[kind.name](kind.params, self.local[piece], pts)
        out = np.empty_like(pts)
        inside = np.zeros(len(pts), dtype=bool)
        for kind, sel in self.by_kind(piece):
            out[sel], inside[sel] = _CLOSEST[kind.name](kind.params, self.local[piece[sel]], pts[sel])
        return out, inside

    def by_kind(self, piece: np.ndarray):
        """``(kind, rows)`` for each kind among the pieces ``piece``: the rows of ``piece`` that are of that kind
        (every row when the set has one kind)."""
        if len(self.kinds) == 1:
            yield self.kinds[0], np.arange(len(piece))
            return
        kinds = self.kind_of[piece]
        for ki, kind in enumerate(self.kinds):
            sel = np.flatnonzero(kinds == ki)
            if len(sel):
                yield kind, sel

    def columns_within(self, a: np.ndarray, b: np.ndarray, piece: np.ndarray, reach_m: float) -> np.ndarray:
        """False where segment a[i]-b[i] is provably farther than ``reach_m`` from the column of ``piece[i]``.

        The candidate filter before the exact search: the ball round a long
        segment's midpoint holds many columns the segment passes far from.
        A lower bound of the distance from the segment to the column is the
        larger of two: the smallest horizontal distance from the segment's
        footprint to the column's disc, and the smallest vertical gap between
        the segment's and the column's z ranges (each is at most the full
        distance at every point of the segment). So a pair dropped here is
        farther than ``reach_m``: never a pair that the exact test needs.
        """
        pa, d = a[:, :2], b[:, :2] - a[:, :2]
        axis = self.axis_xy[piece]
        dd = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", axis - pa, d) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
        across = row_norms(pa + t[:, None] * d - axis) - self.radius_xy[piece]
        z_lo, z_hi = np.minimum(a[:, 2], b[:, 2]), np.maximum(a[:, 2], b[:, 2])
        up = np.maximum(self.z_lo[piece] - z_hi, z_lo - self.z_hi[piece])
        return np.maximum(across, up) <= reach_m + _FILTER_SLACK_M

    def separated(self, a: np.ndarray, b: np.ndarray, piece: np.ndarray, reach_m: float) -> np.ndarray:
        """True where segment a[i]-b[i] is provably farther than ``reach_m`` from ``piece[i]``: wholly beyond
        one of its faces pushed out by the reach (``_SEPARATED``; never for a pair the exact test needs).
        Only for convex pieces (the world's ``_convex`` set): a face's plane bounds a convex piece."""
        out = np.zeros(len(piece), dtype=bool)
        r = reach_m + _FILTER_SLACK_M
        for kind, sel in self.by_kind(piece):
            test = _SEPARATED.get(kind.name)
            if test is not None:
                out[sel] = test(kind.params, self.local[piece[sel]], a[sel], b[sel], r)
        return out

    def pairs_near(self, pts: np.ndarray, reach: np.ndarray | float):
        """(point index, piece index) pairs whose bounding column is within ``reach`` of the point."""
        empty = np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        if not self.trees or len(pts) == 0:
            return empty
        reach = np.asarray(reach, dtype=float)
        scalar = reach.ndim == 0
        if scalar:
            reach = np.full(len(pts), float(reach))
        if len(pts) * len(self.radius_xy) <= _BRUTE_PAIRS:  # every pair at once: the rows and columns kept
            return np.nonzero(self._within(pts, np.arange(len(pts))[:, None], np.arange(len(self.radius_xy))[None],
                                           reach))
        out_p, out_o = [], []
        uniform = scalar or float(reach.max()) <= 1.5 * float(reach.min()) + 1.0
        xy = pts[:, :2]
        query = cKDTree(xy) if uniform and len(pts) > _TREE_QUERY_POINTS else None
        for tree, members, rmax in self.trees:
            if query is not None:
                # one vectorised tree-against-tree query when every point asks about as far
                hits = query.sparse_distance_matrix(tree, float(reach.max()) + rmax, output_type="ndarray")
                if len(hits) == 0:
                    continue
                pi, oi = hits["i"].astype(int), members[hits["j"]]
            else:
                lists = tree.query_ball_point(xy, reach + rmax, return_sorted=False)
                counts = np.fromiter(map(len, lists), dtype=int, count=len(lists))
                total = int(counts.sum())
                if total == 0:
                    continue
                pi = np.repeat(np.arange(len(pts)), counts)
                oi = members[np.fromiter(itertools.chain.from_iterable(lists), dtype=int, count=total)]
            keep = self._within(pts, pi, oi, reach)
            out_p.append(pi[keep])
            out_o.append(oi[keep])
        if not out_p:
            return empty
        return np.concatenate(out_p), np.concatenate(out_o)

    def _within(self, pts: np.ndarray, pi: np.ndarray, oi: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """Whether the candidate pair (``pi``, ``oi``, broadcast together)'s bounding column is within reach."""
        across = np.maximum(row_norms(pts[pi, :2] - self.axis_xy[oi]) - self.radius_xy[oi], 0.0)
        z = pts[pi, 2]
        up = np.maximum(np.maximum(self.z_lo[oi] - z, z - self.z_hi[oi]), 0.0)
        return across * across + up * up <= reach[pi] ** 2


def _build_pieceset(entries: list[tuple[str, dict, int]]) -> _PieceSet:
    """``entries``: (kind name, one piece's params as scalars/arrays, owner index)."""
    kinds: list[_Kind] = []
    columns, kind_of, local = [], [], []
    by_kind: dict[str, list[tuple[dict, int]]] = {}
    for name, prm, owner in entries:
        by_kind.setdefault(name, []).append((prm, owner))
    for ki, (name, items) in enumerate(by_kind.items()):
        if name == "poly":
            vmax = max(len(prm["verts"]) for prm, _ in items)
            verts = np.stack(
                [np.vstack([prm["verts"], np.repeat(prm["verts"][-1:], vmax - len(prm["verts"]), 0)])
                 for prm, _ in items]
            )
            nxt = np.roll(verts, -1, axis=1)
            edge = nxt - verts
            normal = np.stack([edge[:, :, 1], -edge[:, :, 0]], axis=2)
            length = np.linalg.norm(normal, axis=2, keepdims=True)
            normal = np.where(length > 1e-9, normal / np.maximum(length, 1e-9), 0.0)  # padding edges: none
            inner = verts.mean(axis=1, keepdims=True)  # inside: the padding repeats a vertex of the convex piece
            normal = np.where(np.sum(normal * (inner - verts), axis=2, keepdims=True) > 0.0, -normal, normal)
            offset = np.sum(normal * verts, axis=2)
            params = {
                "verts": verts,
                "next": nxt,
                "edge2": np.maximum(np.sum(edge**2, axis=2), 1e-18),
                "normal": normal,  # outward unit normal of each edge (0 for the padding's)
                "offset": np.where(length[:, :, 0] > 1e-9, offset, np.inf),  # a padding edge never separates
                "z_min": np.array([prm["z_min"] for prm, _ in items]),
                "z_max": np.array([prm["z_max"] for prm, _ in items]),
            }
        else:
            keys = [k for k in items[0][0] if k != "_column"]
            params = {k: np.array([prm[k] for prm, _ in items], dtype=float) for k in keys}
        kinds.append(_Kind(name, params, np.array([o for _, o in items], dtype=int)))
        for li, (prm, _) in enumerate(items):
            columns.append(prm["_column"])
            kind_of.append(ki)
            local.append(li)
    col = np.array(columns, dtype=float).reshape(-1, 5)  # x, y, radius, z_lo, z_hi
    ps = _PieceSet(
        kinds=kinds,
        axis_xy=col[:, :2],
        radius_xy=col[:, 2],
        z_lo=col[:, 3],
        z_hi=col[:, 4],
        kind_of=np.array(kind_of, dtype=int),
        local=np.array(local, dtype=int),
    )
    if len(ps.radius_xy):
        size_class = np.ceil(np.log2(np.maximum(ps.radius_xy, _SMALLEST_CLASS_M))).astype(int)
        for cls in np.unique(size_class):
            members = np.flatnonzero(size_class == cls)
            ps.trees.append((cKDTree(ps.axis_xy[members]), members, float(ps.radius_xy[members].max())))
    return ps


def _clip_z(z0: float, z1: float, lo: float, hi: float) -> tuple[float, float]:
    """Extend a vertical range through a bounds face it touches (see module docstring)."""
    return (z0 - _BIG if z0 <= lo else z0), (z1 + _BIG if z1 >= hi else z1)


def _in_bounds_z(z0: float, z1: float, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """The part of a vertical range that a point inside the bounds can be nearest to."""
    return max(z0, lo[2] - _COLUMN_PAD_M), min(z1, hi[2] + _COLUMN_PAD_M)


def _column(x: float, y: float, radius: float, z0: float, z1: float) -> tuple[float, ...]:
    """A bounding column: the vertical cylinder (axis x, y; radius; z0..z1) around a piece."""
    return (float(x), float(y), float(radius), float(z0), float(z1))


def _poly_column(verts: np.ndarray, z0: float, z1: float) -> tuple[float, ...]:
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    cxy = (lo + hi) / 2.0
    return _column(cxy[0], cxy[1], float(np.max(np.linalg.norm(verts - cxy, axis=1))), z0, z1)


def effective_solid(ob: Obstacle, lo: np.ndarray, hi: np.ndarray) -> Obstacle:
    """The solid an obstacle stands for in planning.

    A ``no_fly`` obstacle becomes a geofence exclusion zone, which autopilots
    enforce in 2D; so it is solid from the ground to the ceiling, and no path
    is planned over or under it (a sphere becomes its vertical cylinder).
    """
    if not ob.no_fly:
        return ob
    if isinstance(ob, Sphere):
        return Cylinder(center_m=ob.center_m[:2], radius_m=ob.radius_m, z_min_m=float(lo[2]), z_max_m=float(hi[2]))
    if isinstance(ob, Box):
        return Box(min_m=(ob.min_m[0], ob.min_m[1], float(lo[2])), max_m=(ob.max_m[0], ob.max_m[1], float(hi[2])))
    if isinstance(ob, YawedBox):
        return YawedBox(center_m=(ob.center_m[0], ob.center_m[1], float(lo[2] + hi[2]) / 2),
                        size_m=(ob.size_m[0], ob.size_m[1], float(hi[2] - lo[2])), yaw_deg=ob.yaw_deg)
    return replace(ob, z_min_m=float(lo[2]), z_max_m=float(hi[2]), no_fly=False)


def _obstacle_entries(ob: Obstacle, owner: int, lo: np.ndarray, hi: np.ndarray, convex: bool):
    """Pieces of one (effective) obstacle. ``convex=True`` cuts prism footprints into triangles."""
    if isinstance(ob, Box):
        mn, mx = np.array(ob.min_m, float), np.array(ob.max_m, float)
        mn = np.where(mn <= lo, mn - _BIG, mn)
        mx = np.where(mx >= hi, mx + _BIG, mx)
        c, h = (mn + mx) / 2.0, (mx - mn) / 2.0
        bmn, bmx = np.maximum(mn, lo - _COLUMN_PAD_M), np.minimum(mx, hi + _COLUMN_PAD_M)
        bc, bh = (bmn + bmx) / 2.0, (bmx - bmn) / 2.0
        prm = {"center": c, "half": h, "cos": 1.0, "sin": 0.0,
               "_column": _column(bc[0], bc[1], math.hypot(bh[0], bh[1]), bmn[2], bmx[2])}
        return [("obb", prm, owner)]
    if isinstance(ob, YawedBox):
        c = np.array(ob.center_m, float)
        h = np.array(ob.size_m, float) / 2.0
        z0, z1 = _clip_z(c[2] - h[2], c[2] + h[2], lo[2], hi[2])
        c[2], h[2] = (z0 + z1) / 2.0, (z1 - z0) / 2.0
        yaw = math.radians(ob.yaw_deg)
        bz0, bz1 = _in_bounds_z(z0, z1, lo, hi)
        prm = {"center": c, "half": h, "cos": math.cos(yaw), "sin": math.sin(yaw),
               "_column": _column(c[0], c[1], math.hypot(h[0], h[1]), bz0, bz1)}
        return [("obb", prm, owner)]
    if isinstance(ob, Sphere):
        c = np.array(ob.center_m, float)
        col = _column(c[0], c[1], ob.radius_m, c[2] - ob.radius_m, c[2] + ob.radius_m)
        return [("sphere", {"center": c, "radius": ob.radius_m, "_column": col}, owner)]
    if isinstance(ob, Cylinder):
        z0, z1 = _clip_z(ob.z_min_m, ob.z_max_m, lo[2], hi[2])
        bz0, bz1 = _in_bounds_z(z0, z1, lo, hi)
        prm = {"center": np.array(ob.center_m, float), "radius": ob.radius_m, "z_min": z0,
               "z_max": z1, "_column": _column(ob.center_m[0], ob.center_m[1], ob.radius_m, bz0, bz1)}
        return [("cyl", prm, owner)]
    if isinstance(ob, Prism):
        z0, z1 = _clip_z(ob.z_min_m, ob.z_max_m, lo[2], hi[2])
        poly = ob.footprint()
        parts = triangulate(poly) if convex else [poly]
        bz0, bz1 = _in_bounds_z(z0, z1, lo, hi)
        return [("poly", {"verts": part, "z_min": z0, "z_max": z1,
                          "_column": _poly_column(part, bz0, bz1)}, owner) for part in parts]
    raise TypeError(f"unknown obstacle {ob!r}")


# --------------------------------------------------------------------------- world


@dataclass(frozen=True, kw_only=True)
class Bounds:
    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]

    def contains(self, points: np.ndarray, tol_m: float = BOUNDS_TOL_M) -> np.ndarray:
        p = np.atleast_2d(points)
        return np.all((p >= np.asarray(self.min_m) - tol_m) & (p <= np.asarray(self.max_m) + tol_m), axis=1)

    def distance_inside(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) to the nearest bounds face, positive inside."""
        p = np.atleast_2d(points)
        return np.minimum(p - np.asarray(self.min_m), np.asarray(self.max_m) - p).min(axis=1)


class World:
    """Obstacles, bounds and clearance; the only judge of what is safe.

    Parameters
    ----------
    obstacles : sequence of Box, YawedBox, Sphere, Cylinder, Prism
    bounds : Bounds
        The flyable box (ground and ceiling included). Paths stay inside it.
    clearance_m : float
        Every path segment keeps at least this distance from every obstacle.
    """

    def __init__(self, *, obstacles, bounds: Bounds, clearance_m: float) -> None:
        self.obstacles: tuple = tuple(obstacles)
        self.bounds = bounds
        self.clearance_m = float(clearance_m)
        lo, hi = np.asarray(bounds.min_m, float), np.asarray(bounds.max_m, float)
        self._box_lo, self._box_hi = lo - BOUNDS_TOL_M, hi + BOUNDS_TOL_M  # Bounds.contains, for segments_free
        # What is solid for planning: obstacles[i] as planned around (no_fly ones full height).
        self.solids: tuple = tuple(effective_solid(ob, lo, hi) for ob in self.obstacles)
        self._solid = _build_pieceset(
            [e for i, ob in enumerate(self.solids) for e in _obstacle_entries(ob, i, lo, hi, False)]
        )
        self._convex = _build_pieceset(
            [e for i, ob in enumerate(self.solids) for e in _obstacle_entries(ob, i, lo, hi, True)]
        )

    # ---- points

    def nearest(self, points: np.ndarray, reach_m: float, *, owners: bool = True):
        """Signed distance to the nearest obstacle within ``reach_m``, its surface point, and its index.

        Returns ``(distance (N,), closest (N, 3), obstacle (N,))``; where no
        obstacle lies within reach the distance is ``inf`` and the index -1.
        ``owners=False`` leaves every index -1 (a caller that needs only the
        distance and the point, called many times on a few points).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        n = len(pts)
        best = np.full(n, np.inf)
        closest = np.zeros((n, 3))
        owner = np.full(n, -1, dtype=int)
        pi, oi = self._solid.pairs_near(pts, reach_m)
        if len(pi):
            c, inside = self._solid.closest(oi, pts[pi])
            d = row_norms(pts[pi] - c)
            d = np.where(inside, -d, d)
            np.minimum.at(best, pi, d)
            winner = np.flatnonzero(d == best[pi])
            if owners:  # one winner per point, the same for its point and its owner (ties: the first pair)
                _, first = np.unique(pi[winner], return_index=True)
                sel = winner[first]
                owner[pi[sel]] = self._owner(self._solid, oi[sel])
            else:  # ties: any of them (assigned last to first: in practice the first pair's)
                sel = winner[::-1]
            closest[pi[sel]] = c[sel]
        return best, closest, owner

    def obstacles_near(self, points: np.ndarray, reach_m: float) -> list[int]:
        """Sorted indices of obstacles whose bounding column lies within ``reach_m`` of any point."""
        _, piece = self._solid.pairs_near(np.atleast_2d(np.asarray(points, dtype=float)), reach_m)
        if len(piece) == 0:
            return []
        return sorted(set(self._owner(self._solid, piece).tolist()))

    @staticmethod
    def _owner(ps: _PieceSet, piece: np.ndarray) -> np.ndarray:
        out = np.empty(len(piece), dtype=int)
        for kind, sel in ps.by_kind(piece):
            out[sel] = kind.owner[ps.local[piece[sel]]]
        return out

    def signed_distance(self, points: np.ndarray, reach_m: float = np.inf) -> np.ndarray:
        """Exact signed distance (m) to the nearest obstacle, negative inside; inf if none within reach."""
        if not np.isfinite(reach_m):
            reach_m = self._whole_world_reach()
        return self.nearest(points, reach_m, owners=False)[0]

    def _whole_world_reach(self) -> float:
        lo, hi = np.asarray(self.bounds.min_m), np.asarray(self.bounds.max_m)
        return float(np.linalg.norm(hi - lo)) + 1.0

    def points_free(self, points: np.ndarray, clearance_m: float | None = None) -> np.ndarray:
        """True where a point is inside the bounds and at least the clearance from every obstacle."""
        c = self.clearance_m if clearance_m is None else clearance_m
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        d = self.nearest(pts, c + 1e-6, owners=False)[0]
        return self.bounds.contains(pts) & (d > c)

    # ---- segments

    def segment_distances(self, a: np.ndarray, b: np.ndarray, reach_m: float) -> np.ndarray:
        """Exact distance (m) from each segment a[i]-b[i] to the nearest obstacle (0 if it enters one).

        Obstacles farther than ``reach_m`` from a segment are ignored; a
        segment with none within reach gets ``inf``.
        """
        a, b = _as_points(a), _as_points(b)
        out = np.full(len(a), np.inf)
        si, oi = self._segment_pairs(a, b, reach_m)
        if len(si):
            np.minimum.at(out, si, segment_minima(self._convex.closest, oi, a[si], b[si] - a[si]))
        return out

    def segment_nearest(self, a: np.ndarray, b: np.ndarray, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) from each segment a[i]-b[i] to its nearest obstacle within ``reach_m``, and that obstacle.

        Returns ``(distance (N,), obstacle (N,))``: 0 where a segment enters
        an obstacle, ``inf`` and -1 where none lies within reach. For messages:
        the distance is exact to ``line_search.MIN_TOL_M``.
        """
        a, b = _as_points(a), _as_points(b)
        out = np.full(len(a), np.inf)
        owner = np.full(len(a), -1, dtype=int)
        si, oi = self._segment_pairs(a, b, reach_m)
        if len(si):
            d = segment_minima(self._convex.closest, oi, a[si], b[si] - a[si])
            np.minimum.at(out, si, d)
            win = np.flatnonzero(d == out[si])
            owner[si[win]] = self._owner(self._convex, oi[win])
        return out, owner

    def segments_free(self, a: np.ndarray, b: np.ndarray, clearance_m: float | None = None, *,
                      band_m: float = 0.0) -> np.ndarray:
        """Exact test: True where segment a[i]-b[i] stays inside the bounds and > clearance from obstacles.

        ``band_m`` > 0 makes the test conservative and faster: a segment whose
        distance lies within ``band_m`` above the clearance may be called
        blocked (never the other way round). The final gate uses 0.
        """
        c = self.clearance_m if clearance_m is None else float(clearance_m)
        a, b = _as_points(a), _as_points(b)
        lo, hi = self._box_lo, self._box_hi  # the bounds are convex: both ends inside is the whole segment
        free = ((a >= lo) & (a <= hi) & (b >= lo) & (b <= hi)).all(axis=1)
        free &= ~self._sampled_hits(a, b, c)  # cheap and certain: a sample on the segment is too close
        look = np.flatnonzero(free)
        si, oi = self._segment_pairs(a[look], b[look], c + 1e-6)
        si = look[si]
        if len(si):
            hit = segment_minima(self._convex.closest, oi, a[si], b[si] - a[si], threshold=c, band_m=band_m)
            free[si[hit]] = False
        return free

    def _sampled_hits(self, a: np.ndarray, b: np.ndarray, c: float) -> np.ndarray:
        """True where a point sampled on a long segment is within ``c`` of an obstacle.

        A pre-filter only: a hit found here is a real hit; segments without one
        still go through the exact search. Sparse on purpose (``_SAMPLE_STEPS``,
        ``_SAMPLE_MOST``): the exact search is cheap now, the samples only spare
        it the long segments that plainly run through an obstacle.
        """
        hits = np.zeros(len(a), dtype=bool)
        step = 3.0 * max(c, 1.0) * _SAMPLE_STEPS
        length = row_norms(b - a)
        if not self._solid.trees:
            return hits
        long = np.flatnonzero(length > 2.0 * step)
        if len(long):
            hits[long] = self._samples_hit(a[long], b[long], length[long], step, _SAMPLE_MOST, c)
        return hits

    def _samples_hit(self, a: np.ndarray, b: np.ndarray, length: np.ndarray, step: float, most: int,
                     c: float) -> np.ndarray:
        """True where one of about ``length / step`` (at most ``most``) points on a segment is within ``c``."""
        hits = np.zeros(len(a), dtype=bool)
        k = np.minimum(np.ceil(length / step).astype(int), most)
        seg = np.repeat(np.arange(len(a)), k)
        first = np.repeat(np.cumsum(k) - k, k)
        t = (np.arange(len(seg)) - first + 0.5) / np.repeat(k, k)
        samples = a[seg] + t[:, None] * (b[seg] - a[seg])
        pi, oi = self._solid.pairs_near(samples, c)
        if len(pi):
            cp, inside = self._solid.closest(oi, samples[pi])
            close = inside | (row_norms(samples[pi] - cp) <= c)
            hits[seg[pi[close]]] = True
        return hits

    def _segment_pairs(self, a: np.ndarray, b: np.ndarray, reach_m: float):
        """(segment index, convex piece index) pairs whose bounding column may lie within ``reach_m``."""
        mid = (a + b) / 2.0
        half = row_norms(b - a) / 2.0
        si, oi = self._convex.pairs_near(mid, half + reach_m)
        if len(si):
            keep = self._convex.columns_within(a[si], b[si], oi, reach_m)
            si, oi = si[keep], oi[keep]
        if len(si):
            keep = ~self._convex.separated(a[si], b[si], oi, reach_m)
            si, oi = si[keep], oi[keep]
        return si, oi

    def path_free(self, points: np.ndarray, clearance_m: float | None = None) -> bool:
        """Every segment of the polyline is free (a single point must itself be free)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if len(pts) == 1:
            return bool(self.points_free(pts, clearance_m)[0])
        return bool(np.all(self.segments_free(pts[:-1], pts[1:], clearance_m)))

    def path_min_clearance(self, points: np.ndarray) -> float:
        """Smallest exact distance (m) from the polyline to any obstacle (inf with no obstacles)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if len(self.obstacles) == 0:
            return math.inf
        if len(pts) == 1:
            return float(self.signed_distance(pts)[0])
        # Upper bound: the nearest vertex. Only pieces that could beat it are searched.
        whole = self._whole_world_reach()
        reach = max(4.0 * self.clearance_m, 10.0)
        while True:  # widen the search only until some vertex has an obstacle within reach
            upper = float(np.min(self.nearest(pts, reach, owners=False)[0]))
            if np.isfinite(upper) or reach >= whole:
                break
            reach = min(4.0 * reach, whole)
        if upper <= 0.0:
            return 0.0
        a, b = pts[:-1], pts[1:]
        si, oi = self._segment_pairs(a, b, upper)
        if len(si) == 0:
            return upper
        d = segment_minima(self._convex.closest, oi, a[si], b[si] - a[si], global_min=True)
        return float(min(upper, d.min()))


def _as_points(a) -> np.ndarray:
    return np.atleast_2d(np.asarray(a, dtype=float))
