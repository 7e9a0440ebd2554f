"""World: exact signed distance and exact segment tests, checked against independent computations.

Every reference here is written from scratch in the test (local frames by
hand, analytic spheres and cylinders, brute-force point-in-polygon and edge
distance), never by calling back into ``mbpf_uav.world``'s internals.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mbpf_uav.world import (
    Bounds,
    Box,
    Cylinder,
    Prism,
    Sphere,
    World,
    YawedBox,
    polygon_area,
    polygon_problem,
    triangulate,
)

BOUNDS = Bounds(min_m=(-50.0, -50.0, 0.0), max_m=(50.0, 50.0, 60.0))
HSET = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- references


def ref_box(p: np.ndarray, center, half) -> np.ndarray:
    """Signed distance to an axis-aligned box given in its own (local) frame."""
    q = np.abs(p - np.asarray(center)) - np.asarray(half)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


def ref_yawed(p: np.ndarray, center, size, yaw_deg) -> np.ndarray:
    """Rotate points by -yaw about the box centre by hand, then the axis-aligned formula."""
    a = math.radians(yaw_deg)
    d = p - np.asarray(center)
    local = np.empty_like(d)
    local[:, 0] = math.cos(a) * d[:, 0] + math.sin(a) * d[:, 1]
    local[:, 1] = -math.sin(a) * d[:, 0] + math.cos(a) * d[:, 1]
    local[:, 2] = d[:, 2]
    return ref_box(local, (0.0, 0.0, 0.0), np.asarray(size) / 2.0)


def ref_sphere(p, center, r) -> np.ndarray:
    return np.linalg.norm(p - np.asarray(center), axis=1) - r


def _extrude(d2: np.ndarray, z: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """Signed distance of a vertical extrusion from the 2D signed distance ``d2``."""
    dz = np.maximum(z0 - z, z - z1)
    w = np.stack([d2, dz], axis=1)
    return np.linalg.norm(np.maximum(w, 0.0), axis=1) + np.minimum(w.max(axis=1), 0.0)


def ref_cylinder(p, center_xy, r, z0, z1) -> np.ndarray:
    rho = np.hypot(p[:, 0] - center_xy[0], p[:, 1] - center_xy[1])
    return _extrude(rho - r, p[:, 2], z0, z1)


def _point_in_polygon(x: float, y: float, poly) -> bool:
    return bool(_pip(np.array([[x, y]]), np.asarray(poly, dtype=float))[0])


def _pip(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule, one ray per point towards +x (vectorised over points, loop over edges)."""
    inside = np.zeros(len(xy), dtype=bool)
    x, y = xy[:, 0], xy[:, 1]
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0)):
        if y1 == y2:
            continue
        straddles = (y1 > y) != (y2 > y)
        xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= straddles & (x < xc)
    return inside


