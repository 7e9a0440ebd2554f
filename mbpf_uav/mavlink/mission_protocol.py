"""The MAVLink mission protocol, ground-station side: upload, download, clear.

Upload: send ``MISSION_COUNT``; answer every ``MISSION_REQUEST_INT`` *and*
``MISSION_REQUEST`` (ArduPilot asks with the latter) with ``MISSION_ITEM_INT``
for exactly the seq asked; the vehicle ends with ``MISSION_ACK``. Vehicles
re-request a lost item only after their own timer (ArduPilot 1 s, PX4 250 ms),
so after answering item k we wait a short, RTT-adapted time for the request of
k+1 and, if it does not come, send items k, k+1, k+2 ourselves: either k or the
request for k+1 was lost, and both ArduPilot and PX4 accept the item they are
waiting for even unrequested (and ignore or INVALID_SEQUENCE the others), so
a lost request or item costs ~0.1 s instead of a vehicle re-request timer. ``MISSION_COUNT`` is resent until the first
request arrives; ArduPilot's mid-transfer ``INVALID_SEQUENCE`` is ignored, as
ArduPilot recovers from it; ``DENIED`` before the first request means another
ground station holds the transfer: back off and retry a few times.

Download: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` -> request each seq
with ``MISSION_REQUEST_INT`` (resent on a short timer) -> our final
``MISSION_ACK``. Clear: ``MISSION_CLEAR_ALL`` -> ``MISSION_ACK``, resent until
answered.

Every wait has a timeout and every retry a bound. Ctrl-C sends
``MISSION_ACK(OPERATION_CANCELLED)`` and raises :class:`MissionCancelled`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import MissionBuildError, MissionCancelled, MissionRejected, MissionTimeout
from mbpf_uav.items import Cmd, MissionItemInt, MissionType
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.dialect import enum_name, mavlink
from mbpf_uav.mavlink.link import Link
from mbpf_uav.mavlink.statustext import StatusTexts, vehicle_said

Progress = Callable[[int, int], None]  # (items done, total)

MAV_MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR = mavlink.MAV_MISSION_ERROR
MAV_MISSION_NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED = mavlink.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}


def result_name(code: int) -> str:
    """The dialect's name of a MAV_MISSION_RESULT, e.g. ``MAV_MISSION_NO_SPACE``."""
    return enum_name("MAV_MISSION_RESULT", code)


def command_name(command: int) -> str:
    try:
        return Cmd(command).name
    except ValueError:
        return f"command {command}"


@dataclass(frozen=True, kw_only=True)
class TransferTuning:
    """Timers and retry bounds of one transfer (defaults tuned on the simulator)."""

    count_resend_s: float = 0.3  # resend MISSION_COUNT / REQUEST_LIST / CLEAR_ALL when unanswered
    item_resend_s: float = 0.1  # floor of the proactive item resend / download re-request
    resend_window: int = 3  # on a resend, send this many items from the awaited one on
    resend_window_max: int = 8  # the window grows by one per unanswered resend, up to this
    rtt_factor: float = 3.0  # resend after max(item_resend_s, rtt_factor * smoothed RTT)
    item_resend_max_s: float = 1.0  # ceiling of the adaptive resend timer
    max_retries: int = 60  # resends of one message (count, item, request) before giving up
    ack_retries: int = 10  # resends of the last item while waiting for the final ACK (then verify)
    stall_timeout_s: float = 8.0  # no progress for this long: the vehicle stopped answering
    # DENIED/ERROR before the transfer starts: another transfer holds the vehicle. Retry
    # for this long: past ArduPilot's 8 s upload timeout (the longest a vehicle stays busy
    # after an interrupted upload) and PX4's 5 s.
    busy_wait_s: float = 12.0
    busy_backoff_s: float = 1.0  # wait before retrying after DENIED
    download_window: int = 8  # requests in flight on ArduPilot downloads (PX4: 1)
    reject_grace_s: float = 0.6  # a refusal stands if no request follows within this


