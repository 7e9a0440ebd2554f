"""Seeded random worlds of boxes, cylinders and spheres, for benchmarks and property tests.

The obstacle density is constant (about one obstacle per 400 m^2 of ground),
so a world with more obstacles is larger and its start-goal diagonal longer.
Obstacles that would cover the start or the goal (with the clearance) are
left out, so every world is a valid mission.
"""

from __future__ import annotations

import math

import numpy as np

from mbpf_uav.world import Bounds, Box, Cylinder, Prism, Sphere, World, YawedBox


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
            dist = lambda p, lo=lo, hi=hi: float(np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0)))  # noqa: E731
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


# --------------------------------------------------------------------------- hard families (issue 12)

FAMILIES = ("slalom", "cup", "slot", "low_blocks", "slab", "maze", "courtyard", "tall_blocks", "city", "forest",
            "spheres", "corridor_2km", "obstacles_10k")


def family_world(family: str, seed: int, *, clearance_m: float = 2.0):
    """``(world, start, goal)`` of one seeded world of a family where MBPF is weakest.

    * ``slalom``: five tall staggered boxes across the start-goal line;
    * ``cup``: the start inside a U-shaped building whose mouth faces away from the goal;
    * ``slot``: a wall from the ground to the ceiling with one slot 1.05-1.5 clearance diameters wide;
    * ``low_blocks``: one to three wide, low blocks across the line (over is shorter than around);
    * ``slab``: bounds only 2 m taller than the clearance band, tall cylinders and boxes (in effect 2-D).
    * ``maze``: four walls, ground to ceiling, across the world, each with one gap at a random place;
    * ``courtyard``: the goal inside a walled yard (ground to ceiling) whose one gate faces away from the start;
    * ``tall_blocks``: one to three tall, narrow blocks across the line (around is shorter than over);
    * ``city``: a street grid of turned boxes and prisms of random heights;
    * ``forest``: 60 tall cylinders;
    * ``spheres``: 40 floating spheres;
    * ``corridor_2km``: a 2 km corridor (400 m wide: the random worlds' density) with 2000 boxes, cylinders
      and spheres;
    * ``obstacles_10k``: ``random_world(10000, seed)`` (2 km square, constant density).
    """
    rng = np.random.default_rng(seed)
    c = clearance_m
    obstacles: list = []
    if family == "slalom":
        bounds = Bounds(min_m=(0.0, -40.0, 0.0), max_m=(130.0, 40.0, 40.0))
        start, goal = np.array([5.0, 0.0, 10.0]), np.array([125.0, 0.0, 10.0])
        for k in range(5):
            x = 20.0 + 20.0 * k + rng.uniform(-3, 3)
            side = 1.0 if k % 2 == 0 else -1.0
            w = rng.uniform(4.0, 8.0)
            reach = rng.uniform(6.0, 12.0)  # how far past the line the box reaches
            y0, y1 = sorted((side * -reach, side * 40.0))
            obstacles.append(Box(min_m=(x, y0, 0.0), max_m=(x + w, y1, rng.uniform(30.0, 40.0))))
    elif family == "cup":
        bounds = Bounds(min_m=(-40.0, -40.0, 0.0), max_m=(80.0, 40.0, 30.0))
        start, goal = np.array([0.0, 0.0, 8.0]), np.array([70.0, rng.uniform(-10, 10), 8.0])
        inner, t = rng.uniform(8.0, 12.0), 1.5
        back = inner  # the closed side faces the goal (+x), the mouth faces -x
        h = rng.uniform(15.0, 25.0)
        poly = [(-inner - 10, -inner - t), (back + t, -inner - t), (back + t, inner + t), (-inner - 10, inner + t),
                (-inner - 10, inner), (back, inner), (back, -inner), (-inner - 10, -inner)]
        obstacles.append(Prism(polygon_m=tuple(poly), z_min_m=0.0, z_max_m=h))
    elif family == "slot":
        bounds = Bounds(min_m=(0.0, -40.0, 0.0), max_m=(60.0, 40.0, 30.0))
        ratio = rng.uniform(1.05, 1.5)
        half = ratio * c
        yc = rng.uniform(-10, 10)
        start = np.array([5.0, rng.uniform(-15, 15), rng.uniform(5, 20)])
        goal = np.array([55.0, rng.uniform(-15, 15), rng.uniform(5, 20)])
        obstacles += [Box(min_m=(29.0, -40.0, 0.0), max_m=(31.0, yc - half, 30.0)),
                      Box(min_m=(29.0, yc + half, 0.0), max_m=(31.0, 40.0, 30.0))]
    elif family == "low_blocks":
        bounds = Bounds(min_m=(0.0, -80.0, 0.0), max_m=(120.0, 80.0, 40.0))
        start, goal = np.array([5.0, 0.0, rng.uniform(4, 8)]), np.array([115.0, rng.uniform(-5, 5), rng.uniform(4, 8)])
        n = int(rng.integers(1, 4))
        for k in range(n):
            x = 20.0 + k * 30.0 + rng.uniform(0, 8)
            obstacles.append(Box(min_m=(x, -rng.uniform(40, 70), 0.0),
                                 max_m=(x + rng.uniform(8, 20), rng.uniform(40, 70), rng.uniform(6, 12))))
    elif family == "slab":
        top = 2 * c + 2.0
        bounds = Bounds(min_m=(0.0, 0.0, 0.0), max_m=(120.0, 120.0, top))
        start, goal = np.array([5.0, 5.0, top / 2]), np.array([115.0, 115.0, top / 2])
        guard = 0
        while len(obstacles) < 30 and guard < 500:
            guard += 1
            xy = rng.uniform(10, 110, 2)
            if rng.uniform() < 0.5:
                r = rng.uniform(1.5, 5.0)
                ob = Cylinder(center_m=tuple(xy), radius_m=r, z_min_m=0.0, z_max_m=top)
                far = min(np.hypot(*(start[:2] - xy)), np.hypot(*(goal[:2] - xy))) - r
            else:
                s = rng.uniform(3, 12, 2)
                ob = Box(min_m=(xy[0] - s[0] / 2, xy[1] - s[1] / 2, 0.0), max_m=(xy[0] + s[0] / 2, xy[1] + s[1] / 2, top))
                far = min(np.hypot(*(start[:2] - xy)), np.hypot(*(goal[:2] - xy))) - np.hypot(*s) / 2
            if far > c + 1.0:
                obstacles.append(ob)
    elif family == "maze":
        bounds = Bounds(min_m=(0.0, -40.0, 0.0), max_m=(100.0, 40.0, 20.0))
        start, goal = np.array([5.0, rng.uniform(-30, 30), 8.0]), np.array([95.0, rng.uniform(-30, 30), 8.0])
        for k in range(4):
            x = 20.0 + 20.0 * k
            gap, yc = rng.uniform(8.0, 12.0), rng.uniform(-30.0, 30.0)
            obstacles += [Box(min_m=(x, -40.0, 0.0), max_m=(x + 1.0, yc - gap / 2, 20.0)),
                          Box(min_m=(x, yc + gap / 2, 0.0), max_m=(x + 1.0, 40.0, 20.0))]
    elif family == "courtyard":
        bounds = Bounds(min_m=(0.0, -50.0, 0.0), max_m=(100.0, 50.0, 20.0))
        half, t = rng.uniform(12.0, 18.0), 1.0
        cx = 70.0
        gate = rng.uniform(8.0, 12.0)
        start = np.array([5.0, rng.uniform(-20, 20), 8.0])
        goal = np.array([cx + rng.uniform(-4, 4), rng.uniform(-4, 4), 8.0])
        x0, x1, y0, y1 = cx - half, cx + half, -half, half
        obstacles += [Box(min_m=(x0, y0, 0.0), max_m=(x1, y0 + t, 20.0)),  # south
                      Box(min_m=(x0, y1 - t, 0.0), max_m=(x1, y1, 20.0)),  # north
                      Box(min_m=(x0, y0, 0.0), max_m=(x0 + t, y1, 20.0)),  # west, facing the start
                      Box(min_m=(x1 - t, y0, 0.0), max_m=(x1, -gate / 2, 20.0)),  # east, with the gate
                      Box(min_m=(x1 - t, gate / 2, 0.0), max_m=(x1, y1, 20.0))]
    elif family == "tall_blocks":
        bounds = Bounds(min_m=(0.0, -60.0, 0.0), max_m=(120.0, 60.0, 80.0))
        start, goal = np.array([5.0, 0.0, rng.uniform(5, 10)]), np.array([115.0, rng.uniform(-5, 5), rng.uniform(5, 10)])
        for k in range(int(rng.integers(1, 4))):
            x = 20.0 + k * 30.0 + rng.uniform(0, 8)
            yc = rng.uniform(-4, 4)
            half = rng.uniform(5.0, 10.0)
            obstacles.append(Box(min_m=(x, yc - half, 0.0), max_m=(x + rng.uniform(5, 10), yc + half,
                                                                      rng.uniform(50, 70))))
    elif family == "city":
        bounds = Bounds(min_m=(0.0, 0.0, 0.0), max_m=(200.0, 200.0, 80.0))
        start, goal = np.array([3.0, 3.0, 10.0]), np.array([197.0, 197.0, 10.0])
        for i in range(6):
            for j in range(6):
                cx, cy = 20.0 + 32.0 * i + rng.uniform(-3, 3), 20.0 + 32.0 * j + rng.uniform(-3, 3)
                h = rng.uniform(15.0, 70.0)
                if rng.uniform() < 0.6:
                    obstacles.append(YawedBox(center_m=(cx, cy, h / 2), size_m=(rng.uniform(10, 18), rng.uniform(10, 18), h),
                                              yaw_deg=rng.uniform(0, 90)))
                else:
                    r = rng.uniform(6.0, 10.0)
                    ang = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(5, 8))))
                    rad = r * rng.uniform(0.7, 1.0, len(ang))
                    poly = tuple((cx + q * np.cos(a), cy + q * np.sin(a)) for q, a in zip(rad, ang))
                    obstacles.append(Prism(polygon_m=poly, z_min_m=0.0, z_max_m=h))
    elif family in ("forest", "spheres"):
        bounds = Bounds(min_m=(0.0, 0.0, 0.0), max_m=(150.0, 150.0, 40.0))
        start, goal = np.array([5.0, 5.0, rng.uniform(5, 15)]), np.array([145.0, 145.0, rng.uniform(5, 15)])
        guard = 0
        want = 60 if family == "forest" else 40
        while len(obstacles) < want and guard < 2000:
            guard += 1
            xy = rng.uniform(10, 140, 2)
            if family == "forest":
                r = rng.uniform(1.0, 4.0)
                ob = Cylinder(center_m=tuple(xy), radius_m=r, z_min_m=0.0, z_max_m=rng.uniform(25.0, 40.0))
                far = min(np.hypot(*(start[:2] - xy)), np.hypot(*(goal[:2] - xy))) - r
            else:
                r = rng.uniform(3.0, 10.0)
                centre = np.array([*xy, rng.uniform(r, 40.0 - r)])
                ob = Sphere(center_m=tuple(centre), radius_m=r)
                far = min(np.linalg.norm(start - centre), np.linalg.norm(goal - centre)) - r
            if far > c + 1.0:
                obstacles.append(ob)
    elif family == "corridor_2km":
        world, start, goal = random_world(2000, seed, clearance_m=c)
        side = 2000.0
        width = 400.0
        bounds = Bounds(min_m=(0.0, 0.0, 0.0), max_m=(side, width, 60.0))
        # the same mix of obstacles, at the same density, in a 2000 x 100 m strip
        rng2 = np.random.default_rng(seed + 7919)
        start = np.array([5.0, width / 2, rng2.uniform(5, 15)])
        goal = np.array([side - 5.0, width / 2, rng2.uniform(5, 15)])
        for ob in world.obstacles:
            lo, hi = (np.array(b) for b in _xy_box(ob))
            x, y = rng2.uniform(0, side), rng2.uniform(0, width)
            shift = np.array([x, y]) - 0.5 * (lo + hi)
            moved = _shifted(ob, shift)
            if min(_column_distance(moved, start), _column_distance(moved, goal)) > c + 1.0:
                obstacles.append(moved)
    elif family == "obstacles_10k":
        return random_world(10000, seed, clearance_m=c)
    else:
        raise ValueError(f"unknown family {family!r} (known: {', '.join(FAMILIES)})")
    return World(obstacles=obstacles, bounds=bounds, clearance_m=c), start, goal


