"""One MAVLink link to one autopilot: parse the address, wait for its heartbeat, talk.

``parse_endpoint`` turns the connection strings users know into a typed
:class:`Endpoint` once: pymavlink/MAVProxy spellings (``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``udp:`` = ``udpin:``, ``tcp:HOST:PORT``,
``/dev/ttyX[:baud]``) and MAVSDK spellings (``udpin://``, ``udpout://``,
``tcp://``/``tcpout://``, ``serial://``). Each backend asks the endpoint for its
own spelling; no other module parses addresses.

``connect`` opens the transport with pymavlink (MAVLink 2), installs signing
when asked, sends a ground-station heartbeat at 1 Hz from a daemon thread,
and waits for the autopilot's heartbeat to learn its system/component ids and
flavour (ArduPilot or PX4). :class:`Link` then offers exactly two verbs to the
protocol modules: ``send(name, *fields)`` and ``recv(timeout_s)``, the latter
returning only messages from that autopilot that are meant for us.
"""

from __future__ import annotations

import os
import re
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Literal

from mbpf_uav.errors import ConnectError, EndpointError
from mbpf_uav.mavlink.dialect import mavlink, mavutil
from mbpf_uav.mavlink.signing import (
    NEW_STREAM_WINDOW_TICKS,
    TICKS_PER_S,
    SigningConfig,
    TimestampStore,
    is_signed,
    now_ticks,
    packet_timestamp,
    signature_matches,
)

EndpointKind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
Autopilot = Literal["ardupilot", "px4", "generic"]

MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID
MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE
MSG_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
DEFAULT_BAUD = 57600

_HOST_PORT = re.compile(r"^(?P<host>\[[^\]]*\]|[^:]*):(?P<port>\d{1,5})$")


@dataclass(frozen=True, kw_only=True)
class Endpoint:
    """A parsed connection string; ``host`` is the device path for serial."""

    kind: EndpointKind
    host: str
    port: int = 0  # UDP/TCP port; 0 for serial
    baud: int = DEFAULT_BAUD  # serial only

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.host}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def pymavlink_device(self) -> str:
        if self.kind == "serial":
            return self.host
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        if self.kind == "serial":
            return f"serial://{self.host}:{self.baud}"
        if self.kind == "tcp":
            return f"tcpout://{self.host}:{self.port}"
        return f"{self.kind}://{self.host}:{self.port}"


def parse_endpoint(url: str) -> Endpoint:
    """Parse a pymavlink/MAVProxy or MAVSDK connection string.

    Raises
    ------
    EndpointError
        The string matches no known spelling; the message lists them.
    """
    text = url.strip()
    hint = (
        "use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyX[:baud|,baud],"
        " or MAVSDK's udpin://, udpout://, tcp://, tcpin://, serial://"
    )
    m = re.match(r"^(?P<scheme>[a-z]+):(?P<slashes>//)?(?P<rest>.*)$", text)
    if text.startswith("/") or (m and m.group("scheme") == "serial"):
        path = m.group("rest") if (m and m.group("scheme") == "serial") else text
        return _serial(path, url, hint)
    if m is None:
        raise EndpointError(f"connection string {url!r} not understood: {hint}")
    scheme, mavsdk_style, rest = m.group("scheme"), bool(m.group("slashes")), m.group("rest")
    kinds: dict[str, EndpointKind] = {
        "udpin": "udpin",
        "udp": "udpin",  # pymavlink/MAVProxy and MAVSDK both read udp as "listen"
        "udpout": "udpout",
        "tcp": "tcp",
        "tcpout": "tcp",
        "tcpin": "tcpin",  # listen for the vehicle's TCP connection (pymavlink tcpin:, MAVSDK tcpin://)
    }
    if scheme not in kinds:
        raise EndpointError(f"connection string {url!r}: unknown scheme {scheme!r}: {hint}")
    kind = kinds[scheme]
    hp = _HOST_PORT.match(rest.rstrip("/"))
    if hp is None:
        raise EndpointError(f"connection string {url!r}: expected HOST:PORT after {scheme}:")
    host = hp.group("host").strip("[]")
    port = int(hp.group("port"))
    if not 0 < port < 65536:
        raise EndpointError(f"connection string {url!r}: port {port} out of range 1..65535")
    if not host:
        if kind in ("udpin", "tcpin"):
            host = "0.0.0.0"
        else:
            raise EndpointError(f"connection string {url!r}: {scheme} needs a host")
    del mavsdk_style  # both spellings mean the same endpoint
    return Endpoint(kind=kind, host=host, port=port)


