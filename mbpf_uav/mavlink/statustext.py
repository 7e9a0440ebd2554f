"""STATUSTEXT, reassembled: what the vehicle says, in whole sentences.

A STATUSTEXT carries at most 50 characters. MAVLink 2 names a longer text by
a non-zero ``id`` and sends it in chunks (``chunk_seq`` 0, 1, ...); the chunk
with fewer than 50 characters (the rest of its field is NUL) is the last.
PX4 does this for its longer messages ("Failsafe activated: Autopilot
disengaged, switching to Altitude mode" is two chunks); ``id`` 0 is a text
of one message, as ArduPilot sends them. PX4 gives every text its own id,
one chunk when it is short, and ends each with a tab (its events' end
mark: "Armed by external command\t"); the text is returned without it.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

CHUNK_CHARS = 50  # the size of STATUSTEXT's text field
MAX_PENDING = 8  # long texts being assembled at once; older ones (a chunk lost) are given up


class StatusTexts:
    """Feed it every STATUSTEXT (:meth:`add`); it answers each finished text once."""

    def __init__(self) -> None:
        self._pending: dict[int, dict[int, str]] = {}

    def add(self, msg: Any) -> str | None:
        """The whole text once ``msg`` finishes one, else None (a chunk of a longer one)."""
        text = str(msg.text).split("\0", 1)[0]
        ident = int(getattr(msg, "id", 0) or 0)
        if ident == 0:
            return text.rstrip()
        parts = self._pending.setdefault(ident, {})
        parts[int(getattr(msg, "chunk_seq", 0) or 0)] = text
        if len(text) >= CHUNK_CHARS:
            while len(self._pending) > MAX_PENDING:
                del self._pending[next(iter(self._pending))]
            return None
        del self._pending[ident]
        lost = sorted(parts) != list(range(len(parts)))
        return ("…" if lost else "").join(parts[k] for k in sorted(parts)).rstrip()  # a chunk lost: the gap marked


def chunks(text: str) -> list[str]:
    """``text`` cut as a sender cuts it: 50-character chunks, the last one shorter (maybe empty)."""
    return [text[k:k + CHUNK_CHARS] for k in range(0, len(text) + 1, CHUNK_CHARS)]


def vehicle_said(texts: Iterable[str], last: int = 1) -> str:
    """The vehicle's ``last`` latest texts as the end of an error message (often the reason):
    `` (vehicle said: 'a'; 'b')``, or "" when it said nothing."""
    said = list(texts)[-last:] if last > 0 else []
    return f" (vehicle said: {'; '.join(repr(t) for t in said)})" if said else ""