def _edge_distance(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    best = np.full(len(xy), np.inf)
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0)):
        dx, dy = x2 - x1, y2 - y1
        t = np.clip(((xy[:, 0] - x1) * dx + (xy[:, 1] - y1) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        best = np.minimum(best, np.hypot(xy[:, 0] - (x1 + t * dx), xy[:, 1] - (y1 + t * dy)))
    return best


def ref_polygon2d(p: np.ndarray, poly) -> np.ndarray:
    poly = np.asarray(poly, dtype=float)
    d = _edge_distance(p[:, :2], poly)
    return np.where(_pip(p[:, :2], poly), -d, d)


def ref_prism(p, poly, z0, z1) -> np.ndarray:
    return _extrude(ref_polygon2d(p, poly), p[:, 2], z0, z1)


U_POLY = ((0.0, 0.0), (30.0, 0.0), (30.0, 30.0), (20.0, 30.0), (20.0, 10.0), (10.0, 10.0),
          (10.0, 30.0), (0.0, 30.0))
L_POLY = ((-30.0, -30.0), (-10.0, -30.0), (-10.0, -24.0), (-22.0, -24.0), (-22.0, -10.0),
          (-30.0, -10.0))

# All shapes strictly inside BOUNDS (no face touches a bounds face: nothing is extended).
SHAPES = [
    (Box(min_m=(-5.0, -4.0, 10.0), max_m=(3.0, 6.0, 18.0)),
     lambda p: ref_box(p, (-1.0, 1.0, 14.0), (4.0, 5.0, 4.0))),
    (YawedBox(center_m=(10.0, -20.0, 30.0), size_m=(12.0, 4.0, 6.0), yaw_deg=33.0),
     lambda p: ref_yawed(p, (10.0, -20.0, 30.0), (12.0, 4.0, 6.0), 33.0)),
    (YawedBox(center_m=(-20.0, 20.0, 20.0), size_m=(3.0, 9.0, 2.0), yaw_deg=-121.0),
     lambda p: ref_yawed(p, (-20.0, 20.0, 20.0), (3.0, 9.0, 2.0), -121.0)),
    (Sphere(center_m=(25.0, 25.0, 40.0), radius_m=6.0), lambda p: ref_sphere(p, (25.0, 25.0, 40.0), 6.0)),
    (Cylinder(center_m=(-25.0, -5.0), radius_m=4.0, z_min_m=5.0, z_max_m=35.0),
     lambda p: ref_cylinder(p, (-25.0, -5.0), 4.0, 5.0, 35.0)),
    (Prism(polygon_m=U_POLY, z_min_m=2.0, z_max_m=12.0), lambda p: ref_prism(p, U_POLY, 2.0, 12.0)),
    (Prism(polygon_m=L_POLY[::-1], z_min_m=20.0, z_max_m=50.0),  # clockwise on purpose
     lambda p: ref_prism(p, L_POLY, 20.0, 50.0)),
]


def _world(obstacles, clearance_m=2.0, bounds=BOUNDS) -> World:
    return World(obstacles=obstacles, bounds=bounds, clearance_m=clearance_m)


def _points_near(rng, n: int, lo=(-45, -45, 1), hi=(45, 45, 59)) -> np.ndarray:
    return rng.uniform(lo, hi, size=(n, 3))


# --------------------------------------------------------------------------- signed distance


@pytest.mark.parametrize("k", range(len(SHAPES)), ids=lambda k: type(SHAPES[k][0]).__name__ + str(k))
def test_signed_distance_matches_independent_reference(k: int) -> None:
    shape, ref = SHAPES[k]
    rng = np.random.default_rng(100 + k)
    world = _world([shape])
    pts = _points_near(rng, 1500)
    # and many points close to the surface, inside and out
    pts = np.vstack([pts, _surface_cloud(rng, shape, 1500)])
    got = world.signed_distance(pts)
    want = ref(pts)
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)


def _surface_cloud(rng, shape, n: int) -> np.ndarray:
    """Points within a few metres of the shape (inside too), from its bounding box."""
    if isinstance(shape, Box):
        lo, hi = np.array(shape.min_m), np.array(shape.max_m)
    elif isinstance(shape, YawedBox):
        r = np.linalg.norm(shape.size_m) / 2
        lo, hi = np.array(shape.center_m) - r, np.array(shape.center_m) + r
    elif isinstance(shape, Sphere):
        lo, hi = np.array(shape.center_m) - shape.radius_m, np.array(shape.center_m) + shape.radius_m
    elif isinstance(shape, Cylinder):
        c, r = shape.center_m, shape.radius_m
        lo, hi = np.array([c[0] - r, c[1] - r, shape.z_min_m]), np.array([c[0] + r, c[1] + r, shape.z_max_m])
    else:
        poly = np.array(shape.polygon_m)
        lo = np.r_[poly.min(axis=0), shape.z_min_m]
        hi = np.r_[poly.max(axis=0), shape.z_max_m]
    return rng.uniform(lo - 2.0, hi + 2.0, size=(n, 3))


def test_signed_distance_of_many_obstacles_is_the_min_over_them() -> None:
    rng = np.random.default_rng(7)
    world = _world([s for s, _ in SHAPES])
    pts = np.vstack([_points_near(rng, 2000)] + [_surface_cloud(rng, s, 200) for s, _ in SHAPES])
    want = np.min(np.stack([ref(pts) for _, ref in SHAPES]), axis=0)
    np.testing.assert_allclose(world.signed_distance(pts), want, atol=1e-9, rtol=0)


def test_nearest_reports_the_obstacle_and_a_surface_point_at_that_distance() -> None:
    rng = np.random.default_rng(8)
    world = _world([s for s, _ in SHAPES])
    pts = _points_near(rng, 800)
    d, closest, owner = world.nearest(pts, 200.0)
    per = np.stack([ref(pts) for _, ref in SHAPES])
    assert np.all(owner >= 0)
    np.testing.assert_allclose(per[owner, np.arange(len(pts))], d, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pts - closest, axis=1), np.abs(d), atol=1e-9)
    # the closest point is on the owner's surface
    on = np.array([SHAPES[o][1](closest[i:i + 1])[0] for i, o in enumerate(owner)])
    np.testing.assert_allclose(on, 0.0, atol=1e-9)


