"""``mbpf-uav clear``: clear mission, fence and rally on the vehicle (MISSION_CLEAR_ALL each)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from mbpf_uav.commands.upload import EXIT_CODES_HELP, TYPE_NAMES, add_link_options, emit, open_session
from mbpf_uav.errors import MissionCancelled

_WHICH = {"mission": (0,), "fence": (1,), "rally": (2,), "all": (0, 1, 2)}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "clear", help="clear the vehicle's mission (and fence, rally)",
        description="Clear mission, fence and rally on the vehicle (or just --only one).",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", choices=tuple(_WHICH), default="all", help="what to clear (default all)")
    add_link_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    payload: dict[str, Any] = {"command": "clear", "connect": args.connect, "backend": args.backend}
    cleared: list[str] = []
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            for mtype in _WHICH[args.only]:
                session.clear(session.link, mtype)
                cleared.append(TYPE_NAMES[mtype])
    except MissionCancelled as exc:
        print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 130
    payload.update(ok=True, cleared=cleared)
    emit(args, payload, f"{args.connect}: cleared {', '.join(cleared)}")
    return 0
