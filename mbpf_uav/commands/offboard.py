"""``mbpf-uav offboard MISSION --connect URL``: fly the planned path in PX4 OFFBOARD / ArduPilot GUIDED.

Plans the mission, time-parameterises the final path under the mission's
``vehicle:`` limits (``--speed`` overrides the cruise speed), and streams the
setpoints; ``--dry-run FILE.csv`` writes the timed setpoints instead of
flying. Exit codes: 0 flown, 1 bad input, 2 unsafe path, 3 link, command or
flight aborted (lost link, tracking error, mode change), 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from typing import Any

from mbpf_uav.argtypes import heading, positive_float
from mbpf_uav.errors import EXIT_INTERRUPTED, FormatError
from mbpf_uav.link_options import CONNECT_HELP, add_link_options, check_link_options

EXIT_CODES_HELP = """exit codes:
  0    the whole path was flown and the end action commanded (or --dry-run written)
  1    bad input: mission file, arguments
  2    the planned path failed the safety gate (nothing was flown)
  3    link or command failed, or the flight was aborted (lost heartbeat, too close to an
       obstacle, off the path, a step timed out): the vehicle was told to hold (or RTL) and
       where it is is printed; when the vehicle left the mode by itself nothing is commanded
  130  Ctrl-C: the vehicle was told to hold

