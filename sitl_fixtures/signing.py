"""MAVLink 2 signing for the simulated vehicle.

With a key, the vehicle signs what it sends and accepts only messages whose
signature checks (pymavlink verifies the SHA-256 signature and the
per-stream timestamp, so replays fail too). Unsigned messages, MAVLink 1
messages (which cannot be signed) and wrong signatures are dropped and
counted, as ArduPilot and PX4 do once signing is set up.
"""

from __future__ import annotations

import time

# MAVLink signing timestamps: units of 10 us since 2015-01-01T00:00:00Z.
_EPOCH_2015_S = 1420070400


def signing_timestamp_now() -> int:
    return int((time.time() - _EPOCH_2015_S) * 100_000)


def _reject_unsigned(_mav: object, _msg_id: int) -> bool:
    return False


def enable_outgoing(mav: object, key: bytes, link_id: int = 0) -> None:
    """Sign everything ``mav`` packs from now on."""
    mav.signing.secret_key = bytearray(key)  # type: ignore[attr-defined]
    mav.signing.link_id = link_id  # type: ignore[attr-defined]
    mav.signing.timestamp = signing_timestamp_now()  # type: ignore[attr-defined]
    mav.signing.sign_outgoing = True  # type: ignore[attr-defined]


def enable_checking(mav: object, key: bytes) -> None:
    """Make ``mav``'s parser refuse unsigned and wrongly signed messages."""
    mav.signing.secret_key = bytearray(key)  # type: ignore[attr-defined]
    mav.signing.timestamp = signing_timestamp_now()  # type: ignore[attr-defined]
    mav.signing.sign_outgoing = False  # type: ignore[attr-defined]
    mav.signing.allow_unsigned_callback = _reject_unsigned  # type: ignore[attr-defined]


def is_signature_rejection(reason: str) -> bool:
    """True when pymavlink dropped a message for its signature."""
    return "signature" in reason.lower()
