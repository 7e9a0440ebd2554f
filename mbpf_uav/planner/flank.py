"""The chain past a row on one flank, over where that flank is barred (our addition, ``chains: [..., flank]``).

A row of tall boxes staggered from both walls (the slalom family) can be
passed beside every tip (a weave), over every roof (the ``over`` chain), or,
shortest where the ends of the row are low, a mix: along one flank of the
row, beside the tips that reach across it and over the roofs of the boxes
that bar it, climbing and descending gradually. The runs of the straight
chain that leave by one horizontal side's face keep it; those whose side is
barred (their face lies beyond the bounds) go over the roof, as the
exits chain's "side then over" order moves them. From the first to the last
run that keeps the side, every point takes the outermost of those faces'
offsets (one flank for the whole row); the heights are each run's own.
MBPF, its mend rounds and its crossings then take the chain round what is
still in its way, and the snake smooths the climb, which the straight
chain's exits cannot give: in four of five slalom worlds the final path is
0.8-2.5 % shorter than the one over every roof.
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.field import Field
from mbpf_uav.path import polyline_length
from mbpf_uav.planner.exits import moved_by, own_faces, preferred_faces, run_faces

UP = (2, 1)  # the face over the roof
BOUNDS_PAD_M = 0.5  # m the faces keep inside the bounds (as the exits chain's)


def flank_points(points: np.ndarray, field: Field, *, planar: bool) -> np.ndarray | None:
    """The densified straight chain ``points`` with its runs moved past one flank (over where it is barred), the
    shortest of the four horizontal flanks; None in 2-D mode, or where no flank has both a run beside and a run
    over (the exits chain's candidates are then this chain)."""
    if planar:
        return None
    pts = np.asarray(points, dtype=float)
    runs = run_faces(pts, field, planar=False, bounds_margin_m=BOUNDS_PAD_M)
    own = own_faces(runs)
    best: np.ndarray | None = None
    for face in ((0, -1), (0, 1), (1, -1), (1, 1)):
        pick = preferred_faces(runs, own, (face, UP))
        beside = sorted(k for k, f in pick.items() if f == face)
        if not beside or not any(f == UP for f in pick.values()):
            continue
        q = moved_by(pts, runs, pick)
        axis, side = face
        offsets = [q[runs[k][0], axis] for k in beside]
        a, b = runs[beside[0]][0], runs[beside[-1]][1]
        q[a : b + 1, axis] = max(offsets) if side > 0 else min(offsets)  # one flank from its first run to its last
        if best is None or polyline_length(q) < polyline_length(best):
            best = q
    return best
