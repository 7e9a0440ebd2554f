"""The planning pipeline: densify -> MBPF -> shortcut -> snake -> tighten -> exact safety gate.

The MBPF stage may build six chains (``planner.chains``): coherent exits and
the paper's plain chain from the same densified points, the plain chain
from a line beside the straight one on either side (``aside.py``) and from a
climb over the obstacles (``over.py``), and the straight chain's runs moved
past one flank of a row (``flank.py``); each is post-processed and the
shortest that passes the gate is kept.

The paper's improvements are separate alternatives; we chain them and keep
every stage's ``PlannedPath`` with its metrics, so each improvement's effect can be
measured (and each can be switched off to compare with the paper's
variants). The final gate is exact: the result is ``OK`` only when the final
path is collision-free with the clearance (``World.segments_free``), inside
the bounds, and runs from the start to the goal.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from mbpf_uav.errors import UnsafePathError
from mbpf_uav.field import Field
from mbpf_uav.flight import FlightCheck, check_flight
from mbpf_uav.path import PlannedPath, make_path, polyline_gap_m
from mbpf_uav.planner.aside import SIDES, WEAVE_SLACK, aside_points, first_side, side_ties, weaves
from mbpf_uav.planner.chain import mbpf_chain
from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import LATER_CHAINS, PlannerConfig
from mbpf_uav.planner.deadline import Deadline, TimeLimitReached
from mbpf_uav.planner.flank import flank_points
from mbpf_uav.planner.mbpf import MbpfReport, densify, initial_points
from mbpf_uav.planner.over import over_points
from mbpf_uav.planner.shortcut import shortcut
from mbpf_uav.planner.snake import snake
from mbpf_uav.planner.tighten import tighten
from mbpf_uav.world import World

if TYPE_CHECKING:
    from mbpf_uav.planner.spacetime import SpaceTimeReport
    from mbpf_uav.timed import HeldTrajectory

MARGIN_SHRINK = 0.5  # when no path keeps the planning margin, try this fraction of it, then 0
REASON_NO_PATH = "no_path"  # the detour search covered the world: no path exists, even with no margin
REASON_TIME = "time_limit"  # planner.time_limit_s was reached first
REASON_GATE = "gate_failed"  # a path was built but the exact final gate refused it
REASON_FLIGHT = "flight_unsafe"  # the path passed, the whole flight (climb, end action) did not
STRAIGHT_REL_TOL = 1e-6  # a chain whose final path is this close (relative) to the straight line stops the others
# segments: a plain chain whose settled points leave more segments than this colliding goes second (each
# such segment costs the shortcut a detour search; coherent exits leave few), otherwise it goes first
PLAIN_FIRST_MOST_COLLIDING = 45
# clearances: two shortcut paths closer than this everywhere (Hausdorff) pass the same side of every obstacle
# (grown by the clearance, it is at least two clearances across), so only the first is smoothed
SAME_WAY_GAP = 1.0


class PlanStatus(Enum):
    OK = "ok"
    NO_SAFE_PATH = "no_safe_path"  # the goal is sealed off, or every repair failed
    INVALID_START = "invalid_start"
    INVALID_GOAL = "invalid_goal"


@dataclass(frozen=True, kw_only=True)
class PlanResult:
    status: PlanStatus
    stages: tuple[PlannedPath, ...]  # every stage's path, in order
    mbpf: MbpfReport | None  # per-point convergence of the MBPF stage
    message: str = ""
    flight: FlightCheck | None = None  # the whole flight (climb, path, end action); set by plan_scenario
    margin_m: float | None = None  # the planning margin the post-processing kept (None: it did not run)
    reason: str = ""  # why not OK: REASON_NO_PATH, REASON_TIME, REASON_GATE, REASON_FLIGHT, invalid_start/goal
    trajectory: HeldTrajectory | None = None  # with moving obstacles: the timed flight
    spacetime: SpaceTimeReport | None = None  # with moving obstacles: what keeping clear cost
    chain: str = ""  # the MBPF chain the stages come from, one of CHAINS ("exits+plain": leg by leg)
    chains_tried: tuple[tuple[str, float | None], ...] = ()  # (chain, final length m or None: failed the gate)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def final(self) -> PlannedPath:
        """The path that passed the gate. Raises UnsafePathError when there is none."""
        if not self.ok:
            raise UnsafePathError(self.message or f"no safe path ({self.status.value})")
        return self.stages[-1]

    def stage(self, name: str) -> PlannedPath:
        for p in self.stages:
            if p.stage == name:
                return p
        raise KeyError(name)


def gate(world: World, path: np.ndarray, start: np.ndarray, goal: np.ndarray, *,
         height_m: float | None = None) -> str | None:
    """The exact safety gate: None when ``path`` may leave the planner, else why not. With ``height_m`` (2-D
    mode) every vertex must be at that height."""
    pts = np.asarray(path, dtype=float)
    if len(pts) < 2:
        return "the path has fewer than two points"
    if not np.all(np.isfinite(pts)):
        return "the path has a non-finite coordinate"
    if np.linalg.norm(pts[0] - start) > 1e-9 or np.linalg.norm(pts[-1] - goal) > 1e-9:
        return "the path does not run from the start to the goal"
    if height_m is not None and np.max(np.abs(pts[:, 2] - height_m)) > 1e-9:
        return f"the path leaves the 2-D mode's height {height_m:g} m"
    if not np.all(world.bounds.contains(pts)):
        return "the path leaves the bounds"
    free = world.segments_free(pts[:-1], pts[1:])
    if not np.all(free):
        k = int(np.argmin(free))
        return f"segment {k} ({pts[k].round(2).tolist()} -> {pts[k + 1].round(2).tolist()}) violates the clearance"
    return None


def margins_to_try(margin_m: float) -> tuple[float, ...]:
    """The planning margins tried in turn: the preferred one, then smaller, down to 0."""
    if margin_m <= 0.0:
        return (0.0,)
    return tuple(dict.fromkeys(m for m in (margin_m, margin_m * MARGIN_SHRINK, 0.0)))


def plan(world: World, start, goal, config: PlannerConfig | None = None) -> PlanResult:
    """Plan a collision-free path from ``start`` to ``goal`` (ENU metres) in ``world``.

    In 2-D mode (``config.mode == "2d"``) the start and the goal are taken at
    ``config.altitude_m`` (when given) and every point stays at that height.
    The whole run is bounded by ``config.time_limit_s``.

    Every MBPF chain of ``config.chain_kinds`` (coherent exits, the paper's
    plain chain, both from the same densified points, the chains beside the
    straight line, the chain over the obstacles and the chain past one flank
    of a row) is built in the same
    field and post-processed; the shortest final path that passes the exact
    gate is kept (``PlanResult.chain`` names its chain). The chains are built
    again at each smaller margin. The margins are tried in
    turn, the preferred first: a chain that finds a path with a larger margin
    beats a shorter one that needs a smaller margin. The chains go cheapest
    first (``_chain_order``), and a later chain is post-processed only while
    the shortest final path so far is more than ``config.chain_slack`` longer
    than the straight line, which no path beats: stopping there costs at
    most that fraction (``chain_slack: 0``: every chain, stopping only at the
    straight line itself, ``STRAIGHT_REL_TOL``). But a path within the slack
    and more than ``WEAVE_SLACK`` over the line that weaves round the line's
    obstacles (``aside.weaves``) gets the chains beside the line still, one
    after the other (the side predicted shorter first, ``aside.first_side``)
    until the shortest path does not weave; one whose
    shortcut path is no shorter than the weaving path's is not smoothed
    (the street grid: 1.021x -> 1.005x the reference). A path beyond the
    slack that weaves so sends the chains beside the line next, before the
    other chains still to come (``_weaves_round``); so does a shortcut path
    beyond the slack that weaves, whose snake then waits until the first of
    them is shortcut: it does not run at all if that shortcut path is
    shorter, and runs then, that chain dropped, if not
    (``_waits_for_sides``). A chain equal to one already
    post-processed is not processed again. The snake of a chain whose
    shortcut path cannot end within that slack is deferred until the next
    chain is shortcut; then the chains are smoothed shortest first, and one
    whose shortcut path, less ``config.snake_gain_bound``, is no shorter than
    a final path that passed is dropped unsmoothed (``_finish``).
    """
    cfg = config or PlannerConfig()
    deadline = Deadline(cfg.time_limit_s)
    start = np.array(start, dtype=float)
    goal = np.array(goal, dtype=float)
    if cfg.planar and cfg.altitude_m is not None:
        start[2] = goal[2] = float(cfg.altitude_m)
    for label, p, status in (("start", start, PlanStatus.INVALID_START), ("goal", goal, PlanStatus.INVALID_GOAL)):
        if not world.points_free(p[None])[0]:
            return PlanResult(status=status, stages=(), mbpf=None, message=f"the {label} {p.tolist()} is not free",
                              reason=status.value)
    if cfg.planar and abs(start[2] - goal[2]) > 1e-9:
        return PlanResult(status=PlanStatus.INVALID_GOAL, stages=(), mbpf=None, reason="invalid_goal",
                          message=f"2-D mode plans at one height; the start is at {start[2]:g} m and the goal at "
                                  f"{goal[2]:g} m")
    fld = Field(world, safe_zone=cfg.safe_zone, steepness_per_m=cfg.steepness_per_m)
    stages: list[PlannedPath] = []
    t0 = time.perf_counter()
    pts = initial_points(start, goal, cfg.points)
    if cfg.densify is not None:
        pts = densify(pts, fld, cfg.densify)
        stages.append(make_path("densify", pts, world, time.perf_counter() - t0))
    c_mend, band = planning_limits(world, start, goal, cfg.margin_m)
    straight_m = float(np.linalg.norm(goal - start))
    built: dict[str, _Chain | None] = {}  # each MBPF chain once per margin (None: no such chain)
    first: _Candidate | None = None  # the first chain's outcome at the margin that found a path
    margin = cfg.margin_m
    good_enough_m = straight_m * (1.0 + max(cfg.chain_slack, STRAIGHT_REL_TOL)) + 1e-9
    weave_worth_m = straight_m * (1.0 + WEAVE_SLACK)
    order = list(_chain_order(cfg.chain_kinds, built, pts, fld, cfg, c_mend, band))
    # the straight chain's near-ties, counted once when the first chain beside it is built (not per side, per margin)
    line_ties = functools.cache(lambda: side_ties(pts, fld, planar=cfg.planar))
    sides_turned = False  # the chains beside the line put in the order first_side predicts (once reached)
    sides_next = False  # the chains beside the line moved next, after a path beyond the slack that weaves
    first_part, rest = _split_post(cfg)
    for margin in margins_to_try(cfg.margin_m):
        if margin != cfg.margin_m:  # the chains again, mended at the smaller margin (a slot it now fits)
            c_mend, band = planning_limits(world, start, goal, margin)
            built.clear()
        found: list[_Candidate] = []  # finished: every post-processing stage run, and gated
        waiting: list[_Candidate] = []  # shortcut done, the stages after it (the snake) not yet
        kind = order[0]
        try:
            # a path within the slack that weaves: then only the chains beside the line still run
            weaving: _Candidate | None = None
            # a shortcut path that weaves (``_waits_for_sides``): not smoothed until the first chain beside the line,
            # moved next, has been shortcut, and not at all if that one's is shorter
            early: _Candidate | None = None
            for at in range(len(order)):
                if order[at] in SIDES and not sides_turned:
                    sides_turned = True
                    _side_first(order, at, first_side(pts, fld, planar=cfg.planar))
                kind = order[at]
                if early is not None and kind not in SIDES:  # no chain beside the line came to a shortcut path
                    early = None
                    _finish(waiting, found, world, cfg, margin, deadline, start, goal)
                    if _kept_shortest(found, good_enough_m) is not None:
                        break  # within chain_slack of the straight line (and no chain beside it is left)
                if weaving is not None and kind not in SIDES:
                    continue
                if kind not in built:
                    built[kind] = _build_chain(kind, pts, fld, cfg, c_mend, band, ties=lambda: len(line_ties()))
                chain = built[kind]
                if chain is None:
                    continue  # nothing on the line to fly over
                if any(np.array_equal(c.chain.mbpf.points, chain.mbpf.points) for c in (*found, *waiting)):
                    continue  # the same chain as one already post-processed
                cand = _candidate(chain, chain.mbpf.points, (), first_part, rest, world, cfg, margin, deadline,
                                  start, goal)
                if cand is None:
                    continue
                if weaving is not None and cand.later and cand.length_m >= weaving.post[len(cand.post) - 1].length_m:
                    continue  # beside the weaving path, but its shortcut is no shorter than that path's shortcut
                held, early = early, None  # held: the weaving shortcut path waiting for this chain beside the line
                if held is not None and cand.length_m >= held.length_m:
                    cand = held  # no shorter: this one is not smoothed, and the waiting one is finished now
                else:
                    if held is not None:
                        waiting.remove(held)  # shorter: the weaving shortcut path is not smoothed
                    (waiting if cand.later else found).append(cand)
                if cand.bound_m(cfg.snake_gain_bound) <= good_enough_m:  # it may end within the slack: finish now
                    if cand is not held and weaving is None and \
                            _waits_for_sides(cand, order, at, good_enough_m, weave_worth_m, line_ties):
                        early = cand  # its shortcut weaves: the chains beside the line are shortcut first
                        _sides_next(order, at)
                        continue
                    _finish(waiting, found, world, cfg, margin, deadline, start, goal)
                    shortest = _kept_shortest(found, good_enough_m)
                    if shortest is not None:
                        if _weaves_round(shortest, order, at, weave_worth_m, line_ties):
                            weaving = shortest  # round the line's obstacles: a chain beside may not
                            continue
                        break  # within chain_slack of the straight line: no other chain can gain more than that
                if weaving is None and not sides_next and \
                        _weaves_round(_shortest_passed(found), order, at, weave_worth_m, line_ties):
                    sides_next = True  # beyond the slack, and round the line's obstacles: the chains beside it next
                    _sides_next(order, at)
            _finish(waiting, found, world, cfg, margin, deadline, start, goal)
        except TimeLimitReached as exc:
            if early is not None:  # the weaving shortcut path, gated as it is (it was to be smoothed later)
                gated = _candidate(early.chain, early.final.points, early.post, (), (), world, cfg, margin, deadline,
                                   start, goal)
                assert gated is not None  # no stage left to run: only the gate
                found.append(gated)
            if not any(c.why is None for c in found):
                timed_out = built.get(kind)
                done = tuple(stages) + ((timed_out.mbpf,) if timed_out is not None else ())
                return PlanResult(status=PlanStatus.NO_SAFE_PATH, stages=done,
                                  mbpf=timed_out.report if timed_out is not None else None, reason=REASON_TIME,
                                  message=f"{exc}; set planner.time_limit_s to allow more")
            # keep what passed; the later chains ran out of time
        if found:
            first = found[0]
            break
    else:
        chain = built[order[0]]
        assert chain is not None  # the first chain is exits or plain (scenario and chain_kinds see to it)
        return PlanResult(status=PlanStatus.NO_SAFE_PATH, stages=(*stages, chain.mbpf), mbpf=chain.report,
                          margin_m=0.0, reason=REASON_NO_PATH, chain=chain.kind,
                          message="no collision-free path joins the start to the goal (the detour search "
                                  "covered the world, with every planning margin down to 0)")
    tried = tuple((c.chain.kind, c.length_m if c.why is None else None) for c in found)
    passed = [c for c in found if c.why is None]
    best = min(passed, key=lambda c: c.length_m) if passed else first
    out = (*stages, best.chain.mbpf, *best.post)
    if best.why is None:
        return PlanResult(status=PlanStatus.OK, stages=out, mbpf=best.chain.report, margin_m=margin,
                          chain=best.chain.kind, chains_tried=tried)
    return PlanResult(status=PlanStatus.NO_SAFE_PATH, stages=out, mbpf=best.chain.report, margin_m=margin,
                      reason=REASON_GATE, chain=best.chain.kind, chains_tried=tried,
                      message=f"the final path failed the exact safety gate: {best.why}")


@dataclass(frozen=True, kw_only=True)
class _Chain:
    """One MBPF chain (``kind`` of ``CHAINS``) and its per-point report."""

    kind: str
    mbpf: PlannedPath
    report: MbpfReport


@dataclass(frozen=True, kw_only=True)
class _Candidate:
    """One chain post-processed with one margin: the stages run so far, those still to run and, once
    every stage has run, the gate's verdict (None: it passed)."""

    chain: _Chain
    post: tuple[PlannedPath, ...]
    later: tuple[str, ...]  # post-processing stages not run yet (the snake, deferred)
    why: str | None

    @property
    def final(self) -> PlannedPath:
        return self.post[-1] if self.post else self.chain.mbpf

    @property
    def length_m(self) -> float:
        return self.final.length_m

    def bound_m(self, snake_gain_bound: float) -> float:
        """The shortest its final path is taken to become: its length, less what the later stages may gain."""
        return self.length_m * (1.0 - snake_gain_bound) if self.later else self.length_m