def test_nearest_with_short_reach_gives_inf_and_minus_one() -> None:
    world = _world([Sphere(center_m=(0.0, 0.0, 30.0), radius_m=1.0)])
    d, _, owner = world.nearest(np.array([[20.0, 0.0, 30.0], [2.0, 0.0, 30.0]]), 5.0)
    assert d[0] == math.inf and owner[0] == -1
    assert d[1] == pytest.approx(1.0) and owner[1] == 0


# --------------------------------------------------------------------------- segments vs brute force


def _brute_min(shapes_refs, a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Min over n+1 evenly spaced samples of the reference signed distance, per segment."""
    t = np.linspace(0.0, 1.0, n + 1)
    s = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    d = np.min(np.stack([ref(s) for _, ref in shapes_refs]), axis=0).reshape(len(a), n + 1)
    return np.maximum(d.min(axis=1), 0.0)


@pytest.mark.parametrize("clearance", [0.0, 0.7, 2.0])
def test_segments_free_agrees_with_dense_sampling(clearance: float) -> None:
    rng = np.random.default_rng(int(clearance * 10) + 3)
    world = _world([s for s, _ in SHAPES], clearance_m=clearance)
    n_seg = 400
    a = _points_near(rng, n_seg)
    # short, medium and long segments, all inside the bounds
    b = np.clip(a + rng.normal(size=(n_seg, 3)) * rng.choice([2.0, 10.0, 40.0], size=(n_seg, 1)),
                np.array(BOUNDS.min_m) + 0.5, np.array(BOUNDS.max_m) - 0.5)
    free = world.segments_free(a, b)
    dist = world.segment_distances(a, b, 500.0)
    n = 2000
    length = np.linalg.norm(b - a, axis=1)
    sampled = _brute_min(SHAPES, a, b, n)
    # sampling only finds hits: a sample closer than the clearance means blocked
    assert not np.any(free & (sampled < clearance - 1e-9))
    # where segments_free says blocked, the exact distance is within the clearance ...
    assert np.all(dist[~free] <= clearance + 1e-9)
    # ... and a dense sample comes within clearance + L/N of an obstacle
    assert np.all(sampled[~free] <= clearance + length[~free] / n + 1e-9)
    # free means strictly more than the clearance
    assert np.all(dist[free] > clearance)
    # the exact distance never exceeds what sampling saw, and sampling overshoots by <= L/(2N)
    assert np.all(dist <= sampled + 1e-9)
    assert np.all(sampled <= dist + length / (2 * n) + 1e-9)
    # the test is not vacuous: both outcomes occur
    assert free.sum() > 20 and (~free).sum() > 20


def test_the_face_separation_filter_drops_only_pairs_beyond_reach() -> None:
    """The cheap filter before the exact search (``_PieceSet.separated``): a pair it drops is farther than the
    reach by the brute-force reference, and it does drop the pairs a turned box's wide column lets through."""
    rng = np.random.default_rng(11)
    tri = ((-30.0, 0.0), (-10.0, 5.0), (-25.0, 25.0))
    other = ((30.0, -40.0), (45.0, -10.0), (40.0, -40.0))  # given the other way round: both orientations
    shapes = [*SHAPES[:5],  # one piece per obstacle: a prism's triangles are pieces, not obstacles
              (Prism(polygon_m=tri, z_min_m=2.0, z_max_m=40.0), lambda p: ref_prism(p, tri, 2.0, 40.0)),
              (Prism(polygon_m=other[::-1], z_min_m=0.0, z_max_m=20.0), lambda p: ref_prism(p, other, 0.0, 20.0))]
    world = _world([s for s, _ in shapes])
    pieces = world._convex
    assert len(pieces.kind_of) == len(shapes)
    a = _points_near(rng, 3000)
    b = np.clip(a + rng.normal(size=a.shape) * rng.choice([1.0, 5.0, 20.0], size=(len(a), 1)),
                np.array(BOUNDS.min_m) + 0.5, np.array(BOUNDS.max_m) - 0.5)
    dropped = 0
    for reach in (0.5, 2.0, 6.0):
        for piece in range(len(pieces.kind_of)):
            owner = World._owner(pieces, np.array([piece]))[0]
            sep = pieces.separated(a, b, np.full(len(a), piece), reach)
            if sep.any():
                assert np.all(_brute_min([shapes[owner]], a[sep], b[sep], 400) > reach)
            dropped += int(sep.sum())
    assert dropped > 1000
    # beside the long thin box turned by 33 degrees, inside its bounding column, 3 m from its long side
    side = np.array([math.sin(math.radians(33.0)), -math.cos(math.radians(33.0)), 0.0])
    along = np.array([math.cos(math.radians(33.0)), math.sin(math.radians(33.0)), 0.0])
    mid = np.array([10.0, -20.0, 30.0]) + (2.0 + 3.0) * side
    ends = mid - 4.0 * along, mid + 4.0 * along
    box = int(np.flatnonzero(World._owner(pieces, np.arange(len(pieces.kind_of))) == 1)[0])
    assert pieces.columns_within(ends[0][None], ends[1][None], np.array([box]), 2.0)[0]
    assert pieces.separated(ends[0][None], ends[1][None], np.array([box]), 2.0)[0]
    assert world.segments_free(ends[0][None], ends[1][None], 2.0)[0]
    assert not world.segments_free(ends[0][None], ends[1][None], 3.5)[0]


def test_segment_distances_without_obstacles_in_reach_is_inf() -> None:
    world = _world([Sphere(center_m=(0.0, 0.0, 30.0), radius_m=1.0)])
    d = world.segment_distances(np.array([[20.0, 20.0, 30.0]]), np.array([[20.0, 30.0, 30.0]]), 3.0)
    assert d[0] == math.inf


@pytest.mark.parametrize("clearance", [0.0, 1e-4, 0.4, 2.0])
def test_thin_wall_between_samples_is_caught(clearance: float) -> None:
    # a 1 mm wall across the whole corridor, between any two points sampled 1 m apart
    wall = Box(min_m=(10.0004, -40.0, 5.0), max_m=(10.0014, 40.0, 55.0))
    world = _world([wall], clearance_m=clearance)
    a = np.array([[0.0, 0.0, 30.0], [-40.0, 3.0, 20.0], [9.5, 0.0, 30.0]])
    b = np.array([[40.0, 0.0, 30.0], [45.0, -2.0, 40.0], [10.5, 0.0, 30.0]])
    assert not np.any(world.segments_free(a, b))
    np.testing.assert_array_equal(world.segment_distances(a, b, 10.0), 0.0)
    assert not world.path_free(np.array([[0.0, 0.0, 30.0], [40.0, 0.0, 30.0]]))
    # and beside the wall it is free
    assert world.segments_free(np.array([[0.0, 0.0, 30.0]]), np.array([[9.0, 5.0, 30.0]]))[0] == (
        clearance < 1.0004)


@pytest.mark.parametrize("sign", [+1, -1])
@pytest.mark.parametrize("corner_kind", ["box", "yawed"])
def test_segment_grazing_a_corner_is_decided_right(sign: int, corner_kind: str) -> None:
    clearance = 2.0
    if corner_kind == "box":
        box = Box(min_m=(-3.0, -3.0, 20.0), max_m=(3.0, 3.0, 26.0))
        corner = np.array([3.0, 3.0, 26.0])
        out = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)
        along = np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0)
    else:
        yaw = 27.0
        box = YawedBox(center_m=(0.0, 0.0, 23.0), size_m=(6.0, 6.0, 6.0), yaw_deg=yaw)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        corner = rot @ np.array([3.0, 3.0, 3.0]) + np.array([0.0, 0.0, 23.0])
        out = rot @ (np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0))
        along = rot @ (np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0))
    world = _world([box], clearance_m=clearance)
    gap = clearance + sign * 1e-6
    mid = corner + gap * out
    a, b = mid - 7.0 * along, mid + 13.0 * along  # asymmetric: the minimum is not at t = 0.5
    free = world.segments_free(a[None], b[None])[0]
    assert free == (sign > 0)
    assert world.segment_distances(a[None], b[None], 10.0)[0] == pytest.approx(gap, abs=1e-9)
    # the same segment reversed
    assert world.segments_free(b[None], a[None])[0] == (sign > 0)


