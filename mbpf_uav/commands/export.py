"""``mbpf-uav export MISSION --format plan|waypoints|geojson|csv|html|all -o DIR``: plan, then write files.

Nothing is written when planning fails (exit 2) or the mission cannot be
built (exit 1). The set is written all or nothing: every target is checked
before planning (an existing file without ``--force``, a dangling symlink, a
directory in the way), every file is written to a temporary file first, and
only then are they all renamed into place; on a failure (a full disk) the
directory is as it was.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

FORMATS = ("plan", "waypoints", "geojson", "csv")  # `all`: the ground-station files
PAGES = ("html",)  # written only when asked for by name: the offline map page (mappage.py)
SUFFIX = {"plan": ".plan", "waypoints": ".waypoints", "geojson": ".geojson", "csv": ".csv", "html": ".html"}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export", help="plan a mission file and write .plan/.waypoints/.geojson/.csv",
        description="Plan MISSION and write the mission as QGroundControl .plan, QGC WPL 110 .waypoints, "
                    "GeoJSON and/or CSV into DIR (named after the scenario).",
        epilog="exit codes: 0 written, 1 bad input or a mission that cannot be built, "
               "2 no safe path (nothing written)")
    p.add_argument("mission", nargs="?", metavar="MISSION", help="mission file (YAML or JSON)")
    p.add_argument("--from", dest="from_file", metavar="FILE",
                   help="write a ground station's mission (.plan or .waypoints) made safe in --world instead "
                        "(formats plan, waypoints, csv; files named FILE's stem + '-safe')")
    p.add_argument("--world", metavar="WORLD", help="with --from: the mission file whose world applies")
    p.add_argument("--format", "-f", dest="formats", action="append", choices=(*FORMATS, *PAGES, "all"),
                   help="format to write (repeatable; default: all = plan, waypoints, geojson, csv; html: the "
                        "offline map page, only when named)")
    p.add_argument("-o", "--output", dest="output", metavar="DIR", default=".",
                   help="directory to write into (created if missing)")
    p.add_argument("--name", default=None, help="file name stem (default: the scenario's name)")
    p.add_argument("--force", action="store_true", help="replace existing files")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.add_argument("--ignore-moving", action="store_true",
                   help="with moving obstacles in MISSION: write the path planned round the static ones only "
                        "(a mission file has no timing, so it cannot keep clear of obstacles that move)")
    from mbpf_uav.made_safe import check_usage

    p.set_defaults(run=run, check_usage=check_usage)  # MISSION / --from / --world, when the line is read


def _plan(scenario):
    """The planner, imported late (the CLI must start even while it is being built)."""
    from mbpf_uav.planner.pipeline import plan_scenario

    return plan_scenario(scenario)


def targets(out_dir: Path, stem: str, formats: list[str]) -> dict[str, Path]:
    chosen = FORMATS if (not formats or "all" in formats) else tuple(f for f in FORMATS if f in formats)
    chosen = (*chosen, *(f for f in PAGES if f in formats))
    return {f: out_dir / f"{stem}{SUFFIX[f]}" for f in chosen}


def run(args: argparse.Namespace) -> int:
    from mbpf_uav.errors import FormatError
    from mbpf_uav.files import check_targets, file_stem, write_files
    from mbpf_uav.formats.csv import csv_text
    from mbpf_uav.formats.geojson import geojson_text
    from mbpf_uav.formats.qgc_plan import mission_plan_text
    from mbpf_uav.formats.wpl import waypoints_text
    from mbpf_uav.mappage import map_page
    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.scenario import load_scenario

    if args.from_file:
        return _run_from(args)
    if not args.mission:
        raise FormatError("export: give MISSION (a mission file), or --from FILE --world WORLD")
    scenario = load_scenario(args.mission)
    out_dir = Path(args.output)
    stem = file_stem(args.name, "--name") if args.name is not None else file_stem(scenario.name, f"{scenario.source}: name")
    files = targets(out_dir, stem, args.formats or [])
    if out_dir.exists() and not out_dir.is_dir():
        raise FormatError(f"{out_dir}: not a directory")
    if out_dir.is_dir():
        check_targets(files.values(), force=args.force)
    if scenario.moving:  # as upload: a mission has no timing
        from mbpf_uav.commands.upload import refuse_moving
        from mbpf_uav.planner.spacetime import plan_ignoring_moving

        refuse_moving(scenario, str(args.mission), args.ignore_moving, what="export", nothing="nothing written")
        result = plan_ignoring_moving(scenario)
    else:
        result = _plan(scenario)
    if not result.ok:
        print(f"mbpf-uav: no safe path for {scenario.source} ({result.status.value}): {result.message}; "
              "nothing written", file=sys.stderr)
        return 2
    path = result.final
    plan = mission_for_scenario(scenario, path)
    texts = {
        "plan": lambda: mission_plan_text(plan),
        "waypoints": lambda: waypoints_text(plan.mission, autopilot=plan.autopilot, home=plan.origin),
        "geojson": lambda: geojson_text(plan, path.points, scenario.world),
        "csv": lambda: csv_text(plan.mission, plan.origin),
        "html": lambda: map_page(scenario, result, plan),
    }
    contents = {target: texts[name]() for name, target in files.items()}  # every text before any file
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"{out_dir}: cannot create the directory ({exc.strerror or exc})") from None
    write_files(contents, force=args.force)  # all or nothing
    if not args.quiet:
        n_wp = len(plan.waypoints_enu)
        print(f"{scenario.name}: {len(path.points)} path points -> {n_wp} waypoints, {len(plan.mission)} "
              f"mission items ({plan.autopilot}), {len(plan.fence)} fence, {len(plan.rally)} rally")
        for target in files.values():
            print(f"  wrote {target}")
    return 0


def _run_from(args: argparse.Namespace) -> int:
    """``export --from FILE --world WORLD``: the operator's mission made safe, written all or nothing."""
    from mbpf_uav.errors import FormatError, MbpfError
    from mbpf_uav.files import check_targets, file_stem, write_files
    from mbpf_uav.made_safe import FROM_FORMATS, export_texts, make_safe_files, summary_lines, warn

    if not args.world:
        raise MbpfError("export: --from FILE needs --world WORLD.yaml (the obstacles to make it safe in)")
    out_dir = Path(args.output)
    stem = file_stem(args.name, "--name") if args.name is not None else f"{Path(args.from_file).stem}-safe"
    wanted = list(FROM_FORMATS) if (not args.formats or "all" in args.formats) else list(args.formats)
    bad = [f for f in wanted if f not in FROM_FORMATS]
    if bad:
        raise MbpfError(f"export --from: -f {bad[0]} needs a planned path (write it from a mission file); with "
                        f"--from: {', '.join(FROM_FORMATS)}")
    files = {f: out_dir / f"{stem}{SUFFIX[f]}" for f in wanted}
    if out_dir.exists() and not out_dir.is_dir():
        raise FormatError(f"{out_dir}: not a directory")
    if out_dir.is_dir():
        check_targets(files.values(), force=args.force)
    done = make_safe_files(args.from_file, args.world)  # UnsafePathError: exit 2, nothing written
    texts = export_texts(done, wanted)
    contents = {files[f]: texts[f] for f in wanted}
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"{out_dir}: cannot create the directory ({exc.strerror or exc})") from None
    write_files(contents, force=args.force)  # all or nothing
    warn(done)
    lists = done.safe.lists
    if "waypoints" in wanted and (lists.fence or lists.rally):
        print(f"mbpf-uav: note: {files['waypoints']} holds the mission only (a .waypoints file has no fence or "
              "rally; the .plan keeps them)", file=sys.stderr)
    if not args.quiet:
        print("\n".join(summary_lines(done)))
        for target in files.values():
            print(f"  wrote {target}")
    return 0