def _serial(path: str, url: str, hint: str) -> Endpoint:
    # DEVICE:BAUD, or MAVProxy's DEVICE,BAUD
    device, _, baud_text = path.rpartition(",") if "," in path else path.partition(":")
    if not device.startswith("/") and not device.upper().startswith("COM"):
        raise EndpointError(f"connection string {url!r}: serial needs a device path: {hint}")
    if baud_text and not baud_text.isdigit():
        raise EndpointError(f"connection string {url!r}: baud rate {baud_text!r} is not a number")
    return Endpoint(kind="serial", host=device, baud=int(baud_text) if baud_text else DEFAULT_BAUD)


def check_endpoint(endpoint: Endpoint) -> Endpoint:
    """``endpoint`` if it names something that exists: a host that resolves, a serial device present.

    Raises
    ------
    EndpointError
        ``cannot resolve host NAME`` or ``serial device PATH does not exist``, at once
        (not a heartbeat timeout later).
    """
    if endpoint.kind == "serial":
        if not endpoint.host.upper().startswith("COM") and not os.path.exists(endpoint.host):
            raise EndpointError(f"{endpoint}: serial device {endpoint.host} does not exist")
        return endpoint
    try:
        socket.getaddrinfo(endpoint.host, endpoint.port, type=socket.SOCK_DGRAM if endpoint.kind != "tcp"
                           else socket.SOCK_STREAM)
    except (OSError, UnicodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise EndpointError(f"{endpoint}: cannot resolve host {endpoint.host} ({reason})") from None
    return endpoint


def autopilot_from_heartbeat(autopilot_code: int) -> Autopilot:
    """ArduPilot, PX4 or generic from HEARTBEAT.autopilot."""
    if autopilot_code == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if autopilot_code == MAV_AUTOPILOT_PX4:
        return "px4"
    return "generic"


def _check_signature_first(mav: Any, key: bytes) -> None:
    """Make pymavlink verify a frame's signature before it records the frame's timestamp.

    pymavlink's ``check_signature`` stores a stream's timestamp before it
    compares the signature, so one forged frame with a future timestamp would
    make it drop every real frame of that stream; the MAVLink C library
    checks the signature first, and so do we.
    """
    pymavlink_check = mav.check_signature

    def check(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        return signature_matches(key, msgbuf) and bool(
            pymavlink_check(msgbuf, src_system, src_component))

    mav.check_signature = check


class Link:
    """A connected MAVLink 2 link to one autopilot (use :func:`connect`).

    Attributes: ``endpoint``, ``sysid``/``compid`` (ours),
    ``target_system``/``target_component`` and ``autopilot`` (theirs).
    """

    def __init__(
        self,
        conn: Any,
        *,
        endpoint: Endpoint,
        sysid: int,
        compid: int,
        signing: SigningConfig | None,
        heartbeat_period_s: float = 1.0,
    ) -> None:
        self.endpoint = endpoint
        self.sysid = sysid
        self.compid = compid
        self.target_system = 0
        self.target_component = 0
        self.autopilot: Autopilot = "generic"
        self.signing = signing
        self._conn = conn
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._stamps = TimestampStore(signing) if signing is not None else None
        self._signing_refusal: str | None = None  # why the vehicle's signed heartbeat was dropped
        self._wanted_system = 0  # the system wait_heartbeat waits for (0: any)
        if signing is not None and self._stamps is not None:
            conn.setup_signing(
                signing.key,
                sign_outgoing=True,
                allow_unsigned_callback=None,
                initial_timestamp=self._stamps.start(clock_s=signing.utc_clock_s()),
                link_id=signing.link_id,
            )
            _check_signature_first(conn.mav, signing.key)
        self._heartbeat_period_s = heartbeat_period_s
        self._heartbeat = threading.Thread(
            target=self._heartbeat_loop, name=f"mbpf-gcs-heartbeat-{endpoint}", daemon=True
        )
        self._heartbeat.start()

    # -- the two verbs -------------------------------------------------------

    def send(self, name: str, *fields: Any) -> None:
        """Send one message by its pymavlink name, e.g. ``send("mission_count", ...)``.

        ``target_system``/``target_component`` are *not* filled in: pass them.
        """
        if self._closed.is_set():
            raise ConnectError(f"link to {self.endpoint} is closed")
        with self._lock:
            self._follow_clock()
            getattr(self._conn.mav, f"{name}_send")(*fields)

    def _follow_clock(self) -> None:
        """Keep our signing timestamp at or after the clock (call under the lock).

        pymavlink adds one per signed packet only; a long session would fall
        behind the clock, and a vehicle that restarts refuses a stream more
        than 60 s behind its own timestamp.
        """
        if self.signing is not None:
            state = self._conn.mav.signing
            state.timestamp = max(int(state.timestamp),
                                  now_ticks(clock_s=self.signing.utc_clock_s()))

    def recv(self, timeout_s: float) -> Any | None:
        """The next message from the autopilot addressed to us (or broadcast), or None.

        Messages from other systems, from other components of a target that we
        did not pick, and replies addressed to another ground station are
        dropped here, so a second GCS on the same vehicle does not confuse us.
        """
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            with self._lock:
                msg = self._conn.recv_msg()
            if msg is not None:
                if msg.get_type() == "BAD_DATA":
                    self._note_refused(msg)
                    if self._signing_refusal is not None:
                        return None  # wait_heartbeat reports it
                elif self._wanted(msg):
                    return msg
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._conn.select(min(remaining, 0.1))

    def _note_refused(self, bad: Any) -> None:
        """Remember why pymavlink dropped a vehicle's signed HEARTBEAT, if it did.

        With a key, pymavlink drops a signed frame it cannot verify as BAD_DATA:
        either the signature is not ours (another key), or it is ours but the
        timestamp breaks the rules (a new stream more than 60 s behind us).
        """
        if self.signing is None or self.target_system:
            return
        if self._wanted_system and bad.get_srcSystem() != self._wanted_system:
            return
        frame = bytes(getattr(bad, "data", b"") or b"")
        if not is_signed(frame) or len(frame) < 16:
            return
        sysid, msg_id = frame[5], int.from_bytes(frame[7:10], "little")
        payload = frame[10:10 + frame[1]] + bytes(9)  # MAVLink 2 trims trailing zeros
        if msg_id != MSG_ID_HEARTBEAT or payload[4] == MAV_TYPE_GCS:
            return
        if payload[5] == MAV_AUTOPILOT_INVALID:
            return
        peer = f"system {sysid} at {self.endpoint}"
        if not signature_matches(self.signing.key, frame):
            self._signing_refusal = (
                f"{peer} signs its messages with another key than ours"
                " (check --signing-key; the vehicle's key is set with SETUP_SIGNING)"
            )
            return
        behind_ticks = int(self._conn.mav.signing.timestamp) - packet_timestamp(frame)
        if behind_ticks > NEW_STREAM_WINDOW_TICKS:
            self._signing_refusal = (
                f"{peer} signs with our key but its signing timestamp is"
                f" {behind_ticks / TICKS_PER_S:.0f} s behind"
                " ours (more than the 60 s MAVLink 2 signing allows): check the vehicle's clock"
            )

    def _wanted(self, msg: Any) -> bool:
        if self.target_system and msg.get_srcSystem() != self.target_system:
            return False
        if (self.target_component and msg.get_type() != "HEARTBEAT"
                and msg.get_srcComponent() != self.target_component):
            return False
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.sysid):
            return False
        tc = getattr(msg, "target_component", 0)
        return tc in (0, self.compid)

    # -- lifecycle -----------------------------------------------------------

    def wait_heartbeat(self, *, target_system: int | None, timeout_s: float) -> None:
        """Wait for an autopilot heartbeat; learn its ids and flavour."""
        deadline = time.monotonic() + timeout_s
        self._wanted_system = target_system or 0
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                who = f"system {target_system}" if target_system else "any autopilot"
                raise ConnectError(
                    f"no heartbeat from {who} at {self.endpoint} within {timeout_s:g} s"
                    " (is the vehicle on, the address and port right, and signing matched?)"
                )
            msg = self.recv(remaining)
            if self._signing_refusal is not None:
                raise ConnectError(self._signing_refusal)
            if msg is None or msg.get_type() != "HEARTBEAT":
                continue
            if msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID:
                continue
            if target_system and msg.get_srcSystem() != target_system:
                continue
            if self.signing is None and is_signed(bytes(msg.get_msgbuf())):
                raise ConnectError(
                    f"system {msg.get_srcSystem()} at {self.endpoint} signs its messages"
                    " (MAVLink 2 signing) and we have no key, so it would ignore us:"
                    " pass --signing-key"
                )
            self.target_system = msg.get_srcSystem()
            self.target_component = msg.get_srcComponent()
            self.autopilot = autopilot_from_heartbeat(msg.autopilot)
            return

    def _heartbeat_loop(self) -> None:
        while not self._closed.is_set():
            try:
                with self._lock:
                    self._follow_clock()
                    self._conn.mav.heartbeat_send(
                        MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
                    )
            except (OSError, ValueError, AttributeError):
                pass  # the transport is closing; the main thread reports link errors
            self._closed.wait(self._heartbeat_period_s)

    def close(self) -> None:
        """Stop the heartbeat, store the signing timestamp, close the transport."""
        if self._closed.is_set():
            return
        self._closed.set()
        self._heartbeat.join(timeout=2.0)
        with self._lock:
            if self._stamps is not None:
                self._stamps.save(int(self._conn.mav.signing.timestamp))
            self._conn.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"Link({self.endpoint}, ours={self.sysid}/{self.compid},"
            f" vehicle={self.target_system}/{self.target_component} {self.autopilot})"
        )