def test_segment_grazing_a_sphere_and_a_cylinder_edge() -> None:
    clearance = 1.5
    sph = Sphere(center_m=(0.0, 0.0, 30.0), radius_m=4.0)
    cyl = Cylinder(center_m=(30.0, 0.0), radius_m=3.0, z_min_m=10.0, z_max_m=20.0)
    world = _world([sph, cyl], clearance_m=clearance)
    for sign in (+1, -1):
        gap = clearance + sign * 1e-6
        y = 4.0 + gap
        a, b = np.array([[-10.0, y, 30.0]]), np.array([[12.0, y, 30.0]])
        assert world.segments_free(a, b)[0] == (sign > 0)
        # over the rim of the cylinder's top: nearest point is the rim edge
        off = gap / math.sqrt(2.0)
        p = np.array([30.0 + 3.0 + off, 0.0, 20.0 + off])
        d = np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0)
        a2, b2 = p - 5.0 * d, p + 3.0 * d
        assert world.segments_free(a2[None], b2[None])[0] == (sign > 0)


def test_concave_prism_notch_is_free_and_arms_are_blocked() -> None:
    world = _world([Prism(polygon_m=U_POLY, z_min_m=0.0, z_max_m=10.0)], clearance_m=2.0)
    z = 5.0
    notch = (np.array([[15.0, 13.0, z]]), np.array([[15.0, 45.0, z]]))
    diag_in_notch = (np.array([[13.0, 13.0, z]]), np.array([[17.5, 40.0, z]]))
    across = (np.array([[-5.0, 20.0, z]]), np.array([[35.0, 20.0, z]]))
    across_bottom = (np.array([[15.0, 20.0, z]]), np.array([[15.0, -5.0, z]]))
    assert world.segments_free(*notch)[0]
    assert world.segments_free(*diag_in_notch)[0]
    assert not world.segments_free(*across)[0]
    assert not world.segments_free(*across_bottom)[0]
    assert world.segment_distances(*notch, 10.0)[0] == pytest.approx(3.0)
    # above the prism it is free again
    assert world.segments_free(np.array([[-5.0, 20.0, 13.0]]), np.array([[35.0, 20.0, 13.0]]))[0]


