"""Plans safe in space and time: the static plan, timed, then mended against moving obstacles.

1. Plan the static world as without moving obstacles (the same pipeline and
   gate, but the path is not tightened: ``UNTIGHTENED``) and time the flight under the vehicle's speed and
   acceleration limits (``trajectory.py``); t = 0 is when the vehicle leaves
   the start.
2. Check the timed flight against every moving obstacle (``motion.py``: a
   proved lower bound of the distance at every instant, the hover at the goal
   afterwards, and the climb and end-action legs whose timing is the
   autopilot's).
3. Where it comes within the clearance, mend it, for a bounded number of
   rounds: either **hold** (hover, then go on) at the start or at a point
   some distance before the conflict, for the shortest wait that works, or
   **detour**: re-plan with MBPF where the intruder is *frozen at the places
   it occupies while the vehicle passes* that part of the path, added as
   temporary static obstacles, so the points there are pushed by the field of
   the obstacle where it is when the vehicle passes them (docs/method.md,
   "Moving obstacles"), or **sidestep**: offset the path smoothly left, right,
   up or down (``dodge.py``) beside the encounter with the conflicting
   intruder, far enough to clear its shape there, and back (for a head-on
   intruder flying down the path, which neither a hold nor a frozen-copy
   detour gets past). Of the candidates that pass, the earliest arrival
   wins; when none passes, the one whose first conflict comes latest is
   mended further.
4. ``no_safe_path`` (reason ``moving_obstacle``) with the obstacle, the time,
   the place and, when it is so, that it is faster than the vehicle or comes
   to rest on the goal.

The final path still passes the static gate and the whole-flight check; the
timed flight is a ``timed.HeldTrajectory`` (legs from rest to rest with
hovers between them).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, replace

import numpy as np

from mbpf_uav.flight import airborne_points, flown_polyline
from mbpf_uav.motion import (
    CYLINDER,
    Conflict,
    SpaceTimeCheck,
    clearance_along,
    hold_clearance,
    segment_shape_distance,
    swept_clearance,
)
from mbpf_uav.path import arc_lengths, make_path
from mbpf_uav.planner.deadline import Deadline
from mbpf_uav.timed import HeldTrajectory
from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path
from mbpf_uav.world import Cylinder, Sphere, World

REASON_MOVING = "moving_obstacle"  # no hold or detour kept the clearance from a moving obstacle
# UNTIGHTENED: the static plan and the frozen-copy detours keep the snake's dense path (``planner.tighten``
# is off here). The hovers, sidesteps and their timing were built and measured on it; on a tightened path
# (a few vertices) the sidesteps were slower: 30 seeded encounters (bench_moving --n 30), extra flight time
# mean 3.4 -> 4.1 s, and tests/test_dodge.py's sidestep past a crossing wall lost to a frozen-copy detour.
# Why: a sidestep over a straight leg is its bump sampled every SIDESTEP_STEP_M, evenly; trajectory.py rounds
# every corner with a cut of up to half of each leg and flies arcs at constant speed, so a chain of evenly
# spaced corners keeps no straight piece to accelerate on. From rest into the bump the vehicle stays near
# 2 m/s: 47.1 s instead of 27.3 s for the same bump over the snake's path, whose vertices between the bump's
# samples leave straight pieces. The fix belongs in the trajectory (arcs that may change speed), not here.
MAX_ROUNDS = 8  # mending rounds (each adds or lengthens one hold, or one detour)
CHECK_STEP_S = 0.1  # sample step of the space-time check (the bound between samples: a_max h^2 / 8)
MAX_HOLD_S = 60.0  # longest single hover a mend may add
HOLD_WAITS_S = tuple(np.round(np.concatenate([np.arange(0.5, 10.01, 0.5), np.arange(11.0, 30.01, 1.0),
                                              np.arange(32.0, MAX_HOLD_S + 0.01, 2.0)]), 3))
HOLD_BACKOFF = (1.0, 2.0, 4.0)  # hold this many (extent + clearance + 2 m) before a conflict (and at the start)
FREEZE_COPIES = 24  # most frozen copies of one intruder per detour
FREEZE_SPACING = 0.5  # copies at most this fraction of the radius apart (when the copy budget allows)


@dataclass(frozen=True, kw_only=True, eq=False)
class _Candidate:
    path: np.ndarray  # the static plan's path (start -> goal)
    flown: np.ndarray  # airborne points (top of the climb -> goal)
    holds: tuple[tuple[float, float], ...]  # (arc length along flown m, wait s), sorted
    traj: HeldTrajectory
    check: SpaceTimeCheck
    frozen: tuple = ()  # static stand-ins of intruders this path was planned around

    @property
    def conflict_t(self) -> float:
        conflict = self.check.conflict  # None exactly when the check is ok
        return math.inf if conflict is None else conflict.t_s


class _Legs:
    """Rest-to-rest trajectories of pieces of one flown polyline, cached by arc-length range."""

    def __init__(self, flown: np.ndarray, limits, world: World) -> None:
        self.flown, self.limits, self.world = flown, limits, world
        seg = np.linalg.norm(np.diff(flown, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self._cache: dict = {}

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    def point(self, s_m: float) -> np.ndarray:
        return np.array([np.interp(s_m, self.s, self.flown[:, i]) for i in range(3)])

    def piece(self, s0: float, s1: float):
        key = (round(s0, 6), round(s1, 6))
        if key not in self._cache:
            inner = self.flown[(self.s > s0 + 1e-6) & (self.s < s1 - 1e-6)]
            pts = np.vstack([self.point(s0), inner, self.point(s1)])
            self._cache[key] = trajectory_from_path(pts, self.limits, world=self.world, options=offboard_options())
        return self._cache[key]

    def held(self, holds) -> HeldTrajectory:
        cuts = [s for s, _ in holds if 1e-6 < s < self.length_m - 1e-6]
        waits = dict(holds)
        bounds = [0.0, *cuts, self.length_m]
        legs, starts, t = [], [], float(waits.get(0.0, 0.0))
        for s0, s1 in zip(bounds[:-1], bounds[1:], strict=True):
            if s0 > 0.0:
                t += float(waits.get(s0, 0.0))
            leg = self.piece(s0, s1)
            legs.append(leg)
            starts.append(t)
            t += leg.duration_s
        return HeldTrajectory(legs=tuple(legs), starts_s=tuple(starts))

    def arc_at(self, traj: HeldTrajectory, t_s: float) -> float:
        """Arc length flown by time ``t_s`` (along the polyline, the nearest vertex-run projection)."""
        p = traj.positions_enu(np.array([t_s]))[0]
        a, b = self.flown[:-1], self.flown[1:]
        d = b - a
        dd = np.maximum(np.sum(d * d, axis=1), 1e-18)
        u = np.clip(np.sum((p - a) * d, axis=1) / dd, 0.0, 1.0)
        k = int(np.argmin(np.linalg.norm(a + u[:, None] * d - p, axis=1)))
        return float(self.s[k] + u[k] * math.sqrt(dd[k]))


def judge(scenario, traj: HeldTrajectory, flown: np.ndarray, path: np.ndarray) -> SpaceTimeCheck:
    """The whole flight against the moving obstacles: the timed part, the hover at the goal, the untimed legs."""
    movers, world, c = scenario.moving, scenario.world, scenario.world.clearance_m
    lo, hi = np.asarray(world.bounds.min_m, float), np.asarray(world.bounds.max_m, float)
    chk = clearance_along(movers, traj.positions_enu, traj.duration_s, clearance_m=c,
                          accel_m_s2=traj.limits.accel_m_s2, step_s=CHECK_STEP_S)
    best, first = chk.min_clearance_m, chk.conflict
    end = traj.duration_s
    legs, _ = flown_polyline(path, scenario.vehicle, launch_xy=scenario.vehicle.launch)
    n_climb = _climb_legs(legs, flown)
    goal = flown[-1]
    for j, m in enumerate(movers):
        extra = []
        for k in range(n_climb):  # before t = 0 every mover stands at its start
            a, b = legs[k], legs[k + 1]
            extra.append((float(segment_shape_distance(m, (a - m.start_m)[None], (b - m.start_m)[None])[0]), 0.0,
                          a))
        extra.append((hold_clearance(m, goal, end, lo, hi, c), end, goal))
        for k in range(n_climb + len(flown) - 1, len(legs) - 1):  # the end action's legs, timed by the autopilot
            extra.append((swept_clearance(m, legs[k], legs[k + 1], end, lo, hi, c), end, legs[k]))
        for d, t, at in extra:
            best = min(best, d)
            if d <= c and (first is None or t < first.t_s):
                first = Conflict(t_s=t, obstacle=j, point_m=(float(at[0]), float(at[1]), float(at[2])),
                                 distance_m=d)
    return SpaceTimeCheck(ok=first is None, min_clearance_m=best, conflict=first, sag_m=chk.sag_m)


def _climb_legs(legs: np.ndarray, flown: np.ndarray) -> int:
    """How many legs of the whole flown polyline come before the top of the climb (flown[0])."""
    for k in range(len(legs)):
        if np.linalg.norm(legs[k] - flown[0]) < 1e-6:
            return k
    return 0


def plan_in_time(scenario):
    """Plan ``scenario`` (which has moving obstacles) safe in space and time.

    Returns a ``PlanResult`` whose last stage ``spacetime`` is the path
    flown, whose ``trajectory`` is the timed flight, and whose
    ``spacetime`` holds the figures (``SpaceTimeReport``).
    """
    from mbpf_uav.planner.pipeline import PlanStatus, plan_scenario

    t_start = time.perf_counter()
    scenario = replace(scenario, planner=replace(scenario.planner, tighten=None))  # see UNTIGHTENED
    static_scn = replace(scenario, moving=(), static_index=())
    base = plan_scenario(static_scn)
    base = _renamed(base, scenario)
    if not base.ok:
        return base
    deadline = Deadline(scenario.planner.time_limit_s)
    limits = limits_from_vehicle(scenario.vehicle)
    quick = _quick_refusal(scenario)
    first = _candidate(scenario, base.stages[-1].points, (), limits, ())
    ignoring = first.traj.duration_s
    best, why = (first, None) if quick is None else (None, quick)
    rounds = 0
    while best is not None and not best.check.ok and rounds < MAX_ROUNDS and why is None:
        if deadline.passed:
            why = (f"the planning time limit ({scenario.planner.time_limit_s:g} s) was reached while mending the "
                   f"flight against the moving obstacles; set planner.time_limit_s to allow more")
            break
        rounds += 1
        options = (_holds(scenario, best, limits, deadline) + _detours(scenario, best, limits)
                   + _sidesteps(scenario, best, limits))
        passing = [o for o in options if o.check.ok]
        if passing:
            best = min(passing, key=lambda o: o.traj.duration_s)
            break
        later = [o for o in options if o.conflict_t > best.conflict_t + 1e-6]
        if not later:
            break
        best = max(later, key=_progress)
    elapsed = time.perf_counter() - t_start
    if best is None or not best.check.ok:
        reason = why or _refusal(scenario, best, limits)
        return replace(base, status=PlanStatus.NO_SAFE_PATH, reason=REASON_MOVING if why is None or quick else
                       "time_limit", message=reason)
    from mbpf_uav.flight import check_flight

    flight = check_flight(scenario.world, best.path, scenario.vehicle, launch_xy=scenario.vehicle.launch)
    flight = replace(flight, reason=_file_indices(flight.reason, scenario))
    if not flight.ok:  # a detour's flight is proven as any plan's
        return replace(base, status=PlanStatus.NO_SAFE_PATH, flight=flight, reason="flight_unsafe",
                       message=f"the flight is not safe: {flight.reason}")
    stage = make_path("spacetime", best.path, scenario.world, elapsed)
    stage = replace(stage, clearance_cap_m=best.check.min_clearance_m)
    report = SpaceTimeReport(
        min_clearance_m=best.check.min_clearance_m, flight_time_s=best.traj.duration_s,
        ignoring_time_s=ignoring, holds=tuple((t, w, tuple(map(float, p))) for t, w, p in best.traj.holds),
        detours=len(best.frozen) > 0, rounds=rounds, sag_m=best.check.sag_m)
    return replace(base, stages=(*base.stages, stage), flight=flight, trajectory=best.traj, spacetime=report)


@dataclass(frozen=True, kw_only=True)
class SpaceTimeReport:
    """What the space-time planning did, for the CLI and the benchmark."""

    min_clearance_m: float  # proved lower bound of the distance to every moving obstacle, whole flight
    flight_time_s: float  # from leaving the start to arriving at the goal
    ignoring_time_s: float  # the same for the static plan flown without holds (ignoring the movers)
    holds: tuple  # (start time s, duration s, (x, y, z)) of every hover
    detours: bool  # the path was re-planned around frozen intruders
    rounds: int  # mending rounds used
    sag_m: float  # the bound used between check samples

    @property
    def extra_time_s(self) -> float:
        return self.flight_time_s - self.ignoring_time_s


def _candidate(scenario, path, holds, limits, frozen, legs: _Legs | None = None) -> _Candidate:
    path = np.asarray(path, float)
    if legs is None:
        flown = airborne_points(path, scenario.vehicle, launch_xy=scenario.vehicle.launch)
        legs = _Legs(flown, limits, scenario.world)
    traj = legs.held(holds)
    return _Candidate(path=path, flown=legs.flown, holds=tuple(holds), traj=traj,
                      check=judge(scenario, traj, legs.flown, path), frozen=tuple(frozen))


def _holds(scenario, cur: _Candidate, limits, deadline: Deadline) -> list[_Candidate]:
    """Hover before the first conflict: at the start, or some way back along the path, for the shortest wait."""
    legs = _Legs(cur.flown, limits, scenario.world)
    conflict = cur.check.conflict
    assert conflict is not None  # only a failed check is mended
    mover = scenario.moving[conflict.obstacle]
    s_c = legs.arc_at(cur.traj, min(conflict.t_s, cur.traj.duration_s))
    back = mover.extent_m + scenario.world.clearance_m + 2.0
    last = max((s for s, _ in cur.holds), default=0.0)
    spots = {0.0} | {s for s, _ in cur.holds}
    spots |= {round(s_c - k * back, 3) for k in HOLD_BACKOFF if s_c - k * back > last}
    out = []
    for s_h in sorted(spots):
        if s_h < last - 1e-9:
            continue
        have = dict(cur.holds).get(s_h, 0.0)
        for w in HOLD_WAITS_S:
            holds = dict(cur.holds)
            holds[s_h] = have + float(w)
            cand = _candidate(scenario, cur.path, sorted(holds.items()), limits, cur.frozen, legs)
            out.append(cand)
            if cand.check.ok or deadline.passed:
                break
    return out


def _detours(scenario, cur: _Candidate, limits) -> list[_Candidate]:
    """Re-plan with the intruder frozen where it is while the vehicle passes the conflict."""
    from mbpf_uav.planner.pipeline import plan_scenario

    conflict = cur.check.conflict
    assert conflict is not None  # only a failed check is mended
    if not math.isfinite(conflict.t_s) or conflict.t_s >= cur.traj.duration_s:
        return []  # a conflict on the hover at the goal, or before t = 0: no detour helps
    m = scenario.moving[conflict.obstacle]
    c = scenario.world.clearance_m
    v = max(limits.speed_m_s, 0.1)
    half = min(30.0, (2.0 * (m.extent_m + c) + 4.0) / v)
    t0, t1 = max(0.0, conflict.t_s - half), conflict.t_s + half
    speed = max(m.max_speed_m_s, 1e-6)
    n = int(min(FREEZE_COPIES, max(1, math.ceil((t1 - t0) * speed / (FREEZE_SPACING * m.radius_m)))))
    pts = m.positions_at(np.linspace(t0, t1, n + 1))
    ends = np.vstack([scenario.start_m, scenario.goal_m, cur.flown[0]])
    copies: list[Cylinder | Sphere] = []
    for p in pts:
        if np.min(_copy_distance(m, p, ends)) <= c + 0.5:
            continue  # a copy on an endpoint: that part is for a hold to solve
        if m.kind == CYLINDER:
            copies.append(Cylinder(center_m=(float(p[0]), float(p[1])), radius_m=m.radius_m,
                                   z_min_m=float(p[2] - m.half_height_m), z_max_m=float(p[2] + m.half_height_m)))
        else:
            copies.append(Sphere(center_m=(float(p[0]), float(p[1]), float(p[2])), radius_m=m.radius_m))
    if not copies:
        return []
    frozen = (*cur.frozen, *copies)
    world = World(obstacles=(*scenario.world.obstacles, *frozen), bounds=scenario.world.bounds,
                  clearance_m=c)
    res = plan_scenario(replace(scenario, world=world, moving=(), static_index=()))
    if not res.ok:
        return []
    return [_candidate(scenario, res.stages[-1].points, (), limits, frozen)]


SIDESTEP_STEP_M = 2.0  # the sidestep's bump is sampled this finely into the path
SIDESTEP_HOLD = (1.0, 2.5)  # keep the offset this many (intruder radius + clearance + margin) beyond the encounter


def _sidesteps(scenario, cur: _Candidate, limits) -> list[_Candidate]:
    """Step aside: the path offset left, right, up or down (``dodge.py``) where it meets the first conflict's intruder.

    The offset is sized from every sample of the flight that comes within the
    clearance (plus a margin) of that intruder, held beyond the encounter
    and brought back; only offsets whose whole path is free in the static
    world (the exact segment test) are timed and judged.
    """
    from mbpf_uav.dodge import bump, offsets, ramp_for
    from mbpf_uav.motion import shape_distance

    conflict = cur.check.conflict
    assert conflict is not None  # only a failed check is mended
    if not math.isfinite(conflict.t_s) or conflict.t_s >= cur.traj.duration_s or conflict.t_s <= 0.0:
        return []  # at the goal, or before t = 0: no sidestep helps
    m = scenario.moving[conflict.obstacle]
    c = scenario.world.clearance_m
    t = np.arange(0.0, cur.traj.duration_s, CHECK_STEP_S)
    p = cur.traj.positions_enu(t)
    mp = m.positions_at(t)
    near = np.flatnonzero(shape_distance(m, p - mp) <= c + 1.0)
    if len(near) == 0:
        near = np.array([int(np.argmin(np.abs(t - conflict.t_s)))])
    path = cur.path
    s_path = arc_lengths(path)
    arcs = np.array([_arc_on(path, s_path, q) for q in p[near]])
    k0 = near[int(np.argmin(np.abs(t[near] - conflict.t_s)))]
    g = cur.traj.states_enu(np.array([t[k0]]))[1][0]
    n = len(near)
    ways = offsets(p[near], g, mp[near], kinds=[m.kind] * n, radius_m=np.full(n, m.radius_m),
                   half_height_m=np.full(n, m.half_height_m), clearance_m=c)
    reach = m.radius_m + c + 1.0
    out = []
    for way in ways:
        ramp = ramp_for(way.size_m, limits.speed_m_s, limits.accel_m_s2)
        for f in SIDESTEP_HOLD:
            start = max(float(arcs.min()) - f * reach - ramp, 0.0)
            end = min(float(arcs.max()) + f * reach + ramp, float(s_path[-1]))
            made = bump(path, s_path, start_m=start, end_m=end, ramp_m=ramp, offset_m=way.vector_m,
                        step_m=SIDESTEP_STEP_M)
            if made is None or not scenario.world.path_free(made[0]):
                continue
            out.append(_candidate(scenario, made[0], (), limits, cur.frozen))
    return out


def _progress(o: _Candidate) -> tuple[float, float, float]:
    """How far along its path a candidate gets before its first conflict (then how late, then how short).

    Mended further is the one that gets farthest: a long hover whose
    conflict comes late but where it hovers (an intruder flying down the path
    into the hold) is a dead end that the latest conflict alone would pick.
    """
    conflict = o.check.conflict
    assert conflict is not None  # only failed candidates are ranked
    flown = o.flown
    s = arc_lengths(flown)
    if conflict.t_s >= o.traj.duration_s:
        arc = float(s[-1])
    else:
        arc = _arc_on(flown, s, np.asarray(conflict.point_m, float))
    return round(arc, 0), o.conflict_t, -o.traj.duration_s


def _arc_on(poly: np.ndarray, s: np.ndarray, q: np.ndarray) -> float:
    """Arc length along ``poly`` of the point nearest ``q``."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    dd = np.maximum(np.sum(d * d, axis=1), 1e-18)
    u = np.clip(np.sum((q - a) * d, axis=1) / dd, 0.0, 1.0)
    k = int(np.argmin(np.linalg.norm(a + u[:, None] * d - q, axis=1)))
    return float(s[k] + u[k] * math.sqrt(dd[k]))