@dataclass(frozen=True, kw_only=True)
class UploadReport:
    """What one upload took."""

    mission_type: int
    count: int
    elapsed_s: float
    items_sent: int  # including resends
    proactive_resends: int  # items resent before the vehicle asked again
    count_sends: int
    ack_received: bool  # False: the final ACK never came (verify by download)
    statustexts: tuple[str, ...] = field(default=())


def _msg_mission_type(msg: Any) -> int:
    return int(getattr(msg, "mission_type", 0) or 0)


def check_items(items: Sequence[MissionItemInt], mission_type: int) -> None:
    """Seqs 0..n-1 and one mission type, or MissionBuildError (exit 1): checked before anything is sent."""
    for i, item in enumerate(items):
        if item.seq != i:
            raise MissionBuildError(f"item {i} has seq {item.seq}: seqs must run 0..n-1")
        if int(item.mission_type) != mission_type:
            raise MissionBuildError(
                f"item {i} has mission_type {int(item.mission_type)}, uploading type {mission_type}"
            )


class _Rtt:
    """Smoothed round-trip time from request -> answer pairs that were not resent."""

    def __init__(self, tuning: TransferTuning) -> None:
        self.tuning = tuning
        self.srtt_s: float | None = None

    def sample(self, rtt_s: float) -> None:
        self.srtt_s = rtt_s if self.srtt_s is None else 0.875 * self.srtt_s + 0.125 * rtt_s

    @property
    def resend_s(self) -> float:
        t = self.tuning
        guess = t.item_resend_s if self.srtt_s is None else t.rtt_factor * self.srtt_s
        return min(max(t.item_resend_s, guess), t.item_resend_max_s)

    @property
    def refusal_grace_s(self) -> float:
        """How long a refusal waits for a later answer that would show it was stale."""
        return max(self.tuning.reject_grace_s, 2.0 * self.resend_s)


def _cancel(link: Link, mission_type: int, what: str) -> MissionCancelled:
    for _ in range(2):  # the ACK may be lost; a duplicate is harmless
        try:
            send.mission_ack(link, result=MAV_MISSION_OPERATION_CANCELLED, mission_type=mission_type)
        except Exception:  # noqa: BLE001  (the link may be gone; cancelling anyway)
            break
    return MissionCancelled(f"{TYPE_NAMES.get(mission_type, mission_type)} {what} cancelled (Ctrl-C)")


def upload(
    link: Link,
    items: Sequence[MissionItemInt],
    mission_type: int | None = None,
    *,
    progress: Progress | None = None,
    tuning: TransferTuning = TransferTuning(),
) -> UploadReport:
    """Upload ``items`` (seq 0..n-1, one mission_type) and wait for the vehicle's ACK.

    Raises
    ------
    MissionRejected
        The vehicle answered a non-zero MAV_MISSION_RESULT (names it and the item).
    MissionTimeout
        The vehicle stopped answering (bounded resends exhausted).
    MissionCancelled
        Ctrl-C; the vehicle was told OPERATION_CANCELLED.
    """
    mtype = int(items[0].mission_type if mission_type is None and items else mission_type or 0)
    check_items(items, mtype)
    try:
        return _Upload(link, tuple(items), mtype, progress, tuning).run()
    except KeyboardInterrupt:
        raise _cancel(link, mtype, "upload") from None


