"""``FaultProxy``: a lossy UDP link to put between a ground station and a vehicle.

The GCS talks to ``127.0.0.1:proxy.port``; for each GCS address the proxy
opens its own upstream socket to the vehicle (like a NAT), so the vehicle
sees one peer per GCS. Each datagram (one MAVLink packet or more) is, in
this order: dropped while a :meth:`cut` lasts; dropped with probability
``loss``; held back so that the next datagram of the same direction
overtakes it (``reorder``); sent after ``delay_s``; and sent twice
(``duplicate``). "up" is GCS -> vehicle, "down" vehicle -> GCS;
``direction`` chooses where the random faults apply (a cut always drops
both ways). All times are wall time.

The random faults of a datagram are drawn from its own ``random.Random``,
seeded by ``seed``, its direction, its content (each frame without the
MAVLink sequence byte, checksum and signature, which change on every send)
and how many times that content went that way before. So the n-th
MISSION_ACK(ACCEPTED) of a run meets the same fate whatever telemetry
passed before it and however a loaded machine interleaved the two: a test
that passes with a seed passes with it every time. (One stream shared by
every datagram made the mission traffic's fate depend on how many
heartbeats slipped in between, which depends on scheduling.)
"""

from __future__ import annotations

import hashlib
import heapq
import itertools
import random
import select
import socket
import threading
import time

UP, DOWN, BOTH = "up", "down", "both"
REORDER_HOLD_MAX_S = 0.2  # a held datagram goes out after this even if nothing overtakes it
MAX_CLIENTS = 16


