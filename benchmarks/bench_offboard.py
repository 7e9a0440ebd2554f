"""Offboard stream timing (ours vs MAVSDK's offboard plugin) and tracking in the simulator.

Timing is measured where it matters, at the receiver: a separate process
plays a PX4 heartbeat on 127.0.0.1 and stamps every SET_POSITION_TARGET_LOCAL_NED
it receives with its monotonic clock. Ours streams with
``SetpointStreamer``; MAVSDK gets one ``set_position_velocity_ned`` call per
tick of the same schedule (and resends at 20 Hz on its own). Tracking flies
case 2 (``--mission``) with the offboard command's defaults on the simulated
vehicle (both flavours) and, when ``MBPF_SITL_TOOLS`` names them, on the real
ArduCopter and PX4 SITLs (a fresh one each, instance ``--sitl-instance``).

    python -m benchmarks.bench_offboard [--quick] [--real auto|only|no] [--mission FILE]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time

import numpy as np


def _receiver(port_q, stop_ev, out_q) -> None:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    import socket

    from pymavlink.dialects.v20 import common as mavlink

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    port_q.put(sock.getsockname()[1])
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    peer = None
    times: list[float] = []
    next_hb = 0.0
    while not stop_ev.is_set():
        now = time.monotonic()
        if peer is not None and now >= next_hb:
            hb = mav.heartbeat_encode(2, 12, 1, 0, 3, 3)  # quadrotor, PX4
            sock.sendto(hb.pack(mav), peer)
            next_hb = now + 1.0
        try:
            data, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        stamp = time.monotonic()
        peer = addr
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                times.append(stamp)
    out_q.put(times)


class _Receiver:
    def __enter__(self):
        ctx = mp.get_context("spawn")
        self._port_q, self._out_q, self._stop = ctx.Queue(), ctx.Queue(), ctx.Event()
        self._proc = ctx.Process(target=_receiver, args=(self._port_q, self._stop, self._out_q), daemon=True)
        self._proc.start()
        self.port = self._port_q.get(timeout=20)
        return self

    def times(self) -> np.ndarray:
        self._stop.set()
        t = self._out_q.get(timeout=10)
        self._proc.join(timeout=5)
        return np.array(t)

    def __exit__(self, *exc):
        self._stop.set()
        self._proc.join(timeout=5)


def _stats(times: np.ndarray, rate_hz: float) -> tuple[float, float, float]:
    """Mean rate error (%), p99 |interval - period| (ms), received count, over the steady part."""
    from mbpf_uav.mavlink.offboard import StreamTiming

    t = times[1:-1] if len(times) > 4 else times
    s = StreamTiming.from_times(t, rate_hz)
    return s.rate_error_pct, s.p99_jitter_ms, float(len(times))


def _ours(rate_hz: float, seconds: float):
    from mbpf_uav.mavlink.link import connect
    from mbpf_uav.mavlink.offboard import OffboardOptions, SetpointStreamer, _Hold

    with _Receiver() as rx:
        link = connect(f"udpout:127.0.0.1:{rx.port}", heartbeat_timeout_s=10)
        st = SetpointStreamer(link, OffboardOptions(rate_hz=rate_hz))
        st.start(_Hold(np.array([0.0, 0.0, -10.0]), 0.0))
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:  # the main thread pumps telemetry as in a flight
            link.recv(0.05)
        st.stop()
        link.close()
        return rx.times()


def _mavsdk(rate_hz: float, seconds: float):
    from mbpf_uav.mavlink.mavsdk_offboard import MavsdkSystem, stream
    from mbpf_uav.trajectory import Limits, trajectory_from_path

    traj = trajectory_from_path(np.array([[0, 0, 10.0], [0, 0, 10.0 + 1e-3]]), Limits(speed_m_s=1, accel_m_s2=1))
    with _Receiver() as rx:
        s = MavsdkSystem(f"udpout://127.0.0.1:{rx.port}")
        # a trajectory of `seconds` of flight time: hold a point, one call per tick
        long = _Stretch(traj, seconds)
        stream(s, long, rate_hz)
        s.close()
        return rx.times()


class _Stretch:
    """A trajectory-like hold of a fixed duration (for timing only)."""

    def __init__(self, traj, seconds: float) -> None:
        self._t, self.duration_s = traj, seconds

    def samples_at(self, t):
        return self._t.samples_at(np.zeros_like(np.asarray(t, float)))


def _tracking(autopilot: str, speedup: float, mission: str = "missions/case2.yaml"):
    from mbpf_uav.mavlink.link import connect
    from mbpf_uav.mavlink.offboard import OffboardOptions, fly_offboard
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario
    from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path
    from sitl_fixtures import SimVehicle

    sc = load_scenario(mission)
    res = plan_scenario(sc)
    traj = trajectory_from_path(res.final.points, limits_from_vehicle(sc.vehicle), world=sc.world,
                                options=offboard_options())
    with SimVehicle(autopilot=autopilot, speedup=speedup) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        rep = fly_offboard(link, traj, OffboardOptions(time_scale=speedup, end="hold"), world=sc.world)
        track = np.array(sim.track)
    enu = np.column_stack([track[:, 2], track[:, 1], -track[:, 3]])
    air = enu[enu[:, 2] > 1.0]
    return (rep, sc.world.path_min_clearance(air), res.final.min_clearance_m, sc.world.clearance_m,
            overshoot_m(track, res.final.points))


def overshoot_m(track_ned: np.ndarray, path_points: np.ndarray) -> float:
    """How far past the goal the vehicle went, along the path's last direction (0: it stopped short)."""
    pts = np.asarray(path_points, dtype=float)
    u = pts[-1] - pts[-2]
    u = u / max(float(np.linalg.norm(u)), 1e-9)
    tr = np.asarray(track_ned, dtype=float).reshape(-1, 4)
    enu = np.column_stack([tr[:, 2], tr[:, 1], -tr[:, 3]])
    return float(max(0.0, np.max((enu - pts[-1]) @ u))) if len(enu) else float("nan")


