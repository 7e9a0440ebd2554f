"""Every tunable of the planner, with its unit and default, in one frozen config.

Every number a stage uses is a field here (documented in missions/README.md,
``planner:``), or a named constant with its unit in the stage's module.
"""

from __future__ import annotations

from dataclasses import dataclass, field

POST_STAGES = ("shortcut", "snake", "tighten")  # the post-processing stages a mission may list in ``post``
MODES = ("3d", "2d")
# the MBPF chains a mission may list in ``chains``: coherent exits, the paper's plain MBPF, the plain chain started
# beside the straight line on its left and on its right (``planner/aside.py``), the plain chain started over the
# obstacles on the line (``planner/over.py``), and the straight chain's runs moved past one flank of a row, over
# where it is barred (``planner/flank.py``)
CHAINS = ("exits", "plain", "left", "right", "over", "flank")
# chains built after the first ones (from their own initial points, or the straight chain's runs moved): never the
# only chain built
LATER_CHAINS = ("left", "right", "over", "flank")
CLIMBING_CHAINS = ("over", "flank")  # chains that leave the line's height: not in 2-D mode


@dataclass(frozen=True, kw_only=True)
class DensifyConfig:
    sensitivity: float = 0.1  # lambda step (0..1) of points inserted after a point in collision (docs/method.md, improvement 1)


@dataclass(frozen=True, kw_only=True)
class SnakeConfig:
    alpha: float = 1.0  # weight of the elastic term |v[i+1] - v[i]|^2
    beta: float = 0.3  # weight of the bending term |v[i+1] - 2 v[i] + v[i-1]|^2
    gamma: float = 50.0  # m: weight of the external energy (m of penetration into the collision zone, docs/method.md)
    proximity: float = 1.0  # m, first neighbourhood step
    variation: float = 0.5  # proximity is multiplied by this when a sweep changes nothing
    final_value: float = 0.05  # m, stop when proximity falls below this
    spacing_m: float = 2.0  # resample the path to about this spacing before the snake
    max_sweeps: int = 400  # bound on sweeps over all points, all proximities together
    sweeps_per_level: int = 10  # bound on sweeps at one proximity before it shrinks anyway


@dataclass(frozen=True, kw_only=True)
class TightenConfig:
    """Tightening (``planner/tighten.py``): the smoothed path pulled taut against the obstacles."""

    spacing_m: float = 8.0  # m, the path is resampled to about this spacing first
    sweeps: int = 4  # bound on sweeps over every vertex (it stops sooner when a sweep gains almost nothing)
    extra_margin_m: float = 0.5  # m beyond the planning clearance that every segment it makes keeps


@dataclass(frozen=True, kw_only=True)
class DetourConfig:
    """The detour search (visibility graph) that bridges gaps the chain cannot join by sight."""

    offset_factor: float = 1.02  # nodes sit offset_factor * clearance + offset_m outside each obstacle
    offset_m: float = 0.05  # m, see offset_factor
    height_spacing_m: float = 6.0  # m, spacing of nodes up the vertical edges of boxes, prisms, cylinders
    roof_spacing_m: float = 10.0  # m, spacing of extra nodes along the top edges and across the roof
    neighbours: int = 24  # k of the k-nearest visibility graph
    first_reach_m: float = 10.0  # m, smallest first search region round a gap (also >= 2 gap and 4 clearance)
    growth: float = 2.0  # the region's reach is multiplied by this until it covers the world
    targets: int = 64  # most later chain nodes a detour may aim for in one region


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    points: int = 100  # initial points on the straight start-goal segment (start and goal included)
    safe_zone: float = 0.05  # field value below which a point is safe (docs/method.md); see field.py for metres
    steepness_per_m: float = 1.0  # sigmoid steepness k of the potential
    margin_m: float = 0.5  # preferred planning margin beyond the clearance; shrunk (to 0) when no path keeps it
    step_max_m: float = 2.0  # largest single MBPF move of one point
    step_overshoot: float = 0.05  # an MBPF step is the distance still to go times (1 + this) ...
    step_min_m: float = 0.05  # ... and at least this (m)
    max_iterations: int = 60  # MBPF iterations per point (converging points need ~20 at most)
    exits: bool = True  # points inside one obstacle leave it together by the shortest side (our addition)
    chains: tuple[str, ...] = CHAINS  # MBPF chains post-processed in turn; the shortest that passes the gate is kept
    # a later chain is post-processed only while the shortest final path so far is more than this fraction
    # longer than the straight line (no path is shorter, so stopping costs at most this); 0: every chain
    chain_slack: float = 0.05
    # fraction: the most the snake is taken to shorten a shortcut path. With two chains, a chain whose
    # shortcut path, shortened by this, is no shorter than the other's final path is not smoothed (the
    # snake shortened the benchmark's paths by 12.4 % at most); 1: smooth every chain
    snake_gain_bound: float = 0.15
    mend_rounds: int = 3  # rounds of densifying MBPF segments that still cut a corner
    # spans of segments still crossing an obstacle after the mend rounds, at most, that are taken round it
    # coherently (``chain._mend_crossings``); a chain with more leaves them to the detour search; 0: none
    cross_spans: int = 20
    densify: DensifyConfig | None = field(default_factory=DensifyConfig)  # None: plain MBPF
    shortcut: bool = True  # Visibility-Maps shortcutting
    window: int = 48  # later chain nodes the shortcut tries from each node in its first pass
    snake: SnakeConfig | None = field(default_factory=SnakeConfig)  # None: no active contour
    tighten: TightenConfig | None = field(default_factory=TightenConfig)  # None: the path is not pulled taut
    post: tuple[str, ...] = POST_STAGES  # post-processing stages in order (a subset of POST_STAGES)
    detour: DetourConfig = field(default_factory=DetourConfig)
    mode: str = "3d"  # "2d": plan at the constant height altitude_m above home
    altitude_m: float | None = None  # m above home, required in 2d mode
    time_limit_s: float = 30.0  # wall-time bound on one planning run (every margin tried included)

    @property
    def planar(self) -> bool:
        return self.mode == "2d"

    @property
    def chain_kinds(self) -> tuple[str, ...]:
        """The MBPF chains to build, in order: ``chains``, but only the paper's ``plain`` chain when ``exits`` is
        off (our additions to the chain off), never ``CLIMBING_CHAINS`` in 2-D mode, and ``plain`` first when
        only ``LATER_CHAINS`` are listed (there may be nothing to fly over, or no side to start beside)."""
        kinds = tuple(c for c in self.chains if self.exits or c == "plain")
        if self.planar:
            kinds = tuple(c for c in kinds if c not in CLIMBING_CHAINS)
        if kinds and set(kinds) <= set(LATER_CHAINS):
            kinds = ("plain", *kinds)
        return kinds or ("plain",)

    def runs(self, stage: str) -> bool:
        """Whether post-processing ``stage`` runs: listed in ``post`` and not switched off."""
        if stage not in self.post:
            return False
        if stage == "shortcut":
            return self.shortcut
        return (self.snake if stage == "snake" else self.tighten) is not None