def test_segment_leaving_the_bounds_is_not_free() -> None:
    world = _world([], clearance_m=1.0)
    inside = np.array([[0.0, 0.0, 30.0]])
    for out in ([60.0, 0.0, 30.0], [0.0, -50.001, 30.0], [0.0, 0.0, -0.01], [0.0, 0.0, 60.5]):
        o = np.array([out])
        assert not world.segments_free(inside, o)[0]
        assert not world.segments_free(o, inside)[0]
        assert not world.path_free(np.vstack([inside, o]))
    assert world.segments_free(inside, np.array([[50.0, 50.0, 60.0]]))[0]  # on the boundary is inside
    assert not world.points_free(np.array([[0.0, 0.0, -1.0]]))[0]


# --------------------------------------------------------------------------- ground and no_fly


@pytest.mark.parametrize("shape", [
    Box(min_m=(10.0, 10.0, 0.0), max_m=(20.0, 20.0, 10.0)),
    YawedBox(center_m=(15.0, 15.0, 5.0), size_m=(10.0, 10.0, 10.0), yaw_deg=90.0),
    Cylinder(center_m=(15.0, 15.0), radius_m=5.0, z_min_m=0.0, z_max_m=10.0),
    Prism(polygon_m=((10.0, 10.0), (20.0, 10.0), (20.0, 20.0), (10.0, 20.0)), z_min_m=0.0, z_max_m=10.0),
], ids=["box", "yawed", "cylinder", "prism"])
def test_obstacles_touching_the_ground_extend_below_it(shape) -> None:
    world = _world([shape], clearance_m=1.0)
    # inside near the bottom: nearest way out is a side (5 m), not the ground (0.2 m)
    d = world.signed_distance(np.array([[15.0, 15.0, 0.2], [15.0, 15.0, -0.5], [15.0, 15.0, -30.0]]))
    assert d[0] == pytest.approx(-5.0)
    assert np.all(d[1:] < 0.0)
    # a point under the ground next to the box is as close as beside it, not escaping downward
    beside = world.signed_distance(np.array([[21.0, 15.0, 3.0], [21.0, 15.0, -3.0]]))
    np.testing.assert_allclose(beside, 1.0, atol=1e-9)
    # a segment hugging the ground past the obstacle is blocked
    assert not world.segments_free(np.array([[0.0, 15.0, 0.0]]), np.array([[40.0, 15.0, 0.0]]))[0]


@pytest.mark.parametrize("shape", [
    Box(min_m=(10.0, 10.0, 20.0), max_m=(20.0, 20.0, 25.0), no_fly=True),
    YawedBox(center_m=(15.0, 15.0, 22.0), size_m=(10.0, 10.0, 4.0), yaw_deg=45.0, no_fly=True),
    Sphere(center_m=(15.0, 15.0, 22.0), radius_m=4.0, no_fly=True),
    Cylinder(center_m=(15.0, 15.0), radius_m=4.0, z_min_m=20.0, z_max_m=25.0, no_fly=True),
    Prism(polygon_m=((10.0, 10.0), (20.0, 10.0), (15.0, 20.0)), z_min_m=20.0, z_max_m=25.0, no_fly=True),
], ids=["box", "yawed", "sphere", "cylinder", "prism"])
def test_no_fly_obstacles_are_solid_full_height(shape) -> None:
    world = _world([shape], clearance_m=1.0)
    column = np.array([[15.0, 14.0, z] for z in (0.0, 1.0, 10.0, 22.0, 45.0, 59.0, 60.0)])
    assert np.all(world.signed_distance(column) < 0.0)
    assert not np.any(world.points_free(column))
    # flying over or under it is blocked
    over = (np.array([[-30.0, 14.0, 55.0]]), np.array([[45.0, 14.0, 55.0]]))
    under = (np.array([[-30.0, 14.0, 5.0]]), np.array([[45.0, 14.0, 5.0]]))
    assert not world.segments_free(*over)[0]
    assert not world.segments_free(*under)[0]
    # the same obstacle without no_fly lets both through
    plain = _world([_without_no_fly(shape)], clearance_m=1.0)
    assert plain.segments_free(*over)[0] and plain.segments_free(*under)[0]
    # the world keeps the obstacle as given
    assert world.obstacles == (shape,)


