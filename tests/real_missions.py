"""What the mission tests do against a vehicle, real or simulated: the same script for both.

``every_kind`` is one item of every kind the planner sends (takeoff, speed,
waypoints, land, RTL, loiter; fence polygons inclusion/exclusion and circles;
rally points), with altitudes that show truncation; ``round_trip`` uploads
and downloads them over a pymavlink link; ``cli`` runs the real command line
in a subprocess; ``fly_auto`` flies the uploaded mission in AUTO / MISSION
mode and returns the GLOBAL_POSITION_INT track in ENU metres.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mbpf_uav.geo import GeoOrigin, deg_to_e7, geodetic_to_enu
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mavlink import control as C
from mbpf_uav.mavlink import mission_protocol as mp
from mbpf_uav.mavlink.link import connect

ROOT = Path(__file__).resolve().parents[1]
HOME = GeoOrigin(lat_deg=-35.363261, lon_deg=149.165230, alt_amsl_m=584.0)
CLI_TIMEOUT_S = 120.0
TCP_RETRIES = 5
TCP_RETRY_WAIT_S = 0.5
MAV_CMD_MISSION_START = 300
MSG_GLOBAL_POSITION_INT = 33


def _ll(dn: float, de: float) -> tuple[int, int]:
    return deg_to_e7(HOME.lat_deg + dn * 1e-5), deg_to_e7(HOME.lon_deg + de * 1e-5)


def every_kind(autopilot: str) -> dict[int, list[MissionItemInt]]:
    """One item of every kind we send, per mission type, shaped for ``autopilot``."""
    r6, m2 = Frame.GLOBAL_RELATIVE_ALT_INT, Frame.MISSION
    body = [
        dict(frame=r6, command=Cmd.NAV_TAKEOFF, param4=0.0, xy=_ll(0, 0), z=15.4684),
        dict(frame=m2, command=Cmd.DO_CHANGE_SPEED, param1=1.0, param2=5.0, param3=-1.0),
        dict(frame=r6, command=Cmd.NAV_WAYPOINT, param2=1.0, xy=_ll(1, 1), z=10.4684),
        dict(frame=r6, command=Cmd.NAV_WAYPOINT, param1=2.0, param2=1.5, xy=_ll(2, 2), z=20.6992),
        dict(frame=r6, command=Cmd.NAV_LOITER_UNLIM, xy=_ll(3, 3), z=12.3456),
        dict(frame=r6, command=Cmd.NAV_LAND, xy=_ll(4, 4), z=0.0),
        dict(frame=m2, command=Cmd.NAV_RETURN_TO_LAUNCH),
    ]
    fence = [dict(frame=r6, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1=4.0, xy=_ll(a, b))
             for a, b in ((-10, -10), (-10, 10), (10, 10), (10, -10))]
    fence += [dict(frame=r6, command=Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, param1=3.0, xy=_ll(a, b))
              for a, b in ((1, 1), (1, 2), (2, 2))]
    fence += [dict(frame=r6, command=Cmd.NAV_FENCE_CIRCLE_INCLUSION, param1=500.0, xy=_ll(0, 0)),
              dict(frame=r6, command=Cmd.NAV_FENCE_CIRCLE_EXCLUSION, param1=3.25, xy=_ll(5, 5))]
    rally = [dict(frame=r6, command=Cmd.NAV_RALLY_POINT, xy=_ll(3, -3), z=30.1234),
             dict(frame=r6, command=Cmd.NAV_RALLY_POINT, xy=_ll(-3, 3), z=25.7)]

    def make(rows, mt, first=0):
        out = []
        for i, d in enumerate(rows):
            d = dict(d)
            x, y = d.pop("xy", (0, 0))
            out.append(MissionItemInt(seq=first + i, x=x, y=y, mission_type=mt, current=int(first + i == 0), **d))
        return out

    mission = make(body, MissionType.MISSION, first=1 if autopilot == "ardupilot" else 0)
    if autopilot == "ardupilot":
        x, y = _ll(0, 0)
        mission.insert(0, MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, x=x, y=y,
                                         z=HOME.alt_amsl_m, current=0))
    return {0: mission, 1: make(fence, MissionType.FENCE), 2: make(rally, MissionType.RALLY)}


def round_trip(url: str, *, timeout_s: float = 15.0) -> tuple[str, dict[int, list[MissionItemInt]],
                                                              dict[int, list[MissionItemInt]]]:
    """Upload every kind, download it again: (autopilot, sent, held) per mission type."""
    with open_link(url) as link:
        sent = every_kind(link.autopilot)
        held = {}
        for mt, items in sent.items():
            _upload_when_ready(link, items, mt, timeout_s=timeout_s)
            held[mt] = mp.download(link, mt)
        return link.autopilot, sent, held


def _upload_when_ready(link, items, mt: int, *, timeout_s: float) -> None:
    """Upload; a just-started ArduCopter answers NO_SPACE ("Only 0 items are supported") until its
    mission storage is up, so retry that (bounded) until ``timeout_s``."""
    from mbpf_uav.errors import MissionRejected

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            mp.upload(link, items, mt)
            return
        except MissionRejected as exc:
            if exc.result != mp.MAV_MISSION_NO_SPACE or time.monotonic() > deadline:
                raise
            link.recv(0.5)  # let the vehicle's boot go on


def comparable(items: list[MissionItemInt], autopilot: str) -> list[tuple]:
    """The read-back as tuples, without what is the vehicle's own (``current``, ArduPilot's home)."""
    out = []
    for it in items:
        if autopilot == "ardupilot" and it.mission_type == MissionType.MISSION and it.seq == 0:
            continue
        out.append((it.seq, int(it.frame), int(it.command), it.autocontinue, round(it.param1, 4),
                    round(it.param2, 4), round(it.param3, 4), round(it.param4, 4), it.x, it.y,
                    round(it.z, 4), int(it.mission_type)))
    return out


def cli(*args: str, timeout_s: float = CLI_TIMEOUT_S) -> tuple[int, dict | None, str]:
    """Run ``mbpf-uav ARGS`` as a user does; (exit code, the JSON it printed or None, stderr)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for _ in range(TCP_RETRIES):
        proc = subprocess.run([sys.executable, "-m", "mbpf_uav", *args], capture_output=True, text=True,
                              timeout=timeout_s, env=env, cwd=ROOT, stdin=subprocess.DEVNULL)
        # ArduCopter's SITL serves one TCP client at a time and listens again only a moment after the
        # previous one left ("Connection refused" / "reset by peer" in between): that is the SITL's
        # port, not the vehicle; ask again (bounded).
        if not (proc.returncode == 3 and ("Connection refused" in proc.stderr or "reset by peer" in proc.stderr)):
            break
        time.sleep(TCP_RETRY_WAIT_S)
    lines = proc.stdout.strip().splitlines()
    return proc.returncode, (json.loads(lines[-1]) if lines else None), proc.stderr


