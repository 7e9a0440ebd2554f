"""Our MBPF stage: the chain from coherent exits, the descent, corner mending and crossings taken round.

``mbpf_chain`` builds the MBPF chain the pipeline post-processes. With
``config.exits``, runs of points in a collision zone first leave together
(``exits.exit_candidates``); the points then descend (``mbpf.settle``);
up to ``config.mend_rounds`` rounds insert points on segments that still
cut a corner and let them descend (``_mend``); and each span that still
crosses an obstacle is taken round it by the shortest way that descends
collision-free (``_mend_crossings``), so that the shortcut's detour search
is the safety net, not the planner (docs/method.md).
"""

from __future__ import annotations

import numpy as np

from mbpf_uav.field import Field
from mbpf_uav.path import arc_lengths, polyline_length
from mbpf_uav.planner.config import PlannerConfig
from mbpf_uav.planner.exits import crossing_options, exit_candidates, mend_corners, sight_lengths
from mbpf_uav.planner.mbpf import MbpfReport, settle

ALTERNATIVES = 3  # consistent exit choices (beyond each run's own) that descend and are judged
CROSS_TIE = 0.05  # a crossing span keeps the previous span's face when that is at most this fraction longer
# a way round a crossing longer than this many times the shortest (before the descent) is left to the detour
# search, which sees the gaps between obstacles (over a roof where both sides are barred by their neighbours)
CROSS_STRETCH = 2.0
CROSS_NEAR = 0.25  # ways round at most this fraction longer than the first clear one are judged by sight too ...
CROSS_SIGHT_M = 30.0  # ... along the chain with this many metres of it either side of the span


def mbpf_chain(points: np.ndarray, field: Field, config: PlannerConfig, *, mend_clearance_m: float,
               band_m: float = 0.0) -> tuple[np.ndarray, MbpfReport, int]:
    """Our MBPF stage: coherent exits, the descent, corner mending, then the crossings taken round.

    Runs of points in one obstacle's collision zone first move together onto
    one face (``exits.exit_candidates``, when ``config.exits``): each run its
    own shortest face, and, where neighbouring runs form clusters, chains in
    which they choose together (over the top of a whole row, or past it on
    one side). The first chain descends (``settle``) and is mended: for up to
    ``config.mend_rounds`` rounds, points are inserted on each segment that
    still collides with ``mend_clearance_m`` and descend in turn. Of the
    others, the ``ALTERNATIVES`` shortest before the descent descend too;
    those that then collide no more than the first are mended. The chain kept
    is the one with the fewest segments still colliding, then the shortest
    line of sight through it (``exits.sight_lengths``), and its spans that
    still cross an obstacle are taken round it (``_mend_crossings``). Without
    ``config.exits`` the plain chain descends, is mended and has its crossings
    taken round the same way. Returns the chain, the per-point report and how
    many runs were moved.
    """
    pts = np.asarray(points, dtype=float)
    if not config.exits:
        out, report, free, _ = _settle_and_mend(pts, field, config, mend_clearance_m, band_m)
        moved = 0
    else:
        out, report, free, moved = _exits_chain(pts, field, config, mend_clearance_m, band_m)
    if not np.all(free):  # the chain kept: its spans still crossing an obstacle taken round it
        out, report = _mend_crossings(out, report, free, field, config, mend_clearance_m, band_m)
    return out, report, moved


def _exits_chain(pts: np.ndarray, field: Field, config: PlannerConfig, mend_clearance_m: float,
                 band_m: float) -> tuple[np.ndarray, MbpfReport, np.ndarray, int]:
    """The coherent-exit candidate kept after the descent and the mend rounds (``mbpf_chain``):
    ``(points, report, free segments, runs moved)``."""
    cands = exit_candidates(pts, field, planar=config.planar)
    world = field.world
    out, report, free, own_hits = _settle_and_mend(cands[0][0], field, config, mend_clearance_m, band_m)
    if len(cands) == 1:
        return out, report, free, cands[0][1]
    chains = [(out, report, free, cands[0][1])]
    rest = _distinct(sorted(cands[1:], key=lambda c: polyline_length(c[0]))[:ALTERNATIVES], cands[0][0])
    for cand, moved, _label in rest:
        found = _settle_and_mend(cand, field, config, mend_clearance_m, band_m, most_hits=own_hits)
        if found is not None:
            chains.append((*found[:3], moved))
    keys = sight_lengths([c[0] for c in chains], world, mend_clearance_m, band_m=band_m, window=config.window)
    return chains[min(range(len(chains)), key=lambda n: keys[n])]  # the first of the best, as they were tried


