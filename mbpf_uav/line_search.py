"""The smallest distance from a segment to a convex solid, proved by tangent lines.

Along a segment ``p(t) = a + t d`` (t in [0, 1]) the distance to a convex
solid, ``f(t) = dist(p(t), C)``, is a convex function of ``t``. Outside the
solid it is also continuously differentiable: the gradient of the distance is
the unit vector from the closest point ``c`` to ``p``, so ``f'(t) = u . d``.
A convex function lies above each of its tangent lines, which makes every
evaluation a *proof*: with a bracket ``[lo, hi]`` where ``f'(lo) < 0 <
f'(hi)``, the minimum is inside it and no lower than the point where the two
tangents meet.

Each round evaluates ``f`` and ``f'`` at one new point per pair: the root
of the secant through the two bracket slopes (exact for a quadratic, fast
near a smooth minimum), with a plain bisection every third round so that no
bracket can stall. A threshold question ("is the minimum <= r?") ends as soon
as a sample is <= r (a hit: a real point of the segment is that close) or
the tangent bound exceeds r (free: proved); a minimum ends when sample and
bound agree within ``tol_m``. A pair still undecided after ``max_rounds`` is
called a hit, never free. This replaces a golden-section search that needed
about 13 evaluations per pair for what this decides in 2 to 4.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

MAX_ROUNDS = 64
MIN_TOL_M = 1e-9  # a minimum is reported once sample and proved bound agree this well

# closest(piece indices, points) -> (closest surface points, inside flags)
Closest = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _value_and_slope(closest: Closest, piece, pa, d, t):
    p = pa + t[:, None] * d
    c, inside = closest(piece, p)
    v = p - c
    n = np.linalg.norm(v, axis=1)
    out = inside | (n <= 0.0)
    f = np.where(out, 0.0, n)
    g = np.where(out, 0.0, np.einsum("ij,ij->i", v, d) / np.where(out, 1.0, n))
    return f, g


def segment_minima(closest: Closest, piece: np.ndarray, pa: np.ndarray, d: np.ndarray, *,
                   threshold: float | None = None, band_m: float = 0.0, global_min: bool = False,
                   tol_m: float = MIN_TOL_M, max_rounds: int = MAX_ROUNDS) -> np.ndarray:
    """Per pair i, the minimum over t in [0, 1] of dist(pa[i] + t d[i], piece[i]).

    With ``threshold``: return hit flags instead, True where that minimum is
    <= threshold. ``band_m`` > 0 lets a pair whose best sample is within the
    band above the threshold count as a hit (conservative, faster). With
    ``global_min`` only the smallest minimum over all pairs is wanted: a pair
    stops once its bound exceeds the best sample of any pair, and its entry is
    then only an upper bound of its own minimum.
    """
    n = len(piece)
    if n == 0:
        return np.zeros(0, dtype=bool) if threshold is not None else np.zeros(0)
    # both ends in one evaluation (one call of ``closest`` instead of two: small batches are call-bound)
    f01, g01 = _value_and_slope(closest, np.concatenate([piece, piece]), np.vstack([pa, pa]), np.vstack([d, d]),
                                np.repeat([0.0, 1.0], n))
    f0, f1, g0, g1 = f01[:n], f01[n:], g01[:n], g01[n:]
    lo, hi = np.zeros(n), np.ones(n)
    flo, glo, fhi, ghi = f0, g0, f1, g1
    best = np.minimum(f0, f1)
    lower = np.where(g0 >= 0.0, f0, np.where(g1 <= 0.0, f1, -np.inf))  # minimum at an end: exact
    hit = np.zeros(n, dtype=bool)
    active = np.arange(n)
    for rnd in range(max_rounds + 1):
        # decide what can be decided, keep the rest
        A = active
        inner = (glo[A] < 0.0) & (ghi[A] > 0.0)
        ts = np.where(inner, (fhi[A] - flo[A] + glo[A] * lo[A] - ghi[A] * hi[A])
                      / np.where(inner, glo[A] - ghi[A], 1.0), lo[A])
        bound = np.where(inner, flo[A] + glo[A] * (ts - lo[A]), lower[A])
        lower[A] = np.maximum(lower[A], bound)
        b, lb = best[A], lower[A]
        if threshold is not None:
            newly_hit = b <= threshold + band_m
            hit[A[newly_hit]] = True
            keep = ~newly_hit & (lb <= threshold)
        elif global_min:
            keep = (lb < best.min()) & (b - lb > tol_m)
        else:
            keep = b - lb > tol_m
        active = A[keep]
        if len(active) == 0 or rnd == max_rounds:
            break
        A = active
        w = hi[A] - lo[A]
        if rnd % 3 == 2:
            t = lo[A] + 0.5 * w
        else:
            t = lo[A] - glo[A] * w / (ghi[A] - glo[A])  # the slope's secant root
            t = np.clip(t, lo[A] + 1e-3 * w, hi[A] - 1e-3 * w)
        f, g = _value_and_slope(closest, piece[A], pa[A], d[A], t)
        best[A] = np.minimum(best[A], f)
        right = g > 0.0  # the minimum is left of t
        at_min = g == 0.0
        lower[A[at_min]] = f[at_min]  # a zero slope of a convex function: this is the minimum
        hi[A] = np.where(right, t, hi[A])
        fhi[A], ghi[A] = np.where(right, f, fhi[A]), np.where(right, g, ghi[A])
        lo[A] = np.where(right, lo[A], t)
        flo[A], glo[A] = np.where(right, flo[A], f), np.where(right, glo[A], g)
    if threshold is not None:
        hit[active] = True  # undecided: never called free
        return hit
    return best
