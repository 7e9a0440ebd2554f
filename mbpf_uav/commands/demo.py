"""``mbpf-uav demo``: plan, export, fly on the built-in simulator in AUTO and offboard, report.

What ``make demo`` runs. The steps are in :mod:`mbpf_uav.demo`; this module
parses the flags, prints one progress line per step and the report table,
and turns a failed step into one line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from mbpf_uav.argtypes import positive_float

EPILOG = """exit codes:
  0  every step passed
  1  bad input (mission file, flags) or the files could not be written
  2  no safe path: nothing written
  3  the simulated vehicle, the link, the upload, a flight or the clearance check failed"""


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo", help="plan, export, upload and fly a mission on the built-in simulator (AUTO, then offboard)",
        description="Plan MISSION, export every format and a picture into OUT, start the built-in "
                    "simulated vehicle, upload and verify the mission, fly it in AUTO faster than real "
                    "time, fly the same path again in offboard mode, and report.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mission", default="missions/case2.yaml", help="mission file (default: missions/case2.yaml)")
    p.add_argument("--out", default="out", metavar="DIR",
                   help="output directory (default: out); the demo replaces the files it wrote there"
                        " before, and no other file unless --force")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default=None,
                   help="simulated autopilot flavour (default: the mission file's vehicle.autopilot)")
    p.add_argument("--speedup", type=positive_float, default=10.0, metavar="X",
                   help="simulated seconds per wall second (default 10)")
    p.add_argument("--force", action="store_true",
                   help="replace existing files in OUT even if the demo did not write them")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mbpf_uav.demo import DemoFailed, DemoOptions, run_demo

    def say(line: str) -> None:
        print(line, flush=True)

    opts = DemoOptions(mission=args.mission, out=args.out, autopilot=args.autopilot, speedup=args.speedup,
                       force=args.force)
    say(f"mbpf-uav demo: {args.mission} -> {args.out}/ (speedup x{args.speedup:g})")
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
