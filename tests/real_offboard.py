"""Shared steps of the real-autopilot offboard tests (ArduCopter and PX4 SITL)."""

from __future__ import annotations

import threading

import numpy as np
from real_missions import connect_retried

from mbpf_uav.mavlink.offboard import OffboardOptions, OffboardReport, fly_offboard
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario
from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path

SLALOM = "missions/case1.yaml"  # spheres alternately above and below the line
CASE2 = "missions/case2.yaml"
INSTANCE = 3  # not the session fixtures' 0: these tests start their own vehicles


def planned(mission: str):
    scenario = load_scenario(mission)
    result = plan_scenario(scenario)
    assert result.ok, result.message
    traj = trajectory_from_path(result.final.points, limits_from_vehicle(scenario.vehicle),
                                world=scenario.world, options=offboard_options())
    return scenario, traj


def home_of(scenario) -> tuple[float, float, float]:
    o = scenario.origin
    return (o.lat_deg, o.lon_deg, o.alt_amsl_m)


def fly(url: str, scenario, traj, opts: OffboardOptions, *, cancel: threading.Event | None = None,
        on_event=None) -> tuple[OffboardReport, float]:
    """Fly; returns the report and the flown clearance (exact distance, airborne samples)."""
    with open_link(url) as link:
        report = fly_offboard(link, traj, opts, world=scenario.world, cancel=cancel, on_event=on_event)
    return report, flown_clearance(report, scenario.world)


def open_link(url: str):
    """The offboard tests' link, with connect()'s own defaults (retried, bounded: ``connect_retried``)."""
    return connect_retried(url, attempts=10)


def flown_clearance(report: OffboardReport, world) -> float:
    tr = report.track_ned_m
    enu = np.column_stack([tr[:, 2], tr[:, 1], -tr[:, 3]])
    air = enu[enu[:, 2] > 1.0]
    assert len(air) > 10
    return float(np.min(world.signed_distance(air)))


def altitude_after(url_link, seconds: float) -> list[float]:
    """Heights above home (m) reported over ``seconds`` of wall time, by a fresh telemetry reader.

    GLOBAL_POSITION_INT.relative_alt is the autopilot's own height above home. (LOCAL_POSITION_NED
    is from the EKF origin, which is not home on ArduCopter: mixing the two before HOME_POSITION
    arrives made a steady hold look like a 4 m drop.)
    """
    from mbpf_uav.mavlink import control as C

    tel = C.Telemetry(url_link)
    C.request_streams(tel)
    link = tel.link  # and GLOBAL_POSITION_INT (33) at 10 Hz: MAV_CMD_SET_MESSAGE_INTERVAL (511)
    link.send("command_long", link.target_system, link.target_component, 511, 0, 33.0, 1e5, 0, 0, 0, 0, 0)
    heights: list[float] = []
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = tel.pump(0.1)
        if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
            heights.append(msg.relative_alt / 1000.0)
    return heights