def _without_no_fly(shape):
    from dataclasses import replace

    return replace(shape, no_fly=False)


# --------------------------------------------------------------------------- path metrics


def test_path_min_clearance_is_the_min_of_segment_distances() -> None:
    rng = np.random.default_rng(11)
    world = _world([s for s, _ in SHAPES], clearance_m=1.0)
    lo, hi = np.array(BOUNDS.min_m) + 1, np.array(BOUNDS.max_m) - 1
    for _ in range(40):
        pts = rng.uniform(lo, hi, size=(int(rng.integers(2, 8)), 3))
        want = world.segment_distances(pts[:-1], pts[1:], 1e3).min()
        assert world.path_min_clearance(pts) == pytest.approx(max(want, 0.0), abs=1e-9)
    assert world.path_min_clearance(np.array([[40.0, 40.0, 1.0]])) == pytest.approx(
        float(world.signed_distance(np.array([[40.0, 40.0, 1.0]]))[0]))
    assert _world([]).path_min_clearance(np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])) == math.inf


def test_path_free_checks_a_single_point_and_every_segment() -> None:
    world = _world([Sphere(center_m=(0.0, 0.0, 30.0), radius_m=3.0)], clearance_m=1.0)
    assert world.path_free(np.array([[10.0, 0.0, 30.0]]))
    assert not world.path_free(np.array([[3.5, 0.0, 30.0]]))
    assert not world.path_free(np.array([[-10.0, 5.0, 30.0], [10.0, 5.0, 30.0], [10.0, 0.0, 30.0],
                                         [-10.0, 0.0, 30.0]]))


coord = st.floats(-45.0, 45.0, allow_nan=False)
zc = st.floats(1.0, 59.0, allow_nan=False)
point = st.tuples(coord, coord, zc)
_BAND_WORLD = _world([s for s, _ in SHAPES], clearance_m=1.0)


@HSET
@given(a=point, b=point, band=st.floats(1e-6, 3.0), clearance=st.floats(0.0, 3.0))
def test_band_is_conservative(a, b, band, clearance) -> None:
    A, B = np.array([a]), np.array([b])
    exact = _BAND_WORLD.segments_free(A, B, clearance)[0]
    banded = _BAND_WORLD.segments_free(A, B, clearance, band_m=band)[0]
    assert not (banded and not exact)
    if not banded and exact:  # a band may only block what lies within it
        assert _BAND_WORLD.segment_distances(A, B, 100.0)[0] <= clearance + band + 1e-9


# --------------------------------------------------------------------------- polygons


@pytest.mark.parametrize("poly,word", [
    ([(0, 0), (1, 0), (2, 0)], "degenerate"),
    ([(0, 0), (1, 1), (2, 2), (3, 3)], "degenerate"),
    ([(0, 0), (1e-4, 0), (0, 1e-4)], "degenerate"),
    ([(0, 0), (1, 0)], "at least 3"),
    ([(0, 0), (1, 0), (float("nan"), 1)], "non-finite"),
    ([(0, 0), (4, 0), (4, 3), (1, -1), (0, 3)], "intersects itself"),
    ([(0, 0), (4, 0), (0, 2), (5, 3), (1, 3)], "intersects itself"),
    ([(0, 0), (2, 0), (2, 0), (2, 2), (0, 2)], "repeated"),
    ([(0, 0), (2, 0), (2, 2), (0, 2), (0, 0)], "repeated"),  # closed ring, GeoJSON style
    ([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2), (1, 1)], "intersects itself"),  # hourglass: a vertex twice
    ([(0, 0), (4, 0), (4, 3), (2, 0), (0, 3)], "intersects itself"),  # a vertex on another edge
    ([(0, 0), (4, 0), (4, 2), (4, 1), (0, 2)], "intersects itself"),  # an edge folds back on the previous
])
def test_polygon_problem_names_the_problem(poly, word) -> None:
    why = polygon_problem(np.array(poly, dtype=float))
    assert why is not None and word in why