def _xy_box(ob):
    """Footprint bounding box ``((x0, y0), (x1, y1))`` of a box, cylinder or sphere."""
    if isinstance(ob, Box):
        return ob.min_m[:2], ob.max_m[:2]
    c, r = np.asarray(ob.center_m[:2]), ob.radius_m
    return tuple(c - r), tuple(c + r)


def _shifted(ob, d):
    """``ob`` moved horizontally by ``d`` (2,)."""
    dx, dy = float(d[0]), float(d[1])
    if isinstance(ob, Box):
        return Box(min_m=(ob.min_m[0] + dx, ob.min_m[1] + dy, ob.min_m[2]),
                   max_m=(ob.max_m[0] + dx, ob.max_m[1] + dy, ob.max_m[2]))
    if isinstance(ob, Cylinder):
        return Cylinder(center_m=(ob.center_m[0] + dx, ob.center_m[1] + dy), radius_m=ob.radius_m,
                        z_min_m=ob.z_min_m, z_max_m=ob.z_max_m)
    return Sphere(center_m=(ob.center_m[0] + dx, ob.center_m[1] + dy, ob.center_m[2]), radius_m=ob.radius_m)


def _column_distance(ob, p) -> float:
    """A lower bound (m) on the distance from ``p`` to ``ob``: to its footprint's bounding box."""
    lo, hi = (np.asarray(b) for b in _xy_box(ob))
    return float(np.linalg.norm(np.maximum(np.maximum(lo - p[:2], p[:2] - hi), 0.0)))
