"""Snake-MBPF: the path as an active contour (docs/method.md, improvement 3).

    E = sum_i alpha |v[i+1] - v[i]|^2 + beta |v[i+1] - 2 v[i] + v[i-1]|^2 + gamma sum_i P(v[i]),  ends fixed.

Each interior point looks at its 3x3x3 neighbourhood (3x3 in the plane in
2-D mode) at step ``proximity`` and moves to the position of least energy; a
sweep that changes nothing shrinks ``proximity`` by the factor ``variation``,
and the snake stops when ``proximity < final_value``.

The external (potential) energy ``P`` is what lets the snake alone repair a
colliding chain, as in the paper's case 2. Our reading: ``P`` has the level
sets of the MBPF field (the signed distance) with a linear profile,
``P(p) = max(0, c + h - d(p))`` (metres of penetration into the collision
zone, ``c`` the planning clearance, ``h`` half the contour spacing), so the
push does not fade deep inside an obstacle as a sigmoid does; and it acts
only on points next to a colliding segment. By the spacing, a segment that
collides has an end point with ``P > 0``.

Our reading, where the paper is loose: (1) a segment that is free stays
free: a candidate is refused when it makes a free segment next to it collide
(the exact test with the clearance plus the planning margin), so on a free
path the snake only shortens and smooths; (2) the path is first resampled to
about ``spacing_m`` between points (a shortcut path has too few vertices for
a contour), at most ``LIMITS.snake_points`` points; (3) points are updated in
two interleaved halves (odd, then even indices), each half in one vectorised
batch, so every candidate is judged against neighbours that do not move at
the same time; (4) "reduce proximity by variation" is multiplicative; (5) it
runs coarse to fine, at ``SCALES`` times the spacing.
"""

from __future__ import annotations

import itertools

import numpy as np

from mbpf_uav.limits import LIMITS
from mbpf_uav.path import polyline_length
from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import SnakeConfig
from mbpf_uav.planner.deadline import NEVER, Deadline
from mbpf_uav.world import World

_OFFSETS_3D = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)))  # (27, 3), index 13 is (0,0,0)
_OFFSETS_2D = np.array([(x, y, 0.0) for x, y in itertools.product((-1.0, 0.0, 1.0), repeat=2)])  # (9, 3), 4 stays
SCALES = (4.0, 2.0, 1.0)  # coarse-to-fine resampling: the spacing is this times spacing_m in turn
COARSE_STOP = 0.25  # a coarse pass stops at this fraction of its first proximity


def resample(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Insert points on every segment so that none is longer than ``spacing_m``."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return pts.copy()
    a, b = pts[:-1], pts[1:]
    k = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / spacing_m).astype(int))  # pieces per segment
    seg = np.repeat(np.arange(len(a)), k)  # per output point after the first: its segment ...
    j = np.arange(len(seg)) - np.repeat(np.cumsum(k) - k, k) + 1  # ... and its place on it, 1..k
    kk = k[seg]
    out = a[seg] + (j / kk)[:, None] * (b[seg] - a[seg])
    end = j == kk
    out[end] = b[seg[end]]  # exactly b: a + 1 * (b - a) can differ from b in the last bit
    return np.vstack([pts[:1], out])


