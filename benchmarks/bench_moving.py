"""Moving obstacles: seeded encounter sets, success rate, extra flight time, planning time.

Each encounter is a mission: a 200 m straight run at 15 m through 0-300
static cylinders, with 1-5 intruders (spheres and cylinders, slower than the
vehicle) placed so that each meets the vehicle's straight-line schedule:
crossing (at right angles), head-on (along the path, against it, slightly
offset) or overtaking (the vehicle catches up with one going its way, a
little across). "Kept separation" is judged by an independent dense check
(every 10 ms, and 30 s of hovering at the goal afterwards), not by the
planner's own. The extra flight time is against the static plan flown at
once (ignoring the intruders); "ignoring: loses separation" says how many of
the encounters were real ones.

Replanning in flight (``--replan``, also part of the full run): the
latency of one decision of the offboard TrafficGuard (the check of the flown
trajectory against the predictions, and the retiming when it conflicts) with
300 static obstacles and 5 intruders reported as ADS-B traffic (the default
``traffic:`` cylinders, 30 m x +-15 m), at 5 moments along each of 20 seeded
encounters.

    python -m benchmarks.bench_moving [--quick] [--n N] [--seed S] [--replan]
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from mbpf_uav.scenario import scenario_from_mapping

KINDS = ("crossing", "head-on", "overtaking")
STATIC_COUNTS = (0, 50, 150, 300)
VEHICLE_M_S = 5.0


def encounter(seed: int, kind: str, n_intruders: int, n_static: int) -> dict:
    """One seeded mission (a mapping, as a mission file would hold it)."""
    rng = np.random.default_rng(seed)
    start, goal = np.array([0.0, 0.0, 15.0]), np.array([200.0, 0.0, 15.0])
    obstacles = []
    while len(obstacles) < n_static:
        x, y = rng.uniform(10, 190), rng.uniform(-90, 90)
        r = rng.uniform(1.5, 4.0)
        if min(math.hypot(x - start[0], y), math.hypot(x - goal[0], y)) < r + 10:
            continue
        obstacles.append({"type": "cylinder", "center": [round(x, 2), round(y, 2)], "radius_m": round(r, 2),
                          "z_min_m": 0, "z_max_m": round(rng.uniform(20, 50), 1)})
    for _ in range(n_intruders):
        f = rng.uniform(0.25, 0.75)
        meet = start + f * (goal - start) + np.array([0.0, rng.uniform(-3, 3), rng.uniform(-2, 2)])
        t_meet = f * 200.0 / VEHICLE_M_S + 1.25 + rng.uniform(-2, 2)  # the 2 m/s^2 start costs 1.25 s
        speed = rng.uniform(1.0, 0.8 * VEHICLE_M_S)
        if kind == "crossing":
            u = np.array([0.0, rng.choice([-1.0, 1.0]), 0.0])
        elif kind == "head-on":
            a = math.radians(rng.uniform(-8, 8))
            u = np.array([-math.cos(a), math.sin(a), 0.0])
        else:
            a = math.radians(rng.choice([-1, 1]) * rng.uniform(10, 20))
            u = np.array([math.cos(a), math.sin(a), 0.0])
            speed = rng.uniform(1.0, 0.6 * VEHICLE_M_S)
        p0 = meet - u * speed * t_meet
        if rng.random() < 0.5:
            ob = {"type": "sphere", "center": [round(float(v), 3) for v in p0], "radius_m": round(rng.uniform(1.5, 3), 2)}
        else:
            hh = rng.uniform(3, 8)
            ob = {"type": "cylinder", "center": [round(float(p0[0]), 3), round(float(p0[1]), 3)],
                  "radius_m": round(rng.uniform(1.5, 3), 2), "z_min_m": round(float(p0[2] - hh), 3),
                  "z_max_m": round(float(p0[2] + hh), 3)}
        ob["velocity_m_s"] = [round(float(v), 4) for v in u * speed]
        obstacles.append(ob)
    return {"name": f"{kind}-{seed}", "home": {"lat_deg": -35.36, "lon_deg": 149.16, "alt_amsl_m": 584.0},
            "start": start.tolist(), "goal": goal.tolist(),
            "bounds": {"min": [-20, -100, 0], "max": [220, 100, 60]}, "clearance_m": 2.0,
            "obstacles": obstacles, "vehicle": {"cruise_speed_m_s": VEHICLE_M_S, "max_accel_m_s2": 2.0}}


def dense_gap(mission: dict, states_at, duration_s: float, *, after_s: float = 30.0, step_s: float = 0.01) -> float:
    """Smallest distance to any intruder, every ``step_s`` s, from the file's numbers (not the planner's model)."""
    t = np.arange(0.0, duration_s + after_s, step_s)
    p = states_at(t)
    best = math.inf
    for ob in mission["obstacles"]:
        if "velocity_m_s" not in ob:
            continue
        v = np.array(ob["velocity_m_s"])
        if ob["type"] == "sphere":
            c = np.array(ob["center"]) + t[:, None] * v
            d = np.linalg.norm(p - c, axis=1) - ob["radius_m"]
        else:
            zc = (ob["z_min_m"] + ob["z_max_m"]) / 2
            c = np.array([*ob["center"], zc]) + t[:, None] * v
            dr = np.linalg.norm(p[:, :2] - c[:, :2], axis=1) - ob["radius_m"]
            dz = np.abs(p[:, 2] - c[:, 2]) - (ob["z_max_m"] - ob["z_min_m"]) / 2
            d = np.where((dr < 0) & (dz < 0), np.maximum(dr, dz), np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)))
        best = min(best, float(d.min()))
    return best


def run_one(seed: int, kind: str, n_intruders: int, n_static: int) -> dict:
    from mbpf_uav.flight import airborne_points
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.trajectory import limits_from_vehicle, trajectory_from_path

    mission = encounter(seed, kind, n_intruders, n_static)
    scn = scenario_from_mapping(mission, source=mission["name"])
    t0 = time.perf_counter()
    res = plan_scenario(scn)
    wall = time.perf_counter() - t0
    row = {"kind": kind, "intruders": n_intruders, "static": n_static, "ok": res.ok, "plan_s": wall,
           "reason": res.reason, "kept": False, "extra_s": None, "ignoring_lost": None}
    static = res.stages[len(res.stages) - (2 if res.ok else 1)] if res.stages else None
    if static is not None and static.collision_free:
        ign = trajectory_from_path(airborne_points(static.points, scn.vehicle), limits_from_vehicle(scn.vehicle),
                                   world=scn.world)
        row["ignoring_lost"] = dense_gap(mission, lambda t: ign.states_enu(t)[0], ign.duration_s) <= 2.0
    if res.ok:
        gap = dense_gap(mission, res.trajectory.positions_enu, res.trajectory.duration_s)
        row.update(kept=gap > 2.0, gap_m=gap, extra_s=res.spacetime.extra_time_s)
    return row


def replan_latency(cases: int, seed: int, *, retime_only: bool = False) -> dict:
    """Latency (ms) of the TrafficGuard's decision: the conflict check, and the replan when it conflicts.

    ``retime_only``: without the static world, so no detour is tried (the re-timing alone, as before detours).
    """
    from mbpf_uav.flight import airborne_points
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.replan import conflict, replan
    from mbpf_uav.traffic import TrafficOptions
    from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path

    opts = TrafficOptions()
    check_ms, replan_ms, safe, held, detours, extra_s = [], [], 0, 0, 0, []
    for i in range(cases):
        mission = encounter(seed + i, KINDS[i % 3], 5, 300)
        scn = scenario_from_mapping(mission, source=mission["name"])
        static = plan_scenario(replace(scn, moving=(), static_index=()))
        if not static.ok:
            continue
        traj = trajectory_from_path(airborne_points(static.final.points, scn.vehicle),
                                    limits_from_vehicle(scn.vehicle), world=scn.world, options=offboard_options())
        for tau0 in np.linspace(3.0, 0.6 * traj.duration_s, 5):
            movers = [replace(m, kind="cylinder", radius_m=opts.radius_m, half_height_m=opts.half_height_m,
                              start_m=m.positions_at([tau0])[0]) for m in scn.moving]
            t0 = time.perf_counter()
            chk = conflict(traj, tau0, movers, clearance_m=scn.world.clearance_m, horizon_s=opts.horizon_s,
                           accel_m_s2=4.0)
            check_ms.append((time.perf_counter() - t0) * 1e3)
            if chk.ok:
                continue
            t0 = time.perf_counter()
            dec = replan(traj, tau0, 1.5, movers, clearance_m=scn.world.clearance_m, horizon_s=opts.horizon_s,
                         world=None if retime_only else scn.world)
            replan_ms.append((time.perf_counter() - t0) * 1e3 + check_ms[-1])
            safe += dec.safe and not dec.detour
            detours += bool(dec.detour)
            held += not dec.safe
            if dec.detour:
                extra_s.append(dec.traj.duration_s - (traj.duration_s - tau0))
    return {"check_ms": np.array(check_ms), "replan_ms": np.array(replan_ms), "safe": safe, "held": held,
            "detours": detours, "extra_s": np.array(extra_s)}


def replan_table(r: dict) -> str:
    c, p = r["check_ms"], r["replan_ms"]
    out = ["| decision | count | p50 ms | p99 ms | max ms |", "| --- | ---: | ---: | ---: | ---: |",
           f"| check (every look) | {len(c)} | {np.percentile(c, 50):.1f} | {np.percentile(c, 99):.1f} |"
           f" {c.max():.1f} |"]
    if len(p):
        out.append(f"| check + replan | {len(p)} | {np.percentile(p, 50):.1f} | {np.percentile(p, 99):.1f} |"
                   f" {p.max():.1f} |")
    out.append(f"\nreplans: {r['safe']} found a clear retiming, {r['detours']} a clear detour, {r['held']} braked to "
               "hold (no clear way)")
    if len(r["extra_s"]):
        e = r["extra_s"]
        out.append(f"detours: extra flight time against the plan flown on mean {e.mean():.1f} s, max {e.max():.1f} s")
    return "\n".join(out)


def table(rows: list[dict]) -> str:
    out = ["| set | encounters | ignoring: loses separation | planned | kept separation (dense check) |"
           " extra flight time mean / max s | plan time p50 / p99 s |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    groups = [(k, [r for r in rows if r["kind"] == k]) for k in KINDS]
    groups += [(f"{n} intruder(s)", [r for r in rows if r["intruders"] == n]) for n in range(1, 6)]
    groups += [(f"{n} static", [r for r in rows if r["static"] == n]) for n in STATIC_COUNTS]
    groups.append(("all", rows))
    for name, rs in groups:
        if not rs:
            continue
        lost = sum(1 for r in rs if r["ignoring_lost"])
        ok = sum(r["ok"] for r in rs)
        kept = sum(r["kept"] for r in rs)
        extra = [r["extra_s"] for r in rs if r["extra_s"] is not None]
        times = np.array([r["plan_s"] for r in rs])
        ex = f"{np.mean(extra):.1f} / {np.max(extra):.1f}" if extra else "-"
        out.append(f"| {name} | {len(rs)} | {lost} | {ok} | {kept} ({100 * kept / len(rs):.0f} %) | {ex} |"
                   f" {np.percentile(times, 50):.2f} / {np.percentile(times, 99):.2f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="15 encounters instead of 100")
    ap.add_argument("--n", type=int, default=None, help="number of encounters (default 100)")
    ap.add_argument("--seed", type=int, default=1, help="first seed")
    ap.add_argument("--replan", action="store_true", help="only the in-flight replanning latency")
    ap.add_argument("--retime-only", action="store_true",
                    help="replanning in flight without detours (re-timing along the curve only)")
    args = ap.parse_args(argv)
    cases = 6 if args.quick else 20
    if args.replan:
        print("## Replanning in flight: 300 static obstacles, 5 ADS-B intruders\n")
        print(replan_table(replan_latency(cases, args.seed, retime_only=args.retime_only)))
        return 0
    n = args.n or (15 if args.quick else 100)
    rows = []
    for i in range(n):
        seed = args.seed + i
        rng = np.random.default_rng(10_000 + seed)
        kind = KINDS[i % 3]
        rows.append(run_one(seed, kind, int(rng.integers(1, 6)), int(STATIC_COUNTS[(i // 3) % 4])))
    print("## Moving obstacles: seeded encounters (vehicle 5 m/s, 2 m/s^2; intruders slower; clearance 2 m)\n")
    print(table(rows))
    fails = [r for r in rows if not r["kept"]]
    if fails:
        print("\nnot kept: " + "; ".join(f"{r['kind']} x{r['intruders']} static {r['static']}: "
                                          f"{r['reason'] or 'dense check'}" for r in fails))
    print("\n## Replanning in flight: 300 static obstacles, 5 ADS-B intruders\n")
    print(replan_table(replan_latency(cases, args.seed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