class _Upload:
    def __init__(
        self,
        link: Link,
        items: tuple[MissionItemInt, ...],
        mtype: int,
        progress: Progress | None,
        tuning: TransferTuning,
    ) -> None:
        self.link, self.items, self.mtype, self.progress, self.t = link, items, mtype, progress, tuning
        self.n = len(items)
        self.rtt = _Rtt(tuning)
        self.highest = -1  # highest seq requested so far
        self.sent_at: dict[int, float] = {}  # first send time of items never resent
        self.resent: set[int] = set()
        self.items_sent = 0
        self.sent_last = False  # item n-1 went out at least once
        self.proactive = 0
        self.count_sends = 0
        self.texts: list[str] = []
        self._statustext = StatusTexts()
        self.name = TYPE_NAMES.get(mtype, str(mtype))

    def _send_count(self) -> None:
        send.mission_count(self.link, count=self.n, mission_type=self.mtype)
        self.count_sends += 1

    def _send_item(self, seq: int) -> None:
        send.mission_item_int(self.link, self.items[seq], mission_type=self.mtype)
        self.items_sent += 1
        if seq == self.n - 1:
            self.sent_last = True

    def _where(self) -> str:
        if self.highest < 0:
            return "before the first item"
        seq = self.highest
        return f"at item {seq} ({command_name(int(self.items[seq].command))})"

    def _report(self, start: float, *, acked: bool) -> UploadReport:
        if self.progress is not None:
            self.progress(self.n, self.n)
        return UploadReport(
            mission_type=self.mtype,
            count=self.n,
            elapsed_s=time.monotonic() - start,
            items_sent=self.items_sent,
            proactive_resends=self.proactive,
            count_sends=self.count_sends,
            ack_received=acked,
            statustexts=tuple(self.texts),
        )

    def run(self) -> UploadReport:
        t = self.t
        start = time.monotonic()
        busy_until = start + t.busy_wait_s
        self._send_count()
        retries = 0  # resends of the current message (count, or item `highest`)
        last_progress = start
        next_resend = start + t.count_resend_s
        # A refusal that may not end the transfer (PX4 answers ERROR to a duplicated
        # MISSION_COUNT and goes on): fail only if no request follows within the grace.
        pending: tuple[int, float, str, int | None] | None = None
        while True:
            now = time.monotonic()
            if pending is not None and now >= pending[1]:
                raise MissionRejected(
                    f"vehicle answered {result_name(pending[0])} {pending[2]}" + self._texts(),
                    result=pending[0], mission_type=self.mtype, seq=pending[3],
                )
            if now - last_progress > t.stall_timeout_s:
                raise MissionTimeout(
                    f"{self.name} upload: vehicle stopped answering {self._where()}"
                    f" ({t.stall_timeout_s:g} s without progress)" + self._texts()
                )
            wake = next_resend if pending is None else min(next_resend, pending[1])
            msg = self.link.recv(max(wake - now, 0.0))
            now = time.monotonic()
            if msg is None:
                if now < next_resend:
                    continue
                retries += 1
                if self.highest < 0:
                    if retries > t.max_retries:
                        raise MissionTimeout(
                            f"{self.name} upload: vehicle never requested an item after"
                            f" {self.count_sends} MISSION_COUNT" + self._texts()
                        )
                    self._send_count()
                    next_resend = now + t.count_resend_s
                else:
                    if self.sent_last and retries > t.ack_retries and pending is None:
                        return self._report(start, acked=False)  # ACK lost: caller verifies
                    if retries > t.max_retries:
                        raise MissionTimeout(
                            f"{self.name} upload: vehicle stopped answering {self._where()}"
                            f" after {t.max_retries} resends" + self._texts()
                        )
                    # Item k or the request for k+1 was lost: we cannot tell which, so
                    # send k and the next few; the vehicle takes the one it waits for and
                    # answers the others with INVALID_SEQUENCE (ArduPilot) or nothing (PX4).
                    # The window grows while nothing comes back: the vehicle may have taken
                    # the whole last window and lost only its request for the next item.
                    ahead = min(t.resend_window + retries - 1, t.resend_window_max)
                    for seq in range(self.highest, min(self.highest + ahead, self.n)):
                        self._send_item(seq)
                        self.resent.add(seq)
                        self.proactive += 1
                    next_resend = now + self.rtt.resend_s
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                if (text := self._statustext.add(msg)) is not None:
                    self.texts.append(text)
                continue
            if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                if _msg_mission_type(msg) != self.mtype:
                    continue
                seq = int(msg.seq)
                if not 0 <= seq < self.n:
                    continue  # not ours to answer (a stale request from another transfer)
                pending = None
                last_progress = now
                if seq > self.highest:
                    prev = self.highest
                    if prev >= 0 and prev not in self.resent and prev in self.sent_at:
                        self.rtt.sample(now - self.sent_at[prev])
                    self.highest = seq
                    retries = 0
                    if self.progress is not None:
                        self.progress(seq, self.n)
                self._send_item(seq)
                if seq == self.highest:
                    self.sent_at.setdefault(seq, now)
                    next_resend = now + self.rtt.resend_s
                continue
            if kind == "MISSION_ACK" and _msg_mission_type(msg) == self.mtype:
                code = int(msg.type)
                if code == MAV_MISSION_ACCEPTED:
                    if self.n == 0 or self.highest == self.n - 1:
                        return self._report(start, acked=True)
                    continue  # a stale ACK of an earlier transfer
                if code == MAV_MISSION_INVALID_SEQUENCE:
                    continue  # ArduPilot: a duplicate item; it keeps asking for the right one
                if code == MAV_MISSION_ERROR and self.sent_last and pending is None:
                    # ArduPilot answers ERROR to an item when no upload is open: our resend of
                    # the last item after its final ACK was lost. Done or not, the read-back
                    # decides (a real refusal mid-way would have come before the last item).
                    return self._report(start, acked=False)
                if code in (MAV_MISSION_DENIED, MAV_MISSION_ERROR) and self.highest < 0:
                    if time.monotonic() >= busy_until:
                        raise MissionRejected(
                            f"vehicle answered {result_name(code)} to the {self.name} upload:"
                            " it is busy (another ground station's transfer?)" + self._texts(),
                            result=code, mission_type=self.mtype, busy=True,
                        )
                    self._sleep_draining(t.busy_backoff_s)  # another GCS holds the vehicle
                    self._send_count()
                    retries = 0
                    last_progress = time.monotonic()
                    next_resend = last_progress + t.count_resend_s
                    continue
                if pending is None:
                    grace = self.rtt.refusal_grace_s
                    pending = (code, now + grace, self._where(), self.highest if self.highest >= 0 else None)
                continue

    def _sleep_draining(self, seconds: float) -> None:
        self.texts.extend(_drain(self.link, seconds))

    def _texts(self) -> str:
        return vehicle_said(self.texts, 3)


