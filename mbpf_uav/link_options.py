"""The link options of every command that talks to a vehicle, defined once.

``upload``, ``download``, ``clear`` and ``offboard`` all take ``--connect``,
our ids (``--sysid``, ``--compid``), ``--target-system``,
``--heartbeat-timeout``, ``--backend``, ``--signing-key``,
``--signing-link-id``, ``--quiet`` and ``--json`` from :func:`add_link_options`.
:func:`check_link_options` refuses, when the command line is read, a
combination no backend can honour (``--signing-key`` with ``--backend
mavsdk``: MAVSDK does not sign). :func:`open_session` connects for a mission
transfer (:mod:`mbpf_uav.mavlink.session`), :func:`open_link` opens the
pymavlink link an offboard flight streams on, and :func:`mavsdk_ids` gives the
MAVSDK backend the same ids and waits.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from mbpf_uav.argtypes import connection_string, int_in, mavlink_id, positive_float, signing_key

BACKENDS = ("pymavlink", "mavsdk")  # mbpf_uav.mavlink.session.BACKENDS (not imported: --help stays light)
CONNECT_HELP = ("udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyX[:baud|,baud],"
                " or MAVSDK's udpin://, udpout://, tcp://, tcpin://, serial://")


def add_link_options(p: argparse.ArgumentParser, *, connect_required: bool = True,
                     connect_help: str = CONNECT_HELP,
                     backend_help: str = "pymavlink (the only one that signs) or MAVSDK's mission_raw",
                     quiet_help: str = "print nothing on success but warnings (no progress bar, no summary)",
                     json_help: str = "print one JSON object on stdout") -> None:
    """Add the link and output options to ``p``; they are checked with :func:`check_link_options`."""
    g = p.add_argument_group("link")
    g.add_argument("--connect", required=connect_required, metavar="URL", type=connection_string,
                   help=connect_help)
    g.add_argument("--sysid", type=mavlink_id, default=255, metavar="N", help="our MAVLink system id")
    g.add_argument("--compid", type=mavlink_id, default=190, metavar="N", help="our MAVLink component id")
    g.add_argument("--target-system", type=mavlink_id, default=None, metavar="N",
                   help="talk to this system id (default: the first autopilot heard)")
    g.add_argument("--heartbeat-timeout", type=positive_float, default=10.0, metavar="S",
                   help="seconds to wait for the autopilot's first heartbeat")
    g.add_argument("--backend", choices=BACKENDS, default="pymavlink", help=backend_help)
    g.add_argument("--signing-key", metavar="FILE|HEX", default=None, type=signing_key,
                   help="MAVLink 2 signing key (pymavlink backend): 64 hex digits, or a file of 32 bytes"
                        " / 64 hex digits")
    g.add_argument("--signing-link-id", type=int_in(0, 255), default=0, metavar="N",
                   help="signing link id 0..255")
    o = p.add_argument_group("output")
    o.add_argument("--quiet", action="store_true", help=quiet_help)
    o.add_argument("--json", action="store_true", help=json_help)
    p.set_defaults(check_options=check_link_options)


def check_link_options(args: argparse.Namespace) -> str | None:
    """Why these link options cannot be honoured together (one line), or None.

    ``cli.main`` calls it right after parsing: the answer is an argparse-style
    error and exit 1, before anything is planned, written or sent.
    """
    if getattr(args, "signing_key", None) and args.backend == "mavsdk":
        return "--signing-key needs --backend pymavlink (MAVSDK does not sign)"
    return None


@contextmanager
def open_session(args: argparse.Namespace) -> Iterator[Any]:
    """:func:`mbpf_uav.mavlink.session.connect` with the link options of the command line."""
    from mbpf_uav.mavlink.session import connect

    with connect(args.connect, backend=args.backend, sysid=args.sysid, compid=args.compid,
                 target_system=args.target_system, heartbeat_timeout_s=args.heartbeat_timeout,
                 signing_key=args.signing_key, signing_link_id=args.signing_link_id) as session:
        yield session


def open_link(args: argparse.Namespace) -> Any:
    """A pymavlink :class:`~mbpf_uav.mavlink.link.Link` with every link option (signing included)."""
    from mbpf_uav.mavlink.link import connect
    from mbpf_uav.mavlink.signing import SigningConfig, load_key

    signing = None
    if args.signing_key:
        signing = SigningConfig(key=load_key(args.signing_key), link_id=args.signing_link_id)
    return connect(args.connect, sysid=args.sysid, compid=args.compid, target_system=args.target_system,
                   signing=signing, heartbeat_timeout_s=args.heartbeat_timeout)


def mavsdk_ids(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments that give a MAVSDK connection our ids, its target and its heartbeat wait."""
    return {"sysid": args.sysid, "compid": args.compid, "target_system": args.target_system,
            "heartbeat_timeout_s": args.heartbeat_timeout}
