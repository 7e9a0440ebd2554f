"""The vehicle's UDP telemetry port: who is listening, and what goes to whom.

Like a vehicle's UDP link (or mavlink-router in front of it), it answers
whoever talks to it: every address a datagram came from becomes a peer.
Broadcast messages (telemetry) go to every peer; a message addressed to
a system goes to the peers that system was heard from. Each peer has its
own parser, so one peer's garbage cannot desynchronise another's stream,
and gets MAVLink 1 framing back while it speaks MAVLink 1.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sitl_fixtures import signing, wire

MAX_PEERS = 16
MAX_DATAGRAM = 65535


@dataclass
class Peer:
    address: tuple[str, int]
    parser: object
    systems: set = field(default_factory=set)  # (sysid, compid) heard from here
    mavlink1: bool = False  # the last message it sent was MAVLink 1
    last_heard_s: float = 0.0


class UdpLink:
    """A bound UDP socket plus the peers behind it."""

    def __init__(self, *, port: int, system_id: int, component_id: int,
                 signing_key: bytes | None, clock_s: Callable[[], float] = time.time) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.codec = wire.new_codec(system_id, component_id)
        # One signing state for every peer and for what we send (see signing.py).
        self.signing = None if signing_key is None else signing.VehicleSigning(
            signing_key, clock_s=clock_s)
        if self.signing is not None:
            self.signing.sign_with(self.codec)
        self.peers: dict[tuple[str, int], Peer] = {}
        self.rejected_signature = 0
        self.bad_data = 0

    def close(self) -> None:
        self.sock.close()

    def wait_readable(self, timeout_s: float) -> bool:
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        return bool(r)

    def receive(self, now_s: float, limit: int = 256) -> list[tuple[object, Peer]]:
        """Drain the socket (at most ``limit`` datagrams); decoded messages with their peer."""
        out: list[tuple[object, Peer]] = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later recv
                continue
            peer = self._peer(addr, now_s)
            msgs = peer.parser.parse_buffer(data) or []
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    if signing.is_signature_rejection(str(getattr(msg, "reason", ""))):
                        self.rejected_signature += 1
                    else:
                        self.bad_data += 1
                    continue
                peer.mavlink1 = wire.is_mavlink1(msg)
                peer.systems.add((msg.get_srcSystem(), msg.get_srcComponent()))
                out.append((msg, peer))
        return out

    def _peer(self, addr: tuple[str, int], now_s: float) -> Peer:
        peer = self.peers.get(addr)
        if peer is None:
            if len(self.peers) >= MAX_PEERS:
                oldest = min(self.peers.values(), key=lambda p: p.last_heard_s)
                del self.peers[oldest.address]
            parser = wire.new_codec()
            if self.signing is not None:
                self.signing.check_with(parser)
            peer = Peer(address=addr, parser=parser)
            self.peers[addr] = peer
        peer.last_heard_s = now_s
        return peer

    def send(self, msg: object, *, to: tuple[int, int] | None = None, extension: bytes = b"") -> None:
        """Send to the peers of system ``to[0]`` (all peers if unknown or None)."""
        targets = list(self.peers.values())
        if to is not None:
            mine = [p for p in targets if any(s[0] == to[0] for s in p.systems)]
            targets = mine or targets
        if not targets:
            return
        v2 = v1 = None
        for peer in targets:
            if peer.mavlink1 and self.signing is None and msg.get_msgId() < 256:
                if v1 is None:
                    v1 = wire.pack(self.codec, msg, mavlink1=True)
                data = v1
            else:
                if v2 is None:
                    if self.signing is not None:
                        self.signing.follow_clock()
                    v2 = wire.pack(self.codec, msg, extension=extension)
                data = v2
            try:
                self.sock.sendto(data, peer.address)
            except OSError:
                pass  # a vanished peer must not stop the vehicle
