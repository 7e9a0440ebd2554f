"""``mbpf-uav export MISSION --format plan|waypoints|geojson|csv|all -o DIR``: plan, then write files.

Nothing is written when planning fails (exit 2) or the mission cannot be
built (exit 1). Every target is checked before the first is written, so an
existing file without ``--force`` leaves the directory untouched; each file
is written atomically (temporary file, then rename).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

FORMATS = ("plan", "waypoints", "geojson", "csv")
SUFFIX = {"plan": ".plan", "waypoints": ".waypoints", "geojson": ".geojson", "csv": ".csv"}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export", help="plan a mission file and write .plan/.waypoints/.geojson/.csv",
        description="Plan MISSION and write the mission as QGroundControl .plan, QGC WPL 110 .waypoints, "
                    "GeoJSON and/or CSV into DIR (named after the scenario).",
        epilog="exit codes: 0 written, 1 bad input or a mission that cannot be built, "
               "2 no safe path (nothing written)")
    p.add_argument("mission", metavar="MISSION", help="mission file (YAML or JSON)")
    p.add_argument("--format", "-f", dest="formats", action="append", choices=(*FORMATS, "all"),
                   help="format to write (repeatable; default: all)")
    p.add_argument("-o", "--output", dest="output", metavar="DIR", default=".",
                   help="directory to write into (created if missing; default: .)")
    p.add_argument("--name", default=None, help="file name stem (default: the scenario's name)")
    p.add_argument("--force", action="store_true", help="replace existing files")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def _plan(scenario):
    """The planner, imported late (the CLI must start even while it is being built)."""
    from mbpf_uav.planner.pipeline import plan_scenario

    return plan_scenario(scenario)


def targets(out_dir: Path, stem: str, formats: list[str]) -> dict[str, Path]:
    chosen = FORMATS if (not formats or "all" in formats) else tuple(f for f in FORMATS if f in formats)
    return {f: out_dir / f"{stem}{SUFFIX[f]}" for f in chosen}


def run(args: argparse.Namespace) -> int:
    from mbpf_uav import formats as fmt
    from mbpf_uav.errors import FormatError
    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.scenario import load_scenario

    scenario = load_scenario(args.mission)
    out_dir = Path(args.output)
    files = targets(out_dir, args.name or scenario.name, args.formats or [])
    if not args.force:
        for path in files.values():
            if path.exists():
                raise FormatError(f"{path}: already exists (use --force to replace it)")
    result = _plan(scenario)
    if not result.ok:
        print(f"mbpf-uav: no safe path for {scenario.source} ({result.status.value}): {result.message}; "
              "nothing written", file=sys.stderr)
        return 2
    path = result.final
    plan = mission_for_scenario(scenario, path)
    if out_dir.exists() and not out_dir.is_dir():
        raise FormatError(f"{out_dir}: not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"{out_dir}: cannot create the directory ({exc.strerror or exc})") from None
    writers = {
        "plan": lambda p: fmt.write_plan(plan, p, force=args.force),
        "waypoints": lambda p: fmt.write_waypoints(plan, p, force=args.force),
        "geojson": lambda p: fmt.write_geojson(plan, p, path.points, scenario.world, force=args.force),
        "csv": lambda p: fmt.write_csv(plan, p, force=args.force),
    }
    for name, target in files.items():
        writers[name](target)
    if not args.quiet:
        n_wp = len(plan.waypoints_enu)
        print(f"{scenario.name}: {len(path.points)} path points -> {n_wp} waypoints, {len(plan.mission)} "
              f"mission items ({plan.autopilot}), {len(plan.fence)} fence, {len(plan.rally)} rally")
        for target in files.values():
            print(f"  wrote {target}")
    return 0
