"""``mbpf-uav download``: read mission, fence and rally back into a .plan or .waypoints file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from mbpf_uav.autopilots import profile_for
from mbpf_uav.commands.upload import (
    EXIT_CODES_HELP,
    TYPE_NAMES,
    ProgressBar,
    emit,
)
from mbpf_uav.errors import EXIT_INTERRUPTED, FormatError, MbpfError, MissionCancelled
from mbpf_uav.items import MissionType
from mbpf_uav.link_options import add_link_options, open_session


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "download", help="read the vehicle's mission (+fence, rally) into a file",
        description="Download mission, fence and rally and write them as .plan or .waypoints"
                    " (.waypoints holds the mission only).",
        epilog=EXIT_CODES_HELP)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.plan or FILE.waypoints")
    p.add_argument("--force", action="store_true", help="replace FILE if it exists")
    add_link_options(p)
    p.set_defaults(run=run)


def _placeholder_home(mission) -> Any:
    """The first located item's position at altitude 0: what stands in for an unknown home."""
    from mbpf_uav.formats import has_position
    from mbpf_uav.geo import GeoOrigin

    first = next((it for it in mission if has_position(it.command) and (it.x or it.y)), None)
    return GeoOrigin(lat_deg=first.x / 1e7 if first else 0.0, lon_deg=first.y / 1e7 if first else 0.0,
                     alt_amsl_m=0.0)


def _write(path: Path, autopilot: str, lists: dict[int, list], *, home: Any, force: bool) -> None:
    mission, fence, rally = (tuple(lists.get(int(t), ())) for t in MissionType)
    suffix = path.suffix.lower()
    if home is None and not profile_for(autopilot).home_at_seq0:
        home = _placeholder_home(mission)
    if suffix == ".plan":
        from mbpf_uav.formats.qgc_plan import write_plan_items

        write_plan_items(path, mission=mission, fence=fence, rally=rally, autopilot=autopilot, home=home,
                         force=force)
    elif suffix == ".waypoints":
        from mbpf_uav.formats.wpl import write_waypoints_items

        write_waypoints_items(path, mission=mission, fence=fence, rally=rally, autopilot=autopilot, home=home,
                              force=force)
    else:
        raise FormatError(f"{path}: -o must end in .plan or .waypoints")


def run(args: argparse.Namespace) -> int:
    out = Path(args.output)
    if out.suffix.lower() not in (".plan", ".waypoints"):
        raise FormatError(f"{out}: -o must end in .plan or .waypoints")
    from mbpf_uav.files import check_target

    check_target(out, force=args.force)  # before connecting: a download is never lost to a bad -o
    bar = ProgressBar(enabled=not (args.quiet or args.json))
    lists: dict[int, list] = {}
    payload: dict[str, Any] = {"command": "download", "connect": args.connect, "backend": args.backend}
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            for mtype in MissionType:
                lists[int(mtype)] = session.download(
                    session.link, int(mtype), progress=bar.callback(f"download {mtype.name.lower()}"))
                bar.close()
            home = None
            if not profile_for(session.autopilot).home_at_seq0:  # ArduPilot's mission item 0 is its home; PX4 has none
                from mbpf_uav.mavlink.session import vehicle_home

                home = vehicle_home(session)
                payload["home"] = None if home is None else [home.lat_deg, home.lon_deg, home.alt_amsl_m]
                if home is None:
                    print("mbpf-uav: warning: the vehicle did not report its home position (HOME_POSITION):"
                          f" {out} holds the first waypoint's position at altitude 0 as its planned home",
                          file=sys.stderr)
            _write(out, session.autopilot, lists, home=home, force=args.force)
    except MissionCancelled as exc:
        bar.close()
        print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MbpfError:
        bar.close()
        raise
    counts = {TYPE_NAMES[t]: len(v) for t, v in lists.items()}
    payload.update(ok=True, output=str(out), counts=counts)
    emit(args, payload, f"wrote {out}: " + ", ".join(f"{n} {k}" for k, n in counts.items()))
    return 0