def _chain_order(kinds: tuple[str, ...], built: dict[str, _Chain | None], pts: np.ndarray, fld: Field,
                 cfg: PlannerConfig, c_mend: float, band: float) -> tuple[str, ...]:
    """The chains of ``kinds``, cheapest to post-process first, then those from their own initial points
    (``LATER_CHAINS``: beside the line, over the obstacles, past one flank).

    The plain chain is cheap to build, and cheap to post-process unless many
    of its segments still collide (each one a detour search for the shortcut):
    then coherent exits, which leave few, go first. The plain chain built to
    decide is kept in ``built``. The later chains help only where the first
    ones weave (the street grid, the slalom), and there those are far over
    the straight line, so they run after them (``chain_slack``).
    """
    later = tuple(k for k in LATER_CHAINS if k in kinds)
    kinds = tuple(k for k in kinds if k not in LATER_CHAINS)
    if len(kinds) < 2 or "plain" not in kinds:
        return (*kinds, *later)
    chain = _build_chain("plain", pts, fld, cfg, c_mend, band)
    assert chain is not None  # only the later chains (LATER_CHAINS) may be missing
    built["plain"] = chain
    q = chain.mbpf.points
    colliding = int(np.count_nonzero(~fld.world.segments_free(q[:-1], q[1:], c_mend, band_m=band)))
    plain_first = colliding <= PLAIN_FIRST_MOST_COLLIDING
    rest = tuple(k for k in kinds if k != "plain")
    return (("plain", *rest) if plain_first else (*rest, "plain")) + later


