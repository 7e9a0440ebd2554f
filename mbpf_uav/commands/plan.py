"""``mbpf-uav plan MISSION [--json] [--plot out.png]``: plan and report every stage.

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
        description="Plan MISSION with MBPF (densify -> mbpf -> shortcut -> snake) and check the final "
                    "path exactly against every obstacle inflated by the clearance.",
        epilog="exit codes: 0 ok, 1 bad input, 2 no safe path")
    p.add_argument("mission", metavar="MISSION", help="mission file (YAML or JSON)")
    p.add_argument("--json", action="store_true", help="print the result as JSON (stages and final path)")
    p.add_argument("--plot", metavar="PNG", help="draw the world, every stage and the waypoints to PNG")
    p.add_argument("--force", action="store_true", help="replace the --plot file if it exists")
    p.set_defaults(run=run)


def result_json(result) -> dict:
    """The ``--json`` shape: status, stages with their metrics, and the final path (ENU m)."""
    path = [[round(float(x), 4) for x in p] for p in result.stages[-1].points] if result.ok else []
    out = {
        "status": "ok" if result.ok else "no_safe_path",
        "stages": [s.summary() for s in result.stages],
        "path": path,
    }
    fl = getattr(result, "flight", None)
    out["flight"] = None  # null: the path itself failed, so no flight was checked
    if fl is not None:  # the whole flight: climb, path and end action (null clearance: no obstacles)
        clear = round(fl.min_clearance_m, 4) if math.isfinite(fl.min_clearance_m) else None
        out["flight"] = {"min_clearance_m": clear, "ok": fl.ok, "reason": fl.reason}
    return out


def stage_table(result) -> str:
    rows = [("stage", "length_m", "points", "free", "min_clear_m", "max_turn_deg", "time_s")]
    for s in result.stages:
        clear = "-" if not math.isfinite(s.min_clearance_m) else f"{s.min_clearance_m:.2f}"
        rows.append((s.stage, f"{s.length_m:.2f}", str(s.n_points), "yes" if s.collision_free else "NO",
                     clear, f"{s.max_turn_deg:.1f}", f"{s.time_s:.3f}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _check_plot_target(target: str, *, force: bool) -> None:
    """Refuse a picture path that cannot be written, before any planning."""
    from pathlib import Path

    from mbpf_uav.errors import FormatError
    from mbpf_uav.files import check_target

    out = Path(target)
    if out.suffix.lower() != ".png":
        raise FormatError(f"{target}: --plot writes PNG pictures; give a file name ending in .png")
    check_target(out, force=force)


def run(args: argparse.Namespace) -> int:
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario

    scenario = load_scenario(args.mission)
    if args.plot:
        _check_plot_target(args.plot, force=args.force)
    result = plan_scenario(scenario)
    if args.plot:
        from mbpf_uav.mission import mission_for_scenario
        from mbpf_uav.plot import plot_plan

        plan = mission_for_scenario(scenario, result.final) if result.ok else None
        plot_plan(scenario, result, plan, args.plot, force=args.force)
    if args.json:
        print(json.dumps(result_json(result)))
    else:
        print(f"{scenario.name}: {scenario.source}")
        print(stage_table(result))
        if result.mbpf is not None:
            rep = result.mbpf
            print(f"mbpf: {int(rep.converged.sum())} of {len(rep.converged)} points settled in the safe zone "
                  f"(safe_zone {scenario.planner.safe_zone:g}), at most {int(rep.iterations.max(initial=0))} steps")
        if result.ok:
            final = result.final
            fl = result.flight
            clear = fl.min_clearance_m if fl is not None else final.min_clearance_m
            how = (f"exactly clear of every obstacle by {clear:.2f} m" if math.isfinite(clear)
                   else "no obstacles")
            print(f"status: ok - final path {final.length_m:.1f} m, {final.n_points} points; the whole flight "
                  f"(climb, path, end action) {how} (clearance {scenario.world.clearance_m} m)")
        if args.plot:
            print(f"picture: {args.plot}")
    if not result.ok:
        print(f"mbpf-uav: {scenario.source}: no safe path ({result.status.value}): {result.message}",
              file=sys.stderr)
        return 2
    return 0