def _energy(v: np.ndarray, idx: np.ndarray, step: float, alpha: float, beta: float,
            offsets: np.ndarray) -> np.ndarray:
    """Change of the internal energy if point ``idx[j]`` moved by ``step * offsets[k]``: (M, K).

    Every term that involves the point is a squared norm of a linear
    combination in which the point has a fixed coefficient, so the change is
    exactly ``step * grad . o + step**2 * kappa |o|^2`` with the gradient at the
    point and ``kappa`` the sum of the squared coefficients: one small matrix
    product instead of K evaluations of every term.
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
    return step * (grad @ offsets.T) + step * step * kappa[:, None] * np.sum(offsets**2, axis=1)[None]


def snake(points: np.ndarray, world: World, config: SnakeConfig, *, margin_m: float = 0.1,
          planar: bool = False, deadline: Deadline = NEVER) -> np.ndarray:
    """Relax a polyline as an active contour.

    A free input stays free with the planning clearance; a colliding one is
    pushed out of the obstacles by the external energy where it can be (the
    caller checks the result). Coarse to fine (our addition): the snake runs
    at ``SCALES`` times ``spacing_m`` with ``proximity`` scaled alike, because a
    fine contour moves a long way only over very many sweeps. The coarse
    passes stop at ``COARSE_STOP`` of their first proximity; only the finest
    goes down to ``final_value``.
    """
    pts = np.asarray(points, dtype=float)
    c, band = planning_limits(world, pts[0], pts[-1], margin_m)
    v = pts
    # bounded work: the contour has at most LIMITS.snake_points points (a longer path gets a wider spacing)
    spacing = max(config.spacing_m, polyline_length(pts) / LIMITS.snake_points)
    offsets = _OFFSETS_2D if planar else _OFFSETS_3D
    for scale in SCALES:
        v = resample(v, spacing * scale)
        final = config.final_value if scale == SCALES[-1] else config.proximity * scale * COARSE_STOP
        if len(v) >= 3:
            _relax(v, world, config, c, band, config.proximity * scale, final, offsets,
                   zone_m=0.5 * spacing * scale, deadline=deadline)
    return v


def _relax(v: np.ndarray, world: World, config: SnakeConfig, c: float, band: float, proximity: float,
           final_value: float, offsets: np.ndarray, *, zone_m: float, deadline: Deadline,
           skip_unchanged: bool = True) -> None:
    """Sweeps of the neighbourhood search at one resolution, in place.

    ``skip_unchanged`` (False only to check that it changes nothing): points whose energy window did
    not move since they were last judged at this proximity are not judged again.
    """
    lo, hi = np.asarray(world.bounds.min_m), np.asarray(world.bounds.max_m)
    stay = int(np.flatnonzero(np.all(offsets == 0.0, axis=1))[0])
    halves = (np.arange(1, len(v) - 1, 2), np.arange(2, len(v) - 1, 2))
    reach = c + zone_m

    def penetration(p: np.ndarray) -> np.ndarray:
        return np.maximum(0.0, reach - world.signed_distance(p, reach_m=reach + 1.0))

    level_sweeps = 0
    seg_free = world.segments_free(v[:-1], v[1:], c, band_m=band)  # segment k joins v[k] and v[k + 1]
    # A point whose energy window (itself and two neighbours each side) has not moved since it was last
    # judged at this proximity would be judged the same again, and stay: it is skipped. Ticks count halves.
    tick, level_tick = 0, 0
    last_move = np.full(len(v) + 4, -1)  # padded by 2 each side: last_move[j + 2] is point j's
    last_judged = np.full(len(v), -1)
    for _ in range(config.max_sweeps):
        if proximity < final_value:
            break
        deadline.check()
        level_sweeps += 1
        moved = 0
        for idx in halves:
            tick += 1
            window = np.max(np.stack([last_move[idx + k] for k in range(5)]), axis=0) if len(idx) else idx
            if skip_unchanged:
                idx = idx[(window >= last_judged[idx]) | (last_judged[idx] <= level_tick)]
            if len(idx) == 0:
                continue
            last_judged[idx] = tick
            before, after = seg_free[idx - 1], seg_free[idx]
            hot = ~(before & after)  # next to a colliding segment: the external energy acts
            cand = v[idx][:, None, :] + proximity * offsets[None]  # (M, K, 3)
            energy = _energy(v, idx, proximity, config.alpha, config.beta, offsets)
            if np.any(hot) and config.gamma > 0:
                h = np.flatnonzero(hot)
                pen = penetration(cand[h].reshape(-1, 3)).reshape(len(h), -1)
                energy[h] += config.gamma * (pen - pen[:, stay : stay + 1])
            # Only candidates that lower the energy need the exact test.
            better = energy < energy[:, stay : stay + 1] - 1e-12
            inb = np.all((cand >= lo) & (cand <= hi), axis=2)
            jj, kk = np.nonzero(better & inb)
            ok = np.zeros(better.shape, dtype=bool)
            new_before = np.zeros(better.shape, dtype=bool)
            new_after = np.zeros(better.shape, dtype=bool)
            if len(jj):
                p = cand[jj, kk]
                m = len(p)
                both = world.segments_free(np.vstack([v[idx[jj] - 1], p]), np.vstack([p, v[idx[jj] + 1]]), c,
                                           band_m=band)
                # a free segment must stay free; a colliding one may stay colliding (the energy pushes it out)
                good = (both[:m] | ~before[jj]) & (both[m:] | ~after[jj])
                ok[jj[good], kk[good]] = True
                new_before[jj, kk], new_after[jj, kk] = both[:m], both[m:]
            ok[:, stay] = True
            energy = np.where(ok, energy, np.inf)
            best = np.argmin(energy, axis=1)
            move = np.flatnonzero(best != stay)
            v[idx[move]] = cand[move, best[move]]
            seg_free[idx[move] - 1] = new_before[move, best[move]]
            seg_free[idx[move]] = new_after[move, best[move]]
            last_move[idx[move] + 2] = tick
            moved += len(move)
        if moved == 0 or level_sweeps >= config.sweeps_per_level:
            proximity *= config.variation
            level_sweeps, level_tick = 0, tick
