"""Checked argparse types for the numeric options: one argparse-style line and exit 1 on a bad value.

``float("nan")``, ``inf``, ``0`` or ``-1`` as a timeout, a speed or a rate is
refused here, when the command line is read, before any file is opened or
any byte is sent.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive_float(text: str) -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number (got {text!r})") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 (got {text!r})")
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
