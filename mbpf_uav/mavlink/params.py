"""Read one parameter from the vehicle: PARAM_REQUEST_READ -> PARAM_VALUE, bounded retries.

The value is decoded with the autopilot's profile: ArduPilot sends integer
parameters as a float of the same value, PX4 as the integer's bytes in the
float field (``mbpf_uav.autopilots``).
"""

from __future__ import annotations

import time

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import LinkError
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.link import Link

ANSWER_WAIT_S = 0.5  # wait this long for PARAM_VALUE before asking again
TRIES = 6  # PARAM_REQUEST_READ sent at most this often (3 s in all)


class ParamError(LinkError):
    """The vehicle did not tell the value of a parameter."""


def read_param(link: Link, name: str, *, tries: int = TRIES, answer_wait_s: float = ANSWER_WAIT_S) -> float:
    """The value of parameter ``name`` on the vehicle ``link`` talks to.

    Raises
    ------
    ParamError
        No PARAM_VALUE for ``name`` after ``tries`` requests.
    """
    prof = profile_for(link.autopilot)
    for _ in range(max(1, tries)):
        send.param_request_read(link, name=name)
        deadline = time.monotonic() + answer_wait_s
        while (remaining := deadline - time.monotonic()) > 0:
            msg = link.recv(remaining)
            if msg is None or msg.get_type() != "PARAM_VALUE":
                continue
            pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
            if pid.rstrip("\0") == name:
                return prof.decode_param(float(msg.param_value), int(msg.param_type))
    raise ParamError(f"the vehicle did not answer PARAM_REQUEST_READ for {name} ({tries} requests,"
                     f" {tries * answer_wait_s:g} s)")
