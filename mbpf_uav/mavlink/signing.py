"""MAVLink 2 signing: the secret key, the link id and a timestamp that never goes back.

A signed MAVLink 2 frame carries a 48-bit timestamp in 10 us units since
2015-01-01; a receiver drops any frame whose timestamp is not newer than the
last one it saw from that (link id, system, component), and refuses a stream
it has never seen whose timestamp is more than 60 s behind its own. So our
timestamp follows the clock while a link is open (``link.py``), never goes
back, and grows by one per frame. The wall clock can step back (NTP, a board
without RTC), so the last timestamp used with a key is stored in a small state
file and every run starts strictly after it.

This module only reads keys and keeps timestamps; ``link.py`` installs them
into pymavlink. MAVSDK does not sign, so only the pymavlink backend uses this.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import string
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mbpf_uav.errors import ConnectError

KEY_BYTES = 32
_EPOCH_2015_S = 1420070400  # 2015-01-01T00:00:00Z
TICKS_PER_S = 100_000  # MAVLink signing timestamp unit: 10 us
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # a receiver refuses a new stream older than this
_SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED in a MAVLink 2 header's incompat_flags
_MAVLINK2_MAGIC = 0xFD
_SIGNATURE_BLOCK_BYTES = 13  # link id (1), timestamp (6), signature (6)


@dataclass(frozen=True, kw_only=True)
class SigningConfig:
    """What the link needs to sign: the key, a link id, where the timestamp lives."""

    key: bytes  # 32 bytes
    link_id: int = 0  # 0..255, one per physical link
    state_dir: Path | None = None  # None: $MBPF_UAV_STATE_DIR or ~/.local/state/mbpf-uav
    utc_clock_s: Callable[[], float] = field(default=time.time, compare=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ConnectError(f"signing key must be {KEY_BYTES} bytes (got {len(self.key)})")
        if not 0 <= self.link_id <= 255:
            raise ConnectError(f"signing link id must be 0..255 (got {self.link_id})")

    @property
    def fingerprint(self) -> str:
        """A short, non-secret name for the key (used for the state file)."""
        return hashlib.sha256(b"mbpf-uav-signing:" + self.key).hexdigest()[:16]


def load_key(spec: str) -> bytes:
    """Read a signing key given as 64 hex digits or a file.

    The file holds either 32 raw bytes or 64 hex digits (whitespace ignored).
    """
    text = spec.strip()
    if len(text) == 2 * KEY_BYTES and all(c in string.hexdigits for c in text):
        return bytes.fromhex(text)
    path = Path(spec).expanduser()
    if not path.is_file():
        raise ConnectError(
            f"--signing-key {spec!r}: neither {2 * KEY_BYTES} hex digits nor a readable file"
        )
    data = path.read_bytes()
    if len(data) == KEY_BYTES:
        return data
    stripped = data.decode("ascii", errors="replace").strip()
    if len(stripped) == 2 * KEY_BYTES and all(c in string.hexdigits for c in stripped):
        return bytes.fromhex(stripped)
    raise ConnectError(
        f"{path}: a signing key file holds {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex digits"
        f" (got {len(data)} bytes)"
    )


def now_ticks(*, clock_s: float | None = None) -> int:
    """The signing timestamp for a wall-clock time, in 10 us units since 2015."""
    t = time.time() if clock_s is None else clock_s
    return int(max(t - _EPOCH_2015_S, 0.0) * TICKS_PER_S)


def is_signed(packet: bytes | bytearray) -> bool:
    """True when ``packet`` (one MAVLink frame's bytes) is a signed MAVLink 2 frame."""
    return len(packet) > 2 and packet[0] == _MAVLINK2_MAGIC and bool(packet[2] & _SIGNED_FLAG)


def signature_matches(key: bytes, packet: bytes | bytearray) -> bool:
    """True when the signature of a signed MAVLink 2 frame is right for ``key``.

    The signature is the first 6 bytes of SHA-256(key + the frame up to and
    including its timestamp), as the MAVLink 2 signing spec defines.
    """
    if not is_signed(packet) or len(packet) < _SIGNATURE_BLOCK_BYTES + 12:
        return False
    expected = hashlib.sha256(bytes(key) + bytes(packet[:-6])).digest()[:6]
    return hmac.compare_digest(expected, bytes(packet[-6:]))


def packet_timestamp(packet: bytes) -> int:
    """The 48-bit signing timestamp of a signed MAVLink 2 frame (10 us ticks since 2015)."""
    return int.from_bytes(bytes(packet[-12:-6]), "little")


class TimestampStore:
    """The last signing timestamp used with one key, kept in a file across runs."""

    def __init__(self, config: SigningConfig) -> None:
        base = config.state_dir
        if base is None:
            env = os.environ.get("MBPF_UAV_STATE_DIR")
            if env:
                base = Path(env)
            else:
                xdg = os.environ.get("XDG_STATE_HOME")
                base = (Path(xdg) if xdg else Path.home() / ".local" / "state") / "mbpf-uav"
        self.path = Path(base) / f"signing-timestamp-{config.fingerprint}"

    def last(self) -> int:
        """The stored timestamp, or 0 when none (or unreadable)."""
        try:
            return int(self.path.read_text().strip() or 0)
        except (OSError, ValueError):
            return 0

    def start(self, *, clock_s: float | None = None) -> int:
        """A timestamp strictly after both the clock and anything used before; stored."""
        ticks = max(now_ticks(clock_s=clock_s), self.last() + 1)
        self.save(ticks)
        return ticks

    def save(self, ticks: int) -> None:
        """Store ``ticks`` unless a later one is stored already (atomic replace)."""
        if ticks <= self.last():
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(f".tmp{os.getpid()}")
            tmp.write_text(f"{ticks}\n")
            os.replace(tmp, self.path)
        except OSError as exc:
            raise ConnectError(f"cannot store the signing timestamp in {self.path}: {exc}") from exc
