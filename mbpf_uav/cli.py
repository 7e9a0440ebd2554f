"""``mbpf-uav``: arguments in, exit code out.

Each subcommand lives in ``mbpf_uav/commands/<name>.py`` and exposes
``add_parser(subparsers)`` and ``run(args) -> int``. This module only wires
them together and turns an ``MbpfError`` into one line on stderr and its
exit code; a traceback reaches the user only for a real bug. A bad command
line (an unknown option, a value such as ``--heartbeat-timeout nan``) is bad
input too: one argparse-style line and exit 1.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from mbpf_uav.errors import EXIT_INTERRUPTED, MbpfError

# One entry per subcommand module, in the order `--help` lists them.
COMMANDS = ("plan", "export", "upload", "download", "clear", "offboard", "sim", "demo")


def _available_commands() -> list:
    modules = []
    for name in COMMANDS:
        try:
            modules.append(importlib.import_module(f"mbpf_uav.commands.{name}"))
        except ModuleNotFoundError as exc:
            if exc.name != f"mbpf_uav.commands.{name}":
                raise
    return modules


def build_parser() -> argparse.ArgumentParser:
    from mbpf_uav import __version__
    from mbpf_uav.argtypes import Parser

    parser = Parser(
        prog="mbpf-uav",
        description="Plan collision-free quadrotor paths (MBPF) and deliver them over MAVLink.",
    )
    parser.add_argument("--version", action="version", version=f"mbpf-uav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _available_commands():
        module.add_parser(sub)
    return parser


_ctrl_c_seen = 0  # SIGINTs received since run() started the command


def _on_ctrl_c(_signum: int, _frame: object) -> None:
    """Python's own Ctrl-C (KeyboardInterrupt), counted."""
    global _ctrl_c_seen
    _ctrl_c_seen += 1
    raise KeyboardInterrupt


# How long after a Ctrl-C was swallowed (see _on_unraisable) it is delivered again, in seconds:
# long enough for the code that swallowed it to have returned, short against an operator's patience.
REDELIVER_S = 0.01


def _on_unraisable(unraisable: sys.UnraisableHookArgs) -> None:
    """A Ctrl-C that struck where Python can only ignore an exception, given again to the main code.

    Code such as a weakref callback (importlib runs one when a module's lock
    is dropped) or a ``__del__`` cannot pass an exception on: Python prints
    "Exception ignored in: ..." with a traceback and carries on, so the
    operator's Ctrl-C would be lost and a traceback shown. Here the
    KeyboardInterrupt is not printed and is delivered again a moment later
    (SIGALRM, handled like SIGINT), once that code has returned: raising it
    here, or asking for it at once, would strike this hook itself, which
    Python ignores too. Any other exception goes to Python's own hook.
    """
    if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
        signal.setitimer(signal.ITIMER_REAL, REDELIVER_S)
        return
    sys.__unraisablehook__(unraisable)


def _catch_ctrl_c() -> None:
    """Route every Ctrl-C to :func:`_on_ctrl_c`, including one struck where Python ignores exceptions."""
    signal.signal(signal.SIGINT, _on_ctrl_c)
    signal.signal(signal.SIGALRM, _on_ctrl_c)  # a Ctrl-C delivered again by _on_unraisable
    sys.unraisablehook = _on_unraisable


def _stop_catching_ctrl_c() -> None:
    """The work is done: a late Ctrl-C, or one still to be delivered again, changes nothing now."""
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)


def _interrupted_by(exc: BaseException) -> bool:
    """Whether ``exc`` is a Ctrl-C, or a failure one caused.

    A library's C code that a KeyboardInterrupt strikes while it loads turns
    it into its own error (numpy: an ImportError "PyCapsule_Import could not
    import module 'datetime'"); after a Ctrl-C, any failure is the Ctrl-C's.
    """
    return isinstance(exc, KeyboardInterrupt) or _ctrl_c_seen > 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except (Exception, KeyboardInterrupt) as exc:  # Ctrl-C at any point, reading the command line too
        if not _interrupted_by(exc):
            raise
        print("mbpf-uav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def run() -> NoReturn:
    """The ``mbpf-uav`` command: :func:`main`, exiting with its code, 130 after a Ctrl-C included.

    A Ctrl-C that lands while a library is being imported (seen in scipy's,
    which runs code through ``exec``) can leave CPython's "unhandled
    Ctrl-C" mark set although :func:`main` caught it; the
    interpreter would then end by killing itself with SIGINT instead of
    returning 130. Ctrl-Cs are counted (:func:`_on_ctrl_c`) so that an error
    one caused in a library still reads as the interrupt. After an
    interrupt, everything of ours is already closed,
    so the process ends at once with the code it reported. A Ctrl-C that
    comes once :func:`main` has returned (its output written) is ignored,
    and one that struck a weakref callback or a ``__del__`` is raised again
    in the main code (:func:`_on_unraisable`).
    """
    _catch_ctrl_c()
    code = main()
    _stop_catching_ctrl_c()
    if code == EXIT_INTERRUPTED:
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(code)
    raise SystemExit(code)


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad command line (1): an exit code, like every outcome
        return exc.code if isinstance(exc.code, int) else 1
    # the command's inputs (MISSION / --from / --world) and options that cannot go together (link_options)
    checks = [getattr(args, name, None) for name in ("check_usage", "check_options")]
    problem = next((p for p in (check(args) for check in checks if check is not None) if p), None)
    if problem:
        prog = f"{parser.prog} {args.command}"
        print(f"{prog}: error: {problem} (see {prog} --help)", file=sys.stderr)
        return 1
    try:
        return int(args.run(args))
    except MbpfError as exc:
        print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
        _json_error(args, f"{type(exc).__name__}: {exc}")
        return exc.exit_code
    except BrokenPipeError:  # e.g. `mbpf-uav plan x.yaml --json | head`
        sys.stderr.close()
        return 141
    except (Exception, KeyboardInterrupt) as exc:  # one not turned into a command's own report
        if not _interrupted_by(exc):
            raise
        print("mbpf-uav: interrupted", file=sys.stderr)
        _json_error(args, "interrupted (Ctrl-C)")
        return EXIT_INTERRUPTED


def _json_error(args: argparse.Namespace, error: str) -> None:
    """With ``--json``, an error before the command printed its own object is one object too.

    A command that already printed its object (``upload`` after connecting)
    marks ``args.json_printed``; ``plan`` speaks ``status``, the others ``ok``.
    """
    if not getattr(args, "json", False) or getattr(args, "json_printed", False):
        return
    import json

    payload: dict = {"command": args.command, "error": error}
    payload.update({"status": "error"} if args.command == "plan" else {"ok": False})
    print(json.dumps(payload, sort_keys=True))


if __name__ == "__main__":  # pragma: no cover
    run()