def connect_retried(url: str, *, attempts: int = TCP_RETRIES, pause_s: float = TCP_RETRY_WAIT_S, **connect_kwargs):
    """connect(url, **connect_kwargs), retried (bounded) over the ArduCopter SITL's TCP port: it may reset the
    first connection after real_sitl's readiness probe (seen: "Connection reset by peer"), and it re-listens
    only a moment after a client leaves (seen: "Connection refused" right after a flight; see ``cli``)."""
    from mbpf_uav.errors import ConnectError

    for attempt in range(attempts):
        try:
            return connect(url, **connect_kwargs)
        except (ConnectError, ConnectionError):
            if attempt == attempts - 1:
                raise
            time.sleep(pause_s)  # the port re-listens on its own poll; nothing to wait on
    raise AssertionError("unreachable")


def open_link(url: str, target_system: int | None = None):
    """The mission tests' link (a GCS of its own, sysid 245): to ``target_system`` alone when given (on
    PX4's udp 14550 every PX4 SITL on the machine talks)."""
    return connect_retried(url, sysid=245, compid=190, heartbeat_timeout_s=15, target_system=target_system)


def held_counts(url: str) -> list[int]:
    with open_link(url) as link:
        return [len(mp.download(link, t)) for t in MissionType]


def set_param(url: str, name: str, value: float, param_type: int, *, target_system: int | None = None) -> None:
    """PARAM_SET and wait (bounded) until the vehicle answers with the new value.

    ``target_system``: the one vehicle to set it on where several share the link's port (PX4's
    udp 14550); any other ignores a PARAM_SET addressed to another system.
    """
    from mbpf_uav.mavlink.params import ParamError, read_param

    with open_link(url, target_system=target_system) as link:
        for _ in range(5):
            link.send("param_set", link.target_system, link.target_component, name.encode(), float(value),
                      param_type)
            try:
                if abs(read_param(link, name) - value) < 1e-3:
                    return
            except ParamError:  # the request went to another vehicle on the shared port: again
                continue
        raise AssertionError(f"{name} did not become {value}")


DURING_ABOVE_M = 3.0  # m above home, climbing, when fly_auto's ``during`` runs: the mission is under way