def _side_first(order: list[str], at: int, side: str) -> None:
    """Put ``side`` (of ``SIDES``) at ``order[at]``, the first chain beside the line, if it is still to come: the
    side chains are built one after the other until the shortest path does not weave, so the one predicted
    shorter (``aside.first_side``) goes first."""
    if side in order[at + 1:]:
        k = order.index(side, at + 1)
        order[at], order[k] = order[k], order[at]


def _weaves_round(cand: _Candidate | None, order: list[str], at: int, weave_worth_m: float,
                  line_ties: Callable[[], np.ndarray]) -> bool:
    """Whether ``cand``'s post-processed path makes the chains beside the line still to come (after
    ``order[at]``) worth building: it is more than ``WEAVE_SLACK`` over the straight line and weaves round the
    line's obstacles (``aside.weaves``), as through a street grid, where a chain beside the line is the one
    likely shorter (and coherent exits, which go round every block on its own, the one likely longer)."""
    return cand is not None and cand.length_m > weave_worth_m and bool(cand.post) and \
        any(k in SIDES for k in order[at + 1:]) and weaves(cand.final.points, line_ties())


def _waits_for_sides(cand: _Candidate, order: list[str], at: int, good_enough_m: float, weave_worth_m: float,
                     line_ties: Callable[[], np.ndarray]) -> bool:
    """Whether the smoothing of ``cand`` (of chain ``order[at]``, shortcut, its snake deferred) waits for the chains
    beside the line: it is not one of them, and its shortcut path is beyond the slack (``good_enough_m``) and weaves
    round the line's obstacles (``_weaves_round``). In the street grids such a path, smoothed, stayed 3-9 % over the
    straight line and longer than the chain beside the line that was then built; when the first chain beside the
    line has a shorter shortcut path than its own, it is not smoothed at all."""
    return cand.chain.kind not in SIDES and bool(cand.later) and cand.length_m > good_enough_m and \
        _weaves_round(cand, order, at, weave_worth_m, line_ties)