def connect(
    url: str | Endpoint,
    *,
    sysid: int = 255,
    compid: int = 190,
    target_system: int | None = None,
    signing: SigningConfig | None = None,
    heartbeat_timeout_s: float = 10.0,
) -> Link:
    """Open ``url``, start our heartbeat and wait for the autopilot's.

    Parameters
    ----------
    url
        A connection string (see :func:`parse_endpoint`) or a parsed endpoint.
    sysid, compid
        Our MAVLink ids (255/190 is the usual ground station).
    target_system
        Talk to this system id; None: the first autopilot heard.
    signing
        Sign everything we send and accept only signed frames.
    heartbeat_timeout_s
        How long to wait for the autopilot's heartbeat.

    Raises
    ------
    EndpointError
        Bad string, a host that does not resolve, a serial device that is not there (exit 1).
    ConnectError
        Transport failure, or no heartbeat in time (names the endpoint).
    """
    endpoint = check_endpoint(url if isinstance(url, Endpoint) else parse_endpoint(url))
    for name, value, top in (("sysid", sysid, 255), ("compid", compid, 255)):
        if not 1 <= value <= top:
            raise ConnectError(f"--{name} must be 1..{top} (got {value})")
    try:
        conn = mavutil.mavlink_connection(
            endpoint.pymavlink_device,
            baud=endpoint.baud,
            source_system=sysid,
            source_component=compid,
            autoreconnect=False,
            retries=0 if endpoint.kind == "tcp" else 3,
        )
    except (OSError, ValueError) as exc:
        raise ConnectError(f"cannot open {endpoint}: {exc}") from exc
    link = Link(conn, endpoint=endpoint, sysid=sysid, compid=compid, signing=signing)
    try:
        link.wait_heartbeat(target_system=target_system, timeout_s=heartbeat_timeout_s)
    except BaseException:
        link.close()
        raise
    return link
