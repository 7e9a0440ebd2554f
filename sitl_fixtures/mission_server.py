"""Mission protocol server for mission, fence and rally, in two flavours.

Upload: MISSION_COUNT -> the vehicle requests each seq -> the GCS answers
-> MISSION_ACK. Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> the GCS
requests each seq -> the GCS sends the final ACK. Clear: MISSION_CLEAR_ALL
-> MISSION_ACK. Follows ArduPilot's MissionItemProtocol and PX4's
MavlinkMissionManager where they differ:

=====================  ==============================  ===========================
                       ArduPilot                        PX4
=====================  ==============================  ===========================
request message        MISSION_REQUEST (40)            MISSION_REQUEST (40) until a
                                                       MISSION_ITEM_INT came, then 51
seq 0 (mission)        home; written item ignored      first item
on MISSION_COUNT       truncate stored list now        keep old list until done
item out of sequence   ACK INVALID_SEQUENCE, go on     ignored (re-requested)
item, no upload        ACK ERROR                       ignored
read mid-upload        ACK DENIED                      served
clear mid-upload       ACK ERROR, upload goes on       accepted, upload dropped
read past the end      mission: COUNT + ACK ERROR      ACK INVALID_SEQUENCE
other GCS mid-upload   ACK DENIED to it, go on         ACK ERROR to it, go on
re-request / give up   1 s / 8 s, ACK CANCELLED        250 ms / 5 s, STATUSTEXT only
plan version           opaque_id 0                     opaque_id = CRC32 of the plan
clear while flying     ACK ERROR (mission running)     accepted
=====================  ==============================  ===========================

ArduPilot rows cite ``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` (MIP),
``MissionItemProtocol_Waypoints.cpp`` (MIPW) and ``GCS_Common.cpp``
(``GCS_MAVLINK::handle_mission_item``) of ArduPilot master.

All timers run on the *protocol* clock given to :meth:`tick` and
:meth:`handle` (wall time unless the vehicle was built with another
``protocol_speedup``).
"""

from __future__ import annotations

import struct
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from sitl_fixtures import item_rules as R
from sitl_fixtures.config import TIMER_EVENTS_KEPT, FlavourProfile
from sitl_fixtures.wire import is_mavlink1

Sender = Callable[..., None]  # send(msg, to=(sysid, compid) | None, extension=b"")


@dataclass
class _Upload:
    """One upload in progress."""

    mission_type: int
    count: int
    partner: tuple[int, int]
    next_seq: int = 0
    buffer: list = field(default_factory=list)  # PX4: the new plan until it is complete
    last_request_t: float = 0.0
    last_receive_t: float = 0.0


