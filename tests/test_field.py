"""Field: the sigmoid potential, its analytic gradient, and the safe_zone <-> metres mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mbpf_uav.field import Field, safe_distance_m, safe_zone_for_distance
from mbpf_uav.world import Bounds, Box, Cylinder, Prism, Sphere, World, YawedBox

HSET = settings(max_examples=80, deadline=None)
FAR = Bounds(min_m=(-500.0, -500.0, -500.0), max_m=(500.0, 500.0, 500.0))
BOUNDS = Bounds(min_m=(-40.0, -40.0, 0.0), max_m=(40.0, 40.0, 50.0))


def _world(obstacles, clearance_m=2.0, bounds=BOUNDS) -> World:
    return World(obstacles=obstacles, bounds=bounds, clearance_m=clearance_m)


OBSTACLES = [
    Box(min_m=(-10.0, -10.0, 0.0), max_m=(-2.0, -4.0, 15.0)),
    YawedBox(center_m=(15.0, 10.0, 20.0), size_m=(10.0, 3.0, 8.0), yaw_deg=30.0),
    Sphere(center_m=(-15.0, 15.0, 25.0), radius_m=5.0),
    Cylinder(center_m=(20.0, -20.0), radius_m=4.0, z_min_m=0.0, z_max_m=30.0),
    Prism(polygon_m=((0.0, 15.0), (10.0, 25.0), (0.0, 35.0), (5.0, 25.0)), z_min_m=5.0, z_max_m=40.0),
]


def _unit(rng, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("steepness", [0.3, 1.0, 3.0])
def test_gradient_matches_central_finite_differences(steepness: float) -> None:
    world = _world(OBSTACLES)
    fld = Field(world, safe_zone=0.01, steepness_per_m=steepness)
    rng = np.random.default_rng(int(steepness * 10))
    pts = rng.uniform(np.array(BOUNDS.min_m) + 0.5, np.array(BOUNDS.max_m) - 0.5, size=(3000, 3))
    phi, grad = fld.value_and_gradient(pts)
    h = 1e-4

    def fd(step):
        out = np.empty_like(pts)
        for ax in range(3):
            e = np.zeros(3)
            e[ax] = step
            out[:, ax] = (fld.value(pts + e) - fld.value(pts - e)) / (2 * step)
        return out

    g1, g2 = fd(h), fd(h / 2)
    scale = np.maximum(np.abs(g1).max(axis=1), 1e-300)
    smooth = np.all(np.abs(g1 - g2) <= 1e-4 * scale[:, None] + 1e-12, axis=1)
    # kinks (nearest obstacle or nearest face changes within h) are rare: most points are compared
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(grad[smooth], g2[smooth], rtol=1e-3, atol=1e-9 * scale.max())
    np.testing.assert_allclose(phi, fld.value(pts), rtol=0, atol=0)


def test_gradient_points_away_from_the_obstacle_and_has_the_sigmoid_slope() -> None:
    world = _world([Sphere(center_m=(0.0, 0.0, 0.0), radius_m=3.0)], clearance_m=1.0, bounds=FAR)
    k = 2.0
    fld = Field(world, safe_zone=0.05, steepness_per_m=k)
    rng = np.random.default_rng(2)
    u = _unit(rng, 200)
    # within the field's reach (farther obstacles are not evaluated, see field.py)
    r = rng.uniform(0.5, 3.0 + fld.safe_distance_m + 0.99, size=200)
    pts = u * r[:, None]
    phi, g = fld.value_and_gradient(pts)
    e = r - 3.0 - 1.0
    np.testing.assert_allclose(phi, 1.0 / (1.0 + np.exp(k * e)), rtol=1e-12)
    np.testing.assert_allclose(g, (-k * phi * (1 - phi))[:, None] * u, rtol=1e-9, atol=1e-15)


@HSET
@given(safe_zone=st.floats(1e-4, 0.4), steepness=st.floats(0.2, 5.0), clearance=st.floats(0.0, 5.0),
       seed=st.integers(0, 2**32 - 1))
def test_safe_distance_mapping_splits_safe_from_unsafe(safe_zone, steepness, clearance, seed) -> None:
    radius = 4.0
    world = _world([Sphere(center_m=(10.0, -20.0, 30.0), radius_m=radius)], clearance_m=clearance,
                   bounds=FAR)
    fld = Field(world, safe_zone=safe_zone, steepness_per_m=steepness)
    d0 = safe_distance_m(clearance, safe_zone, steepness)
    assert fld.safe_distance_m == pytest.approx(d0, rel=1e-12)
    assert d0 == pytest.approx(clearance + math.log(1 / safe_zone - 1) / steepness, rel=1e-12)
    assert safe_zone_for_distance(d0, clearance, steepness) == pytest.approx(safe_zone, rel=1e-9)
    u = _unit(np.random.default_rng(seed), 16)
    c = np.array([10.0, -20.0, 30.0])
    out = c + u * (radius + d0 + 1e-3)
    inn = c + u * (radius + d0 - 1e-3)
    assert np.all(fld.is_safe(out))
    assert not np.any(fld.is_safe(inn))
    assert np.all(fld.value(out) < safe_zone)
    assert np.all(fld.value(inn) > safe_zone)


@HSET
@given(clearance=st.floats(0.0, 5.0), steepness=st.floats(0.2, 5.0), seed=st.integers(0, 2**32 - 1))
def test_value_is_one_half_on_the_inflated_surface(clearance, steepness, seed) -> None:
    world = _world([Sphere(center_m=(0.0, 0.0, 0.0), radius_m=2.5)], clearance_m=clearance, bounds=FAR)
    fld = Field(world, safe_zone=0.05, steepness_per_m=steepness)
    u = _unit(np.random.default_rng(seed), 16)
    np.testing.assert_allclose(fld.value(u * (2.5 + clearance)), 0.5, atol=1e-12)
    assert np.all(fld.value(u * (2.5 + clearance + 0.01)) < 0.5)
    assert np.all(fld.value(u * (2.5 + clearance - 0.01)) > 0.5)


@pytest.mark.parametrize("steepness", [0.2, 1.0, 5.0])
def test_value_is_strictly_between_zero_and_one(steepness: float) -> None:
    world = _world(OBSTACLES)
    fld = Field(world, safe_zone=0.0005, steepness_per_m=steepness)
    rng = np.random.default_rng(5)
    pts = rng.uniform(BOUNDS.min_m, BOUNDS.max_m, size=(5000, 3))
    # include points deep inside obstacles and on the bounds
    pts = np.vstack([pts, [[-6.0, -7.0, 7.0], [-15.0, 15.0, 25.0], [20.0, -20.0, 15.0], [0.0, 0.0, 0.0],
                           [40.0, 40.0, 50.0]]])
    v = fld.value(pts)
    assert np.all((v > 0.0) & (v < 1.0))
    # and it is monotone in the excess: larger excess, smaller value
    e, _ = fld.excess(pts)
    order = np.argsort(e)
    assert np.all(np.diff(v[order]) <= 0.0)


@pytest.mark.parametrize("safe_zone", [0.0005, 0.01, 0.05, 0.3])
def test_is_safe_is_consistent_with_value_below_safe_zone(safe_zone: float) -> None:
    world = _world(OBSTACLES)
    fld = Field(world, safe_zone=safe_zone)
    rng = np.random.default_rng(int(safe_zone * 1e4))
    pts = rng.uniform(BOUNDS.min_m, BOUNDS.max_m, size=(5000, 3))
    v = fld.value(pts)
    safe = fld.is_safe(pts)
    decided = np.abs(v - safe_zone) > 1e-12 * safe_zone
    np.testing.assert_array_equal(safe[decided], (v < safe_zone)[decided])
    assert safe.any() and (~safe).any()
    # a safe point is outside the clearance of every obstacle, by at least the safe distance
    d = world.signed_distance(pts[safe])
    assert np.all(d > fld.safe_distance_m - 1e-9)


def test_bounds_enter_the_field_with_the_margin() -> None:
    world = _world([], clearance_m=2.0)
    margin = 0.5
    fld = Field(world, safe_zone=0.05, bounds_margin_m=margin)
    # safe from `margin` inside every face, whatever the safe_zone
    inside = np.array([[0.0, 0.0, margin + 1e-3], [40.0 - margin - 1e-3, 0.0, 25.0], [0.0, -40.0 + margin + 1e-3, 25.0]])
    edge = np.array([[0.0, 0.0, margin - 1e-3], [40.0 - margin + 1e-3, 0.0, 25.0], [0.0, -40.0 + margin - 1e-3, 25.0]])
    assert np.all(fld.is_safe(inside))
    assert not np.any(fld.is_safe(edge))
    _, g = fld.value_and_gradient(edge)
    # the gradient of the potential points out of the bounds (the descent goes inward)
    assert g[0, 2] < 0 and g[1, 0] > 0 and g[2, 1] < 0


@pytest.mark.parametrize("bad", [0.0, 0.5, 0.7, -0.1, 1.0])
def test_safe_zone_outside_open_interval_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="safe_zone"):
        Field(_world([]), safe_zone=bad)


def test_far_obstacles_do_not_change_safety() -> None:
    # an obstacle beyond the field's reach is not evaluated, but a point there is still judged right
    world = _world([Sphere(center_m=(0.0, 0.0, 25.0), radius_m=2.0)], clearance_m=1.0)
    fld = Field(world, safe_zone=0.05)
    rng = np.random.default_rng(9)
    u = _unit(rng, 200)
    r = rng.uniform(0.0, 30.0, size=200)
    pts = np.array([0.0, 0.0, 25.0]) + u * r[:, None]
    pts = pts[world.bounds.contains(pts) & (world.bounds.distance_inside(pts) > 1.0)]
    want = world.signed_distance(pts) > fld.safe_distance_m
    np.testing.assert_array_equal(fld.is_safe(pts), want)
