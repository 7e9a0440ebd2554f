"""``mbpf-uav clear``: clear mission, fence and rally on the vehicle (MISSION_CLEAR_ALL each)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from mbpf_uav.commands.upload import (
    EXIT_CODES_HELP,
    TYPE_NAMES,
    emit,
)
from mbpf_uav.errors import EXIT_INTERRUPTED, MbpfError, MissionCancelled
from mbpf_uav.link_options import add_link_options, open_session

_WHICH = {"mission": (0,), "fence": (1,), "rally": (2,), "all": (0, 1, 2)}


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "clear", help="clear the vehicle's mission (and fence, rally)",
        description="Clear mission, fence and rally on the vehicle (or just --only one).",
        epilog=EXIT_CODES_HELP)
    p.add_argument("--only", choices=tuple(_WHICH), default="all", help="what to clear")
    add_link_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Clear each asked mission type; a failure does not stop the others, and every outcome is said."""
    payload: dict[str, Any] = {"command": "clear", "connect": args.connect, "backend": args.backend}
    cleared: list[str] = []
    failed: dict[str, str] = {}
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            for mtype in _WHICH[args.only]:
                name = TYPE_NAMES[mtype]
                try:
                    session.clear(session.link, mtype)
                except MissionCancelled:
                    raise
                except MbpfError as exc:
                    failed[name] = f"{type(exc).__name__}: {exc}"
                    continue
                cleared.append(name)
    except MissionCancelled as exc:
        payload.update(ok=False, cleared=cleared, failed=failed, error=f"{type(exc).__name__}: {exc}")
        if args.json:
            print(json.dumps(payload, sort_keys=True))
        print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MbpfError as exc:  # no link: nothing was cleared
        payload.update(ok=False, cleared=cleared, failed=failed, error=f"{type(exc).__name__}: {exc}")
        if args.json:
            print(json.dumps(payload, sort_keys=True))
        raise
    payload.update(ok=not failed, cleared=cleared, failed=failed,
                   error=None if not failed else "; ".join(f"{k}: {v}" for k, v in failed.items()))
    if failed:
        if args.json:
            print(json.dumps(payload, sort_keys=True))
        for name, why in failed.items():
            print(f"mbpf-uav: {name} NOT cleared (the vehicle still holds its {name}): {why}", file=sys.stderr)
        if cleared and not args.json and not args.quiet:
            print(f"{args.connect}: cleared {', '.join(cleared)}")
        return 3
    emit(args, payload, f"{args.connect}: cleared {', '.join(cleared)}")
    return 0
