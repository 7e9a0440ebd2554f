"""The mission file's limits, in one place: every reader checks against these.

They bound the work any mission file can ask for (reading, building the
world, planning) to seconds on a laptop, and each error names the limit it
hit. They are documented in ``missions/README.md``; change both together.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class MissionLimits:
    file_bytes: int = 1_048_576  # the mission file's size (1 MiB); read only after this is checked
    obstacles: int = 5_000  # entries of `obstacles`
    polygon_vertices: int = 100  # vertices of one prism's polygon (the polygon checks are quadratic)
    total_vertices: int = 10_000  # polygon vertices over all prisms together
    rally_points: int = 100  # entries of `rally`
    extent_m: float = 5_000.0  # the bounds' size along each axis, and |coordinate| of everything in them
    planner_points: int = 10_000  # planner.points
    densified_points: int = 100_000  # planner.points x (1 / densify.sensitivity): what densify may insert
    max_iterations: int = 1_000  # planner.max_iterations
    snake_spacing_min_m: float = 0.1  # planner.snake.spacing_m
    snake_points: int = 20_000  # the snake resamples to at most this many points (its spacing grows)
    snake_sweeps: int = 10_000  # planner.snake.max_sweeps and sweeps_per_level
    snake_final_value_min_m: float = 1e-4  # planner.snake.final_value
    imports: int = 16  # entries of `imports`
    import_file_bytes: int = 268_435_456  # one imported map file (256 MiB; a city's .osm.pbf is a few MiB)
    imported_features: int = 20_000  # features loaded (within the bounds) over all imports: a city centre
    imported_vertices: int = 1_000_000  # footprint vertices over all imported prisms
    track_points: int = 1_000  # entries of one moving obstacle's `track`


LIMITS = MissionLimits()