def _kept_shortest(found: list[_Candidate], good_enough_m: float) -> _Candidate | None:
    """The finished candidate with the shortest path that passed the gate, if it is within ``good_enough_m``."""
    best = _shortest_passed(found)
    return best if best is not None and best.length_m <= good_enough_m else None


def _shortest_passed(found: list[_Candidate]) -> _Candidate | None:
    """The finished candidate with the shortest path that passed the gate, if any."""
    return min((c for c in found if c.why is None), key=lambda c: c.length_m, default=None)


def _sides_next(order: list[str], at: int) -> None:
    """Move the chains beside the line (``SIDES``) still to come to just after ``order[at]``, in their order."""
    rest = order[at + 1:]
    order[at + 1:] = [k for k in rest if k in SIDES] + [k for k in rest if k not in SIDES]


def _build_chain(kind: str, pts: np.ndarray, fld: Field, cfg: PlannerConfig, c_mend: float,
                 band: float, *, ties: Callable[[], int] | None = None) -> _Chain | None:
    """The MBPF stage from the (densified) points: coherent exits (``exits``), the plain chain, or the plain chain
    from its own initial points, densified alike (``left`` and ``right``: beside the straight line, ``aside.py``;
    ``over``: over the obstacles, ``over.py``), or from the straight chain's runs moved past one flank of a row
    (``flank``, ``flank.py``); None when there is no such chain (nothing to fly over, no obstacle met near its
    middle, no flank with runs beside and over). ``ties`` gives the straight chain's ``side_ties`` (counted
    once by the caller)."""
    t0 = time.perf_counter()
    if kind == "flank":  # the densified straight chain's runs moved: dense already
        moved = flank_points(pts, fld, planar=cfg.planar)
        if moved is None:
            return None
        pts = moved
    elif kind in LATER_CHAINS:
        own = (over_points(fld.world, pts[0], pts[-1], cfg.points, fld.safe_distance_m) if kind == "over"
               else aside_points(pts, fld, cfg.points, kind, planar=cfg.planar, ties=None if ties is None else ties()))
        if own is None:
            return None
        pts = densify(own, fld, cfg.densify) if cfg.densify is not None else own
    out, report, _ = mbpf_chain(pts, fld, replace(cfg, exits=kind == "exits"), mend_clearance_m=c_mend, band_m=band)
    return _Chain(kind=kind, mbpf=make_path("mbpf", out, fld.world, time.perf_counter() - t0), report=report)