def _to_item(msg: Any, mtype: int) -> MissionItemInt:
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":  # float lat/lon (deprecated form)
        x, y = round(float(x) * 1e7), round(float(y) * 1e7)
    return MissionItemInt(
        seq=int(msg.seq),
        frame=int(msg.frame),
        command=int(msg.command),
        current=int(msg.current),
        autocontinue=int(msg.autocontinue),
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=int(x),
        y=int(y),
        z=float(msg.z),
        mission_type=mtype,
    )


def download(
    link: Link,
    mission_type: int = MissionType.MISSION,
    *,
    progress: Progress | None = None,
    tuning: TransferTuning = TransferTuning(),
) -> list[MissionItemInt]:
    """Read everything the vehicle holds for ``mission_type`` (seq 0..n-1).

    Raises MissionTimeout, MissionRejected or MissionCancelled.
    """
    mtype = int(mission_type)
    try:
        return _download(link, mtype, progress, tuning)
    except KeyboardInterrupt:
        raise _cancel(link, mtype, "download") from None


def _download(
    link: Link, mtype: int, progress: Progress | None, t: TransferTuning
) -> list[MissionItemInt]:
    name = TYPE_NAMES.get(mtype, str(mtype))
    # DENIED / ERROR to the request list: the vehicle is taking an upload (ArduPilot
    # until its 8 s timeout, e.g. after an interrupted one; PX4 while busy): wait it out.
    answer = _ask(link, mtype, "mission_request_list", t, what=f"the {name} download", want="MISSION_COUNT",
                  busy=(MAV_MISSION_DENIED, MAV_MISSION_ERROR))
    count = int(answer.count)
    items = _fetch_items(link, mtype, count, progress, t, window=_download_window(link, t))
    for _ in range(2):  # the final ACK is ours; a lost one leaves PX4 waiting, so send two
        send.mission_ack(link, result=MAV_MISSION_ACCEPTED, mission_type=mtype)
    if progress is not None:
        progress(count, count)
    return items


def _download_window(link: Link, t: TransferTuning) -> int:
    """Requests in flight: ArduPilot answers any seq; PX4 aborts on an out-of-order request."""
    return t.download_window if profile_for(link.autopilot).download_any_order else 1


