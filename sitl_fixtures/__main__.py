"""``python -m sitl_fixtures --autopilot px4 --port 14550 [--speedup N]``: run until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

from mbpf_uav.argtypes import Parser, finite_float, int_in, non_negative_float, positive_float


def _key_hex(text: str) -> str:
    """64 hex digits (a 32-byte signing key)."""
    try:
        ok = len(bytes.fromhex(text)) == 32
    except ValueError:
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"must be 64 hex digits (got {text!r})")
    return text


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options shared by ``python -m sitl_fixtures`` and ``mbpf-uav sim``."""
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot",
                   help="which autopilot to imitate")
    p.add_argument("--port", type=int_in(0, 65535), default=14550,
                   help="UDP port on 127.0.0.1; a GCS connects with udpout:127.0.0.1:PORT")
    p.add_argument("--speedup", type=positive_float, default=1.0, help="sim seconds per wall second")
    p.add_argument("--home", type=finite_float, nargs=3, metavar=("LAT_DEG", "LON_DEG", "ALT_AMSL_M"),
                   default=None, help="home position (default: CMAC, Canberra)")
    p.add_argument("--arm-delay", type=non_negative_float, default=0.0, dest="arm_delay_s",
                   help="sim seconds after start before arming is allowed")
    p.add_argument("--signing-key-hex", default=None, type=_key_hex,
                   help="64 hex digits: accept only messages signed with this key")
    p.add_argument("--traffic", metavar="MISSION", default=None,
                   help="fly the mission file's moving obstacles as other aircraft, reported as ADSB_VEHICLE "
                        "at 2 Hz (their t = 0: when the vehicle first leaves the ground)")


def serve(args: argparse.Namespace, stop: threading.Event | None = None) -> int:
    """Run a vehicle until ``stop`` is set, Ctrl-C or SIGTERM; 0 on a clean stop.

    On the main thread, Ctrl-C and SIGTERM only set ``stop`` (from before the
    vehicle starts until it has stopped): a KeyboardInterrupt raised where
    Python cannot pass it on (a weakref callback or a ``__del__`` that the
    garbage collector runs on this thread) would be lost, and the vehicle
    would run on.
    """
    stop = stop or threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        return _serve(args, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _serve(args: argparse.Namespace, stop: threading.Event) -> int:
    from sitl_fixtures.vehicle import SimVehicle

    key = bytes.fromhex(args.signing_key_hex) if args.signing_key_hex else None
    kwargs = {} if args.home is None else {"home": tuple(args.home)}
    traffic_file = getattr(args, "traffic", None)
    if traffic_file:
        from mbpf_uav.errors import MbpfError
        from mbpf_uav.scenario import load_scenario
        from sitl_fixtures.traffic import TrafficScript, intruders_from_scenario

        try:
            scn = load_scenario(traffic_file)
        except MbpfError as exc:
            print(f"sitl_fixtures: --traffic: {exc}", file=sys.stderr)
            return 1
        if not scn.moving:
            print(f"sitl_fixtures: --traffic: {traffic_file} has no moving obstacles to fly", file=sys.stderr)
            return 1
        o = scn.origin
        kwargs["traffic"] = TrafficScript(intruders=intruders_from_scenario(scn),
                                          origin=(o.lat_deg, o.lon_deg, o.alt_amsl_m))
    sim = SimVehicle(args.autopilot, args.port, speedup=args.speedup, arm_delay_s=args.arm_delay_s,
                     signing_key=key, **kwargs)
    try:
        try:
            sim.start()
        except OSError as exc:
            print(f"sitl_fixtures: cannot bind 127.0.0.1:{args.port}: {exc}", file=sys.stderr)
            return 3
        print(f"sitl_fixtures: {args.autopilot} vehicle on udp 127.0.0.1:{sim.port} "
              f"(connect with udpout:127.0.0.1:{sim.port}); Ctrl-C to stop", flush=True)
        while not stop.wait(0.2):
            if not sim.running:
                print(f"sitl_fixtures: vehicle loop died: {sim.error!r}", file=sys.stderr)
                return 1
    except KeyboardInterrupt:  # raised by a caller's own handler (mbpf-uav sim delivers a lost Ctrl-C again)
        pass
    finally:
        sim.stop()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m sitl_fixtures", description="Simulated ArduPilot/PX4 quadrotor on MAVLink 2 UDP.")
    add_arguments(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad value (1, Parser): an exit code, as for mbpf-uav
        return exc.code if isinstance(exc.code, int) else 1
    return serve(args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
