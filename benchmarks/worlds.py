"""Seeded random worlds of boxes, cylinders and spheres, for benchmarks and property tests.

The obstacle density is constant (about one obstacle per 400 m^2 of ground),
so a world with more obstacles is larger and its start-goal diagonal longer.
Obstacles that would cover the start or the goal (with the clearance) are
left out, so every world is a valid mission.
"""

from __future__ import annotations

import math

import numpy as np

from mbpf_uav.world import Bounds, Box, Cylinder, Sphere, World


def random_world(n_obstacles: int, seed: int, *, clearance_m: float = 2.0, height_m: float = 60.0,
                 area_per_obstacle_m2: float = 400.0):
    """Return ``(world, start (3,), goal (3,))`` for a seeded random world."""
    rng = np.random.default_rng(seed)
    side = max(60.0, math.sqrt(n_obstacles * area_per_obstacle_m2))
    bounds = Bounds(min_m=(0.0, 0.0, 0.0), max_m=(side, side, height_m))
    start = np.array([5.0, 5.0, rng.uniform(5.0, 15.0)])
    goal = np.array([side - 5.0, side - 5.0, rng.uniform(5.0, 15.0)])
    obstacles = []
    guard = 0
    while len(obstacles) < n_obstacles and guard < 20 * n_obstacles + 100:
        guard += 1
        kind = rng.choice(3, p=[0.45, 0.35, 0.2])
        xy = rng.uniform(0.0, side, 2)
        if kind == 0:
            size = rng.uniform([3.0, 3.0, 8.0], [14.0, 14.0, height_m * 0.9])
            ob = Box(min_m=(xy[0] - size[0] / 2, xy[1] - size[1] / 2, 0.0),
                     max_m=(xy[0] + size[0] / 2, xy[1] + size[1] / 2, size[2]))
            lo, hi = np.array(ob.min_m), np.array(ob.max_m)
            dist = lambda p: float(np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0)))  # noqa: E731
        elif kind == 1:
            r, h = rng.uniform(1.0, 5.0), rng.uniform(10.0, height_m * 0.9)
            ob = Cylinder(center_m=(xy[0], xy[1]), radius_m=r, z_min_m=0.0, z_max_m=h)
            dist = lambda p, xy=xy, r=r, h=h: math.hypot(max(math.hypot(*(p[:2] - xy)) - r, 0.0),  # noqa: E731
                                                         max(p[2] - h, 0.0))
        else:
            r = rng.uniform(2.0, 8.0)
            z = rng.uniform(r, height_m - r)
            c = np.array([xy[0], xy[1], z])
            ob = Sphere(center_m=tuple(c), radius_m=r)
            dist = lambda p, c=c, r=r: max(float(np.linalg.norm(p - c)) - r, 0.0)  # noqa: E731
        if dist(start) <= clearance_m + 1.0 or dist(goal) <= clearance_m + 1.0:
            continue
        obstacles.append(ob)
    world = World(obstacles=obstacles, bounds=bounds, clearance_m=clearance_m)
    return world, start, goal
