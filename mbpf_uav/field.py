"""The sigmoid potential field of MBPF (docs/method.md, "MBPF").

We read the paper's "sigmoid field" as a sigmoid of the signed distance to
the nearest obstacle, so its level sets follow every obstacle's shape and
``safe_zone`` maps exactly to metres (docs/method.md, "Our reading"):

    phi(p) = 1 / (1 + exp(k * e(p))),   e(p) = d(p) - clearance_m

with ``d`` the exact signed distance to the nearest obstacle (``World``) and
``k`` the steepness (1/m). ``phi`` is 1/2 on the inflated surface, close to 1
inside, falling to 0 away from it, and

    phi(p) < s   <=>   d(p) > clearance_m + ln(1/s - 1) / k

which is ``safe_distance_m``. Taking the nearest obstacle (the max of the
obstacles' potentials) rather than their sum keeps that mapping exact and
avoids the flat ridge that a sum builds in narrow gaps (docs/method.md, "Our
reading" of MBPF). The bounds enter as one more "obstacle" whose offset is chosen so
that the safe zone ends ``bounds_margin_m`` inside them, whatever ``s``.
Obstacles farther than ``safe_distance_m`` + 1 m are not evaluated: they
cannot change whether a point is safe.
"""

from __future__ import annotations

import math

import numpy as np

from mbpf_uav.line_search import row_norms
from mbpf_uav.world import World


def safe_distance_m(clearance_m: float, safe_zone: float, steepness_per_m: float) -> float:
    """Distance from an obstacle's surface beyond which the field is below ``safe_zone``."""
    return clearance_m + math.log(1.0 / safe_zone - 1.0) / steepness_per_m


def safe_zone_for_distance(distance_m: float, clearance_m: float, steepness_per_m: float) -> float:
    """Inverse of ``safe_distance_m``: the safe_zone value whose boundary lies at ``distance_m``."""
    return 1.0 / (1.0 + math.exp(steepness_per_m * (distance_m - clearance_m)))


class Field:
    """Sigmoid potential of a ``World``: value and analytic gradient for (N, 3) points."""

    def __init__(self, world: World, *, safe_zone: float, steepness_per_m: float = 1.0,
                 bounds_margin_m: float = 0.5) -> None:
        if not 0.0 < safe_zone < 0.5:
            raise ValueError(f"safe_zone must be in (0, 0.5), got {safe_zone}")
        self.world = world
        self.safe_zone = float(safe_zone)
        self.k = float(steepness_per_m)
        self.e_safe = math.log(1.0 / safe_zone - 1.0) / self.k  # e above this is safe
        self.safe_distance_m = world.clearance_m + self.e_safe
        self._bounds_offset = bounds_margin_m - self.e_safe  # bounds are safe from margin inward
        self._reach = self.safe_distance_m + 1.0
        self._lo = np.asarray(world.bounds.min_m, dtype=float)
        self._hi = np.asarray(world.bounds.max_m, dtype=float)

    def excess(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e(p)`` (m) and its gradient ``de/dp`` (unit where defined), for (N, 3) points."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        n = len(pts)
        d, closest, _ = self.world.nearest(pts, self._reach, owners=False)
        e_obs = d - self.world.clearance_m
        diff = pts - closest
        norm = row_norms(diff)
        ok = np.isfinite(d) & (norm > 1e-12)
        g_obs = np.where(ok[:, None], np.sign(d)[:, None] * diff / np.where(ok, norm, 1.0)[:, None], 0.0)

        walls = np.concatenate([pts - self._lo, self._hi - pts], axis=1)  # (N, 6)
        w = np.argmin(walls, axis=1)
        rows = np.arange(n)
        e_b = walls[rows, w] - self._bounds_offset
        use_b = e_b < e_obs
        e = np.where(use_b, e_b, e_obs)
        g = g_obs
        if np.any(use_b):  # a wall nearer than every obstacle: its inward normal
            b = np.flatnonzero(use_b)
            g[b] = 0.0
            g[b, w[b] % 3] = np.where(w[b] < 3, 1.0, -1.0)
        return e, g

    def value(self, points: np.ndarray) -> np.ndarray:
        """Potential in [0, 1) for (N, 3) points (obstacles beyond the safe distance + 1 m count as 0)."""
        e, _ = self.excess(points)
        return _sigmoid(-self.k * e)

    def value_and_gradient(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Potential (N,) and its analytic gradient (N, 3) (1/m)."""
        e, g = self.excess(points)
        phi = _sigmoid(-self.k * e)
        return phi, (-self.k * phi * (1.0 - phi))[:, None] * g

    def is_safe(self, points: np.ndarray) -> np.ndarray:
        """True where the potential is below ``safe_zone`` (computed on e, without rounding)."""
        e, _ = self.excess(points)
        return e > self.e_safe


def _sigmoid(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x, dtype=float)
    pos = x >= 0
    out[pos] = 1.0 / (1.0 + np.exp(-x[pos]))
    ex = np.exp(x[~pos])
    out[~pos] = ex / (1.0 + ex)
    return out
