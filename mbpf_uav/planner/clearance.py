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


def planning_limits(world: World, start: np.ndarray, goal: np.ndarray, margin_m: float) -> tuple[float, float]:
    """The clearance the post-processing keeps and the band of its exact tests.

    The clearance is the world's plus a margin the endpoints allow (at most
    half their room beyond the world's clearance); the band is ``BAND_M``,
    shrunk to half the room left between that clearance and the nearer
    endpoint. Without the shrinking, an endpoint a hair's breadth beyond the
    clearance (valid by the rule: more than ``clearance_m`` from every
    obstacle) would have every segment from it called blocked by the band.
    """
    c = world.clearance_m
    if not world.obstacles:
        return c, BAND_M
    d = world.signed_distance(np.vstack([start, goal]), reach_m=c + margin_m + 1.0)
    room = float(np.min(d)) - c
    planned = c + max(0.0, min(margin_m, 0.5 * room))
    left = float(np.min(d)) - planned
    return planned, float(min(BAND_M, max(0.0, 0.5 * left)))


def planning_clearance(world: World, start: np.ndarray, goal: np.ndarray, margin_m: float) -> float:
    """The clearance the post-processing keeps: the world's plus a margin the endpoints allow."""
    return planning_limits(world, start, goal, margin_m)[0]
