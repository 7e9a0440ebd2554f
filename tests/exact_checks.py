"""The exact safety check a planner test ends with: the gate, the exact segment test and the exact clearance."""

from __future__ import annotations

import numpy as np

from mbpf_uav.planner import gate
from mbpf_uav.world import World


def assert_exactly_safe(world: World, pts: np.ndarray, start, goal) -> None:
    """``pts`` runs from ``start`` to ``goal``, passes the final gate, and keeps more than the clearance everywhere."""
    assert gate(world, pts, np.asarray(start, float), np.asarray(goal, float)) is None
    assert world.path_free(pts)
    assert world.path_min_clearance(pts) > world.clearance_m