class MissionServer:
    """Holds the vehicle's mission, fence and rally lists and serves the protocol."""

    def __init__(
        self,
        *,
        profile: FlavourProfile,
        item_limit: int,
        home: tuple[float, float, float],
        codec: object,
        send: Sender,
        statustext: Callable[[str, int], None],
        mission_running: Callable[[], bool] = lambda: False,
        on_change: Callable[[int], None] = lambda mission_type: None,
    ) -> None:
        self._p = profile
        self._limit = item_limit
        self._home = home
        self._mav = codec
        self._send = send
        self._text = statustext
        self._mission_running = mission_running
        self._on_change = on_change
        self._stores: dict[int, list[dict]] = {R.MISSION: [], R.FENCE: [], R.RALLY: []}
        if profile.home_at_seq0:
            self._stores[R.MISSION] = [R.home_item(home)]
        self._opaque: dict[int, int] = {R.MISSION: 0, R.FENCE: 0, R.RALLY: 0}
        self._upload: _Upload | None = None
        self._request_int = profile.request_int  # PX4's _int_mode: follows the items received
        self.ignored_items = 0  # items that arrived with no matching transfer
        # timer-driven events as (name, protocol time it fired, protocol time it counts from)
        self.timer_events: deque[tuple[str, float, float]] = deque(maxlen=TIMER_EVENTS_KEPT)

    # ---- what the vehicle holds --------------------------------------------------
    def items(self, mission_type: int = R.MISSION) -> list[dict]:
        """The stored list exactly as a download would return it."""
        stored = [dict(it) for it in self._stores.get(mission_type, [])]
        if self._p.home_at_seq0 and mission_type == R.MISSION:
            stored[0] = R.home_item(self._home)
        for i, it in enumerate(stored):
            it["seq"] = i
            it["mission_type"] = mission_type
        if not self._p.home_at_seq0 and stored:
            stored[0]["current"] = 1  # PX4 marks item 0 current (mission, fence and rally alike)
        return stored

    def opaque_id(self, mission_type: int) -> int:
        return self._opaque.get(mission_type, 0)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # ---- protocol ------------------------------------------------------------
    def handle(self, msg: object, now: float) -> bool:
        """Serve one received message; False when it is not a mission-protocol message."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if is_mavlink1(msg) and getattr(msg, "mission_type", 0):
            # A MAVLink 1 frame has no room for the mission_type extension (the C
            # library's v1 length stops before it): fence and rally need MAVLink 2.
            msg.mission_type = 0
        if kind == "MISSION_COUNT":
            self._on_count(msg, src, now)
        elif kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            self._on_item(msg, src, now)
        elif kind == "MISSION_REQUEST_LIST":
            self._on_request_list(msg, src)
        elif kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            self._on_request(msg, src, as_int=(kind == "MISSION_REQUEST_INT"))
        elif kind == "MISSION_CLEAR_ALL":
            self._on_clear(msg, src)
        elif kind == "MISSION_ACK":
            self._on_ack(msg, src)
        else:
            return False
        return True

    def _on_ack(self, msg: object, src: tuple[int, int]) -> None:
        """A GCS ends a download with ACCEPTED (nothing is held for it). PX4 also takes a
        non-zero ACK from the upload's partner as "cancel" and goes idle at once, keeping
        the old plan (but UNSUPPORTED to a MISSION_REQUEST means "ask with _INT"; the real
        PX4 then uploads to MAVSDK at once); ArduPilot waits for its own timeout."""
        up = self._upload
        if (up is not None and self._p.name == "px4" and src == up.partner
                and getattr(msg, "type", 0) != R.ACCEPTED
                and getattr(msg, "mission_type", 0) == up.mission_type):
            if (self._p.request_follows_items and not self._request_int
                    and getattr(msg, "type", 0) == R.UNSUPPORTED):
                # A GCS that only speaks MISSION_ITEM_INT (MAVSDK) answers MISSION_REQUEST
                # with UNSUPPORTED: PX4 switches to MISSION_REQUEST_INT and asks again.
                self._request_int = True
                self._request(up, up.last_request_t)
                return
            self._upload = None

    def tick(self, now: float) -> None:
        """Re-request a lost item, or give the upload up."""
        up = self._upload
        if up is None:
            return
        if now - up.last_receive_t > self._p.transfer_timeout_s:
            self.timer_events.append(("mission_upload_timeout", now, up.last_receive_t))
            self._upload = None
            if self._p.name == "ardupilot":
                self._text("Mission upload timeout", 4)
                self._ack(up.partner, R.OPERATION_CANCELLED, up.mission_type)
            else:
                self._text("Operation timeout", 2)
            return
        if now - up.last_request_t >= self._p.item_retry_s:
            self.timer_events.append(("mission_rerequest", now, up.last_request_t))
            self._request(up, now)

    # ---- upload ----------------------------------------------------------------
    def _on_count(self, msg: object, src: tuple[int, int], now: float) -> None:
        mission_type = msg.mission_type
        if mission_type not in self._stores:
            self._ack(src, R.UNSUPPORTED, mission_type)
            return
        up = self._upload
        if up is not None:
            if src != up.partner:
                # Busy with someone else: ArduPilot DENIED, PX4 ERROR; the transfer goes on.
                self._ack(src, R.DENIED if self._p.name == "ardupilot" else R.ERROR, mission_type)
                return
            if self._p.name == "px4" and up.mission_type == mission_type and up.next_seq == 0:
                self._request(up, now)  # PX4: our first request was lost; ask again
                return
            if self._p.name == "px4":
                self._text("WPM: REJ. CMD: Busy", 2)
                self._ack(src, R.ERROR, mission_type)
                return
            self._upload = None  # ArduPilot: the same GCS starts over
        count = msg.count
        if count > self._limit:
            self._ack(src, R.NO_SPACE, mission_type)
            return
        if not self._p.atomic_upload:
            self._truncate(mission_type, count)
        if count == 0:
            self._replace(mission_type, [])
            self._ack(src, R.ACCEPTED, mission_type)
            return
        up = _Upload(mission_type=mission_type, count=count, partner=src,
                     last_receive_t=now, last_request_t=now)
        if self._p.home_at_seq0 and mission_type == R.MISSION:
            up.buffer = []
        self._upload = up
        self._request(up, now)

    def _on_item(self, msg: object, src: tuple[int, int], now: float) -> None:
        up = self._upload
        if self._p.request_follows_items:
            self._request_int = msg.get_type() == "MISSION_ITEM_INT"
        mission_type = msg.mission_type
        ardupilot = self._p.name == "ardupilot"
        if up is None or mission_type != up.mission_type:
            self.ignored_items += 1
            if ardupilot:
                # GCS_MAVLINK::handle_mission_item: `if (!prot->receiving)
                # send_mission_ack(msg, type, MAV_MISSION_ERROR)`. A late or duplicated
                # item after the final ACK (or after a cancel) gets ERROR, not silence.
                self._ack(src, R.ERROR, mission_type)
            return
        if ardupilot:
            # MIP handle_mission_item checks the seq first (`cmd.seq != request_i` ->
            # INVALID_SEQUENCE, the transfer goes on), then the sender (-> DENIED).
            if msg.seq != up.next_seq:
                self._ack(src, R.INVALID_SEQUENCE, mission_type)
                return
            if src != up.partner:
                self._ack(src, R.DENIED, mission_type)
                return
        elif src != up.partner or msg.seq != up.next_seq:
            return
        up.last_receive_t = now
        item = R.item_from_message(msg, mission_type)
        home_slot = self._p.home_at_seq0 and mission_type == R.MISSION and msg.seq == 0
        result = R.ACCEPTED if home_slot else R.check_item(item, autopilot=self._p.name)
        if result != R.ACCEPTED:
            self._upload = None  # any refusal ends the transfer
            self._ack(src, result, mission_type)
            return
        stored = R.home_item(self._home) if home_slot else R.stored_form(item, autopilot=self._p.name)
        if self._p.atomic_upload:
            up.buffer.append(stored)
        else:
            self._write(mission_type, msg.seq, stored)
        up.next_seq += 1
        if up.next_seq < up.count:
            self._request(up, now)
            return
        self._upload = None
        if self._p.atomic_upload:
            self._replace(mission_type, up.buffer)
        else:
            self._on_change(mission_type)
        self._ack(src, R.ACCEPTED, mission_type)

    def _request(self, up: _Upload, now: float) -> None:
        up.last_request_t = now
        ts, tc = up.partner
        if self._request_int:
            msg = self._mav.mission_request_int_encode(ts, tc, up.next_seq, up.mission_type)
        else:
            msg = self._mav.mission_request_encode(ts, tc, up.next_seq, up.mission_type)
        self._send(msg, to=up.partner)

    # ---- download and clear ----------------------------------------------------
    def _receiving(self, mission_type: int) -> bool:
        """ArduPilot is taking an upload of ``mission_type`` (MIP's ``receiving``)."""
        return (self._p.name == "ardupilot" and self._upload is not None
                and self._upload.mission_type == mission_type)

    def _on_request_list(self, msg: object, src: tuple[int, int]) -> None:
        mission_type = msg.mission_type
        if mission_type not in self._stores:
            self._ack(src, R.UNSUPPORTED, mission_type)
            return
        if self._receiving(mission_type):
            # MIP handle_mission_request_list: "someone is uploading a mission; reject
            # fetching of points until done or timeout" -> DENIED (to anyone, uploader too).
            self._ack(src, R.DENIED, mission_type)
            return
        count = len(self._stores[mission_type])
        out = self._mav.mission_count_encode(src[0], src[1], count, mission_type)
        self._send(out, to=src, extension=self._opaque_ext(mission_type))

    def _on_request(self, msg: object, src: tuple[int, int], *, as_int: bool) -> None:
        mission_type = msg.mission_type
        if self._receiving(mission_type):
            self._ack(src, R.DENIED, mission_type)  # MIP handle_mission_request_int: same rule
            return
        items = self.items(mission_type) if mission_type in self._stores else []
        if msg.seq >= len(items):
            if self._p.name == "ardupilot" and mission_type == R.MISSION:
                # MIPW get_item: "try to educate the GCS on the actual size of the
                # mission": MISSION_COUNT, then ACK ERROR.
                self._send(self._mav.mission_count_encode(src[0], src[1], len(items), mission_type),
                           to=src, extension=self._opaque_ext(mission_type))
                self._ack(src, R.ERROR, mission_type)
            else:
                self._ack(src, R.INVALID_SEQUENCE, mission_type)
            return
        it = items[msg.seq]
        if as_int:
            out = self._mav.mission_item_int_encode(
                src[0], src[1], it["seq"], it["frame"], it["command"], it["current"],
                it["autocontinue"], it["param1"], it["param2"], it["param3"], it["param4"],
                it["x"], it["y"], it["z"], mission_type)
        else:
            located = it["command"] in R.LOCATED and it["frame"] in R.GLOBAL_FRAMES_ALL
            x = it["x"] / 1e7 if located else float(it["x"])
            y = it["y"] / 1e7 if located else float(it["y"])
            out = self._mav.mission_item_encode(
                src[0], src[1], it["seq"], it["frame"], it["command"], it["current"],
                it["autocontinue"], it["param1"], it["param2"], it["param3"], it["param4"],
                x, y, it["z"], mission_type)
        self._send(out, to=src)

    def _on_clear(self, msg: object, src: tuple[int, int]) -> None:
        mission_type = msg.mission_type
        types = list(self._stores) if mission_type == R.MISSION_TYPE_ALL else [mission_type]
        if any(t not in self._stores for t in types):
            self._ack(src, R.UNSUPPORTED, mission_type)
            return
        if (self._p.name == "ardupilot" and R.MISSION in types and self._mission_running()):
            self._ack(src, R.ERROR, mission_type)  # AP_Mission::clear refuses while running
            return
        if any(self._receiving(t) for t in types):
            self._ack(src, R.ERROR, mission_type)  # MIP handle_mission_clear_all: `!receiving`
            return
        if self._upload is not None and self._upload.mission_type in types:
            self._upload = None
        for t in types:
            self._replace(t, [])
        self._ack(src, R.ACCEPTED, mission_type)

    # ---- storage ----------------------------------------------------------------
    def _truncate(self, mission_type: int, count: int) -> None:
        store = self._stores[mission_type]
        keep = max(count, 1) if (self._p.home_at_seq0 and mission_type == R.MISSION) else count
        if len(store) > keep:
            del store[keep:]
            self._on_change(mission_type)

    def _write(self, mission_type: int, seq: int, item: dict) -> None:
        store = self._stores[mission_type]
        if seq < len(store):
            store[seq] = item
        else:
            store.append(item)

    def _replace(self, mission_type: int, items: list[dict]) -> None:
        if self._p.home_at_seq0 and mission_type == R.MISSION:
            items = [R.home_item(self._home)] + list(items[1:]) if items else [R.home_item(self._home)]
        self._stores[mission_type] = list(items)
        if self._p.opaque_ids:
            self._opaque[mission_type] = _plan_crc(mission_type, self._stores[mission_type])
        self._on_change(mission_type)

    # ---- replies ----------------------------------------------------------------
    def _opaque_ext(self, mission_type: int) -> bytes:
        return struct.pack("<I", self._opaque[mission_type]) if self._p.opaque_ids else b""

    def _ack(self, to: tuple[int, int], result: int, mission_type: int) -> None:
        msg = self._mav.mission_ack_encode(to[0], to[1], result, mission_type)
        ext = self._opaque_ext(mission_type) if (result == R.ACCEPTED and mission_type in self._opaque) else b""
        self._send(msg, to=to, extension=ext)


def _plan_crc(mission_type: int, items: list[dict]) -> int:
    """A plan-version id like PX4's: CRC32 over the items (never 0 for a non-empty plan)."""
    crc = zlib.crc32(bytes([mission_type]))
    for it in items:
        crc = zlib.crc32(struct.pack("<HHffffiif", it["frame"], it["command"], it["param1"],
                                     it["param2"], it["param3"], it["param4"], it["x"], it["y"],
                                     it["z"]), crc)
    return crc or 1
