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


def row_norms(v: np.ndarray) -> np.ndarray:
    """Euclidean norms over the last axis: ``np.linalg.norm(v, axis=-1)`` at a fraction of its call cost
    (these arrays are small and the calls many)."""
    return np.sqrt(np.einsum("...k,...k->...", v, v))


def _value_and_slope(closest: Closest, piece, pa, d, t):
    p = pa + t[:, None] * d
    c, inside = closest(piece, p)
    v = p - c
    n = row_norms(v)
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
    best_all = np.minimum(f0, f1)  # per pair, the smallest sample (the answer without a threshold)
    best_min = float(best_all.min())  # over all pairs, for global_min
    hit = np.zeros(n, dtype=bool)
    # The state of the pairs still undecided, compacted each round (the decided ones leave the arrays).
    idx = np.arange(n)
    lo, hi = np.zeros(n), np.ones(n)
    flo, glo, fhi, ghi = f0, g0, f1, g1
    best = best_all.copy()
    lower = np.where(g0 >= 0.0, f0, np.where(g1 <= 0.0, f1, -np.inf))  # minimum at an end: exact
    piece, pa, d = np.asarray(piece), np.asarray(pa), np.asarray(d)
    for rnd in range(max_rounds + 1):
        # decide what can be decided, keep the rest
        inner = (glo < 0.0) & (ghi > 0.0)
        ts = np.where(inner, (fhi - flo + glo * lo - ghi * hi) / np.where(inner, glo - ghi, 1.0), lo)
        lower = np.maximum(lower, np.where(inner, flo + glo * (ts - lo), lower))
        if threshold is not None:
            newly_hit = best <= threshold + band_m
            hit[idx[newly_hit]] = True
            keep = ~newly_hit & (lower <= threshold)
        elif global_min:
            keep = (lower < best_min) & (best - lower > tol_m)
        else:
            keep = best - lower > tol_m
        if not keep.all():
            best_all[idx[~keep]] = best[~keep]
            idx, lo, hi, flo, glo, fhi, ghi, best, lower = (
                x[keep] for x in (idx, lo, hi, flo, glo, fhi, ghi, best, lower))
            piece, pa, d = piece[keep], pa[keep], d[keep]
        if len(idx) == 0 or rnd == max_rounds:
            break
        w = hi - lo
        if rnd % 3 == 2:
            t = lo + 0.5 * w
        else:
            t = lo - glo * w / (ghi - glo)  # the slope's secant root
            t = np.minimum(np.maximum(t, lo + 1e-3 * w), hi - 1e-3 * w)
        f, g = _value_and_slope(closest, piece, pa, d, t)
        best = np.minimum(best, f)
        best_min = min(best_min, float(f.min()))
        right = g > 0.0  # the minimum is left of t
        lower = np.where(g == 0.0, f, lower)  # a zero slope of a convex function: this is the minimum
        hi, fhi, ghi = np.where(right, t, hi), np.where(right, f, fhi), np.where(right, g, ghi)
        lo, flo, glo = np.where(right, lo, t), np.where(right, flo, f), np.where(right, glo, g)
    if threshold is not None:
        hit[idx] = True  # undecided: never called free
        return hit
    best_all[idx] = best
    return best_all
