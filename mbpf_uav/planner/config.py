"""Every tunable of the planner, with its unit and default, in one frozen config."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, kw_only=True)
class DensifyConfig:
    sensitivity: float = 0.1  # lambda step (0..1) of points inserted after a point in collision (docs/method.md, improvement 1)


@dataclass(frozen=True, kw_only=True)
class SnakeConfig:
    alpha: float = 1.0  # weight of the elastic term |v[i+1] - v[i]|^2
    beta: float = 1.0  # weight of the bending term |v[i+1] - 2 v[i] + v[i-1]|^2
    proximity: float = 1.0  # m, first neighbourhood step
    variation: float = 0.5  # proximity is multiplied by this when a sweep changes nothing
    final_value: float = 0.05  # m, stop when proximity falls below this
    spacing_m: float = 2.0  # resample the path to about this spacing before the snake
    max_sweeps: int = 400  # bound on sweeps over all points, all proximities together
    sweeps_per_level: int = 40  # bound on sweeps at one proximity before it shrinks anyway


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    points: int = 100  # initial points on the straight start-goal segment (start and goal included)
    safe_zone: float = 0.05  # field value below which a point is safe (docs/method.md); see field.py for metres
    steepness_per_m: float = 1.0  # sigmoid steepness k of the potential
    margin_m: float = 0.5  # planning margin beyond the clearance: the gate never sits on the edge, and a flown track that cuts a corner by the acceptance radius still keeps the clearance
    step_max_m: float = 2.0  # largest single MBPF move of one point
    max_iterations: int = 60  # MBPF iterations per point (converging points need ~20 at most)
    densify: DensifyConfig | None = field(default_factory=DensifyConfig)  # None: plain MBPF
    shortcut: bool = True  # Visibility-Maps shortcutting
    snake: SnakeConfig | None = field(default_factory=SnakeConfig)  # None: no active contour