def _copy_distance(m, p: np.ndarray, points: np.ndarray) -> np.ndarray:
    from mbpf_uav.motion import shape_distance

    return shape_distance(m, points - p[None])


def _quick_refusal(scenario) -> str | None:
    """Reasons no plan can exist: an intruder at the start at t = 0, or at rest on the goal for ever."""
    c = scenario.world.clearance_m
    for m in scenario.moving:
        d0 = float(_copy_distance(m, m.start_m, np.asarray(scenario.start_m, float)[None])[0])
        if d0 <= c:
            return (f"{m.label} is {max(d0, 0):.2f} m from the start at t = 0 (clearance {c:g} m): the vehicle "
                    "cannot leave")
        if m.velocity_m_s is None and len(m.track_t_s):
            rest = m.track_m[-1]
            d = float(_copy_distance(m, rest, np.asarray(scenario.goal_m, float)[None])[0])
            if d <= c:
                return (f"{m.label} comes to rest {max(d, 0):.2f} m from the goal at t = {m.track_t_s[-1]:g} s and "
                        f"stays there (clearance {c:g} m): the goal is in its way for ever")
    return None


def _refusal(scenario, best: _Candidate | None, limits) -> str:
    assert best is not None and best.check.conflict is not None  # a refusal follows a failed check
    conflict = best.check.conflict
    m = scenario.moving[conflict.obstacle]
    c = scenario.world.clearance_m
    where = "[" + ", ".join(f"{x:.1f}" for x in conflict.point_m) + "]"
    if conflict.t_s >= best.traj.duration_s - 1e-9:
        what = f"comes within {max(conflict.distance_m, 0):.2f} m of the goal {where} after the vehicle arrives"
        what += ": the goal is in its way"
    elif conflict.t_s == 0.0 and conflict.distance_m <= c and np.linalg.norm(
            np.asarray(conflict.point_m) - best.flown[0]) > 1e-6:
        what = f"is within {max(conflict.distance_m, 0):.2f} m of the climb at t = 0"
    else:
        what = f"comes within {max(conflict.distance_m, 0):.2f} m of the vehicle at t = {conflict.t_s:.1f} s near {where}"
    faster = ""
    if m.max_speed_m_s > limits.speed_m_s:
        faster = f"; it moves at {m.max_speed_m_s:.1f} m/s, faster than the vehicle's {limits.speed_m_s:g} m/s"
    return (f"no flight keeps the clearance ({c:g} m) from the moving obstacles: {m.label} {what}{faster} "
            f"(no hover of up to {MAX_HOLD_S:g} s and no detour within {MAX_ROUNDS} mending rounds avoids it)")


def plan_ignoring_moving(scenario):
    """The plan round the static obstacles only (``upload`` / ``export --ignore-moving``).

    Its messages name the mission file's obstacles (``obstacles[i]`` as in
    the file, the moving ones counted), not the static world's own numbering.
    """
    from mbpf_uav.planner.pipeline import plan_scenario

    return _renamed(plan_scenario(replace(scenario, moving=(), static_index=())), scenario)


def _renamed(result, scenario):
    """Static messages name world.obstacles[i]; the user knows the file's obstacles[...]."""
    fl = result.flight
    if fl is not None:
        fl = replace(fl, reason=_file_indices(fl.reason, scenario))
    return replace(result, message=_file_indices(result.message, scenario), flight=fl)


def _file_indices(text: str, scenario) -> str:
    if not text or not scenario.static_index:
        return text
    return re.sub(r"obstacles\[(\d+)\]", lambda mt: f"obstacles[{scenario.file_index(int(mt.group(1)))}]", text)