class FaultProxy:
    """Seeded loss, duplication, reordering, delay and link cuts on UDP."""

    def __init__(
        self,
        target_port: int,
        loss: float = 0.0,
        duplicate: float = 0.0,
        reorder: float = 0.0,
        delay_s: float = 0.0,
        seed: int = 1,
        direction: str = BOTH,
        *,
        target_host: str = "127.0.0.1",
        listen_port: int = 0,
    ) -> None:
        for name, p in (("loss", loss), ("duplicate", duplicate), ("reorder", reorder)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be within [0, 1] (got {p})")
        if delay_s < 0:
            raise ValueError(f"delay_s must be >= 0 (got {delay_s})")
        if direction not in (UP, DOWN, BOTH):
            raise ValueError(f"direction must be 'up', 'down' or 'both' (got {direction!r})")
        self.target = (target_host, target_port)
        self.loss, self.duplicate, self.reorder, self.delay_s = loss, duplicate, reorder, delay_s
        self.direction = direction
        self._seed = seed
        self._seen: dict[tuple[str, bytes], int] = {}  # (way, content digest) -> times seen
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listen_port = listen_port
        self._sock: socket.socket | None = None
        self._upstream: dict[tuple[str, int], socket.socket] = {}  # GCS address -> socket
        self._owner: dict[socket.socket, tuple[str, int]] = {}
        self._queue: list[tuple[float, int, socket.socket, bytes, tuple[str, int]]] = []
        self._tiebreak = itertools.count()
        self._held: dict[str, tuple[float, socket.socket, bytes, tuple[str, int]] | None] = {UP: None, DOWN: None}
        self._cut_until = 0.0
        self._targeted: dict[tuple[str, int], int] = {}  # (way, msgid) -> datagrams still to drop
        self._stats = {"forwarded": 0, "dropped": 0, "duplicated": 0, "reordered": 0, "cut": 0,
                       "up": 0, "down": 0}

    # ---- lifecycle ----------------------------------------------------------
    def start(self) -> FaultProxy:
        if self._thread is not None:
            raise RuntimeError("FaultProxy already started")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", self._listen_port))
        self._sock.setblocking(False)
        self._thread = threading.Thread(target=self._run, name=f"FaultProxy:{self.port}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        for s in [self._sock, *self._upstream.values()]:
            if s is not None:
                s.close()

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        if self._sock is None:
            raise RuntimeError("start() the proxy first")
        return self._sock.getsockname()[1]

    @property
    def stats(self) -> dict[str, int]:
        with self._lock:
            return dict(self._stats)

    def cut(self, seconds: float) -> None:
        """Drop everything, both ways, for ``seconds`` wall seconds from now."""
        with self._lock:
            self._cut_until = max(self._cut_until, time.monotonic() + seconds)

    def drop_next(self, way: str, msgid: int, count: int = 1) -> None:
        """Drop the next ``count`` datagrams going ``way`` ("up"/"down") that carry message ``msgid``.

        A targeted fault, for tests of one exact loss (say the final MISSION_ACK),
        on top of the seeded random ones.
        """
        if way not in (UP, DOWN):
            raise ValueError(f"way must be 'up' or 'down' (got {way!r})")
        with self._lock:
            self._targeted[(way, msgid)] = self._targeted.get((way, msgid), 0) + count

    @property
    def is_cut(self) -> bool:
        with self._lock:
            return time.monotonic() < self._cut_until

    # ---- the loop -------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            wait = 0.01
            if self._queue:
                wait = max(0.0, min(wait, self._queue[0][0] - now))
            socks = [self._sock, *self._upstream.values()]
            try:
                readable, _, _ = select.select(socks, [], [], wait)
            except (OSError, ValueError):
                break  # sockets closed under us by stop()
            for s in readable:
                self._drain(s)
            self._flush_held(time.monotonic())
            self._send_due(time.monotonic())

    def _drain(self, s: socket.socket) -> None:
        for _ in range(256):
            try:
                data, addr = s.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            if s is self._sock:
                up = self._upstream_for(addr)
                if up is not None:
                    self._handle(UP, data, up, self.target)
            else:
                self._handle(DOWN, data, self._sock, self._owner[s])

    def _upstream_for(self, addr: tuple[str, int]) -> socket.socket | None:
        up = self._upstream.get(addr)
        if up is None:
            if len(self._upstream) >= MAX_CLIENTS:
                return None
            up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            up.bind(("127.0.0.1", 0))
            up.setblocking(False)
            self._upstream[addr] = up
            self._owner[up] = addr
        return up

    def _handle(self, way: str, data: bytes, out: socket.socket, dest: tuple[str, int]) -> None:
        now = time.monotonic()
        with self._lock:
            self._stats[way] += 1
            if now < self._cut_until:
                self._stats["dropped"] += 1
                self._stats["cut"] += 1
                return
            key = (way, _msgid(data))
            if self._targeted.get(key, 0) > 0:
                self._targeted[key] -= 1
                self._stats["dropped"] += 1
                return
            faulty = self.direction in (BOTH, way)
            rng = self._fate(way, data) if faulty and (self.loss or self.duplicate or self.reorder) else None
            if rng is not None and self.loss and rng.random() < self.loss:
                self._stats["dropped"] += 1
                return
            copies = 2 if rng is not None and self.duplicate and rng.random() < self.duplicate else 1
            if copies == 2:
                self._stats["duplicated"] += 1
            hold = rng is not None and self.reorder and rng.random() < self.reorder
        delay = self.delay_s if faulty else 0.0
        held = self._held[way]
        if hold and held is None:
            with self._lock:
                self._stats["reordered"] += 1
            self._held[way] = (now, out, data, dest)
            if copies == 2:
                self._schedule(now + delay, out, data, dest)
            return
        for _ in range(copies):
            self._schedule(now + delay, out, data, dest)
        if held is not None:  # this one overtook the held datagram: now release it
            self._held[way] = None
            self._schedule(now + delay, held[1], held[2], held[3])

    def _fate(self, way: str, data: bytes) -> random.Random:
        """The random source of this datagram: seed, direction, content, and its occurrence count."""
        digest = hashlib.blake2b(_content(data), digest_size=16).digest()
        n = self._seen.get((way, digest), 0)
        self._seen[(way, digest)] = n + 1
        return random.Random(b"%d:%s:%d:" % (self._seed, way.encode(), n) + digest)

    def _flush_held(self, now: float) -> None:
        for way, held in self._held.items():
            if held is not None and now - held[0] >= REORDER_HOLD_MAX_S:
                self._held[way] = None
                self._schedule(now + (self.delay_s if self.direction in (BOTH, way) else 0.0),
                               held[1], held[2], held[3])

    def _schedule(self, at: float, out: socket.socket, data: bytes, dest: tuple[str, int]) -> None:
        heapq.heappush(self._queue, (at, next(self._tiebreak), out, data, dest))

    def _send_due(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, out, data, dest = heapq.heappop(self._queue)
            try:
                out.sendto(data, dest)
                with self._lock:
                    self._stats["forwarded"] += 1
            except OSError:
                with self._lock:
                    self._stats["dropped"] += 1


def _content(data: bytes) -> bytes:
    """A datagram's MAVLink frames without what changes on a resend (sequence byte, CRC, signature).

    Anything that does not parse as MAVLink is taken whole.
    """
    out, i = [], 0
    while i < len(data):
        magic = data[i]
        if magic == 0xFD and i + 10 <= len(data):
            n = data[i + 1]
            end = i + 10 + n
            out.append(data[i:i + 4] + data[i + 5:end])
            i = end + 2 + (13 if data[i + 2] & 0x01 else 0)
        elif magic == 0xFE and i + 6 <= len(data):
            n = data[i + 1]
            end = i + 6 + n
            out.append(data[i:i + 2] + data[i + 3:end])
            i = end + 2
        else:
            out.append(data[i:])
            break
    return b"".join(out)


def _msgid(data: bytes) -> int:
    """Message id of the first MAVLink frame in a datagram (-1 if it is not MAVLink)."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return -1
