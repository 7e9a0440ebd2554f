"""The exception tree of mbpf-uav.

Expected outcomes (no path found, a collision) are statuses on results; these
exceptions are for bad input and failed operations. Every message names the
file, the field or the peer, so the CLI can print it on one line.

    MbpfError
     +-- ScenarioError          a mission file is malformed            (exit 1)
     +-- FormatError            an exported/imported file is malformed (exit 1)
     +-- MissionBuildError      a path cannot become a mission         (exit 1)
     +-- MissingExtraError      an optional extra is not installed     (exit 1)
     +-- FarHomeError           the mission's home is far from the vehicle's (exit 1)
     +-- UnsafePathError        the exact safety gate refused a path   (exit 2)
     +-- LinkError              the MAVLink peer or transport failed   (exit 3)
          +-- ConnectError          no heartbeat, transport failure
          |    +-- EndpointError        bad connection string, unknown host, no such device (exit 1)
          +-- MissionTransferError  upload/download/clear failed
          |    +-- MissionRejected      the vehicle answered a MAV_MISSION_RESULT
          |    +-- MissionTimeout       the vehicle stopped answering
          |    +-- MissionCancelled     the operator pressed Ctrl-C
          +-- VerifyError           read-back differs from what was sent
          +-- CommandError          a COMMAND_LONG was refused or unanswered
          +-- OffboardError         the setpoint stream had to stop
"""

from __future__ import annotations

EXIT_INTERRUPTED = 130  # Ctrl-C, as a shell reports a process it interrupted (128 + SIGINT)


class MbpfError(Exception):
    """Base of every error this package raises on purpose.

    ``delivery`` is set on an error that ended a delivery
    (:func:`mbpf_uav.mavlink.session.deliver`): its ``DeliveryReport``, saying
    what was sent and what the vehicle now holds; None otherwise.
    """

    exit_code = 1
    delivery: object | None = None


class ScenarioError(MbpfError):
    """A mission file is malformed; the message names the file and the key."""


class FormatError(MbpfError):
    """A .plan/.waypoints/... file is malformed; names the file and line or item."""


class MissionBuildError(MbpfError):
    """A planned path cannot be turned into a mission (e.g. too many items)."""


class MissingExtraError(MbpfError):
    """An option needs an optional extra (``mavsdk``, ``plot``) that is not installed; names the pip line."""


class FarHomeError(MbpfError):
    """The mission's home is farther from the vehicle's own home than allowed; nothing was sent.

    A mission planned for another field (a wrong file, a wrong vehicle)
    would be flown there: ``upload --force`` sends it anyway.
    """


class UnsafePathError(MbpfError):
    """The exact safety gate refused a path: it is never exported or flown."""

    exit_code = 2


class LinkError(MbpfError):
    """Something went wrong talking to the vehicle."""

    exit_code = 3


class ConnectError(LinkError):
    """Bad connection string, or no heartbeat from the endpoint in time."""


class EndpointError(ConnectError):
    """A connection string names no endpoint: malformed, a host that does not resolve, no such device.

    Bad input (exit 1), found before anything is opened or sent.
    """

    exit_code = 1


class MissionTransferError(LinkError):
    """A mission upload, download or clear did not complete."""


class MissionRejected(MissionTransferError):
    """The vehicle answered a MISSION_ACK with a non-zero MAV_MISSION_RESULT.

    Callers branch on the attributes, never on the message text (like MAVSDK's
    ``MissionRawError``, which carries its result).

    Attributes
    ----------
    result : int or None
        The MAV_MISSION_RESULT value (e.g. 4 = MAV_MISSION_NO_SPACE); None when
        the backend did not say which (MAVSDK's own result names a cause that
        has no MAV_MISSION_RESULT).
    mission_type : int or None
        The MAV_MISSION_TYPE of the transfer (0 mission, 1 fence, 2 rally).
    seq : int or None
        The item the refusal came at, when known.
    busy : bool
        The vehicle refused because another transfer holds it (DENIED/ERROR
        before the first item, still so after waiting).
    """

    def __init__(
        self,
        message: str,
        *,
        result: int | None = None,
        mission_type: int | None = None,
        seq: int | None = None,
        busy: bool = False,
    ) -> None:
        super().__init__(message)
        self.result = None if result is None else int(result)
        self.mission_type = None if mission_type is None else int(mission_type)
        self.seq = None if seq is None else int(seq)
        self.busy = bool(busy)


class MissionTimeout(MissionTransferError):
    """The vehicle stopped answering during a transfer."""


class MissionCancelled(MissionTransferError):
    """The operator cancelled a transfer (Ctrl-C)."""


class VerifyError(LinkError):
    """The mission read back from the vehicle differs from what was sent."""


class CommandError(LinkError):
    """A command was refused (COMMAND_ACK result) or never acknowledged."""


class OffboardError(LinkError):
    """The offboard setpoint stream had to stop (lost link, tracking error)."""
