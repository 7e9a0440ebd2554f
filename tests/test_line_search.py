"""The tangent-line search that decides segment distances: exact answers, never a false "free"."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mbpf_uav.line_search import segment_minima

CENTRE, RADIUS = np.array([0.0, 0.0, 0.0]), 3.0


def _closest_sphere(piece: np.ndarray, p: np.ndarray):
    v = p - CENTRE
    n = np.linalg.norm(v, axis=1)
    unit = v / np.maximum(n, 1e-12)[:, None]
    return CENTRE + RADIUS * unit, n < RADIUS


def _exact_sphere_distance(a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    t = 0.0 if np.dot(d, d) < 1e-18 else float(np.clip(np.dot(CENTRE - a, d) / np.dot(d, d), 0.0, 1.0))
    return max(float(np.linalg.norm(a + t * d - CENTRE)) - RADIUS, 0.0)


coord = st.floats(-20.0, 20.0, allow_nan=False)
point = st.tuples(coord, coord, coord).map(np.array)


@settings(max_examples=300, deadline=None)
@given(point, point)
def test_minimum_matches_the_closed_form(a: np.ndarray, b: np.ndarray) -> None:
    got = segment_minima(_closest_sphere, np.zeros(1, dtype=int), a[None], (b - a)[None])[0]
    assert abs(got - _exact_sphere_distance(a, b)) < 1e-6


@settings(max_examples=300, deadline=None)
@given(point, point, st.floats(0.0, 5.0))
def test_threshold_answer_agrees_with_the_closed_form(a: np.ndarray, b: np.ndarray, r: float) -> None:
    exact = _exact_sphere_distance(a, b)
    hit = segment_minima(_closest_sphere, np.zeros(1, dtype=int), a[None], (b - a)[None], threshold=r)[0]
    if abs(exact - r) > 1e-7:  # away from a tie, the answer is the truth
        assert hit == (exact <= r)


def test_a_grazing_segment_is_decided_both_ways_at_a_micrometre() -> None:
    # a segment passing 1 um outside, and 1 um inside, a 2 m clearance around the sphere
    for gap, expect_hit in ((1e-6, False), (-1e-6, True)):
        y = RADIUS + 2.0 + gap
        a, d = np.array([[-40.0, y, 0.0]]), np.array([[80.0, 0.0, 0.0]])
        assert segment_minima(_closest_sphere, np.zeros(1, dtype=int), a, d, threshold=2.0)[0] == expect_hit


def test_undecided_pairs_are_called_hits_never_free() -> None:
    a, d = np.array([[-40.0, RADIUS + 2.0 + 1e-3, 0.0]]), np.array([[80.0, 0.0, 0.0]])
    piece = np.zeros(1, dtype=int)
    assert not segment_minima(_closest_sphere, piece, a, d, threshold=2.0)[0]
    assert segment_minima(_closest_sphere, piece, a, d, threshold=2.0, max_rounds=0)[0]


def test_band_turns_a_near_miss_into_a_hit_only_within_the_band() -> None:
    a, d = np.array([[-40.0, RADIUS + 2.0 + 0.01, 0.0]]), np.array([[80.0, 0.0, 0.0]])
    piece = np.zeros(1, dtype=int)
    assert segment_minima(_closest_sphere, piece, a, d, threshold=2.0, band_m=0.05)[0]
    assert not segment_minima(_closest_sphere, piece, a, d, threshold=2.0, band_m=0.001)[0]


def test_global_min_finds_the_smallest_of_many_pairs() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-20, 20, (200, 3))
    b = rng.uniform(-20, 20, (200, 3))
    got = segment_minima(_closest_sphere, np.zeros(200, dtype=int), a, b - a, global_min=True)
    exact = min(_exact_sphere_distance(p, q) for p, q in zip(a, b))
    assert abs(got.min() - exact) < 1e-6
