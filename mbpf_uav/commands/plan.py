"""``mbpf-uav plan MISSION [--json] [--plot out.png] [--html map.html]``: plan and report every stage.

Exit codes: 0 a safe path was found, 2 no safe path (``no_safe_path``), 1 bad
input (the mission file, or the plot path).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan", help="plan a mission file and print each stage's figures",
        description="Plan MISSION with MBPF (densify -> mbpf -> shortcut -> snake -> tighten) and check the final "
                    "path exactly against every obstacle inflated by the clearance.",
        epilog="exit codes: 0 ok, 1 bad input, 2 no safe path")
    p.add_argument("mission", nargs="?", metavar="MISSION", help="mission file (YAML or JSON)")
    p.add_argument("--from", dest="from_file", metavar="FILE",
                   help="a ground station's mission (.plan or .waypoints) to make safe in --world: each blocked "
                        "leg is planned round the obstacles, every other item kept")
    p.add_argument("--world", metavar="WORLD",
                   help="with --from: a mission file whose obstacles, imports, clearance, planner and vehicle "
                        "sections apply (its start and goal are not needed)")
    p.add_argument("--json", action="store_true", help="print the result as JSON (stages and final path)")
    p.add_argument("--plot", metavar="PNG", help="draw the world, every stage and the waypoints to PNG")
    p.add_argument("--html", metavar="HTML", help="write a self-contained map page (works offline) of the plan")
    p.add_argument("--force", action="store_true", help="replace the --plot / --html file if it exists")
    p.add_argument("--compare", action="store_true",
                   help="plan four times and print the paper's Table 1 rows: MBPF, Visibility Maps alone, "
                        "Snake alone, Visibility Maps then Snake")
    from mbpf_uav.made_safe import check_usage

    p.set_defaults(run=run, check_usage=check_usage)  # MISSION / --from / --world, when the line is read


def path_geo(origin, points) -> list[list[float]]:
    """``[[lat_deg, lon_deg, alt_m], ...]`` of ENU points (``alt_m`` above home): the ``path_geo`` of --json."""
    import numpy as np

    from mbpf_uav.geo import enu_to_geodetic

    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return []
    lat, lon, alt = enu_to_geodetic(origin, pts)
    return [[round(float(a), 8), round(float(b), 8), round(float(c), 4)] for a, b, c in zip(lat, lon, alt)]


def result_json(result, scenario=None) -> dict:
    """The ``--json`` shape: status, stages, the final path (ENU m) and, given the scenario, ``path_geo``
    (the same points in latitude/longitude, altitude above home) and ``imports`` (what each map file brought)."""
    path = [[round(float(x), 4) for x in p] for p in result.stages[-1].points] if result.ok else []
    out = {
        "status": "ok" if result.ok else "no_safe_path",
        "reason": result.reason or None,  # null when ok; no_path | time_limit | gate_failed | flight_unsafe
        "margin_m": None if result.margin_m is None else round(result.margin_m, 4),
        "mbpf_chain": getattr(result, "chain", "") or None,  # exits | plain (exits+plain: leg by leg); null: none
        "stages": [s.summary() for s in result.stages],
        "path": path,
    }
    if scenario is not None:
        out["path_geo"] = path_geo(scenario.origin, result.stages[-1].points) if result.ok else []
        out["imports"] = [rep.as_json() for rep in scenario.imports]
    fl = getattr(result, "flight", None)
    out["flight"] = None  # null: the path itself failed, so no flight was checked
    if fl is not None:  # the whole flight: climb, path and end action (null clearance: no obstacles)
        clear = round(fl.min_clearance_m, 4) if math.isfinite(fl.min_clearance_m) else None
        out["flight"] = {"min_clearance_m": clear, "ok": fl.ok, "reason": fl.reason}
    st = getattr(result, "spacetime", None)
    if st is not None:  # moving obstacles: the timed flight that keeps clear of them
        out["spacetime"] = spacetime_json(st)
        out["trajectory"] = trajectory_json(result.trajectory)
    return out


TRAJECTORY_RATE_HZ = 10.0  # plan --json's "trajectory" samples


def trajectory_json(trajectory, rate_hz: float = TRAJECTORY_RATE_HZ) -> list[list[float]]:
    """``[[t_s, x, y, z], ...]`` (ENU m) every ``1 / rate_hz`` s from leaving the start to arriving."""
    from mbpf_uav.geo import ned_to_enu

    s = trajectory.sample_arrays(rate_hz)
    enu = ned_to_enu(s.pos_ned_m)
    return [[round(float(t), 3), *(round(float(x), 4) for x in p)] for t, p in zip(s.t_s, enu, strict=True)]


def spacetime_json(st) -> dict:
    clear = round(st.min_clearance_m, 4) if math.isfinite(st.min_clearance_m) else None
    return {"min_clearance_m": clear, "flight_time_s": round(st.flight_time_s, 3),
            "ignoring_moving_time_s": round(st.ignoring_time_s, 3), "extra_time_s": round(st.extra_time_s, 3),
            "holds": [{"t_s": round(t, 3), "wait_s": round(w, 3), "at": [round(x, 3) for x in p]}
                      for t, w, p in st.holds],
            "detour": st.detours, "check_bound_m": st.sag_m}


def stage_table(result) -> str:
    rows = [("stage", "length_m", "points", "free", "min_clear_m", "max_turn_deg", "bridges", "time_s")]
    for s in result.stages:
        clear = "-" if not math.isfinite(s.min_clearance_m) else f"{s.min_clearance_m:.2f}"
        rows.append((s.stage, f"{s.length_m:.2f}", str(s.n_points), "yes" if s.collision_free else "NO",
                     clear, f"{s.max_turn_deg:.1f}", "-" if s.bridges is None else str(s.bridges),
                     f"{s.time_s:.3f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def chain_line(result) -> str:
    """One line on the MBPF chain kept, and every chain tried with its final length."""
    tried = "; ".join(f"{k} {'failed the gate' if m is None else f'{m:.1f} m'}" for k, m in result.chains_tried)
    return f"mbpf chain: {result.chain} kept" + (f" (final path: {tried})" if len(result.chains_tried) > 1 else "")


def spacetime_line(st, n_moving: int) -> str:
    """One line on the timed flight against the moving obstacles."""
    clear = f"{st.min_clearance_m:.2f} m" if math.isfinite(st.min_clearance_m) else "-"
    holds = ", ".join(f"{w:.1f} s at t = {t:.1f} s" for t, w, _ in st.holds) or "none"
    return (f"space-time: {n_moving} moving obstacle(s) kept clear by at least {clear} at every instant "
            f"(proved; {st.sag_m * 1000:.1f} mm bound between samples); flight {st.flight_time_s:.1f} s, "
            f"{st.extra_time_s:+.1f} s against ignoring them; hovers: {holds}; detour: {'yes' if st.detours else 'no'}")


def _check_plot_target(target: str, *, force: bool, option: str = "--plot", suffixes=(".png",),
                       what: str = "PNG pictures") -> None:
    """Refuse a picture or page path that cannot be written, before any planning."""
    from pathlib import Path

    from mbpf_uav.errors import FormatError
    from mbpf_uav.files import check_target

    out = Path(target)
    if out.suffix.lower() not in suffixes:
        raise FormatError(f"{target}: {option} writes {what}; give a file name ending in {' or '.join(suffixes)}")
    check_target(out, force=force)


def run(args: argparse.Namespace) -> int:
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario

    if args.from_file:
        return _run_from(args)
    if not args.mission:
        from mbpf_uav.errors import MbpfError

        raise MbpfError("plan: give MISSION (a mission file), or --from FILE --world WORLD")

    if args.plot:  # before planning: the operator learns at once
        from mbpf_uav.extras import require

        require("plot", "--plot")
    scenario = load_scenario(args.mission)
    if args.compare:
        return _compare(scenario, args.json)
    html = getattr(args, "html", None)
    if args.plot:
        _check_plot_target(args.plot, force=args.force)
    if html:
        _check_plot_target(html, force=args.force, option="--html", suffixes=(".html", ".htm"), what="a map page")
    result = plan_scenario(scenario)
    plan = None
    if (args.plot or html) and result.ok:
        from mbpf_uav.mission import mission_for_scenario

        plan = mission_for_scenario(scenario, result.final)
    if args.plot:
        from mbpf_uav.plot import plot_plan

        plot_plan(scenario, result, plan, args.plot, force=args.force)
    if html:
        from mbpf_uav.files import write_file
        from mbpf_uav.mappage import map_page

        write_file(html, map_page(scenario, result, plan), force=args.force)
    if args.json:
        print(json.dumps(result_json(result, scenario)))
    else:
        print(f"{scenario.name}: {scenario.source}")
        for rep in scenario.imports:
            print(f"imports: {rep.summary()}")
        print(stage_table(result))
        if result.mbpf is not None:
            rep = result.mbpf
            print(f"mbpf: {int(rep.converged.sum())} of {len(rep.converged)} points settled in the safe zone "
                  f"(safe_zone {scenario.planner.safe_zone:g}), at most {int(rep.iterations.max(initial=0))} steps")
        if result.margin_m is not None:
            asked = scenario.planner.margin_m
            kept = (f"planning margin {result.margin_m:g} m" if result.margin_m == asked else
                    f"planning margin {result.margin_m:g} m (no path kept the {asked:g} m asked)")
            print(f"{kept} beyond the clearance")
        if getattr(result, "chain", ""):
            print(chain_line(result))
        if result.ok:
            final = result.final
            fl = result.flight
            clear = fl.min_clearance_m if fl is not None else final.min_clearance_m
            how = (f"exactly clear of every obstacle by {clear:.2f} m" if math.isfinite(clear)
                   else "no obstacles")
            print(f"status: ok - final path {final.length_m:.1f} m, {final.n_points} points; the whole flight "
                  f"(climb, path, end action) {how} (clearance {scenario.world.clearance_m} m)")
            if result.spacetime is not None:
                print(spacetime_line(result.spacetime, len(scenario.moving)))
        if args.plot:
            print(f"picture: {args.plot}")
        if html:
            print(f"map page: {html}")
    if not result.ok:
        print(f"mbpf-uav: {scenario.source}: no safe path ({result.reason or result.status.value}): "
              f"{result.message}", file=sys.stderr)
        return 2
    return 0


def _run_from(args: argparse.Namespace) -> int:
    """``plan --from FILE --world WORLD``: make the operator's mission safe and say what was done (no file)."""
    from mbpf_uav.errors import MbpfError, UnsafePathError
    from mbpf_uav.made_safe import make_safe_files, summary_json, summary_lines, warn

    if not args.world:
        raise MbpfError("plan: --from FILE needs --world WORLD.yaml (the obstacles to make it safe in)")
    if args.plot or args.html or args.compare:
        raise MbpfError("plan: --plot, --html and --compare plan a mission file; not available with --from")
    try:
        done = make_safe_files(args.from_file, args.world)
    except UnsafePathError as exc:
        if args.json:
            print(json.dumps({"status": "no_safe_path", "reason": "unsafe_leg", "error": str(exc)}))
            args.json_printed = True
        print(f"mbpf-uav: {args.from_file}: no safe mission: {exc}", file=sys.stderr)
        return 2
    warn(done)
    if args.json:
        print(json.dumps(summary_json(done)))
    else:
        print("\n".join(summary_lines(done)))
    return 0


