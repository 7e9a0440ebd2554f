"""``mbpf-uav sim``: run the simulated vehicle (sitl_fixtures) until Ctrl-C."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from sitl_fixtures.__main__ import add_arguments

    p = subparsers.add_parser(
        "sim",
        help="run a simulated ArduPilot/PX4 quadrotor on 127.0.0.1",
        description="Simulated quadrotor autopilot speaking MAVLink 2 over UDP on 127.0.0.1. "
        "A ground station connects with udpout:127.0.0.1:PORT.",
    )
    add_arguments(p)
    p.set_defaults(run=run, check_options=check_options)
    return p


def check_options(args: argparse.Namespace) -> str | None:
    """A --home that is no place on Earth (``cli.main`` makes it an argparse-style error, exit 1)."""
    if args.home is not None:
        lat, lon, _ = args.home
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return f"--home: latitude must be -90..90 and longitude -180..180 (got {lat:g} {lon:g})"
    return None


def run(args: argparse.Namespace) -> int:
    from sitl_fixtures.__main__ import serve

    return serve(args)
