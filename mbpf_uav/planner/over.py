"""The chain over the obstacles: a second initial chain for MBPF (our addition, ``chains: [..., over]``).

The paper starts MBPF from the straight start-goal segment, and each point
leaves the obstacle it is in by the nearest way out. Across a row of tall
boxes staggered from both sides, that passes every box beside its tip: a
weave that was up to 21 % longer than flying over the row (the slalom
family, seeds 6 and 7 of ten). This chain starts instead from the start,
straight up to a height ``h``, across at ``h`` and straight down to the
goal. ``h`` is a safe zone (plus ``ABOVE_M``) above the highest obstacle near
the straight line that can be flown over, and no higher than ``CEILING_GAP_M``
below the bounds' ceiling. An obstacle can be flown over when its top is more
than the clearance plus ``CEILING_ROOM_M`` below the ceiling. Obstacles too
tall to fly over stay in the chain's way, and MBPF, its mend rounds and its
crossings take it round them as they take the plain chain. The descent never
pulls the chain down: points above the obstacles are already safe, and the
post-processing (shortcut, snake, tightening) straightens the climb.
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.path import points_along
from mbpf_uav.planner.mbpf import initial_points
from mbpf_uav.world import World

ABOVE_M = 0.5  # m beyond the safe zone above the highest obstacle flown over
CEILING_GAP_M = 0.05  # m, the chain's height stays at least this far below the bounds' ceiling
CEILING_ROOM_M = 0.15  # m beyond the clearance between an obstacle's top and the ceiling, to fly over it
LINE_STEP_M = 1.0  # m between the straight line's points whose nearby obstacles are looked at
LINE_MOST = 10_000  # at most this many of them


def over_points(world: World, start: np.ndarray, goal: np.ndarray, n: int, safe_distance_m: float) -> np.ndarray | None:
    """``n`` points from ``start`` up, across and down to ``goal``; None when nothing on the line can be flown over
    (or the line meets nothing)."""
    c = world.clearance_m
    k = int(min(LINE_MOST, max(2, np.ceil(np.linalg.norm(goal - start) / LINE_STEP_M) + 1)))
    near = world.obstacles_near(initial_points(start, goal, k), c)
    ceiling = float(world.bounds.max_m[2])
    tops = [t for t in (world.obstacles[i].z_range_m[1] for i in near) if t < ceiling - c - CEILING_ROOM_M]
    if not tops:
        return None
    top = max(tops)
    h = min(top + safe_distance_m + ABOVE_M, ceiling - CEILING_GAP_M)
    if h <= max(start[2], goal[2]):
        return None  # the line already passes above them: the plain chain is this chain
    return points_along(np.vstack([start, [start[0], start[1], h], [goal[0], goal[1], h], goal]), n)
