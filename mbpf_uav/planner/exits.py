"""Coherent exits and corner mending for the MBPF chain (our addition to MBPF, docs/method.md).

Plain MBPF moves every point on its own, so the points inside one obstacle
leave it through different faces (the front, the back and a side of a
block; both faces of a thin wall), and the segments between them cut through
the obstacle. Before the descent, ``leave_together`` takes every run of
consecutive chain points in the collision zone of the obstacles (one
obstacle, or several close ones whose zones touch) and moves the whole run
onto one face of the box that bounds those obstacles grown by the safe
distance: the face (sides and roof included, never outside the bounds) that
leaves the chain, entry point -> run -> exit point, with the fewest colliding
segments and then the shortest. After the descent, ``mend_corners`` inserts
points on every segment that still cuts a corner and lets them descend too;
a span of segments that still crosses an obstacle after that is resampled
and offered every way round it (``crossing_options``), and the caller keeps
the shortest that descends collision-free.
"""

from __future__ import annotations

import weakref

import numpy as np

from mbpf_uav.field import Field
from mbpf_uav.path import arc_lengths, points_along, polyline_length
from mbpf_uav.world import Box, Cylinder, Prism, Sphere, World, YawedBox

EXIT_PAD_M = 0.05  # m beyond the safe distance where a run is placed on its face
CLUSTER_GAP_SAFE = 4.0  # runs closer than this many safe distances along the chain form one cluster
MEND_POINTS = 3  # points inserted on a segment that still cuts a corner, per round
CROSS_SPACING_M = 1.0  # m: a span that still crosses an obstacle is resampled to about this spacing ...
CROSS_MOST_POINTS = 60  # ... with at most this many points
CROSS_ALONG = 0.9  # a face across a span whose direction is this close (cosine) to the face's axis is not tried
# a way onto a face that a neighbour blocks is also offered in the gap between the two: the run is tried at this
# many offsets from the grown face back to the clearance, and placed where it is furthest from every obstacle
GAP_STEPS = 12
GAP_SIDE = 2  # a gap way's face is (axis, GAP_SIDE * side): the gap beyond that face of the obstacle


