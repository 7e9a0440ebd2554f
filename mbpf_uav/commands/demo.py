"""``mbpf-uav demo``: plan, export, fly in AUTO and offboard (built-in simulator or a real SITL), report.

What ``make demo`` runs. The steps are in :mod:`mbpf_uav.demo`; this module
parses the flags, prints one progress line per step and the report table,
and turns a failed step into one line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from mbpf_uav.argtypes import int_in, positive_float

VEHICLES = ("sim", "sitl", "px4-sitl")  # mbpf_uav.demo.VEHICLES (not imported here: --help stays light)

EPILOG = """exit codes:
  0  every step passed
  1  bad input (mission file, flags) or the files could not be written
  1  also: --vehicle sitl / px4-sitl without the real SITL (MBPF_SITL_TOOLS unset or wrong)
  2  no safe path: nothing written
  3  the vehicle, the link, the upload, a flight or the clearance check failed"""


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo", help="plan, export, upload and fly a mission on the built-in simulator or a real SITL"
                     " (AUTO, then offboard)",
        description="Plan MISSION, export every format and a picture into OUT, start the vehicle "
                    "(the built-in simulator, or with --vehicle sitl / px4-sitl the real ArduCopter / "
                    "PX4 SITL from the directory MBPF_SITL_TOOLS names), upload and verify the mission, "
                    "fly it in AUTO, fly the same path again in offboard mode, and report. A real SITL "
                    "the demo started is stopped again, also on failure and Ctrl-C.",
        epilog=EPILOG)
    p.add_argument("--mission", default="missions/case2.yaml", help="mission file")
    p.add_argument("--out", default="out", metavar="DIR",
                   help="output directory; the demo replaces the files it wrote there before, and no other"
                        " file unless --force")
    p.add_argument("--vehicle", choices=VEHICLES, default="sim",
                   help="sim: the built-in simulated vehicle; sitl: the real ArduCopter SITL; "
                        "px4-sitl: the real PX4 SITL (both from MBPF_SITL_TOOLS; the mission is planned "
                        "for that autopilot)")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default=None,
                   help="simulated autopilot flavour (default: the mission file's vehicle.autopilot)")
    p.add_argument("--speedup", type=positive_float, default=None, metavar="X",
                   help="vehicle seconds per wall second (default: sim 10, sitl 5, px4-sitl 1; the real "
                        "SITLs need the CPU for it: on 2 cores about 5 for ArduCopter, 3 for PX4)")
    p.add_argument("--sitl-instance", type=int_in(0, 99), default=0, metavar="I",
                   help="instance 0..99 of the real SITL (its ports: ArduCopter tcp 5760+10*I, PX4 udp "
                        "14540+I / 14580+I / 18570+I)")
    p.add_argument("--force", action="store_true",
                   help="replace existing files in OUT even if the demo did not write them")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mbpf_uav.demo import DEFAULT_SPEEDUP, DemoFailed, DemoOptions, run_demo
    from mbpf_uav.extras import require

    require("plot", "the demo (it draws the planned path)")

    def say(line: str) -> None:
        print(line, flush=True)

    speedup = args.speedup if args.speedup is not None else DEFAULT_SPEEDUP[args.vehicle]
    try:
        opts = DemoOptions(mission=args.mission, out=args.out, vehicle=args.vehicle, autopilot=args.autopilot,
                           speedup=speedup, sitl_instance=args.sitl_instance, force=args.force)
    except ValueError as exc:
        print(f"mbpf-uav demo: {exc}", file=sys.stderr)
        return 1
    pace = "real time" if speedup == 1.0 else f"speedup x{speedup:g}"
    say(f"mbpf-uav demo: {args.mission} -> {args.out}/ ({args.vehicle}, {pace})")
    try:
        report = run_demo(opts, say)
    except DemoFailed as exc:
        if exc.report is not None:
            say(exc.report.table())
        print(f"mbpf-uav demo: {exc}", file=sys.stderr)
        return exc.exit_code
    say("report:")
    say(report.table())
    say(f"demo passed in {report.total_s:.1f} s")
    return 0