def _split_post(cfg: PlannerConfig) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The post-processing stages that run, split after the shortcut: ``(run at once, may be deferred)``.

    The stages after the shortcut (the snake) are deferred only when ``snake_gain_bound`` is below 1
    and a shortcut runs first (its length is what the bound applies to).
    """
    names = tuple(n for n in cfg.post if cfg.runs(n))
    if "shortcut" in names and cfg.snake_gain_bound < 1.0:
        k = names.index("shortcut") + 1
        return names[:k], names[k:]
    return names, ()


def _candidate(chain: _Chain, pts: np.ndarray, done: tuple[PlannedPath, ...], names: tuple[str, ...],
               later: tuple[str, ...], world: World, cfg: PlannerConfig, margin_m: float, deadline: Deadline,
               start: np.ndarray, goal: np.ndarray) -> _Candidate | None:
    """``chain`` (at ``pts`` after the stages ``done``) post-processed by ``names`` with ``margin_m``,
    ``later`` left to run; gated once nothing is left. None when the shortcut finds no path."""
    post = _post_process(pts, world, cfg, names, margin_m, deadline)
    if post is None:
        return None
    out = (*done, *post)
    final = out[-1].points if out else chain.mbpf.points
    why = None if later else gate(world, final, start, goal, height_m=float(start[2]) if cfg.planar else None)
    return _Candidate(chain=chain, post=out, later=later, why=why)


def _finish(waiting: list[_Candidate], found: list[_Candidate], world: World, cfg: PlannerConfig,
            margin_m: float, deadline: Deadline, start: np.ndarray, goal: np.ndarray) -> None:
    """Run the deferred stages of the ``waiting`` candidates, shortest first, into ``found``.

    A candidate whose path, shortened by ``snake_gain_bound``, would still be no shorter than the
    shortest finished path that passed the gate is dropped unsmoothed: it cannot be kept. So is one
    whose path runs the same way as a finished candidate's at the same stage (``SAME_WAY_GAP``): the
    two pass the same side of every obstacle, and smoothing it again gives the same path to within a
    fraction of a percent (the cup: every chain shortcuts to one corner over the wall).
    """
    waiting.sort(key=lambda c: c.length_m)
    while waiting:
        c = waiting.pop(0)
        best = min((f.length_m for f in found if f.why is None), default=np.inf)
        if c.bound_m(cfg.snake_gain_bound) >= best:
            continue
        k = len(c.post) - 1  # the stage the deferred ones start from
        if any(len(f.post) > k and _same_way(f.post[k].points, c.final.points, world) for f in found):
            continue  # two chains shortcut to the same way (courtyard, cup): it is smoothed once
        done = _candidate(c.chain, c.final.points, c.post, c.later, (), world, cfg, margin_m, deadline, start, goal)
        if done is not None:
            found.append(done)


def _same_way(a: np.ndarray, b: np.ndarray, world: World) -> bool:
    """Whether two free paths run the same way: closer than ``SAME_WAY_GAP`` clearances everywhere."""
    return np.array_equal(a, b) or polyline_gap_m(a, b) < SAME_WAY_GAP * world.clearance_m


def _post_process(pts: np.ndarray, world: World, cfg: PlannerConfig, names: tuple[str, ...], margin_m: float,
                  deadline: Deadline) -> list[PlannedPath] | None:
    """The post-processing stages ``names`` (of ``cfg.post``) with one margin; None when the shortcut finds
    no path."""
    out: list[PlannedPath] = []
    for name in names:
        t0 = time.perf_counter()
        if name == "shortcut":
            found = shortcut(pts, world, cfg, margin_m=margin_m, deadline=deadline)
            if found is None:
                return None
            pts = found.points
            out.append(make_path("shortcut", pts, world, time.perf_counter() - t0, bridges=found.bridges))
        elif name == "snake":
            assert cfg.snake is not None  # cfg.runs("snake") said so
            pts = snake(pts, world, cfg.snake, margin_m=margin_m, planar=cfg.planar, deadline=deadline)
            out.append(make_path("snake", pts, world, time.perf_counter() - t0))
        else:
            assert cfg.tighten is not None  # cfg.runs("tighten") said so
            pts = tighten(pts, world, cfg.tighten, margin_m=margin_m, deadline=deadline)
            out.append(make_path("tighten", pts, world, time.perf_counter() - t0))
    return out


def plan_scenario(scenario) -> PlanResult:
    """Plan a loaded ``Scenario`` and prove its whole flight (:func:`mbpf_uav.flight.check_flight`).

    With ``vehicle.launch`` away from the start, the path is planned in two
    legs, from above the launch point (at the takeoff altitude) to the start
    and from the start to the goal, and joined: the path then begins above
    the launch point, so the climb is vertical and the whole path is gated.
    The result is ``NO_SAFE_PATH`` when the path or any leg of the flight
    fails; ``flight`` holds the verdict on the whole flight.

    With moving obstacles (``scenario.moving``) the static plan is then timed
    and mended against them (``planner/spacetime.py``).
    """
    if getattr(scenario, "moving", ()):  # safe in space and time (planner/spacetime.py)
        from mbpf_uav.planner.spacetime import plan_in_time

        return plan_in_time(scenario)
    world, start, goal = scenario.world, np.asarray(scenario.start_m, float), np.asarray(scenario.goal_m, float)
    launch = scenario.vehicle.launch
    above = None
    if launch is not None and np.hypot(launch[0] - start[0], launch[1] - start[1]) >= 1e-6:
        alt = scenario.vehicle.takeoff_alt_m if scenario.vehicle.takeoff_alt_m is not None else start[2]
        above = np.array([launch[0], launch[1], float(alt)])
    if above is None:
        result = plan(world, start, goal, scenario.planner)
    else:
        first = plan(world, above, start, scenario.planner)
        if not first.ok:
            why = first.message.replace("the start", "the point above the launch point", 1)
            return replace(first, message=f"the leg from above the launch point to the start: {why}")
        result = _joined(world, first, plan(world, start, goal, scenario.planner), above, goal)
    if not result.ok:
        return result
    flight = check_flight(world, result.stages[-1].points, scenario.vehicle, launch_xy=launch)
    if not flight.ok:
        return replace(result, status=PlanStatus.NO_SAFE_PATH, flight=flight, reason=REASON_FLIGHT,
                       message=f"the flight is not safe: {flight.reason}")
    return replace(result, flight=flight)


def _joined(world: World, first: PlanResult, second: PlanResult, start: np.ndarray, goal: np.ndarray) -> PlanResult:
    """Two plans end to end (``first`` ends where ``second`` begins), stage by stage, gated as one."""
    if not second.ok:
        return second
    by_name = {p.stage: p for p in first.stages}
    def bridges(p: PlannedPath) -> int | None:
        q = by_name[p.stage]
        return None if p.bridges is None else p.bridges + (q.bridges or 0)

    stages = tuple(make_path(p.stage, np.vstack([by_name[p.stage].points, p.points[1:]]), world,
                             by_name[p.stage].time_s + p.time_s, bridges=bridges(p))
                   for p in second.stages if p.stage in by_name)
    why = gate(world, stages[-1].points, start, goal)
    margins = [m for m in (first.margin_m, second.margin_m) if m is not None]
    chain = first.chain if first.chain == second.chain else f"{first.chain}+{second.chain}"
    return PlanResult(status=PlanStatus.OK if why is None else PlanStatus.NO_SAFE_PATH, stages=stages,
                      mbpf=second.mbpf, margin_m=min(margins) if margins else None, chain=chain,
                      chains_tried=second.chains_tried,
                      reason="" if why is None else REASON_GATE,
                      message="" if why is None else f"the final path failed the exact safety gate: {why}")
