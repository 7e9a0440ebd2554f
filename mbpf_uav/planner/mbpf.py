"""MBPF: independent mobile points that slide down a sigmoid field (docs/method.md, "MBPF").

The chain starts as points spread uniformly on the straight start-goal
segment (``initial_points``). Densified-MBPF (docs/method.md, improvement 1)
inserts extra points after every point in the collision zone at parameter
steps ``lambda = sensitivity, 2 sensitivity, ... < 1`` and keeps those that are
themselves in the collision zone (``densify``). Then every point outside the
safe zone descends the field independently of the others along its
normalised negative gradient until it is inside the safe zone, with start and
goal fixed (``settle``).

Our reading of the step: the paper moves points by fixed normalised gradient
steps. Because our field is a sigmoid of an exact signed distance, the
distance still to go is known, so each step is that distance (plus
``step_overshoot``, at least ``step_min_m``) capped at ``step_max_m``; for a convex obstacle one step usually
lands in the safe zone. Iterations are bounded, and which points settled is
reported, not hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mbpf_uav.field import Field
from mbpf_uav.planner.config import DensifyConfig, PlannerConfig

BOUNDS_PAD_M = 0.05  # m: the descent keeps points this far inside the bounds
STALL_ITERATIONS = 10  # steps without getting STALL_GAIN_M further from the obstacles stop a point
STALL_GAIN_M = 0.01  # m


@dataclass(frozen=True, kw_only=True)
class MbpfReport:
    """Per-point outcome of the descent."""

    converged: np.ndarray  # (N,) bool, True where the point ended in the safe zone
    iterations: np.ndarray  # (N,) int, steps each point took

    @property
    def all_converged(self) -> bool:
        return bool(np.all(self.converged))

    @property
    def fraction_converged(self) -> float:
        return float(np.mean(self.converged)) if len(self.converged) else 1.0


def initial_points(start: np.ndarray, goal: np.ndarray, n: int) -> np.ndarray:
    """``n`` points uniformly on the segment from ``start`` to ``goal`` (both included)."""
    t = np.linspace(0.0, 1.0, max(int(n), 2))
    pts = start[None, :] + t[:, None] * (goal - start)[None, :]
    pts[0], pts[-1] = start, goal  # exactly, not to the last bit
    return pts


def densify(points: np.ndarray, field: Field, config: DensifyConfig) -> np.ndarray:
    """Densified-MBPF: extra points after each point in the collision zone (docs/method.md, improvement 1)."""
    pts = np.asarray(points, dtype=float)
    unsafe = ~field.is_safe(pts)
    lam = np.arange(config.sensitivity, 1.0 - 1e-12, config.sensitivity)
    seg = np.flatnonzero(unsafe[:-1]) if len(lam) else np.zeros(0, dtype=int)  # segments after an unsafe point
    if len(seg) == 0:
        return pts.copy()
    # every candidate of every such segment in one batch, judged at once, kept in chain order
    cand = pts[seg][:, None, :] + lam[None, :, None] * (pts[seg + 1] - pts[seg])[:, None, :]
    keep = ~field.is_safe(cand.reshape(-1, 3)).reshape(len(seg), len(lam))
    after = np.repeat(seg + 1, keep.sum(axis=1))  # inserted before the segment's end point
    return np.insert(pts, after, cand[keep], axis=0)


def settle(points: np.ndarray, field: Field, config: PlannerConfig,
           movable: np.ndarray | None = None) -> tuple[np.ndarray, MbpfReport]:
    """Move every interior point outside the safe zone down the field until it is safe.

    ``movable`` (N,) bool limits the descent to some points (corner mending);
    in 2-D mode (``config.planar``) points move only horizontally.
    """
    pts = np.array(points, dtype=float, copy=True)
    n = len(pts)
    iters = np.zeros(n, dtype=int)
    interior = np.zeros(n, dtype=bool)
    interior[1:-1] = True
    axis = pts[-1] - pts[0]
    if config.planar:
        axis[2] = 0.0
    axis = axis / max(np.linalg.norm(axis), 1e-12)
    fallback = _perpendicular(axis, planar=config.planar)
    active = interior.copy() if movable is None else interior & movable
    lo = np.asarray(field.world.bounds.min_m, float) + BOUNDS_PAD_M
    hi = np.asarray(field.world.bounds.max_m, float) - BOUNDS_PAD_M
    best_e = np.full(n, -np.inf)  # the largest excess each point has reached, and where
    best_at = pts.copy()
    since_best = np.zeros(n, dtype=int)
    reached = np.zeros(n, dtype=bool)  # seen in the safe zone, where it then stayed
    for _ in range(config.max_iterations):
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        e, g = field.excess(pts[idx])
        safe = e > field.e_safe
        active[idx[safe]] = False
        reached[idx[safe]] = True
        gained = e > best_e[idx] + STALL_GAIN_M
        best_e[idx[gained]], best_at[idx[gained]] = e[gained], pts[idx[gained]]
        since_best[idx] = np.where(gained, 0, since_best[idx] + 1)
        # a point that has not got further from the obstacles for STALL_ITERATIONS steps is bouncing
        # between two of them (a gap narrower than the safe zone): it stops, unsettled, at its best
        stalled = ~safe & (since_best[idx] >= STALL_ITERATIONS)
        active[idx[stalled]] = False
        pts[idx[stalled]] = best_at[idx[stalled]]
        keep = ~safe & ~stalled
        idx, e, g = idx[keep], e[keep], g[keep]
        if len(idx) == 0:
            break
        if config.planar:
            g[:, 2] = 0.0  # 2-D mode: the height stays
        norm = np.linalg.norm(g, axis=1)
        g[norm < 1e-9] = fallback  # a point exactly on a medial axis: leave sideways
        g /= np.maximum(np.linalg.norm(g, axis=1), 1e-12)[:, None]
        step = np.clip((1.0 + config.step_overshoot) * (field.e_safe - e) + config.step_min_m, config.step_min_m,
                       config.step_max_m)
        # the bounds stop the descent (a point pushed up against the ceiling stays inside, unsettled)
        moved = np.clip(pts[idx] + step[:, None] * g, lo, hi)
        iters[idx] += 1
        # a point the bounds held exactly where it was would take the same step again: it stays unsettled
        active[idx[np.all(moved == pts[idx], axis=1)]] = False
        pts[idx] = moved
    # a point that stopped was judged where it stopped (safe, or stalled, or held by the bounds: not safe);
    # only those the iteration bound stopped moved since they were last judged
    judged = interior if movable is None else interior & movable  # the others did not move
    converged = reached | ~judged
    if np.any(active):
        converged[active] = field.is_safe(pts[active])
    return pts, MbpfReport(converged=converged, iterations=iters)


def _perpendicular(axis: np.ndarray, *, planar: bool = False) -> np.ndarray:
    """A unit vector perpendicular to ``axis``, preferring up (horizontal in 2-D mode)."""
    if planar:
        v = np.array([-axis[1], axis[0], 0.0])
        return v / max(np.linalg.norm(v), 1e-12)
    up = np.array([0.0, 0.0, 1.0])
    v = up - np.dot(up, axis) * axis
    if np.linalg.norm(v) < 1e-6:
        v = np.array([0.0, 1.0, 0.0]) - axis[1] * axis
    return v / np.linalg.norm(v)