def _fetch_items(
    link: Link, mtype: int, count: int, progress: Progress | None, t: TransferTuning, *, window: int
) -> list[MissionItemInt]:
    """Request seq 0..count-1 (up to ``window`` at a time), resending on a short timer."""
    name = TYPE_NAMES.get(mtype, str(mtype))
    rtt = _Rtt(t)
    got: dict[int, MissionItemInt] = {}
    sent_at: dict[int, float] = {}
    tries: dict[int, int] = {}
    next_seq = 0  # lowest seq never requested
    last_progress = time.monotonic()

    def request(seq: int) -> None:
        tries[seq] = tries.get(seq, 0) + 1
        if tries[seq] > t.max_retries + 1:
            raise MissionTimeout(
                f"{name} download: no answer for item {seq} of {count} after {t.max_retries + 1} requests"
            )
        sent_at[seq] = time.monotonic()
        send.mission_request_int(link, seq=seq, mission_type=mtype)

    # A refusal stands only if no item follows within the grace: ArduPilot answers a late
    # duplicate of an item from the upload before with ERROR, which is not about this download.
    refused: tuple[int, float] | None = None
    while len(got) < count:
        now = time.monotonic()
        if refused is not None and now >= refused[1]:
            at = min(sent_at, default=next_seq)
            raise MissionRejected(
                f"vehicle answered {result_name(refused[0])} during the {name} download at item {at}",
                result=refused[0], mission_type=mtype, seq=at,
            )
        if now - last_progress > t.stall_timeout_s:
            raise MissionTimeout(
                f"{name} download: vehicle stopped answering at item {min(sent_at, default=0)} of {count}"
            )
        while next_seq < count and len(sent_at) < window:
            request(next_seq)
            next_seq += 1
        for seq, sent_t in sorted(sent_at.items()):
            if now - sent_t >= rtt.resend_s:
                request(seq)
        wake = min(sent_at.values()) + rtt.resend_s
        if refused is not None:
            wake = min(wake, refused[1])
        msg = link.recv(max(wake - time.monotonic(), 0.0))
        if msg is None:
            continue
        kind = msg.get_type()
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and _msg_mission_type(msg) == mtype:
            seq = int(msg.seq)
            if seq in sent_at:
                if tries.get(seq) == 1:
                    rtt.sample(time.monotonic() - sent_at[seq])
                del sent_at[seq]
                got[seq] = _to_item(msg, mtype)
                last_progress = time.monotonic()
                refused = None
                if progress is not None:
                    progress(len(got), count)
        elif kind == "MISSION_ACK" and _msg_mission_type(msg) == mtype:
            code = int(msg.type)
            if code not in (MAV_MISSION_ACCEPTED, MAV_MISSION_INVALID_SEQUENCE) and refused is None:
                refused = (code, time.monotonic() + rtt.refusal_grace_s)
    return [got[i] for i in range(count)]


def clear(
    link: Link, mission_type: int = MissionType.MISSION, *, tuning: TransferTuning = TransferTuning()
) -> None:
    """Clear ``mission_type`` on the vehicle (MISSION_CLEAR_ALL, resent until acknowledged), then
    ask the vehicle how many items it holds, so a clear is never reported done on a stale ACK.

    An ACCEPTED of the same mission type can arrive late from the transfer before (PX4 answers
    a resent last item with its final ACK again): taken as the clear's answer, the vehicle would
    be said to be empty while it still holds the list (seen on the real PX4). So the clear counts
    only when a MISSION_REQUEST_LIST then answers no items (ArduPilot's mission: its home at seq
    0 alone); otherwise it is sent again, ``_CLEAR_ATTEMPTS`` times in all.
    """
    mtype = int(mission_type)
    name = TYPE_NAMES.get(mtype, str(mtype))
    keeps = 1 if profile_for(link.autopilot).home_at_seq0 and mtype == MissionType.MISSION else 0  # its home
    held = None
    try:
        for _ in range(_CLEAR_ATTEMPTS):
            _ask(link, mtype, "mission_clear_all", tuning, what=f"clearing the {name}", want="MISSION_ACK",
                 busy=())
            count = _ask(link, mtype, "mission_request_list", tuning, what=f"counting the {name} after the clear",
                         want="MISSION_COUNT", busy=(MAV_MISSION_DENIED, MAV_MISSION_ERROR))
            held = int(count.count)
            if held > 0:  # end the download we opened; we only wanted the count
                send.mission_ack(link, result=MAV_MISSION_ACCEPTED, mission_type=mtype)
            if held <= keeps:
                return
    except KeyboardInterrupt:
        raise MissionCancelled(f"{name} clear cancelled (Ctrl-C)") from None
    raise MissionRejected(f"the vehicle acknowledged clearing the {name} {_CLEAR_ATTEMPTS} times but still "
                          f"holds {held} items", mission_type=mtype)


