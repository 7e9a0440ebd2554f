"""The planning pipeline: densify -> MBPF -> shortcut -> snake -> exact safety gate.

The paper's improvements are separate alternatives; we chain them and keep
every stage's ``Path`` with its metrics, so each improvement's effect can be
measured (and each can be switched off to compare with the paper's
variants). The final gate is exact: the result is ``OK`` only when the final
path is collision-free with the clearance (``World.segments_free``), inside
the bounds, and runs from the start to the goal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from mbpf_uav.errors import UnsafePathError
from mbpf_uav.field import Field
from mbpf_uav.flight import FlightCheck, check_flight
from mbpf_uav.path import Path, make_path
from mbpf_uav.planner.config import PlannerConfig
from mbpf_uav.planner.mbpf import MbpfReport, densify, initial_points, settle
from mbpf_uav.planner.shortcut import shortcut
from mbpf_uav.planner.snake import snake
from mbpf_uav.world import World


class PlanStatus(Enum):
    OK = "ok"
    NO_SAFE_PATH = "no_safe_path"  # the goal is sealed off, or every repair failed
    INVALID_START = "invalid_start"
    INVALID_GOAL = "invalid_goal"


@dataclass(frozen=True, kw_only=True)
class PlanResult:
    status: PlanStatus
    stages: tuple[Path, ...]  # every stage's path, in order
    mbpf: MbpfReport | None  # per-point convergence of the MBPF stage
    message: str = ""
    flight: FlightCheck | None = None  # the whole flight (climb, path, end action); set by plan_scenario

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def final(self) -> Path:
        """The path that passed the gate. Raises UnsafePathError when there is none."""
        if not self.ok:
            raise UnsafePathError(self.message or f"no safe path ({self.status.value})")
        return self.stages[-1]

    def stage(self, name: str) -> Path:
        for p in self.stages:
            if p.stage == name:
                return p
        raise KeyError(name)


def gate(world: World, path: np.ndarray, start: np.ndarray, goal: np.ndarray) -> str | None:
    """The exact safety gate: None when ``path`` may leave the planner, else why not."""
    pts = np.asarray(path, dtype=float)
    if len(pts) < 2:
        return "the path has fewer than two points"
    if not np.all(np.isfinite(pts)):
        return "the path has a non-finite coordinate"
    if np.linalg.norm(pts[0] - start) > 1e-9 or np.linalg.norm(pts[-1] - goal) > 1e-9:
        return "the path does not run from the start to the goal"
    if not np.all(world.bounds.contains(pts)):
        return "the path leaves the bounds"
    free = world.segments_free(pts[:-1], pts[1:])
    if not np.all(free):
        k = int(np.argmin(free))
        return f"segment {k} ({pts[k].round(2).tolist()} -> {pts[k + 1].round(2).tolist()}) violates the clearance"
    return None


def plan(world: World, start, goal, config: PlannerConfig | None = None) -> PlanResult:
    """Plan a collision-free path from ``start`` to ``goal`` (ENU metres) in ``world``."""
    cfg = config or PlannerConfig()
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    for label, p, status in (("start", start, PlanStatus.INVALID_START), ("goal", goal, PlanStatus.INVALID_GOAL)):
        if not world.points_free(p[None])[0]:
            return PlanResult(status=status, stages=(), mbpf=None, message=f"the {label} {p.tolist()} is not free")
    fld = Field(world, safe_zone=cfg.safe_zone, steepness_per_m=cfg.steepness_per_m)
    stages: list[Path] = []

    t0 = time.perf_counter()
    pts = initial_points(start, goal, cfg.points)
    if cfg.densify is not None:
        pts = densify(pts, fld, cfg.densify)
        stages.append(make_path("densify", pts, world, time.perf_counter() - t0))

    t0 = time.perf_counter()
    pts, report = settle(pts, fld, cfg)
    stages.append(make_path("mbpf", pts, world, time.perf_counter() - t0))

    if cfg.shortcut:
        t0 = time.perf_counter()
        found = shortcut(pts, world, cfg)
        if found is None:
            return PlanResult(status=PlanStatus.NO_SAFE_PATH, stages=tuple(stages), mbpf=report,
                              message="no collision-free path joins the start to the goal")
        pts = found
        stages.append(make_path("shortcut", pts, world, time.perf_counter() - t0))

    if cfg.snake is not None:
        t0 = time.perf_counter()
        pts = snake(pts, world, cfg.snake, margin_m=cfg.margin_m)
        stages.append(make_path("snake", pts, world, time.perf_counter() - t0))

    why = gate(world, pts, start, goal)
    status = PlanStatus.OK if why is None else PlanStatus.NO_SAFE_PATH
    return PlanResult(status=status, stages=tuple(stages), mbpf=report,
                      message="" if why is None else f"the final path failed the exact safety gate: {why}")


def plan_scenario(scenario) -> PlanResult:
    """Plan a loaded ``Scenario`` and prove its whole flight (:func:`mbpf_uav.flight.check_flight`).

    With ``vehicle.launch`` away from the start, the path is planned in two
    legs, from above the launch point (at the takeoff altitude) to the start
    and from the start to the goal, and joined: the path then begins above
    the launch point, so the climb is vertical and the whole path is gated.
    The result is ``NO_SAFE_PATH`` when the path or any leg of the flight
    fails; ``flight`` holds the verdict on the whole flight.
    """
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
        return replace(result, status=PlanStatus.NO_SAFE_PATH, flight=flight,
                       message=f"the flight is not safe: {flight.reason}")
    return replace(result, flight=flight)


def _joined(world: World, first: PlanResult, second: PlanResult, start: np.ndarray, goal: np.ndarray) -> PlanResult:
    """Two plans end to end (``first`` ends where ``second`` begins), stage by stage, gated as one."""
    if not second.ok:
        return second
    by_name = {p.stage: p for p in first.stages}
    stages = tuple(make_path(p.stage, np.vstack([by_name[p.stage].points, p.points[1:]]), world,
                             by_name[p.stage].time_s + p.time_s) for p in second.stages if p.stage in by_name)
    why = gate(world, stages[-1].points, start, goal)
    return PlanResult(status=PlanStatus.OK if why is None else PlanStatus.NO_SAFE_PATH, stages=stages,
                      mbpf=second.mbpf,
                      message="" if why is None else f"the final path failed the exact safety gate: {why}")
