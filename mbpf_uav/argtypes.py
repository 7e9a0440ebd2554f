"""Checked argparse types, and the help formatter every ``mbpf-uav`` parser uses.

``float("nan")``, ``inf``, ``0`` or ``-1`` as a timeout, a speed or a rate is
refused here, when the command line is read, before any file is opened or
any byte is sent: one argparse-style line and exit 1 on a bad value.
:class:`HelpFormatter` shows each option's default in ``--help``; :class:`Parser`
makes a bad command line exit 1 with one line.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any, NoReturn


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text!r})")
    return value


def finite_float(text: str) -> float:
    """Any finite number (a coordinate, an altitude)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number (got {text!r})")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (a delay that may be none)."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0 (got {text!r})")
    return value


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """A whole number in ``lo..hi``."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number {lo}..{hi} (got {text!r})") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be {lo}..{hi} (got {value})")
        return value

    parse.__name__ = f"int_{lo}_{hi}"
    return parse


mavlink_id = int_in(1, 255)  # a system or component id we use or target


def connection_string(text: str) -> str:
    """A connection string that parses and names something that exists (host resolves, device present).

    Checked when the command line is read, so ``udpout:nohost:14550`` says
    "cannot resolve host nohost" at once instead of "no heartbeat" seconds later.
    """
    from mbpf_uav.errors import EndpointError
    from mbpf_uav.mavlink.link import check_endpoint, parse_endpoint

    try:
        check_endpoint(parse_endpoint(text))
    except EndpointError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def heading(text: str) -> str | float:
    """``path`` (face along the path), or a heading in degrees: a finite number."""
    if text == "path":
        return "path"
    try:
        return finite_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"'path' or a finite heading in degrees (got {text!r})") from None


def signing_key(text: str) -> str:
    """A signing key that loads: 64 hex digits, or a file of 32 raw bytes or 64 hex digits."""
    from mbpf_uav.errors import MbpfError
    from mbpf_uav.mavlink.signing import load_key

    try:
        load_key(text)
    except MbpfError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Epilogs and descriptions as written, and every option that has a default says it.

    ``(default: X)`` is added to an option whose default is a value; an option
    without one (None), a flag (False) and a help text that already spells
    ``%(default)s`` are left as they are, so ``--help`` shows neither
    ``(default: None)`` nor a default twice.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help
        default = action.default
        if (text is None or "%(default)" in text or default is None or default is False
                or default is argparse.SUPPRESS or not action.option_strings):
            return text
        return f"{text} (default: {show_default(default)})"


class Parser(argparse.ArgumentParser):
    """argparse, but a bad command line is bad input: one line on stderr and exit 1.

    (argparse's own exit 2 would read as "no safe path" in the exit-code table.)
    Every parser, subcommands included, shows the options' defaults in
    ``--help`` (:class:`HelpFormatter`). ``mbpf-uav`` and ``python -m
    sitl_fixtures`` both use it.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["formatter_class"] = HelpFormatter  # one look for every subcommand
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(1, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def show_default(value: object) -> str:
    """A default as ``--help`` shows it: 10.0 as 10, a path as written; ``%`` escaped for argparse."""
    if isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, (list, tuple)):
        text = " ".join(show_default(v) for v in value)
    else:
        text = str(value)
    return text.replace("%", "%%")