_CLEAR_ATTEMPTS = 3  # MISSION_CLEAR_ALL sent (each resent until acknowledged) until a count shows it took


# MISSION_ACK codes that only ever end an upload (a count, an item): never the answer to a
# MISSION_REQUEST_LIST or a MISSION_CLEAR_ALL. Met while asking, they are stale: the end
# of a transfer we did not start in this exchange (ArduPilot's 8 s upload timeout sends
# OPERATION_CANCELLED after we gave up; NO_SPACE answers a MISSION_COUNT).
_UPLOAD_ONLY_RESULTS = frozenset({
    MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_UNSUPPORTED_FRAME, MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_INVALID,
    mavlink.MAV_MISSION_INVALID_PARAM1, mavlink.MAV_MISSION_INVALID_PARAM2, mavlink.MAV_MISSION_INVALID_PARAM3,
    mavlink.MAV_MISSION_INVALID_PARAM4, mavlink.MAV_MISSION_INVALID_PARAM5_X, mavlink.MAV_MISSION_INVALID_PARAM6_Y,
    mavlink.MAV_MISSION_INVALID_PARAM7, MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_OPERATION_CANCELLED,
})


def _ask(link: Link, mtype: int, request: str, t: TransferTuning, *, what: str, want: str,
         busy: tuple[int, ...]) -> Any:
    """Send ``request`` (MISSION_REQUEST_LIST or MISSION_CLEAR_ALL) until the vehicle answers it.

    ``want`` is ``MISSION_COUNT`` (a download's first answer) or ``MISSION_ACK``
    (ACCEPTED is the answer). The request is resent every ``count_resend_s``.
    An ACK whose code only ever ends an upload (``_UPLOAD_ONLY_RESULTS``, except
    ACCEPTED when it is the answer we want) is stale and ignored. A refusal
    whose code is in ``busy`` is retried after a back-off for up to
    ``busy_wait_s``. Any other refusal stands only when it answers two of our
    requests (it arrives again after a resend): a single stale one, even
    duplicated on the way, is not the answer.
    """
    busy_until = time.monotonic() + t.busy_wait_s
    refused_by: set[int] = set()  # codes refused in answer to an earlier send
    for _ in range(t.max_retries + 1):
        getattr(send, request)(link, mission_type=mtype)
        refused_now: set[int] = set()
        deadline = time.monotonic() + t.count_resend_s
        while (remaining := deadline - time.monotonic()) > 0:
            msg = link.recv(remaining)
            if msg is None or _msg_mission_type(msg) != mtype:
                continue
            kind = msg.get_type()
            if kind == want == "MISSION_COUNT":
                return msg
            if kind != "MISSION_ACK":
                continue
            code = int(msg.type)
            if want == "MISSION_ACK" and code == MAV_MISSION_ACCEPTED:
                return msg
            if code in _UPLOAD_ONLY_RESULTS:
                continue  # stale: the end of an earlier upload, not an answer to this request
            if code in busy and time.monotonic() < busy_until:
                _drain(link, t.busy_backoff_s)
                break  # ask again
            if code in busy or code in refused_by:
                hint = " (still busy after waiting; another ground station's transfer?)" if code in busy else ""
                raise MissionRejected(f"vehicle answered {result_name(code)} to {what}{hint}",
                                      result=code, mission_type=mtype, busy=code in busy)
            refused_now.add(code)
            break  # ask again at once: a refusal stands only if the fresh request gets it too
        refused_by |= refused_now
    raise MissionTimeout(f"{what}: no {want} after {t.max_retries + 1} {request.upper()}")