A hold holds: on ArduPilot it is GUIDED with a position target where the vehicle is
(LOITER without RC throttle descends); on PX4 it is Hold (AUTO.LOITER)."""

CSV_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
               "an_m_s2", "ae_m_s2", "ad_m_s2", "yaw_rad")  # fmt: skip


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "offboard",
        help="fly the planned path in PX4 OFFBOARD or ArduPilot GUIDED",
        description=__doc__,
        epilog=EXIT_CODES_HELP,
    )
    p.add_argument("mission", metavar="MISSION", help="mission file (YAML or JSON)")
    p.add_argument("--speed", type=positive_float, default=None, metavar="M_S", help="cruise speed (default: vehicle.cruise_speed_m_s)")
    p.add_argument("--rate", type=positive_float, default=20.0, metavar="HZ", help="setpoint rate")
    p.add_argument("--yaw", type=heading, default="path", metavar="path|DEG",
                   help="'path' (face along the path) or a fixed heading in degrees")
    p.add_argument("--dry-run", metavar="CSV", default=None, help="write the timed setpoints (NED) to CSV, do not fly")
    p.add_argument("--force", action="store_true", help="replace the --dry-run CSV if it exists")
    p.add_argument("--setpoint", choices=("position", "velocity"), default="position",
                   help="position+velocity targets, or velocity targets with our own position loop")
    p.add_argument("--link-timeout", type=positive_float, default=3.0, metavar="S",
                   help="in flight: the link is lost after S seconds without the vehicle's heartbeat")
    p.add_argument("--max-error", type=positive_float, default=5.0, metavar="M",
                   help="abort when this far off the planned path (a backstop: the obstacle bound below is "
                        "what keeps the flight safe)")
    p.add_argument("--min-distance", type=positive_float, default=None, metavar="M",
                   help="abort when closer than this to an obstacle, by the world's exact distance "
                        "(default: half the mission clearance)")
    p.add_argument("--on-abort", choices=("hold", "rtl"), default="hold", help="what to command on an abort")
    p.add_argument("--end", choices=("land", "rtl", "loiter"), default=None, help="end action (default: vehicle.end)")
    p.add_argument("--time-scale", type=positive_float, default=1.0, metavar="X",
                   help="trajectory seconds per wall second: 1 for a real vehicle, the speedup of a simulator")
    p.add_argument("--ignore-traffic", action="store_true",
                   help="do not listen for ADSB_VEHICLE (by default other aircraft are avoided in flight "
                        "as the mission's traffic: section says)")
    add_link_options(p, connect_required=False,
                     connect_help=f"where the vehicle is (required unless --dry-run): {CONNECT_HELP}",
                     backend_help="pymavlink (the only one that signs), or MAVSDK's offboard plugin (PX4 only)",
                     quiet_help="print nothing on success but warnings (traffic replans, a backend that "
                                "cannot listen for traffic); a failed flight's report is always printed",
                     json_help="print the report as JSON")
    p.set_defaults(check_options=check_options)
    p.set_defaults(run=run)


def check_options(args: argparse.Namespace) -> str | None:
    """Options that cannot go together (``cli.main`` makes the answer an argparse-style error, exit 1)."""
    if not args.dry_run and not args.connect:
        return "--connect URL is required (or --dry-run CSV)"
    return check_link_options(args)


def _yaw(value: str | float) -> str | float:
    """``path``, or the heading given in degrees as radians."""
    return "path" if value == "path" else math.radians(float(value))


def _warning(message: str) -> bool:
    """An in-flight event said even with --quiet: a traffic replan changes the flight."""
    return message.startswith("traffic")


def setpoints_csv_text(trajectory, rate_hz: float) -> tuple[str, int]:
    """The trajectory sampled at ``rate_hz`` as CSV text (NED, relative to home), and its row count."""
    s = trajectory.sample_arrays(rate_hz)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    for i in range(len(s.t_s)):
        p, v, a = s.pos_ned_m[i], s.vel_ned_m_s[i], s.acc_ned_m_s2[i]
        w.writerow([f"{s.t_s[i]:.4f}", *(f"{x:.4f}" for x in (*p, *v, *a)), f"{s.yaw_rad[i]:.5f}"])
    return buf.getvalue(), len(s.t_s)


def write_setpoints_csv(path: str, trajectory, rate_hz: float, *, force: bool = False) -> int:
    """Write the trajectory sampled at ``rate_hz`` atomically; returns the row count."""
    from mbpf_uav.files import write_file

    text, n = setpoints_csv_text(trajectory, rate_hz)
    write_file(path, text, force=force)
    return n


def run(args) -> int:
    from mbpf_uav.flight import airborne_points
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario
    from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path

    if args.backend == "mavsdk":  # before planning: the operator learns at once
        from mbpf_uav.extras import require

        require("mavsdk", "--backend mavsdk")
    if args.dry_run:
        from mbpf_uav.files import check_target

        check_target(args.dry_run, force=args.force)  # before any planning
    scenario = load_scenario(args.mission)
    if scenario.moving and (args.speed is not None or args.end):
        # the timing decides what is safe from moving obstacles: plan with the speed and end action flown
        from dataclasses import replace

        vehicle = scenario.vehicle
        if args.speed is not None:
            vehicle = replace(vehicle, cruise_speed_m_s=args.speed)
        scenario = replace(scenario, vehicle=replace(vehicle, end=args.end or vehicle.end))
    result = plan_scenario(scenario)
    path = result.final  # raises UnsafePathError (exit 2) when the gate refused it
    if args.end and args.end != scenario.vehicle.end:  # another end action: prove that flight too
        from dataclasses import replace

        from mbpf_uav.errors import UnsafePathError
        from mbpf_uav.flight import check_flight

        other = check_flight(scenario.world, path.points, replace(scenario.vehicle, end=args.end),
                             launch_xy=scenario.vehicle.launch)
        if not other.ok:
            raise UnsafePathError(f"{scenario.source}: --end {args.end}: the flight is not safe: {other.reason}")
    limits = limits_from_vehicle(scenario.vehicle, speed_m_s=args.speed)
    # exactly the checked flight: from the top of the climb (takeoff altitude above the launch point) on
    flown = airborne_points(path.points, scenario.vehicle, launch_xy=scenario.vehicle.launch)
    traj: Any  # a Trajectory, or a HeldTrajectory (the same setpoint interface, hovers included)
    if result.trajectory is not None:  # moving obstacles: the timed flight that keeps clear of them
        traj = result.trajectory.with_yaw(_yaw(args.yaw))
    else:
        traj = trajectory_from_path(flown, limits, world=scenario.world, yaw=_yaw(args.yaw),
                                    options=offboard_options())
    head = (f"{scenario.name}: {path.length_m:.1f} m, flight time {traj.duration_s:.1f} s at "
            f"<= {limits.speed_m_s:g} m/s, <= {limits.accel_m_s2:g} m/s^2; {traj.rounded_corners} rounded, "
            f"{traj.stop_corners} stop corners (deviation <= {traj.max_deviation_m:.2f} m)")  # fmt: skip
    if result.spacetime is not None:
        st = result.spacetime
        head += (f"; {len(scenario.moving)} moving obstacle(s) kept clear by >= {st.min_clearance_m:.2f} m, "
                 f"{len(st.holds)} hover(s), {st.extra_time_s:+.1f} s against ignoring them")
    if args.dry_run:
        n = write_setpoints_csv(args.dry_run, traj, args.rate, force=args.force)
        if not args.quiet:
            print(f"{head}\nwrote {n} setpoints at {args.rate:g} Hz to {args.dry_run}")
        return 0
    if not args.connect:
        raise FormatError("--connect URL is required (or --dry-run CSV)")
    from mbpf_uav.mavlink.offboard import OffboardOptions, Outcome

    opts = OffboardOptions(
        rate_hz=args.rate, time_scale=args.time_scale, setpoint=args.setpoint,
        heartbeat_timeout_s=args.link_timeout, max_tracking_error_m=args.max_error,
        min_obstacle_distance_m=args.min_distance,
        on_abort=args.on_abort, end=args.end or scenario.vehicle.end,
    )  # fmt: skip

    def say(message: str) -> None:
        if not args.quiet or _warning(message):
            print(f"  {message}", file=sys.stderr)

    if not args.quiet:
        print(head, file=sys.stderr)
    if args.backend == "mavsdk":
        from mbpf_uav.link_options import mavsdk_ids
        from mbpf_uav.mavlink.mavsdk_offboard import fly_mavsdk

        if not args.ignore_traffic:
            print("mbpf-uav: warning: ADS-B traffic is not listened for with --backend mavsdk", file=sys.stderr)
        report = fly_mavsdk(args.connect, traj, opts, on_event=say, **mavsdk_ids(args))
    else:
        from mbpf_uav.link_options import open_link
        from mbpf_uav.mavlink.offboard import fly_offboard
        from mbpf_uav.mavlink.traffic import TrafficGuard

        guard = None if args.ignore_traffic else TrafficGuard(
            scenario.traffic, scenario.origin, scenario.world.clearance_m,
            movers=scenario.moving if result.trajectory is not None else ())
        with open_link(args) as link:
            report = fly_offboard(link, traj, opts, world=scenario.world, on_event=say, traffic=guard)
    if args.json:
        print(json.dumps(report_dict(report), indent=2))
    elif not args.quiet or report.outcome is not Outcome.COMPLETED:
        print(report.summary())
    if report.outcome is Outcome.COMPLETED:
        return 0
    return EXIT_INTERRUPTED if report.outcome is Outcome.INTERRUPTED else 3


def report_dict(report) -> dict:
    t = report.timing
    return {
        "outcome": report.outcome.value, "phase": report.phase, "message": report.message,
        "autopilot": report.autopilot,
        "min_obstacle_distance_m": None if report.min_obstacle_distance_m is None
        else round(report.min_obstacle_distance_m, 3),
        "flight_time_s": round(report.flight_time_s, 3), "wall_time_s": round(report.wall_time_s, 3),
        "trajectory_time_s": round(report.trajectory_time_s, 3),
        "max_tracking_error_m": round(report.max_tracking_error_m, 3),
        "rms_tracking_error_m": round(report.rms_tracking_error_m, 3),
        "max_setpoint_error_m": round(report.max_setpoint_error_m, 3),
        "position_ned_m": report.position_ned_m, "mode": report.mode, "action": report.action,
        "replans": [{"t_s": round(ev.t_s, 3), "cause": ev.cause, "action": ev.action,
                     "length_m": round(ev.length_m, 3), "duration_s": round(ev.duration_s, 3),
                     "latency_ms": round(ev.latency_ms, 2)} for ev in getattr(report, "replans", ())],
        "traffic_events": [[round(t, 3), text] for t, text in getattr(report, "traffic_events", ())],
        "stream": {"rate_hz": t.target_rate_hz, "sent": t.sent, "mean_rate_hz": round(t.mean_rate_hz, 3),
                   "rate_error_pct": round(t.rate_error_pct, 3), "p99_jitter_ms": round(t.p99_jitter_ms, 3),
                   "skipped_ticks": t.skipped_ticks},
    }  # fmt: skip