def solid_box(ob) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box ``(lo (3,), hi (3,))`` of a solid (m)."""
    if isinstance(ob, Sphere):
        c = np.asarray(ob.center_m, float)
        return c - ob.radius_m, c + ob.radius_m
    if isinstance(ob, Cylinder):
        c = np.asarray(ob.center_m, float)
        return (np.array([c[0] - ob.radius_m, c[1] - ob.radius_m, ob.z_min_m]),
                np.array([c[0] + ob.radius_m, c[1] + ob.radius_m, ob.z_max_m]))
    if isinstance(ob, Box):
        return np.asarray(ob.min_m, float), np.asarray(ob.max_m, float)
    assert isinstance(ob, (YawedBox, Prism))
    fp = ob.footprint()
    z0, z1 = ob.z_range_m
    return np.array([*fp.min(axis=0), z0]), np.array([*fp.max(axis=0), z1])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` index of every run of consecutive True values."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


# per field: run_faces' answers by (points, planar, bounds margin). The densified straight chain is asked about
# by the exits chain, the side chains (``aside.side_ties``) and the flank chain; it is worked out once.
_FACES: weakref.WeakKeyDictionary[Field, dict] = weakref.WeakKeyDictionary()


def run_faces(pts: np.ndarray, field: Field, *, planar: bool, bounds_margin_m: float):
    """Every run of chain points in a collision zone and the faces it may move to.

    Returns a list, one entry per run: ``(i0, i1, faces)`` where ``faces`` maps
    ``(axis, side)`` (side -1 low, +1 high) to ``(key, moved run)``, ``key``
    being (colliding segments, length) of entry point -> run -> exit point.
    A face beyond the bounds is pulled back to them when that still leaves
    more than the clearance (plus ``EXIT_PAD_M``) to the obstacles' box: a roof
    just under the ceiling is still a way over (the descent then stops at the
    bounds, see ``mbpf.settle``). The same question of the same field is
    answered from memory: callers must not change what it returns.
    """
    pts = np.asarray(pts, dtype=float)
    memo = _FACES.setdefault(field, {})
    key = (pts.shape, pts.tobytes(), planar, bounds_margin_m)
    if key not in memo:
        memo[key] = _run_faces(pts, field, planar=planar, bounds_margin_m=bounds_margin_m)
    return memo[key]


def _run_faces(pts: np.ndarray, field: Field, *, planar: bool, bounds_margin_m: float):
    world: World = field.world
    reach = field.safe_distance_m + 1.0
    d, _, owner = world.nearest(pts, reach)
    zone = (d - world.clearance_m <= field.e_safe) & (owner >= 0)
    zone[0] = zone[-1] = False
    lo_b = np.asarray(world.bounds.min_m, float) + bounds_margin_m
    hi_b = np.asarray(world.bounds.max_m, float) - bounds_margin_m
    grow = field.safe_distance_m + EXIT_PAD_M
    least = world.clearance_m + EXIT_PAD_M
    axes = (0, 1) if planar else (0, 1, 2)
    moves = []  # (run, face, moved run, entry -> run -> exit): every face of every run, tested in one batch
    runs = _runs(zone)
    for n, (i0, i1) in enumerate(runs):
        boxes = [solid_box(world.solids[o]) for o in np.unique(owner[i0 : i1 + 1])]
        raw_lo = np.min([b[0] for b in boxes], axis=0)
        raw_hi = np.max([b[1] for b in boxes], axis=0)
        run = pts[i0 : i1 + 1]
        for axis in axes:
            for side in (-1, 1):
                if side < 0:
                    face = max(raw_lo[axis] - grow, lo_b[axis])
                    if raw_lo[axis] - face < least:
                        continue
                else:
                    face = min(raw_hi[axis] + grow, hi_b[axis])
                    if face - raw_hi[axis] < least:
                        continue
                q = run.copy()
                q[:, axis] = face
                moves.append((n, (axis, side), q, np.vstack([pts[i0 - 1 : i0], q, pts[i1 + 1 : i1 + 2]])))
    faces: list[dict] = [{} for _ in runs]
    if moves:
        free = world.segments_free(np.vstack([c[:-1] for *_, c in moves]), np.vstack([c[1:] for *_, c in moves]))
        hits = np.split(~free, np.cumsum([len(c) - 1 for *_, c in moves])[:-1])
        for (n, face, q, chain), h in zip(moves, hits):
            faces[n][face] = ((int(np.count_nonzero(h)), polyline_length(chain)), q)
    return [(i0, i1, f) for (i0, i1), f in zip(runs, faces)]


def leave_together(points: np.ndarray, field: Field, *, planar: bool = False,
                   bounds_margin_m: float = 0.5) -> tuple[np.ndarray, int]:
    """Move every run of chain points in an obstacle's collision zone onto one face; ``(points, runs moved)``.

    Each run takes its own best face: the fewest colliding segments, then the
    shortest (see ``exit_candidates`` for the choices made across runs).
    """
    pts, moved, _ = exit_candidates(points, field, planar=planar, bounds_margin_m=bounds_margin_m)[0]
    return pts, moved


def _preferences(planar: bool) -> list[tuple[tuple[int, int], ...]]:
    """Orders of face preference tried across all runs: ``(axis, side)`` first, then the next...

    Over the top; under; and each horizontal side, alone and with over the top
    where that side is barred (a row of blocks, each reaching one wall).
    """
    up, down = (2, 1), (2, -1)
    sides = [(axis, side) for axis in (0, 1) for side in (-1, 1)]
    if planar:
        return [(f,) for f in sides]
    return [(up,), (down,)] + [order for f in sides for order in ((f,), (f, up))]


def exit_candidates(points: np.ndarray, field: Field, *, planar: bool = False,
                    bounds_margin_m: float = 0.5) -> list[tuple[np.ndarray, int, str]]:
    """The chain with its runs moved out, in every consistent way: ``[(points, runs moved, label), ...]``.

    The first entry lets each run pick its own best face (``leave_together``).
    Then, where runs are neighbours (closer than ``CLUSTER_GAP_SAFE`` safe
    distances along the chain), for each order of face preference
    (``_preferences``) one chain in which every such run leaves by the first
    face of the order it can (with no more colliding segments than its own
    best), the others keeping their own best: a run that picks its side alone
    passes a row of staggered blocks by alternate sides, while one climb over
    the row, or one consistent side, is shorter. Each such chain comes three
    ways: as is, with the gaps between runs blended (``_blend_gaps``), and
    with one envelope per cluster (``_envelope``). Duplicates are left out;
    the caller judges the candidates after the descent.
    """
    pts = np.array(points, dtype=float, copy=True)
    if len(pts) < 3 or not field.world.obstacles:
        return [(pts, 0, "own")]
    runs = run_faces(pts, field, planar=planar, bounds_margin_m=bounds_margin_m)
    own = own_faces(runs)
    choices, orders = [own], []
    # only runs with a neighbour closer than the cluster gap along the chain choose together
    arc = arc_lengths(pts)
    gap_m = CLUSTER_GAP_SAFE * field.safe_distance_m
    close = [arc[b[0]] - arc[a[1]] <= gap_m for a, b in zip(runs[:-1], runs[1:])]
    together = {k for k in own if (k > 0 and close[k - 1]) or (k < len(runs) - 1 and close[k])}
    if together:
        for order in _preferences(planar):
            pick = preferred_faces(runs, own, order, among=together)
            if pick not in choices:
                choices.append(pick)
                orders.append(order)
    out = []
    for n, pick in enumerate(choices):
        q = moved_by(pts, runs, pick)
        label = "own" if n == 0 else "prefer " + " then ".join(_face_name(f) for f in orders[n - 1])
        out.append((q, len(pick), label))
        if len(pick) >= 2:
            spans = [runs[k][:2] for k in sorted(pick)]
            out.append((_blend_gaps(pts, q, spans), len(pick), label + ", gaps blended"))
            env = _envelope(pts, q, [(runs[k][0], runs[k][1], pick[k]) for k in sorted(pick)],
                            CLUSTER_GAP_SAFE * field.safe_distance_m)
            if env is not None:
                out.append((env, len(pick), label + ", cluster envelope"))
    return out


def own_faces(runs: list) -> dict[int, tuple[int, int]]:
    """Each run's own best face (fewest colliding segments, then shortest), by run index (of ``run_faces``);
    a run with no face is left out."""
    return {k: min(faces, key=lambda f: faces[f][0]) for k, (_, _, faces) in enumerate(runs) if faces}


def preferred_faces(runs: list, own: dict[int, tuple[int, int]], order: tuple[tuple[int, int], ...], *,
                    among: set[int] | None = None) -> dict[int, tuple[int, int]]:
    """Each run's face under the preference ``order``: the first face of the order it has with no more
    colliding segments than its own best (``own``), else its own; runs not ``among`` (None: all) keep their own."""
    pick = {}
    for k, face in own.items():
        faces = runs[k][2]
        if among is None or k in among:
            face = next((f for f in order if f in faces and faces[f][0][0] <= faces[face][0][0]), face)
        pick[k] = face
    return pick


def moved_by(pts: np.ndarray, runs: list, pick: dict[int, tuple[int, int]]) -> np.ndarray:
    """A copy of the chain ``pts`` with each run of ``pick`` moved onto its picked face."""
    q = pts.copy()
    for k, face in pick.items():
        i0, i1, faces = runs[k]
        q[i0 : i1 + 1] = faces[face][1]
    return q


def _envelope(pts: np.ndarray, moved: np.ndarray, spans: list[tuple[int, int, tuple[int, int]]],
              gap_m: float) -> np.ndarray | None:
    """One offset for a whole cluster of runs: every face its runs use, applied to all its points.

    Runs whose gap along the chain is under ``gap_m`` form a cluster; from its
    first point to its last (gaps included) each coordinate a run's face sets
    takes the outermost such face of the cluster (a row passed over some roofs
    and beside other blocks: one line above the highest roof, beside the
    furthest side). None where no cluster has two runs, or one cluster's
    runs leave one axis by both sides.
    """
    q = moved.copy()
    arc = arc_lengths(pts)
    clusters, cur = [], [spans[0]]
    for span in spans[1:]:
        if arc[span[0]] - arc[cur[-1][1]] <= gap_m:
            cur.append(span)
        else:
            clusters.append(cur)
            cur = [span]
    clusters.append(cur)
    changed = False
    for cl in clusters:
        if len(cl) < 2:
            continue
        faces = {f for _, _, f in cl}
        if any((axis, -side) in faces for axis, side in faces):
            return None
        a, b = cl[0][0], cl[-1][1]
        for axis, side in faces:
            vals = [moved[i0, axis] for i0, _, f in cl if f == (axis, side)]
            q[a : b + 1, axis] = max(vals) if side > 0 else min(vals)
        changed = True
    return q if changed else None


def _face_name(face: tuple[int, int]) -> str:
    return ("-" if face[1] < 0 else "+") + "xyz"[face[0]]


def _blend_gaps(pts: np.ndarray, moved: np.ndarray, spans: list[tuple[int, int]]) -> np.ndarray:
    """``moved`` with the free points between two moved runs shifted too, blending the runs' shifts.

    Between run ``(a0, a1)`` and the next ``(b0, b1)``, point ``j`` moves by
    ``(1 - t) shift[a1] + t shift[b0]``, ``t`` its arc-length fraction of the
    gap: the chain then stays up on a row's roofs (or out on its side) from
    one block to the next instead of dipping back to the straight line.
    """
    q = moved.copy()
    shift = moved - pts
    for (_, a1), (b0, _) in zip(spans[:-1], spans[1:]):
        if b0 - a1 < 2:
            continue
        seg = np.linalg.norm(np.diff(pts[a1 : b0 + 1], axis=0), axis=1)
        t = np.cumsum(seg)[:-1] / max(seg.sum(), 1e-12)
        q[a1 + 1 : b0] = pts[a1 + 1 : b0] + (1 - t)[:, None] * shift[a1] + t[:, None] * shift[b0]
    return q


def crossing_options(span: np.ndarray, field: Field, *, planar: bool = False,
                     bounds_margin_m: float = 0.5) -> list[tuple[tuple[int, int] | None, np.ndarray]]:
    """The ways round an obstacle for a span of the chain that still crosses it, shortest first.

    ``span`` runs from a settled point to a settled point through segments
    that collide. It is resampled every ``CROSS_SPACING_M`` (at most
    ``CROSS_MOST_POINTS``), and the points in a collision zone move onto one
    face, as coherent exits move a run (``run_faces``): with one run, each
    face, except the two across the span's own direction (they leave the
    crossing where it is); with several, the chains of ``exit_candidates``.
    Where a neighbour blocks a face (the run placed there collides), the run
    is also offered in the gap between the two (``_in_gap``): a slot in a
    wall, a lane between two trees, narrower than the safe zone. Returns
    ``[(face (axis, side), (axis, GAP_SIDE * side) for a gap way, or None for
    a chain of several runs, points), ...]`` by length before the descent;
    the ends are ``span``'s.
    """
    pts = np.asarray(span, dtype=float)
    length = float(arc_lengths(pts)[-1])
    sub = points_along(pts, int(min(CROSS_MOST_POINTS, max(3, np.ceil(length / CROSS_SPACING_M)))) + 1)
    runs = run_faces(sub, field, planar=planar, bounds_margin_m=bounds_margin_m)
    out: list[tuple[tuple[int, int] | None, np.ndarray]] = []
    if len(runs) == 1:
        i0, i1, faces = runs[0]
        way = (sub[-1] - sub[0]) / max(length, 1e-12)
        for face, ((hits, _), moved) in faces.items():
            if abs(way[face[0]]) >= CROSS_ALONG:
                continue
            q = sub.copy()
            q[i0 : i1 + 1] = moved
            out.append((face, q))
            gap = _in_gap(moved, face, field) if hits else None
            if gap is not None:
                q = sub.copy()
                q[i0 : i1 + 1] = gap
                out.append(((face[0], GAP_SIDE * face[1]), q))
    elif runs:
        out = [(None, q) for q, _, _ in exit_candidates(sub, field, planar=planar, bounds_margin_m=bounds_margin_m)]
    return sorted(out, key=lambda o: polyline_length(o[1]))


def _in_gap(moved: np.ndarray, face: tuple[int, int], field: Field) -> np.ndarray | None:
    """The run ``moved`` onto ``face`` pulled back towards the obstacle to where it is furthest from every
    obstacle (``GAP_STEPS`` offsets, from the grown face to the clearance), or None when that is the grown face
    itself or no offset keeps more than the clearance (plus ``EXIT_PAD_M``)."""
    world = field.world
    axis, side = face
    least = world.clearance_m + EXIT_PAD_M
    at = moved[0, axis] - side * np.linspace(0.0, field.safe_distance_m - world.clearance_m, GAP_STEPS)
    trial = np.repeat(moved[None], GAP_STEPS, axis=0)
    trial[:, :, axis] = at[:, None]
    d, _, _ = world.nearest(trial.reshape(-1, 3), field.safe_distance_m + 1.0, owners=False)
    room = d.reshape(GAP_STEPS, -1).min(axis=1)
    k = int(np.argmax(room))
    return trial[k] if k > 0 and room[k] > least else None


def mend_corners(points: np.ndarray, colliding: np.ndarray):
    """The chain with ``MEND_POINTS`` evenly spaced points inserted on every segment ``colliding`` marks.

    Returns ``(points, inserted mask)``, the mask marking the new points so the
    caller lets only them descend.
    """
    pts = np.asarray(points, dtype=float)
    k = np.flatnonzero(colliding)
    t = np.arange(1, MEND_POINTS + 1) / (MEND_POINTS + 1)
    inserted = pts[k][:, None, :] + t[None, :, None] * (pts[k + 1] - pts[k])[:, None, :]  # (K, MEND_POINTS, 3)
    at = np.repeat(k + 1, MEND_POINTS)  # before the segment's end, in order
    return np.insert(pts, at, inserted.reshape(-1, 3), axis=0), np.insert(np.zeros(len(pts), dtype=bool), at, True)


def sight_lengths(chains: list[np.ndarray], world: World, clearance_m: float, *, band_m: float = 0.0,
                  window: int = 48) -> list[tuple[int, float]]:
    """How good each chain is for the shortcut: ``(segments still colliding, line-of-sight length m)`` per chain.

    The colliding segments are counted with ``clearance_m``; the length is that
    of a greedy line-of-sight pass over the chain's points that are free (from
    each kept point, the furthest of the next ``window`` it sees; where it sees
    none, the next point, as the shortcut would bridge there). The chains'
    passes go in step: one exact test per step for all of them.
    """
    lines = [np.asarray(p, dtype=float) for p in chains]
    free = world.segments_free(np.vstack([p[:-1] for p in lines]), np.vstack([p[1:] for p in lines]), clearance_m,
                               band_m=band_m)
    keep = world.points_free(np.vstack(lines), clearance_m)
    ends = np.cumsum([len(p) for p in lines])
    kept = []
    for p, k in zip(lines, np.split(keep, ends[:-1])):
        k[0] = k[-1] = True
        kept.append(p[k])
    at = [0] * len(kept)
    total = [0.0] * len(kept)
    for _ in range(max(len(c) for c in kept)):  # every step moves every pass on by at least one point
        going = [n for n, c in enumerate(kept) if at[n] < len(c) - 1]
        if not going:
            break
        later = [kept[n][at[n] + 1 : at[n] + 1 + window] for n in going]
        src = np.vstack([np.repeat(kept[n][at[n]][None], len(q), 0) for n, q in zip(going, later)])
        seen = np.split(world.segments_free(src, np.vstack(later), clearance_m, band_m=band_m),
                        np.cumsum([len(q) for q in later])[:-1])
        for n, s in zip(going, seen):
            i = at[n]
            j = i + 1 + (int(np.flatnonzero(s)[-1]) if np.any(s) else 0)
            total[n] += float(np.linalg.norm(kept[n][j] - kept[n][i]))
            at[n] = j
    colliding = [int(np.count_nonzero(~f)) for f in np.split(free, ends[:-1] - np.arange(1, len(lines)))]
    return list(zip(colliding, total))