def _distinct(cands: list, first: np.ndarray) -> list:
    """The candidates whose points differ from ``first``'s and from every earlier one's (the same
    points would descend to the same chain)."""
    out: list = []
    for c in cands:
        if not np.array_equal(c[0], first) and not any(np.array_equal(c[0], o[0]) for o in out):
            out.append(c)
    return out


def _settle_and_mend(pts: np.ndarray, field: Field, config: PlannerConfig, mend_clearance_m: float,
                     band_m: float, most_hits: int | None = None):
    """The descent, then up to ``config.mend_rounds`` rounds of corner mending.

    Returns ``(points, report, free segments after the mending, segments
    colliding after the descent)``, or None when ``most_hits`` is given and
    more segments than that collide after the descent (not worth mending).
    """
    world = field.world
    pts, report = settle(pts, field, config)
    free = world.segments_free(pts[:-1], pts[1:], mend_clearance_m, band_m=band_m)
    hits = int(np.count_nonzero(~free))
    if most_hits is not None and hits > most_hits:
        return None
    pts, report, free, _ = _mend(pts, report, free, field, config, mend_clearance_m, band_m)
    return pts, report, free, hits


def _mend(pts: np.ndarray, report: MbpfReport, free: np.ndarray, field: Field, config: PlannerConfig,
          mend_clearance_m: float, band_m: float, label: np.ndarray | None = None):
    """Up to ``config.mend_rounds`` rounds of corner mending of descended points.

    Each round inserts points on every segment that still collides (``free``
    False) and has a settled end, and lets only them descend. A segment
    between two points that did not settle (a gap narrower than the safe
    zone) is left to the shortcut: points inserted there would not settle
    either, and would grow the chain each round. ``label`` (N,) numbers
    separate chains laid end to end (``_descend_all``): a segment between two
    of them is neither mended nor judged. Returns ``(points, report, free,
    label)``.
    """
    world = field.world
    label = np.zeros(len(pts), dtype=int) if label is None else label
    joint = label[:-1] != label[1:]
    free = free | joint
    conv, iters = report.converged, report.iterations
    for _ in range(config.mend_rounds):
        mend = ~free & (conv[:-1] | conv[1:])
        if not np.any(mend):
            break
        grown, new = mend_corners(pts, mend)
        old = np.flatnonzero(~new)
        old_conv, old_iters, grown_label = (np.zeros(len(grown), dtype=bool), np.zeros(len(grown), dtype=int),
                                            np.zeros(len(grown), dtype=int))
        old_conv[old], old_iters[old], grown_label[old] = conv, iters, label
        grown_label[new] = label[np.searchsorted(old, np.flatnonzero(new)) - 1]  # the point each follows
        pts, rep = settle(grown, field, config, movable=new)
        conv = np.where(new, rep.converged, old_conv)
        iters = old_iters + rep.iterations
        label = grown_label
        # a segment not mended is the same segment between the same two old points, and keeps its verdict
        kept = np.ones(len(pts) - 1, dtype=bool)
        kept[old[:-1][~mend]] = free[~mend]
        touched = new[:-1] | new[1:]
        kept[touched] = world.segments_free(pts[:-1][touched], pts[1:][touched], mend_clearance_m, band_m=band_m)
        free = kept | (label[:-1] != label[1:])
    return pts, MbpfReport(converged=conv, iterations=iters), free, label