# the paper's Table 1 columns, as rows, then ours: the default post-processing, the path pulled taut
COMPARE_ROWS = (("MBPF", ()), ("Visibility Maps", ("shortcut",)), ("Snake", ("snake",)),
                ("Visibility Maps + Snake", ("shortcut", "snake")),
                ("Visibility Maps + Snake + tighten", ("shortcut", "snake", "tighten")))


def compare_rows(scenario) -> list[dict]:
    """Plan the mission once per row of ``COMPARE_ROWS`` (same MBPF chain, different post-processing)."""
    import time
    from dataclasses import replace

    from mbpf_uav.planner import SnakeConfig, TightenConfig, plan

    rows = []
    mbpf_len = None
    for label, post in COMPARE_ROWS:
        cfg = replace(scenario.planner, post=post, shortcut=True, snake=scenario.planner.snake or SnakeConfig(),
                      tighten=scenario.planner.tighten or TightenConfig(),
                      chains=scenario.planner.chain_kinds[:1])  # one chain, so every row post-processes it
        t0 = time.perf_counter()
        res = plan(scenario.world, scenario.start_m, scenario.goal_m, cfg)
        wall = time.perf_counter() - t0
        last = res.stages[-1] if res.stages else None
        if mbpf_len is None and res.stages:
            mbpf_len = res.stage("mbpf").length_m
        length = last.length_m if last is not None and (last.stage != "mbpf" or not post) else None
        rows.append({
            "method": label,
            "post": list(post),
            "length_m": None if length is None else round(length, 3),
            "reduction_pct": (None if length is None or not mbpf_len
                              else round(100.0 * (mbpf_len - length) / mbpf_len, 2)),
            "collision_free": bool(last is not None and length is not None and last.collision_free),
            "status": "ok" if res.ok else "no_safe_path",
            "time_s": round(wall, 4),
        })
    return rows


def _compare(scenario, as_json: bool) -> int:
    rows = compare_rows(scenario)
    if as_json:
        print(json.dumps({"mission": scenario.name, "rows": rows}))
        return 0
    print(f"{scenario.name}: {scenario.source}")
    table = [("method", "length_m", "vs MBPF", "collision-free", "time_s")]
    for r in rows:
        red = "-" if r["reduction_pct"] is None or r["method"] == "MBPF" else f"{-r['reduction_pct']:+.2f} %"
        length = "-" if r["length_m"] is None else f"{r['length_m']:.2f}"
        table.append((r["method"], length, red, "yes" if r["collision_free"] else "NO", f"{r['time_s']:.3f}"))
    widths = [max(len(t[i]) for t in table) for i in range(len(table[0]))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(t, widths))) for t in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    print("\n".join(lines))
    return 0
