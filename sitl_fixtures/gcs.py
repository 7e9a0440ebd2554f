"""A deliberately small pymavlink ground station for tests and demos.

Only plumbing: open ``udpout:127.0.0.1:<port>``, wait for messages with a
deadline, answer whatever seq the vehicle requests. Every wait is bounded;
nothing retries behind the caller's back unless asked to. Tests spell out
the protocol steps themselves with ``conn.mav.*_send``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402


class Gcs:
    """A pymavlink connection to a vehicle, with deadline-bounded receive helpers."""

    def __init__(self, port: int, *, system_id: int = 255, component_id: int = 190,
                 signing_key: bytes | None = None, host: str = "127.0.0.1") -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=system_id,
                                               source_component=component_id, dialect="common")
        if signing_key is not None:
            self.conn.setup_signing(bytes(signing_key), sign_outgoing=True)
        self.mav = self.conn.mav
        self.target = (1, 1)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Gcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def hello(self, timeout_s: float = 5.0) -> object:
        """Say something (the vehicle learns our address) and wait for its HEARTBEAT."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            hb = self.recv("HEARTBEAT", timeout_s=min(0.5, max(0.0, deadline - time.monotonic())))
            if hb is not None:
                self.target = (hb.get_srcSystem(), hb.get_srcComponent())
                return hb
        raise TimeoutError(f"no HEARTBEAT within {timeout_s} s")

    def recv(self, types: str | Sequence[str], timeout_s: float,
             cond: Callable[[object], bool] | None = None) -> object | None:
        """The next message of ``types`` (passing ``cond``) within ``timeout_s``, else None."""
        wanted = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=list(wanted), blocking=True, timeout=min(left, 0.1))
            if msg is not None and (cond is None or cond(msg)):
                return msg

    def collect(self, types: str | Sequence[str], duration_s: float) -> list:
        """Every message of ``types`` received during ``duration_s``."""
        out = []
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            msg = self.recv(types, timeout_s=deadline - time.monotonic())
            if msg is not None:
                out.append(msg)
        return out

    def command(self, command: int, *params: float, timeout_s: float = 2.0) -> int | None:
        """COMMAND_LONG; the COMMAND_ACK result, or None if none came."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.target[0], self.target[1], command, 0, *p)
        ack = self.recv("COMMAND_ACK", timeout_s, cond=lambda m: m.command == command)
        return None if ack is None else ack.result

    def upload(self, items: Sequence[dict], mission_type: int = 0, timeout_s: float = 10.0,
               use_int: bool = True) -> object | None:
        """Send MISSION_COUNT and answer each requested seq; the final MISSION_ACK or None."""
        ts, tc = self.target
        self.mav.mission_count_send(ts, tc, len(items), mission_type)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                            timeout_s=deadline - time.monotonic(),
                            cond=lambda m: m.target_system == self.conn.source_system)
            if msg is None:
                return None
            if msg.get_type() == "MISSION_ACK":
                if msg.type == 13:  # INVALID_SEQUENCE: ArduPilot goes on
                    continue
                return msg
            self.send_item(items[msg.seq], mission_type, use_int=use_int)
        return None

    def send_item(self, it: dict, mission_type: int = 0, use_int: bool = True) -> None:
        ts, tc = self.target
        if use_int:
            self.mav.mission_item_int_send(ts, tc, it["seq"], it["frame"], it["command"],
                                           it.get("current", 0), it.get("autocontinue", 1),
                                           it.get("param1", 0.0), it.get("param2", 0.0),
                                           it.get("param3", 0.0), it.get("param4", 0.0),
                                           it["x"], it["y"], it["z"], mission_type)
        else:
            self.mav.mission_item_send(ts, tc, it["seq"], it["frame"], it["command"],
                                       it.get("current", 0), it.get("autocontinue", 1),
                                       it.get("param1", 0.0), it.get("param2", 0.0),
                                       it.get("param3", 0.0), it.get("param4", 0.0),
                                       it["x"] / 1e7, it["y"] / 1e7, it["z"], mission_type)

    def download(self, mission_type: int = 0, timeout_s: float = 10.0,
                 use_int: bool = True) -> list[dict] | None:
        """REQUEST_LIST, then request each seq (re-requesting after 0.3 s); None on timeout."""
        ts, tc = self.target
        mine = lambda m: m.target_system == self.conn.source_system  # noqa: E731
        deadline = time.monotonic() + timeout_s
        count_msg = None
        while count_msg is None and time.monotonic() < deadline:
            self.mav.mission_request_list_send(ts, tc, mission_type)
            count_msg = self.recv("MISSION_COUNT", 0.5, cond=mine)
        if count_msg is None:
            return None
        items: list[dict] = []
        while len(items) < count_msg.count and time.monotonic() < deadline:
            seq = len(items)
            if use_int:
                self.mav.mission_request_int_send(ts, tc, seq, mission_type)
            else:
                self.mav.mission_request_send(ts, tc, seq, mission_type)
            msg = self.recv(["MISSION_ITEM_INT", "MISSION_ITEM"], 0.3,
                            cond=lambda m: mine(m) and m.seq == seq)  # noqa: B023 - called here
            if msg is not None:
                d = msg.to_dict()
                d.pop("mavpackettype", None)
                items.append(d)
        if len(items) < count_msg.count:
            return None
        self.mav.mission_ack_send(ts, tc, 0, mission_type)
        return items


def waypoint(seq: int, lat_deg: float, lon_deg: float, rel_alt_m: float, *, command: int = 16,
             frame: int = 6, param1: float = 0.0, param2: float = 0.0, param3: float = 0.0,
             param4: float = 0.0, mission_type: int = 0) -> dict:
    """A MISSION_ITEM_INT-shaped dict."""
    return {"seq": seq, "frame": frame, "command": command, "current": 1 if seq == 0 else 0,
            "autocontinue": 1, "param1": param1, "param2": param2, "param3": param3,
            "param4": param4, "x": int(round(lat_deg * 1e7)), "y": int(round(lon_deg * 1e7)),
            "z": rel_alt_m, "mission_type": mission_type}
