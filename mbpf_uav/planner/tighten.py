"""Tightening: the smoothed path pulled taut against the obstacles (our addition, after the snake).

The shortcut keeps only vertices the MBPF chain had, and MBPF points settle
a safe zone's width outside the obstacles, so its corners sit wide of them;
the snake's elastic and bending terms pull them in, but stop short where the
shortest path needs a sharp corner. Tightening is line-of-sight shortcutting
made continuous:

1. the path is resampled to about ``spacing_m``: points are inserted on
   longer segments, and a denser path (the snake's) is thinned wherever the
   thinned segment stays free; wider for a path beyond
   ``LIMITS.snake_points`` points;
2. ``pull_string`` keeps the shortest chain of free segments through those
   vertices (joining vertices at most ``FIRST_PULL_REACH`` apart), which is
   resampled again;
3. for at most ``sweeps`` sweeps (fewer once a sweep gains less than
   ``STOP_GAIN``), every interior vertex moves towards the midpoint of its
   two neighbours, the whole way, half or a quarter: the largest move that
   shortens its two segments and leaves both free in the exact test (the
   planning clearance plus ``extra_margin_m``, and the band). The two
   interleaved halves of the vertices move in turn, so each move is judged
   against neighbours that stay put;
4. the vertices a straight segment makes needless are dropped: first those
   of the straight stretches (``_straightened``: a run of vertices each
   within ``STRAIGHT_TOL_M`` of its neighbours' chord becomes one segment,
   where that segment is free), then ``pull_string`` over what is left.
   (On the street grid's taut paths the string pull alone tested about
   1,500 vertex pairs, most of them along the straight stretches.)

Every segment it makes (thinned, pulled or moved) keeps ``extra_margin_m``
beyond the planning clearance: a taut path has the obstacle on the inside of
its corners, where an autopilot flying the waypoints cuts them (case 2 on
the real ArduCopter in AUTO: 1.91 m from the obstacle of a 2.0 m clearance
without it, 2.09 m with 0.5 m). A free path stays free; a colliding one is
returned as it is. Every move is towards a point between two vertices, so
the path stays inside the bounds, and a path at one height (2-D mode) stays
at it.
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.limits import LIMITS
from mbpf_uav.path import arc_lengths, point_segment_distances, polyline_length
from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import TightenConfig
from mbpf_uav.planner.deadline import NEVER, Deadline
from mbpf_uav.planner.shortcut import pull_string
from mbpf_uav.planner.snake import resample
from mbpf_uav.world import World

FRACTIONS = np.array([1.0, 0.5, 0.25])  # of the way to the neighbours' midpoint, largest first
MIN_GAIN_M = 1e-6  # m, a move must shorten the vertex's two segments by more than this
STOP_GAIN = 1e-4  # stop when a sweep shortens the path by less than this fraction of its length
# vertices: the first string pull joins vertices at most this far apart along the path; the sweeps after it take
# in what longer segments would. Against pairs up to shortcut.PULL_PAIRS / n apart (about 30 on the street grid's
# paths): every length of the 120 benchmark worlds within 0.08 %, 3.5 % fewer instructions.
FIRST_PULL_REACH = 8
STRAIGHT_TOL_M = 0.01  # m: a vertex this close to the chord of its two neighbours lies on a straight stretch


def tighten(points: np.ndarray, world: World, config: TightenConfig, *, margin_m: float = 0.1,
            deadline: Deadline = NEVER) -> np.ndarray:
    """Pull a free polyline taut; it stays free with the planning clearance, and what it adds keeps
    ``config.extra_margin_m`` more (a colliding polyline is returned as is).

    Every vertex moves towards the midpoint of two others, so a path at one height (2-D mode) stays at it.
    """
    pts = np.asarray(points, dtype=float)
    c, band = planning_limits(world, pts[0], pts[-1], margin_m)
    if len(pts) < 3 or not np.all(world.segments_free(pts[:-1], pts[1:], c, band_m=band)):
        return pts
    c += config.extra_margin_m  # every segment made here keeps this; those kept from the input keep the planning one
    spacing = max(config.spacing_m, polyline_length(pts) / LIMITS.snake_points)
    v = _thinned(resample(pts, spacing), spacing, world, c, band)
    v = resample(pull_string(v, world, c, band, most_reach=FIRST_PULL_REACH), spacing)
    length = polyline_length(v)
    for _ in range(config.sweeps):
        deadline.check()
        for idx in (np.arange(1, len(v) - 1, 2), np.arange(2, len(v) - 1, 2)):
            if len(idx):
                _move(v, idx, world, c, band)
        now = polyline_length(v)
        if length - now <= STOP_GAIN * now:
            break
        length = now
    return pull_string(_straightened(v, world, c, band), world, c, band)


def _thinned(pts: np.ndarray, spacing_m: float, world: World, c: float, band: float) -> np.ndarray:
    """A free polyline with about one vertex every ``spacing_m`` along it (the snake's is denser).

    A stretch whose thinned segment would not be free keeps all its vertices.
    """
    along = arc_lengths(pts)
    pick = np.unique(np.concatenate([np.searchsorted(along, np.arange(0.0, along[-1], spacing_m)), [len(pts) - 1]]))
    if len(pick) == len(pts):
        return pts
    keep = np.zeros(len(pts), dtype=bool)
    keep[pick] = True
    free = world.segments_free(pts[pick[:-1]], pts[pick[1:]], c, band_m=band)
    for j in np.flatnonzero(~free):
        keep[pick[j] : pick[j + 1] + 1] = True
    return pts[keep]


def _straightened(v: np.ndarray, world: World, c: float, band: float) -> np.ndarray:
    """A free polyline without the vertices of its straight stretches.

    Each run of consecutive interior vertices that lie within ``STRAIGHT_TOL_M`` of the chord of their two
    neighbours is replaced by one segment from the vertex before the run to the vertex after it, where that
    segment is free (clearance ``c``, band ``band`` of the exact test); a run whose segment is not free is kept.
    Dropping vertices never lengthens the path.
    """
    if len(v) < 3:
        return v
    straight = point_segment_distances(v[1:-1], v[:-2], v[2:]) <= STRAIGHT_TOL_M  # interior vertex k + 1
    if not straight.any():
        return v
    edges = np.diff(np.concatenate([[0], straight.astype(np.int8), [0]]))
    first, last = np.flatnonzero(edges == 1) + 1, np.flatnonzero(edges == -1)  # each run: vertices first..last
    free = world.segments_free(v[first - 1], v[last + 1], c, band_m=band)
    keep = np.ones(len(v), dtype=bool)
    for lo, hi in zip(first[free], last[free]):
        keep[lo : hi + 1] = False
    return v[keep]


def _move(v: np.ndarray, idx: np.ndarray, world: World, c: float, band: float) -> None:
    """One half-sweep, in place: each vertex ``idx`` takes the largest allowed move towards its neighbours."""
    prev, nxt, here = v[idx - 1], v[idx + 1], v[idx]
    f, m = len(FRACTIONS), len(idx)
    cand = (here[None] + FRACTIONS[:, None, None] * (0.5 * (prev + nxt) - here)[None]).reshape(-1, 3)  # (F M, 3)
    p_, n_ = np.tile(prev, (f, 1)), np.tile(nxt, (f, 1))
    old = np.tile(np.linalg.norm(here - prev, axis=1) + np.linalg.norm(nxt - here, axis=1), f)
    new = np.linalg.norm(cand - p_, axis=1) + np.linalg.norm(n_ - cand, axis=1)
    k = np.flatnonzero(new < old - MIN_GAIN_M)
    flat_ok = np.zeros(f * m, dtype=bool)
    if len(k):
        both = world.segments_free(np.vstack([p_[k], cand[k]]), np.vstack([cand[k], n_[k]]), c, band_m=band)
        flat_ok[k] = both[: len(k)] & both[len(k) :]
    ok = flat_ok.reshape(f, m)
    moves = np.flatnonzero(ok.any(axis=0))
    if len(moves):
        first = np.argmax(ok[:, moves], axis=0)  # the largest fraction allowed
        v[idx[moves]] = cand.reshape(f, m, 3)[first, moves]