def fly_auto(url: str, *, timeout_s: float, during: Callable[[], None] | None = None) -> np.ndarray:
    """Arm and fly the uploaded mission (ArduPilot AUTO + MISSION_START, PX4 MISSION) until the
    vehicle has landed and disarmed; the GLOBAL_POSITION_INT track as ENU metres (N, 3).
    ``during`` is called once, when the vehicle is first ``DURING_ABOVE_M`` up: the mission is flying (its
    takeoff), on any speed-up of the simulator."""
    track: list[tuple[float, float, float]] = []
    with open_link(url) as link:
        tel = C.Telemetry(link)
        C.command_long(tel, C.MAV_CMD_SET_MESSAGE_INTERVAL, (MSG_GLOBAL_POSITION_INT, 100_000), what="stream")
        C.request_heartbeat(tel)
        deadline = time.monotonic() + timeout_s
        if link.autopilot == "ardupilot":
            C.set_mode(tel, "GUIDED")
            C.arm(tel, timeout_s=90.0)
            C.set_mode(tel, "AUTO")
            assert C.command_long(tel, MAV_CMD_MISSION_START, (0, 0), what="mission start") == 0
        else:
            C.set_mode(tel, "MISSION")
            C.arm(tel, timeout_s=30.0)
        armed_seen = False
        while time.monotonic() < deadline:
            msg = tel.pump(0.2)
            if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
                track.append((msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0))
            armed_seen |= tel.armed
            if during is not None and tel.armed and track and track[-1][2] > DURING_ABOVE_M:
                during()
                during = None
            if armed_seen and not tel.armed and len(track) > 10:
                break
        else:
            raise AssertionError(f"the mission did not end (landed and disarmed) within {timeout_s:g} s;"
                                 f" mode {tel.mode_name}, said: {tel.texts[-3:]}")
    lat, lon, alt = (np.array(c) for c in zip(*track, strict=True))
    return geodetic_to_enu(HOME, lat, lon, alt)


# Every mission command a survey or inspection file may carry (and a few ArduPilot refuses: 113, 214,
# 2003, 2004), each uploaded on its own after a takeoff with params 1, 2, 3, 4 and (without a
# position) z 7, then downloaded: what the vehicle keeps of each.
PROBED_COMMANDS = (16, 17, 18, 19, 20, 21, 22, 31, 82, 93, 112, 113, 114, 115, 177, 178, 179, 181, 182, 183,
                   184, 189, 201, 202, 203, 205, 206, 207, 211, 212, 214, 1000, 2000, 2001, 2003, 2004, 3000)


def _probe_items(autopilot: str, command: int) -> list[MissionItemInt]:
    from mbpf_uav.formats.mavcmd import has_location

    x, y = _ll(0, 0)
    located = has_location(command)
    rows = [MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF, x=x, y=y, z=20.0)]
    if autopilot == "ardupilot":
        rows.insert(0, MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, x=x, y=y,
                                      z=HOME.alt_amsl_m))
    px, py = _ll(1, 1)
    rows.append(MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT if located else Frame.MISSION,
                               command=command, param1=1.0, param2=2.0, param3=3.0, param4=4.0,
                               x=px if located else 0, y=py if located else 0, z=25.0 if located else 7.0))
    from dataclasses import replace

    return [replace(it, seq=i) for i, it in enumerate(rows)]


def _held_row(it) -> list:
    """A downloaded item as compared with the recording: frame, param1..4, x, y, z, autocontinue, and its
    command last (not part of the recording)."""
    return [int(it.frame), round(it.param1, 4), round(it.param2, 4), round(it.param3, 4), round(it.param4, 4),
            it.x, it.y, round(it.z, 3), it.autocontinue, int(it.command)]


def commands_round_trip(url: str, *, timeout_s: float = 15.0) -> tuple[str, dict[int, list]]:
    """Each of :data:`PROBED_COMMANDS` up and down again: (autopilot, {command: the MAV_MISSION_RESULT
    name of a refusal, or [frame, param1..4, x, y, z, autocontinue] as held})."""
    from mbpf_uav.errors import MissionRejected

    out: dict[int, list] = {}
    with open_link(url) as link:
        for command in PROBED_COMMANDS:
            try:
                _upload_when_ready(link, _probe_items(link.autopilot, command), MissionType.MISSION,
                                   timeout_s=timeout_s)
            except MissionRejected as exc:
                out[command] = [f"rejected {exc.result}"]
                continue
            # Seen on the real PX4 under a loaded suite, each once: the download right after the upload
            # gave the previous list, or the probed takeoff with the param2 it was sent (every other read
            # gives 0). What the vehicle keeps is what two reads in a row agree on (at most four reads).
            rows = [_held_row(mp.download(link, MissionType.MISSION)[-1])]
            for _ in range(3):
                if len(rows) >= 2 and rows[-1] == rows[-2] and rows[-1][-1] == command:
                    break
                rows.append(_held_row(mp.download(link, MissionType.MISSION)[-1]))
            out[command] = rows[-1][:-1]
        return link.autopilot, out