def _descend_all(chains: list[np.ndarray], field: Field, config: PlannerConfig, mend_clearance_m: float,
                 band_m: float) -> list[tuple[tuple[int, float], np.ndarray, MbpfReport]]:
    """Each of ``chains`` (its ends fixed) descended and mended, as ``_settle_and_mend`` would, all in
    one batch (one field evaluation per step for all of them).

    Returns, per chain, ``((segments still colliding, length m), points, report)``.
    """
    world = field.world
    sizes = [len(q) for q in chains]
    label = np.repeat(np.arange(len(chains)), sizes)
    pts = np.vstack(chains)
    movable = np.ones(len(pts), dtype=bool)
    ends = np.cumsum(sizes)
    movable[ends - 1] = movable[ends - np.asarray(sizes)] = False
    pts, report = settle(pts, field, config, movable=movable)
    free = world.segments_free(pts[:-1], pts[1:], mend_clearance_m, band_m=band_m)
    pts, report, free, label = _mend(pts, report, free, field, config, mend_clearance_m, band_m, label=label)
    out = []
    for k in range(len(chains)):
        at = np.flatnonzero(label == k)
        q = pts[at]
        hits = int(np.count_nonzero(~free[at[:-1]]))
        out.append(((hits, polyline_length(q)), q,
                    MbpfReport(converged=report.converged[at], iterations=report.iterations[at])))
    return out


def _mend_crossings(pts: np.ndarray, report: MbpfReport, free: np.ndarray, field: Field, config: PlannerConfig,
                    mend_clearance_m: float, band_m: float) -> tuple[np.ndarray, MbpfReport]:
    """Each span of segments that still crosses an obstacle, taken round it by the shortest way that
    descends collision-free (MBPF picking the side; the detour search is then not needed there).

    A span runs from a settled point to a settled point through colliding
    segments (two points either side of a wall, on its two faces). Its ways
    round (``exits.crossing_options``: each face of the obstacle's grown box,
    roof included) descend and are mended in turn, shortest first, until one
    is collision-free; those not much longer than that one descend too, and
    the one with the shortest line of sight wins (``_by_sight``); where the
    previous span went by a face, that face is
    kept if it is at most ``CROSS_TIE`` longer (a row of blocks passed on one
    side, not alternately). Ways more than ``CROSS_STRETCH`` times the
    shortest are not tried (on the random worlds, the climb over a roof
    where both sides were barred by neighbours: up to 5 % longer paths than
    the detour search's). A span no way clears keeps the way with the fewest
    colliding segments, or stays. Spans between points that did not
    settle (a gap narrower than the safe zone) stay, and a chain with more
    than ``config.cross_spans`` spans is left as it is: the shortcut's detour
    search bridges what is left.
    """
    m = np.concatenate([[0], ~free, [0]]).astype(np.int8)
    edges = np.diff(m)
    conv = report.converged
    spans = [(int(a), int(b)) for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))
             if conv[a] and conv[b]]
    if not spans or len(spans) > config.cross_spans:
        return pts, report

    options = [crossing_options(pts[a : b + 1], field, planar=config.planar) for a, b in spans]
    # a way round much longer than the shortest face's is left to the detour search, which sees the gaps
    # between (a gap way, nearer the obstacle, does not set the limit)
    limit = [CROSS_STRETCH * min((polyline_length(q) for f, q in o if f is None or abs(f[1]) == 1), default=0.0)
             for o in options]
    options = [[w for w in o if polyline_length(w[1]) <= lim] for o, lim in zip(options, limit)]
    best = [((b - a, polyline_length(pts[a : b + 1])), pts[a : b + 1],
             MbpfReport(converged=conv[a : b + 1], iterations=report.iterations[a : b + 1])) for a, b in spans]
    face: list = [None] * len(spans)
    tried = [0] * len(spans)
    # each round descends the next way round of every span not yet clear, all spans in one batch
    while todo := [k for k in range(len(spans)) if best[k][0][0] > 0 and tried[k] < len(options[k])]:
        for k, found in zip(todo, _descend_all([options[k][tried[k]][1] for k in todo], field, config,
                                               mend_clearance_m, band_m)):
            if found[0] < best[k][0] and found[0][1] <= limit[k]:
                best[k], face[k] = found, options[k][tried[k]][0]
            tried[k] += 1
    descended = _by_sight(pts, spans, options, best, face, tried, field, config, mend_clearance_m, band_m)
    # a span that went by another face than the span before it takes that face if it is about as short
    ties = []
    for k in range(1, len(spans)):
        prev = face[k - 1]
        if best[k][0][0] == 0 and prev is not None and face[k] != prev:
            alt = next((n for n, (f, _) in enumerate(options[k]) if f == prev and n >= tried[k]), None)
            if alt is not None and polyline_length(options[k][alt][1]) <= (1.0 + CROSS_TIE) * best[k][0][1]:
                ties.append((k, alt))
    fresh = [t for t in ties if t not in descended]  # those _by_sight did not descend already
    descended.update(zip(fresh, _descend_all([options[k][alt][1] for k, alt in fresh], field, config,
                                             mend_clearance_m, band_m) if fresh else []))
    for k, alt in ties:
        found = descended[(k, alt)]
        if found[0][0] == 0 and found[0][1] <= (1.0 + CROSS_TIE) * best[k][0][1]:
            best[k], face[k] = found, options[k][alt][0]
    pieces, convs, iters, last = [], [], [], 0
    for (a, b), (_, q, rep) in zip(spans, best):
        pieces += [pts[last : a + 1], q[1:-1]]
        convs += [conv[last : a + 1], rep.converged[1:-1]]
        iters += [report.iterations[last : a + 1], rep.iterations[1:-1]]
        last = b
    pieces.append(pts[last:])
    convs.append(conv[last:])
    iters.append(report.iterations[last:])
    return np.vstack(pieces), MbpfReport(converged=np.concatenate(convs), iterations=np.concatenate(iters))



