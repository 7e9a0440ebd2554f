"""``mbpf-uav clear``: clear mission, fence and rally on the vehicle (MISSION_CLEAR_ALL each)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from typing import Any

from mbpf_uav.autopilots import profile_for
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
    """Clear each asked mission type; a failure does not stop the others, and every outcome is said.

    A type whose clear failed, or was cancelled by Ctrl-C, is read back: the
    operator is told what the vehicle holds of it now (a clear can take
    although its answer was lost). A clear that failed but left the type
    empty counts as cleared, with a note. After Ctrl-C the types not yet
    tried are named as untouched.
    """
    payload: dict[str, Any] = {"command": "clear", "connect": args.connect, "backend": args.backend}
    outcome = _Outcome()
    names = [TYPE_NAMES[t] for t in _WHICH[args.only]]
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            _clear_each(session, names, outcome)
    except KeyboardInterrupt:  # outside a transfer: between two types, or while the link opened or closed
        outcome.interrupted(names, link_up="autopilot" in payload)
    except MbpfError as exc:  # no link: nothing was cleared
        payload.update(outcome.fields(), ok=False, error=f"{type(exc).__name__}: {exc}")
        if args.json:
            print(json.dumps(payload, sort_keys=True))
        raise
    payload.update(outcome.fields())
    if outcome.cancelled is not None:
        payload.update(ok=False, error=f"MissionCancelled: {outcome.cancelled}")
        if args.json:
            print(json.dumps(payload, sort_keys=True))
        print(f"mbpf-uav: MissionCancelled: {outcome.cancelled}; {outcome.summary()}", file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = outcome.failed
    payload.update(ok=not failed, error=None if not failed else "; ".join(f"{k}: {v}" for k, v in failed.items()))
    for note in outcome.notes:
        print(f"mbpf-uav: warning: {note}", file=sys.stderr)
    if failed:
        if args.json:
            print(json.dumps(payload, sort_keys=True))
        for name, why in failed.items():
            print(f"mbpf-uav: {name} NOT cleared: {why}; {outcome.holds_said[name]}", file=sys.stderr)
        if outcome.cleared and not args.json and not args.quiet:
            print(f"{args.connect}: cleared {', '.join(outcome.cleared)}")
        return 3
    emit(args, payload, f"{args.connect}: cleared {', '.join(outcome.cleared)}")
    return 0


@dataclass
class _Outcome:
    """What a clear did, type by type (names: ``mission``, ``fence``, ``rally``)."""

    cleared: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)  # name -> why (the vehicle still holds some of it)
    holds: dict[str, int | None] = field(default_factory=dict)  # read back after a failure (None: unknown)
    holds_said: dict[str, str] = field(default_factory=dict)  # the read-back, in one sentence
    notes: list[str] = field(default_factory=list)
    cancelled: str | None = None  # the Ctrl-C's message
    untouched: list[str] = field(default_factory=list)  # not tried, after a Ctrl-C
    started: list[str] = field(default_factory=list)  # those whose clear began

    def interrupted(self, names: list[str], *, link_up: bool) -> None:
        """A Ctrl-C outside any transfer: a type begun and not read back is unknown; one not begun untouched."""
        if self.cancelled is None:
            self.cancelled = "clear cancelled (Ctrl-C)" + ("" if link_up else " before the link was up")
        for name in names:
            if name in self.cleared or name in self.holds_said or name in self.untouched:
                continue
            if name in self.started:
                self.holds[name] = None
                self.holds_said[name] = ("its clear was cut short and not read back: run mbpf-uav download "
                                         "before flying")
            else:
                self.untouched.append(name)

    def fields(self) -> dict[str, Any]:
        return {"cleared": self.cleared, "failed": self.failed, "holds": self.holds, "notes": self.notes,
                "not_attempted": self.untouched}

    def summary(self) -> str:
        """After a Ctrl-C: each type's state, in one line."""
        parts = [f"cleared: {', '.join(self.cleared) or 'nothing'}"]
        parts += [f"{name} NOT cleared ({self.failed[name]}): {said}" if name in self.failed else f"{name}: {said}"
                  for name, said in self.holds_said.items()]
        if self.untouched:
            parts.append(f"not attempted: {', '.join(self.untouched)} (as the vehicle held them)")
        return "; ".join(parts)


def _clear_each(session: Any, names: list[str], outcome: _Outcome) -> None:
    """Clear ``names`` in turn into ``outcome``; a failed or cancelled one is read back."""
    for k, name in enumerate(names):
        mtype = next(t for t, n in TYPE_NAMES.items() if n == name)
        outcome.started.append(name)
        try:
            session.clear(session.link, mtype)
        except (MissionCancelled, KeyboardInterrupt) as exc:
            outcome.cancelled = str(exc) or f"clear cancelled (Ctrl-C) before the {name}"
            outcome.untouched = names[k + 1:]
            _read_back(session, name, mtype, outcome)
            return
        except MbpfError as exc:
            why = f"{type(exc).__name__}: {exc}"
            if not _read_back(session, name, mtype, outcome):
                outcome.failed[name] = why
                if outcome.cancelled is not None:  # Ctrl-C while it was read back
                    outcome.untouched = names[k + 1:]
                    return
                continue
            outcome.notes.append(f"the vehicle did not confirm clearing the {name} ({why}), but "
                                 f"{outcome.holds_said.pop(name)}")
            del outcome.holds[name]
        outcome.cleared.append(name)


def _read_back(session: Any, name: str, mtype: int, outcome: _Outcome) -> bool:
    """Download ``mtype`` into ``outcome``; True when it shows the vehicle holds none of it."""
    try:
        held = session.download(session.link, mtype)
    except (MbpfError, KeyboardInterrupt) as exc:
        if isinstance(exc, (MissionCancelled, KeyboardInterrupt)) and outcome.cancelled is None:
            outcome.cancelled = f"{name} read-back cancelled (Ctrl-C)"
        outcome.holds[name] = None
        outcome.holds_said[name] = (f"could not read the {name} back to tell what the vehicle holds "
                                    f"({exc or 'Ctrl-C'}): run mbpf-uav download before flying")
        return False
    n = len(profile_for(session.autopilot).body(held, mtype))
    outcome.holds[name] = n
    if n == 0:
        outcome.holds_said[name] = f"a download shows the vehicle holds no {name} items"
        return True
    outcome.holds_said[name] = f"a download shows the vehicle still holds {n} {name} items"
    return False
