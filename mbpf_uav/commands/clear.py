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
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            _clear_each(session, _WHICH[args.only], outcome)
    except KeyboardInterrupt:  # outside a transfer: between two types, or while the link opened or closed
        outcome.interrupted([TYPE_NAMES[t] for t in _WHICH[args.only]], link_up="autopilot" in payload)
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
            print(f"mbpf-uav: {name} NOT cleared: {why}; {outcome.said(name)}", file=sys.stderr)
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
    # read back after a failure or a Ctrl-C: name -> (operator's items held, None: unknown; the sentence)
    read: dict[str, tuple[int | None, str]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    cancelled: str | None = None  # the Ctrl-C's message
    untouched: list[str] = field(default_factory=list)  # not tried, after a Ctrl-C
    started: list[str] = field(default_factory=list)  # those whose clear began

    def interrupted(self, names: list[str], *, link_up: bool) -> None:
        """A Ctrl-C outside any transfer: a type begun and not read back is unknown; one not begun untouched."""
        if self.cancelled is None:
            self.cancelled = "clear cancelled (Ctrl-C)" + ("" if link_up else " before the link was up")
        for name in names:
            if name in self.cleared or name in self.read or name in self.untouched:
                continue
            if name in self.started:
                self.read[name] = (None, "its clear was cut short and not read back: run mbpf-uav download "
                                         "before flying")
            else:
                self.untouched.append(name)

    def said(self, name: str) -> str:
        return self.read[name][1]

    def fields(self) -> dict[str, Any]:
        return {"cleared": self.cleared, "failed": self.failed, "holds": {k: n for k, (n, _) in self.read.items()},
                "notes": self.notes, "not_attempted": self.untouched}

    def summary(self) -> str:
        """After a Ctrl-C: each type's state, in one line."""
        parts = [f"cleared: {', '.join(self.cleared) or 'nothing'}"]
        parts += [f"{name} NOT cleared ({self.failed[name]}): {said}" if name in self.failed else f"{name}: {said}"
                  for name, (_, said) in self.read.items()]
        if self.untouched:
            parts.append(f"not attempted: {', '.join(self.untouched)} (as the vehicle held them)")
        return "; ".join(parts)


def _clear_each(session: Any, types: tuple[int, ...], outcome: _Outcome) -> None:
    """Clear ``types`` in turn into ``outcome``; a failed or cancelled one is read back."""
    for k, mtype in enumerate(types):
        name, later = TYPE_NAMES[mtype], [TYPE_NAMES[t] for t in types[k + 1:]]
        outcome.started.append(name)
        try:
            session.clear(session.link, mtype)
        except (MissionCancelled, KeyboardInterrupt) as exc:
            outcome.cancelled = str(exc) or f"clear cancelled (Ctrl-C) before the {name}"
            outcome.untouched = later
            outcome.read[name] = _read_back(session, name, mtype)[:2]
            return
        except MbpfError as exc:
            why = f"{type(exc).__name__}: {exc}"
            held, said, cut = _read_back(session, name, mtype)
            if held == 0:
                outcome.notes.append(f"the vehicle did not confirm clearing the {name} ({why}), but {said}")
            else:
                outcome.failed[name] = why
                outcome.read[name] = (held, said)
                if cut:  # Ctrl-C while it was read back
                    outcome.cancelled = f"{name} read-back cancelled (Ctrl-C)"
                    outcome.untouched = later
                    return
                continue
        outcome.cleared.append(name)


def _read_back(session: Any, name: str, mtype: int) -> tuple[int | None, str, bool]:
    """Download ``mtype``: (the operator's items it holds, None when unknown; one sentence saying so; whether a
    Ctrl-C cut the download)."""
    try:
        held = session.download(session.link, mtype)
    except (MbpfError, KeyboardInterrupt) as exc:
        return (None, f"could not read the {name} back to tell what the vehicle holds ({exc or 'Ctrl-C'}): "
                      "run mbpf-uav download before flying", isinstance(exc, (MissionCancelled, KeyboardInterrupt)))
    n = len(profile_for(session.autopilot).body(held, mtype))
    if n == 0:
        return 0, f"a download shows the vehicle holds no {name} items", False
    return n, f"a download shows the vehicle still holds {n} {name} items", False