def _tracking_real(kind: str, mission: str, instance: int, speedup: float):
    """One offboard flight of ``mission`` on a fresh real SITL (ArduCopter at ``speedup``, PX4 real time),
    with the offboard command's defaults (end: hold, so the overshoot at the goal is the vehicle's own)."""
    import tempfile
    from pathlib import Path

    from mbpf_uav.mavlink.link import connect
    from mbpf_uav.mavlink.offboard import OffboardOptions, fly_offboard
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario
    from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path
    from sitl_fixtures import real

    sc = load_scenario(mission)
    res = plan_scenario(sc)
    traj = trajectory_from_path(res.final.points, limits_from_vehicle(sc.vehicle), world=sc.world,
                                options=offboard_options())
    home = (sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_amsl_m)
    with tempfile.TemporaryDirectory(prefix=f"bench-offboard-{kind}-") as tmp:
        if kind == "arducopter":
            sitl = real.start_arducopter(Path(tmp), home=home, speedup=speedup, instance=instance)
            url, scale = sitl.connect, speedup
        else:
            sitl = real.start_px4(Path(tmp), home=home, instance=instance)
            url, scale = sitl.api_connect, 1.0
        try:
            link = None
            for _ in range(3):  # ArduCopter's TCP port may reset the first connection after start
                try:
                    link = connect(url, heartbeat_timeout_s=30)
                    break
                except (ConnectionError, OSError, Exception):  # noqa: BLE001 - retried, then raised below
                    time.sleep(0.5)
            if link is None:
                raise RuntimeError(f"no heartbeat from {url}")
            with link:
                rep = fly_offboard(link, traj, OffboardOptions(time_scale=scale, end="hold", arm_timeout_s=90,
                                                               ready_timeout_s=60), world=sc.world)
        finally:
            sitl.stop()
    tr = rep.track_ned_m
    enu = np.column_stack([tr[:, 2], tr[:, 1], -tr[:, 3]])
    air = enu[enu[:, 2] > 1.0]
    return (rep, float(sc.world.path_min_clearance(air)), res.final.min_clearance_m, sc.world.clearance_m,
            overshoot_m(tr, res.final.points))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short streams and a 10x simulator")
    ap.add_argument("--mission", default="missions/case2.yaml", help="tracking mission (default case 2)")
    ap.add_argument("--real", choices=("auto", "only", "no"), default="auto",
                    help="also fly the real ArduCopter / PX4 SITL (auto: when MBPF_SITL_TOOLS is set;"
                         " only: just those tracking rows)")
    ap.add_argument("--sitl-instance", type=int, default=7, help="real SITL instance (default 7)")
    ap.add_argument("--arducopter-speedup", type=float, default=5.0, help="ArduCopter SITL speed-up (default 5)")
    args = ap.parse_args(argv)
    import os

    real_rows = args.real == "only" or (args.real == "auto" and bool(os.environ.get("MBPF_SITL_TOOLS")))
    if args.real == "only":
        return _print_tracking(args, sim=False, real_rows=True)
    seconds = 3.0 if args.quick else 20.0
    print("## Offboard setpoint stream timing (at the receiver, 127.0.0.1)\n")
    print(f"{seconds:g} s per stream. Targets: rate error < 1 %, p99 jitter < 5 ms at 50 Hz.\n")
    print("| streamer | rate Hz | received | mean rate error % | p99 jitter ms |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for rate in (20.0, 50.0):
        for name, fn in (("mbpf-uav SetpointStreamer", _ours), ("MAVSDK offboard (4.x)", _mavsdk)):
            try:
                err, jit, n = _stats(fn(rate, seconds), rate)
                print(f"| {name} | {rate:g} | {n:.0f} | {err:.3f} | {jit:.2f} |")
            except Exception as exc:  # noqa: BLE001 - a peer failing is a result, not a crash
                print(f"| {name} | {rate:g} | - | failed: {type(exc).__name__}: {exc} | - |")
    return _print_tracking(args, sim=True, real_rows=real_rows)


def _print_tracking(args, *, sim: bool, real_rows: bool) -> int:
    """One tracking table: the simulated vehicle (both flavours) and, with ``real_rows``, the real SITLs."""
    from sitl_fixtures.real import missing_reason

    speed = 10.0 if args.quick else 1.0
    print(f"\n## Offboard tracking ({args.mission}; simulator speedup {speed:g}, real ArduCopter"
          f" x{args.arducopter_speedup:g}, real PX4 real time)\n")
    print("| vehicle | outcome | off-path max m | off-path rms m | setpoint lag max m |"
          " flown clearance m | planned clearance m | required (half) m | past the goal m |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    rows = []
    if sim:
        rows += [(f"simulated {a}", lambda a=a: _tracking(a, speed, args.mission)) for a in ("px4", "ardupilot")]
    if real_rows:
        for kind, name in (("arducopter", "real ArduCopter V4.7.0-dev SITL"), ("px4", "real PX4 v1.16.0 SITL")):
            why = missing_reason(kind)
            if why:
                print(f"| {name} | skipped: {why} | | | | | | | |")
                continue
            rows.append((name, lambda k=kind: _tracking_real(k, args.mission, args.sitl_instance,
                                                              args.arducopter_speedup)))
    for name, run in rows:
        try:
            rep, flown, planned, c, past = run()
        except Exception as exc:  # noqa: BLE001 - a vehicle failing is a result, not a crash
            print(f"| {name} | failed: {type(exc).__name__}: {exc} | | | | | | | |")
            continue
        print(f"| {name} | {rep.outcome.value} | {rep.max_tracking_error_m:.2f} | {rep.rms_tracking_error_m:.2f} |"
              f" {rep.max_setpoint_error_m:.2f} | {flown:.2f} | {planned:.2f} | {c / 2:.2f} | {past:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