@pytest.mark.parametrize("poly", [U_POLY, L_POLY, L_POLY[::-1], ((0, 0), (1, 0), (0, 1))])
def test_polygon_problem_accepts_simple_polygons(poly) -> None:
    assert polygon_problem(np.array(poly, dtype=float)) is None


def test_polygon_problem_rejects_collinear_overlapping_edges() -> None:
    # (2,0)->(1,0) runs back along (0,0)->(4,0): not a simple polygon
    poly = np.array([(0, 0), (4, 0), (4, 2), (2, 2), (2, 0), (1, 0), (1, -2)], dtype=float)
    assert polygon_problem(poly) is not None


@pytest.mark.parametrize("poly", [
    [(0, 0), (1, 0), (2, 0), (2, 1), (0, 1)],
    [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1)],
    [(0, 0), (10, 0), (10, 1)] + [(float(x), 1.0) for x in range(9, -1, -1)],
    list(U_POLY), list(L_POLY)[::-1],
], ids=["mid_edge", "square_midpoints", "comb_edge", "U", "L_cw"])
def test_polygons_with_collinear_vertices_are_accepted_and_triangulated_exactly(poly) -> None:
    p = np.array(poly, dtype=float)
    assert polygon_problem(p) is None
    tris = triangulate(p)
    assert len(tris) == len(p) - 2 and all(t.shape == (3, 2) for t in tris)
    assert all(polygon_area(t) >= 0 for t in tris)
    assert sum(polygon_area(t) for t in tris) == pytest.approx(abs(polygon_area(p)), rel=1e-12)


def _star(draw_radii, angles_jitter) -> np.ndarray:
    n = len(draw_radii)
    base = np.arange(n) * 2 * np.pi / n
    ang = base + np.asarray(angles_jitter) * (2 * np.pi / n)
    r = np.asarray(draw_radii)
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


@st.composite
def star_polygons(draw):
    n = draw(st.integers(3, 24))
    radii = draw(st.lists(st.floats(0.5, 20.0), min_size=n, max_size=n))
    jitter = draw(st.lists(st.floats(-0.4, 0.4), min_size=n, max_size=n))
    poly = _star(radii, jitter)
    if draw(st.booleans()):
        poly = poly[::-1]
    return poly


@HSET
@given(poly=star_polygons())
def test_triangulate_covers_star_polygons_exactly(poly) -> None:
    if polygon_problem(poly) is not None:
        return
    tris = triangulate(poly)
    area = abs(polygon_area(poly))
    assert len(tris) == len(poly) - 2
    assert all(t.shape == (3, 2) for t in tris)
    assert all(polygon_area(t) > 0 for t in tris)  # counter-clockwise, non-degenerate
    assert sum(polygon_area(t) for t in tris) == pytest.approx(area, rel=1e-9, abs=1e-9)
    # every triangle vertex is a polygon vertex
    for t in tris:
        for v in t:
            assert np.min(np.linalg.norm(poly - v, axis=1)) < 1e-12
    # no triangle pokes outside: its centroid is inside the polygon
    for t in tris:
        c = t.mean(axis=0)
        assert _point_in_polygon(c[0], c[1], [tuple(v) for v in poly])


# --------------------------------------------------------------------------- random worlds

_RB = Bounds(min_m=(0.0, 0.0, 0.0), max_m=(100.0, 100.0, 40.0))


def _extend(z0: float, z1: float) -> tuple[float, float]:
    """What the world promises for a vertical range touching the ground or ceiling: it goes on through."""
    return (z0 - 1e4 if z0 <= 0.0 else z0), (z1 + 1e4 if z1 >= 40.0 else z1)


