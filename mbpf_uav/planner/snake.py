"""Snake-MBPF: the path as an active contour with internal energy only (docs/method.md, improvement 3).

    E = sum_i alpha |v[i+1] - v[i]|^2 + beta |v[i+1] - 2 v[i] + v[i-1]|^2,  ends fixed.

Each interior point looks at its 3x3x3 neighbourhood at step ``proximity``
and moves to the position of least energy that is still safe; a sweep that
changes nothing shrinks ``proximity`` by the factor ``variation``, and the
snake stops when ``proximity < final_value``.

Our reading, where the paper is loose: (1) "still in the safe zone" is the
exact test that both segments joining the candidate to its neighbours keep
the clearance plus the planning margin, so the snake never moves a point so
that a neighbouring segment collides; (2) the path is first resampled to
about ``spacing_m`` between points (a shortcut path has too few vertices for
a contour); (3) points are updated in two interleaved halves (odd, then even
indices), each half in one vectorised batch, so every candidate is judged
against neighbours that do not move at the same time; (4) "reduce proximity
by variation" is multiplicative.
"""

from __future__ import annotations

import itertools

import numpy as np

from mbpf_uav.limits import LIMITS
from mbpf_uav.path import polyline_length
from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import SnakeConfig
from mbpf_uav.world import World

_OFFSETS = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)))  # (27, 3), index 13 is (0,0,0)
_STAY = 13
_OFFSET_NORM2 = np.sum(_OFFSETS**2, axis=1)


def resample(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Insert points on every segment so that none is longer than ``spacing_m``."""
    pts = np.asarray(points, dtype=float)
    rows = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing_m)))
        t = np.arange(1, k)[:, None] / k
        rows.append(a + t * (b - a))
        rows.append(b[None])  # exactly b: a + 1 * (b - a) can differ from b in the last bit
    return np.vstack(rows)


def _energy(v: np.ndarray, idx: np.ndarray, step: float, alpha: float, beta: float) -> np.ndarray:
    """Change of the energy if point ``idx[j]`` moved by ``step * _OFFSETS[k]``: (M, 27), 0 at ``_STAY``.

    Every term that involves the point is a squared norm of a linear
    combination in which the point has a fixed coefficient, so the change is
    exactly ``step * grad . o + step**2 * kappa |o|^2`` with the gradient at the
    point and ``kappa`` the sum of the squared coefficients: one small matrix
    product instead of 27 evaluations of every term.
    """
    n = len(v)
    p, prev, nxt = v[idx], v[idx - 1], v[idx + 1]
    has_pp = (idx - 2 >= 0)[:, None]
    has_nn = (idx + 2 <= n - 1)[:, None]
    pp = v[np.maximum(idx - 2, 0)]
    nn = v[np.minimum(idx + 2, n - 1)]
    grad = 2 * alpha * (2 * p - prev - nxt) - 4 * beta * (nxt - 2 * p + prev)
    grad += 2 * beta * has_pp * (p - 2 * prev + pp) + 2 * beta * has_nn * (nn - 2 * nxt + p)
    kappa = 2 * alpha + beta * (4 + has_pp[:, 0] + has_nn[:, 0])
    return step * (grad @ _OFFSETS.T) + step * step * kappa[:, None] * _OFFSET_NORM2[None]


def snake(points: np.ndarray, world: World, config: SnakeConfig, *, margin_m: float = 0.1) -> np.ndarray:
    """Relax a free polyline as an active contour; the result is free with the same clearance.

    Coarse to fine (our addition): the snake runs at 4x, 2x, then 1x
    ``spacing_m`` with ``proximity`` scaled alike, because a fine contour moves a
    long way only over very many sweeps. The coarse passes stop at a quarter of
    their first proximity; only the finest goes down to ``final_value``.
    """
    pts = np.asarray(points, dtype=float)
    c, band = planning_limits(world, pts[0], pts[-1], margin_m)
    v = pts
    # bounded work: the contour has at most LIMITS.snake_points points (a longer path gets a wider spacing)
    spacing = max(config.spacing_m, polyline_length(pts) / LIMITS.snake_points)
    for scale in (4.0, 2.0, 1.0):
        v = resample(v, spacing * scale)
        # the coarse passes only make the big moves; the finest one goes down to final_value
        final = config.final_value if scale == 1.0 else config.proximity * scale / 4.0
        if len(v) >= 3:
            _relax(v, world, config, c, band, config.proximity * scale, final)
    return v


def _relax(v: np.ndarray, world: World, config: SnakeConfig, c: float, band: float, proximity: float,
           final_value: float) -> None:
    """Sweeps of the 3x3x3 search at one resolution, in place."""
    lo, hi = np.asarray(world.bounds.min_m), np.asarray(world.bounds.max_m)
    halves = (np.arange(1, len(v) - 1, 2), np.arange(2, len(v) - 1, 2))
    level_sweeps = 0
    for _ in range(config.max_sweeps):
        if proximity < final_value:
            break
        level_sweeps += 1
        moved = 0
        for idx in halves:
            if len(idx) == 0:
                continue
            cand = v[idx][:, None, :] + proximity * _OFFSETS[None]  # (M, 27, 3)
            energy = _energy(v, idx, proximity, config.alpha, config.beta)
            # Only candidates that lower the energy need the exact test.
            better = energy < energy[:, _STAY : _STAY + 1] - 1e-12
            inb = np.all((cand >= lo) & (cand <= hi), axis=2)
            jj, kk = np.nonzero(better & inb)
            ok = np.zeros(better.shape, dtype=bool)
            if len(jj):
                p = cand[jj, kk]
                m = len(p)
                both = world.segments_free(np.vstack([v[idx[jj] - 1], p]), np.vstack([p, v[idx[jj] + 1]]), c,
                                           band_m=band)
                free = both[:m] & both[m:]
                ok[jj[free], kk[free]] = True
            ok[:, _STAY] = True
            energy = np.where(ok, energy, np.inf)
            best = np.argmin(energy, axis=1)
            move = best != _STAY
            v[idx[move]] = cand[move, best[move]]
            moved += int(move.sum())
        if moved == 0 or level_sweeps >= config.sweeps_per_level:
            proximity *= config.variation
            level_sweeps = 0
