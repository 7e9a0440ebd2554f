"""What an interrupted ``mbpf-uav upload --json`` says the vehicle's mission holds, as an item count.

Shared by the simulated vehicle's and the real autopilots' Ctrl-C tests: they compare it with what a
download shows.
"""

from __future__ import annotations

import re
import signal


def mission_items_claimed(code: int, payload: dict, before: int, autopilot: str) -> int:
    """The number of mission items (home included on ArduPilot) the output says the vehicle holds.

    ``before``: what a download showed before the upload (the claim when nothing was sent).
    """
    transfers = payload.get("transfers") or []
    finished = code == 0 or (code == -signal.SIGINT and payload["ok"])  # -2: the signal came at exit
    assert finished or code == 130, (code, payload)
    if finished or (transfers and transfers[0]["verified"]):
        return transfers[0]["count"]
    if not transfers:  # interrupted before the mission went out: nothing changed
        return before
    note = transfers[0]["note"]
    said = [0] if "holds no mission items" in note else [
        int(x) for x in re.findall(r"(\d+)\s+(?:\w+\s+)?items", note)]
    assert said, note
    return said[0] + (1 if autopilot == "ardupilot" and "plus its home" in note else 0)  # seq 0, not counted