def _random_world(rng, clearance: float):
    obs, refs = [], []
    for _ in range(int(rng.integers(1, 12))):
        kind = int(rng.integers(0, 5))
        c = rng.uniform(_RB.min_m, _RB.max_m)
        s = rng.uniform(0.01, 30.0, 3)
        z0, z1 = _extend(c[2] - s[2] / 2, c[2] + s[2] / 2)
        if kind == 0:
            mn, mx = c - s / 2, c + s / 2
            obs.append(Box(min_m=tuple(mn), max_m=tuple(mx)))
            lo = np.where(mn <= np.array(_RB.min_m), mn - 1e4, mn)
            hi = np.where(mx >= np.array(_RB.max_m), mx + 1e4, mx)
            refs.append(lambda p, lo=lo, hi=hi: ref_box(p, (lo + hi) / 2, (hi - lo) / 2))
        elif kind == 1:
            yaw = float(rng.uniform(-180, 180))
            obs.append(YawedBox(center_m=tuple(c), size_m=tuple(s), yaw_deg=yaw))
            cc = np.array([c[0], c[1], (z0 + z1) / 2])
            ss = np.array([s[0], s[1], z1 - z0])
            refs.append(lambda p, cc=cc, ss=ss, yaw=yaw: ref_yawed(p, cc, ss, yaw))
        elif kind == 2:
            obs.append(Sphere(center_m=tuple(c), radius_m=s[0] / 2))
            refs.append(lambda p, c=c, r=s[0] / 2: ref_sphere(p, c, r))
        elif kind == 3:
            obs.append(Cylinder(center_m=tuple(c[:2]), radius_m=s[0] / 2, z_min_m=c[2] - s[2] / 2,
                                z_max_m=c[2] + s[2] / 2))
            refs.append(lambda p, c=c, r=s[0] / 2, z0=z0, z1=z1: ref_cylinder(p, c[:2], r, z0, z1))
        else:
            n = int(rng.integers(3, 12))
            poly = _star(rng.uniform(0.5, 15.0, n), rng.uniform(-0.4, 0.4, n)) + c[:2]
            if polygon_problem(poly) is not None:
                continue
            obs.append(Prism(polygon_m=tuple(map(tuple, poly)), z_min_m=c[2] - s[2] / 2, z_max_m=c[2] + s[2] / 2))
            refs.append(lambda p, poly=poly, z0=z0, z1=z1: ref_prism(p, poly, z0, z1))
    return World(obstacles=obs, bounds=_RB, clearance_m=clearance), refs


@pytest.mark.parametrize("seed", range(8))
def test_random_worlds_agree_with_references(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    clearance = float(rng.choice([0.0, 0.5, 2.0, 5.0]))
    world, refs = _random_world(rng, clearance)
    lo, hi = np.array(_RB.min_m), np.array(_RB.max_m)
    pts = rng.uniform(lo, hi, (400, 3))
    want = np.min([r(pts) for r in refs], axis=0)
    np.testing.assert_allclose(world.signed_distance(pts), want, atol=1e-9, rtol=0)
    m = 150
    a = rng.uniform(lo, hi, (m, 3))
    b = np.clip(a + rng.normal(size=(m, 3)) * rng.choice([1.0, 10.0, 60.0], (m, 1)), lo, hi)
    free = world.segments_free(a, b)
    dist = world.segment_distances(a, b, 1e3)
    n = 600
    t = np.linspace(0.0, 1.0, n + 1)
    s = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 3)
    sampled = np.maximum(np.min([r(s) for r in refs], axis=0).reshape(m, n + 1).min(axis=1), 0.0)
    length = np.linalg.norm(b - a, axis=1)
    assert not np.any(free & (sampled < clearance - 1e-9))
    assert np.all(dist[~free] <= clearance + 1e-9)
    assert np.all(dist[free] > clearance)
    assert np.all(dist <= sampled + 1e-9)
    assert np.all(sampled <= dist + length / (2 * n) + 1e-9)
    path = rng.uniform(lo, hi, (5, 3))
    assert world.path_min_clearance(path) == pytest.approx(
        max(world.segment_distances(path[:-1], path[1:], 1e5).min(), 0.0), abs=1e-9)


@pytest.mark.parametrize("reach", [0.0, 2.0, 9.0])
def test_the_segment_candidate_filter_drops_only_pieces_out_of_reach(reach: float) -> None:
    """The column filter before the exact search: every (segment, piece) pair it drops is farther than reach."""
    from mbpf_uav.line_search import segment_minima

    rng = np.random.default_rng(17)
    world, _ = _random_world(rng, 0.0)
    lo, hi = np.array(_RB.min_m), np.array(_RB.max_m)
    a = rng.uniform(lo, hi, (300, 3))
    b = np.clip(a + rng.normal(size=(300, 3)) * rng.choice([1.0, 10.0, 60.0], (300, 1)), lo, hi)
    ps = world._convex
    si, oi = ps.pairs_near((a + b) / 2, np.linalg.norm(b - a, axis=1) / 2 + reach)
    keep = ps.columns_within(a[si], b[si], oi, reach)
    assert keep.any() and (~keep).any()  # not vacuous: the ball round the midpoint holds pieces it drops
    dropped = ~keep
    d = segment_minima(ps.closest, oi[dropped], a[si[dropped]], b[si[dropped]] - a[si[dropped]])
    assert np.all(d > reach)
