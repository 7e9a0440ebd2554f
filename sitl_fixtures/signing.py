"""MAVLink 2 signing for the simulated vehicle.

With a key, the vehicle signs what it sends and accepts only messages whose
signature checks. Unsigned messages, MAVLink 1 messages (which cannot be
signed), wrong signatures and replays are dropped and counted, as ArduPilot
and PX4 do once signing is set up.

Like ArduPilot (``GCS_Signing.cpp`` shares one ``signing_streams`` table and
one timestamp across all its links), the vehicle keeps *one* signing state,
:class:`VehicleSigning`, for every peer and for what it sends:

* each (link id, system, component) stream's timestamp must increase, so a
  packet replayed from another socket is refused like one from the same socket;
* a stream seen for the first time is refused when its timestamp is more than
  60 s (6,000,000 ticks) older than the vehicle's own timestamp;
* the vehicle's own timestamp follows the wall clock (10 us ticks since
  2015-01-01 UTC), never goes back, and grows by one per signed packet.

pymavlink's ``check_signature`` applies the two stream rules, but it records a
stream's timestamp *before* it checks the signature, so one forged packet with
a future timestamp would silence a real ground station. We check the
signature first (as the MAVLink C library's ``mavlink_signature_check`` does)
and only then hand the packet to pymavlink.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable

from sitl_fixtures import wire

# MAVLink signing timestamps: units of 10 us since 2015-01-01T00:00:00Z.
_EPOCH_2015_S = 1420070400
TICKS_PER_S = 100_000
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # a new stream may lag by at most 1 minute
SIGNATURE_BLOCK_BYTES = 13  # link id (1) + timestamp (6) + signature (6)


def ticks_at(clock_s: float) -> int:
    """The signing timestamp for a UTC time in seconds (10 us ticks since 2015)."""
    return int(max(clock_s - _EPOCH_2015_S, 0.0) * TICKS_PER_S)


def signing_timestamp_now() -> int:
    return ticks_at(time.time())


def signature_matches(key: bytes, msgbuf: bytes) -> bool:
    """True when the 6-byte signature at the end of ``msgbuf`` is right for ``key``."""
    if len(msgbuf) < SIGNATURE_BLOCK_BYTES + 12:
        return False
    expected = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
    return hmac.compare_digest(expected, bytes(msgbuf[-6:]))


def packet_timestamp(msgbuf: bytes) -> int:
    """The 48-bit signing timestamp of a signed MAVLink 2 packet."""
    return int.from_bytes(bytes(msgbuf[-12:-6]), "little")


def packet_link_id(msgbuf: bytes) -> int:
    return int(msgbuf[-13])


def _reject_unsigned(_mav: object, _msg_id: int) -> bool:
    return False


class VehicleSigning:
    """The one signing state of a vehicle: its key, its timestamp, every stream it heard.

    Parameters
    ----------
    key
        The 32-byte secret key.
    link_id
        The link id the vehicle signs with.
    clock_s
        UTC seconds now (default ``time.time``); tests drive it to move the
        vehicle's timestamp without waiting.
    """

    def __init__(self, key: bytes, *, link_id: int = 0,
                 clock_s: Callable[[], float] = time.time) -> None:
        self.key = bytes(key)
        self._clock_s = clock_s
        self.state = wire.mavlink.MAVLinkSigning()
        self.state.secret_key = bytearray(self.key)
        self.state.link_id = link_id
        self.state.sign_outgoing = True
        self.state.allow_unsigned_callback = _reject_unsigned
        self.state.timestamp = ticks_at(clock_s())

    @property
    def timestamp(self) -> int:
        """The timestamp the next signed packet gets (before :meth:`follow_clock`)."""
        return int(self.state.timestamp)

    @property
    def stream_timestamps(self) -> dict[tuple[int, int, int], int]:
        """The last accepted timestamp of each (link id, system, component) stream."""
        return dict(self.state.stream_timestamps)

    def follow_clock(self) -> None:
        """Move the timestamp up to the clock; never back."""
        self.state.timestamp = max(int(self.state.timestamp), ticks_at(self._clock_s()))

    def sign_with(self, codec: wire.MAVLink) -> None:
        """Make ``codec`` sign what it packs with this state (call :meth:`follow_clock` first)."""
        codec.signing = self.state

    def check_with(self, parser: wire.MAVLink) -> None:
        """Make ``parser`` accept only packets this state verifies (shared with every peer)."""
        parser.signing = self.state
        pymavlink_check = parser.check_signature

        def check(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
            if not signature_matches(self.key, msgbuf):
                return False  # forged: must not touch any stream's timestamp
            self.follow_clock()  # the 60 s rule for new streams judges against now
            return bool(pymavlink_check(msgbuf, src_system, src_component))

        parser.check_signature = check  # type: ignore[method-assign]


def enable_outgoing(mav: object, key: bytes, link_id: int = 0) -> None:
    """Sign everything ``mav`` packs from now on (a test ground station's codec)."""
    mav.signing.secret_key = bytearray(key)  # type: ignore[attr-defined]
    mav.signing.link_id = link_id  # type: ignore[attr-defined]
    mav.signing.timestamp = signing_timestamp_now()  # type: ignore[attr-defined]
    mav.signing.sign_outgoing = True  # type: ignore[attr-defined]


def is_signature_rejection(reason: str) -> bool:
    """True when pymavlink dropped a message for its signature."""
    return "signature" in reason.lower()
