"""The clearance the post-processing stages keep, shared by the shortcut and the snake.

The stages plan with the world's clearance plus a margin (``margin_m``,
shrunk where the start or the goal sits closer than that to an obstacle) and
ask the exact test with a small conservative band, so that the final gate,
which uses the bare clearance and no band, never rejects what they built.
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.world import World

BAND_M = 1e-3  # conservative band of the exact test while planning (the final gate uses none)


def planning_clearance(world: World, start: np.ndarray, goal: np.ndarray, margin_m: float) -> float:
    """The clearance the post-processing keeps: the world's plus a margin the endpoints allow."""
    c = world.clearance_m
    if not world.obstacles:
        return c
    d = world.signed_distance(np.vstack([start, goal]), reach_m=c + margin_m + 1.0)
    room = float(np.min(d)) - c
    return c + max(0.0, min(margin_m, 0.5 * room))