def _by_sight(pts: np.ndarray, spans: list[tuple[int, int]], options: list, best: list, face: list, tried: list,
              field: Field, config: PlannerConfig, mend_clearance_m: float, band_m: float) -> dict:
    """Where a span found a clear way round, the ways not much longer (``CROSS_NEAR``) are descended
    too, and the one the shortcut would make shortest is kept: the shortest line of sight
    (``exits.sight_lengths``) over the way and ``CROSS_SIGHT_M`` of the chain either side.

    Two ways round a block may be as long as each other between the span's
    ends and still differ once the path is straightened: the side the line
    passes next to, or the far side (a street grid: 1.040 -> 1.029 of the
    reference in median). Updates ``best`` and ``face`` in place, and returns every way it descended,
    ``{(span, option): ((hits, length), points, report)}``, for the tie pass to reuse.
    """
    arc = arc_lengths(pts)
    more = [(k, n) for k in range(len(spans)) if best[k][0][0] == 0
            for n in range(tried[k], len(options[k]))
            if polyline_length(options[k][n][1]) <= (1.0 + CROSS_NEAR) * best[k][0][1]]
    if not more:
        return {}
    descended = dict(zip(more, _descend_all([options[k][n][1] for k, n in more], field, config, mend_clearance_m,
                                            band_m)))
    clear: dict[int, list] = {}
    for (k, n), found in descended.items():
        if found[0][0] == 0:
            clear.setdefault(k, []).append((options[k][n][0], found))
    if not clear:
        return descended
    locals_: list[np.ndarray] = []  # per span: the chain near it with its best way, then with each clear way
    for k, ways in clear.items():
        a, b = spans[k]
        lo = int(np.searchsorted(arc, arc[a] - CROSS_SIGHT_M))
        hi = int(np.searchsorted(arc, arc[b] + CROSS_SIGHT_M, side="right"))
        locals_ += [np.vstack([pts[lo : a + 1], q[1:-1], pts[b:hi]]) for q in (best[k][1], *(f[1] for _, f in ways))]
    keys = iter(sight_lengths(locals_, field.world, mend_clearance_m, band_m=band_m, window=config.window))
    for k, ways in clear.items():
        shortest = next(keys)
        for f, found in ways:
            key = next(keys)
            if key < shortest:
                shortest, best[k], face[k] = key, found, f
    return descended