def _drain(link: Link, seconds: float) -> list[str]:
    """Wait ``seconds`` reading (and dropping) what arrives; return any STATUSTEXT said meanwhile."""
    texts, reader = [], StatusTexts()
    deadline = time.monotonic() + seconds
    while (remaining := deadline - time.monotonic()) > 0:
        msg = link.recv(remaining)
        if msg is not None and msg.get_type() == "STATUSTEXT" and (text := reader.add(msg)) is not None:
            texts.append(text)
    return texts


# ---- what the vehicle holds after a failed upload ------------------------------------


def _body(items: Sequence[MissionItemInt], autopilot: str, mtype: int) -> Sequence[MissionItemInt]:
    """The items that are the operator's: ArduPilot's mission seq 0 is its own home."""
    return profile_for(autopilot).body(items, mtype)


def _same_items(a: Sequence[MissionItemInt], b: Sequence[MissionItemInt], autopilot: str) -> int:
    """How many leading items of ``a`` and ``b`` are the same item (by read-back rules)."""
    from mbpf_uav.mavlink.verify import compare_item

    n = 0
    for x, y in zip(a, b):
        if compare_item(x, y, autopilot):
            break
        n += 1
    return n


def _span(first: int, last: int) -> str:
    return f"item {first}" if first == last else f"items {first}-{last}"


def holdings_report(
    sent: Sequence[MissionItemInt],
    held: Sequence[MissionItemInt],
    autopilot: str,
    mission_type: int = MissionType.MISSION,
    *,
    before: Sequence[MissionItemInt] | None = None,
) -> str:
    """One sentence saying what a download (``held``) shows, after a failed upload of ``sent``.

    Only what the download shows: how many items the vehicle holds, which of
    them are the new list's and which its previous list's (``before``, the
    download taken before the upload, when there is one), and what is missing.
    ArduPilot's mission seq 0 is its home, never the operator's: it is not
    counted and not compared. Items are numbered by their seq on the vehicle.
    """
    mtype = int(mission_type)
    name = TYPE_NAMES.get(mtype, str(mtype))
    new, got = _body(sent, autopilot, mtype), _body(held, autopilot, mtype)
    old = None if before is None else _body(before, autopilot, mtype)
    first_seq = 1 if len(got) != len(held) else 0  # ArduPilot: seq 0 is home
    home = " (plus its home at seq 0)" if first_seq else ""
    n_new, n_got = len(new), len(got)
    if n_got == 0:
        return f"a download shows the vehicle holds no {name} items{home}: it has no {name} now"
    if n_got == n_new and _same_items(new, got, autopilot) == n_new:
        return f"a download shows the vehicle holds the new {name} complete ({n_new} items{home})"
    if old is not None and len(old) == n_got and _same_items(old, got, autopilot) == n_got:
        return (f"a download shows the vehicle still holds its previous {name} ({n_got} items{home})"
                " unchanged")
    k = _same_items(new, got, autopilot)
    head = f"a download shows the vehicle holds {n_got} {name} items{home}"
    if k == n_got:  # every item present is the new list's, in order
        return (f"{head}: all {n_got} are the first {n_got} of the new {name} and the other"
                f" {n_new - n_got} of its {n_new} are missing: upload again or clear before flying")
    parts = []
    if k:
        parts.append(f"{_span(first_seq, first_seq + k - 1)} are the first {k} of the new {name}")
    rest = got[k:]
    rest_old = 0 if old is None else _same_items(old[k:], rest, autopilot)
    lo = first_seq + k
    if rest_old:
        of_old = f"of the previous {name}'s {len(old or ())}"
        parts.append(f"{_span(lo, lo + rest_old - 1)} are the same items {of_old}, left in place")
    if rest_old < len(rest):
        neither = f"neither the new {name}'s nor the previous one's" if old is not None else \
            f"not the new {name}'s"
        parts.append(f"{_span(lo + rest_old, first_seq + n_got - 1)} are {neither}")
    return f"{head}: " + "; ".join(parts) + ": upload again or clear before flying"
