"""Start and stop the real ArduCopter and PX4 SITLs (for ``mbpf-uav demo --vehicle`` and the tests).

The real autopilots are the reference for everything the product relies on:
the simulated vehicle in this package is ours and may be wrong, they are not.
They are not part of this repository. A directory holding
``arducopter-sitl/`` (``arducopter``, ``copter.parm``, ``start.sh``) and ``px4-sitl/`` (a SITL build of each
autopilot, listening on 127.0.0.1 only, with ``bin/px4`` and ``etc/``) is
named by the environment variable ``MBPF_SITL_TOOLS``. Without it,
:func:`missing_reason` says why nothing can be started.

Both are started here as their ``start.sh`` would start them (the same
binary, arguments and environment), as children of this process, each in its
own process group, which :meth:`RealSitl.stop` ends and waits for; the PIDs
are written to ``RUN_DIR/sitl.pid`` and ``RUN_DIR/px4.pid``. ArduCopter is
not started through its ``start.sh``: the SITL notes its parent process at
start-up and exits, silently, as soon as that parent is gone. Started by the
script (which exits at once), it lived only when the script had already
exited before the SITL looked, and died a second or two after start-up when
not: the more loaded the machine, the more often.

Ports:

* ArduCopter: MAVLink 2 over TCP on ``127.0.0.1:5760 + 10 * instance``
  (SERIAL0) and ``5762 + 10 * instance`` (SERIAL1).
* PX4: UDP; the ground-station link listens on ``18570 + instance`` and
  sends to ``127.0.0.1:14550``; the API/offboard link listens on
  ``14580 + instance`` and sends to ``14540 + instance``, or to ``14549``
  from instance 10 on (PX4's ``px4-rc.mavlink``: every such instance shares
  it; tell them apart by system id, ``instance + 1`` in PX4's SITL). Seen
  with instance 12: once a client talks to the link's own port, PX4 sends
  only to that client's address for the rest of its run.

Before starting, the ports of the instance are checked to be free: a SITL
already running there would otherwise answer in the new one's place.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

TOOLS_ENV = "MBPF_SITL_TOOLS"
KINDS = ("arducopter", "px4")
DEFAULT_HOME = "-35.363261,149.165230,584,0"  # start.sh's default: lat, lon, alt AMSL, heading
START_TIMEOUT_S = 30.0  # from start to a listening port that talks (measured: under 2 s)
STOP_TIMEOUT_S = 10.0
_CHILDREN: dict[int, subprocess.Popen] = {}  # the SITL processes we started, reaped by RealSitl.stop()


class SitlError(RuntimeError):
    """A real SITL could not be started (missing, its ports taken, it exited)."""


def tools_dir() -> Path | None:
    """The SITL tools directory named by ``MBPF_SITL_TOOLS``, or None."""
    value = os.environ.get(TOOLS_ENV, "").strip()
    return Path(value) if value else None


def _needed(kind: str, top: Path) -> list[Path]:
    if kind == "arducopter":
        return [top / "arducopter-sitl" / "arducopter", top / "arducopter-sitl" / "copter.parm"]
    return [top / "px4-sitl" / "bin" / "px4", top / "px4-sitl" / "etc"]


def missing_reason(kind: str) -> str | None:
    """None when the ``kind`` SITL (``arducopter`` or ``px4``) can be started, else why not."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS} (got {kind!r})")
    top = tools_dir()
    if top is None:
        return f"no real {kind} SITL: set {TOOLS_ENV} to a directory with {kind}-sitl/"
    for need in _needed(kind, top):
        if not need.exists():
            return f"no real {kind} SITL: {need} does not exist ({TOOLS_ENV}={top})"
    return None


def ports_of(kind: str, instance: int) -> dict[str, tuple[str, int]]:
    """The loopback ports instance ``instance`` of ``kind`` binds (or we bind to hear it): name -> (proto, port)."""
    if kind == "arducopter":
        return {"SERIAL0": ("tcp", 5760 + 10 * instance), "SERIAL1": ("tcp", 5762 + 10 * instance)}
    return {"ground-station link": ("udp", 18570 + instance), "API link": ("udp", 14580 + instance),
            "API link (ours)": ("udp", px4_api_port(instance))}


def px4_api_port(instance: int) -> int:
    """Where PX4 instance ``instance`` sends its API/offboard link (we listen there)."""
    return 14540 + instance if instance < 10 else 14549


def busy_port(kind: str, instance: int) -> str | None:
    """None when every port of the instance is free on 127.0.0.1, else which one is taken."""
    for name, (proto, port) in ports_of(kind, instance).items():
        kind_ = socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM
        with socket.socket(socket.AF_INET, kind_) as s:
            if proto == "tcp":
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a TIME_WAIT leftover is free
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return f"{proto} 127.0.0.1:{port} ({name} of {kind} instance {instance}) is in use"
    return None


@dataclass(frozen=True, kw_only=True)
class RealSitl:
    """One running real SITL."""

    kind: str  # "arducopter" or "px4"
    pid: int
    run_dir: Path
    connect: str  # our connection string for the ground-station link
    api_connect: str | None = None  # PX4: the offboard/API link; ArduCopter: SERIAL1
    instance: int = 0
    speedup: float = 1.0  # the vehicle's clock per wall second (PX4: real time)
    process: Any = field(default=None, compare=False, repr=False)  # our Popen of it, reaped by stop()

    @property
    def log(self) -> Path:
        return self.run_dir / ("sitl.log" if self.kind == "arducopter" else "px4.log")

    def alive(self) -> bool:
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        return True

    def stop(self) -> None:
        """Stop the SITL's process group and wait (bounded) until it is gone."""
        try:
            self._signal_until_gone()
        finally:
            _reap(self.pid)

    def _signal_until_gone(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                return
            except PermissionError:
                os.kill(self.pid, sig)
            deadline = time.monotonic() + STOP_TIMEOUT_S
            while time.monotonic() < deadline:  # bounded; polls the pid every 50 ms
                if self.process is not None and self.process.poll() is not None:
                    return
                if not self.alive():
                    return
                try:
                    os.waitpid(self.pid, os.WNOHANG)
                except ChildProcessError:
                    pass
                time.sleep(0.05)


def _reap(pid: int) -> None:
    proc = _CHILDREN.pop(pid, None)
    if proc is not None:
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=STOP_TIMEOUT_S)


def _check(kind: str, instance: int) -> Path:
    why = missing_reason(kind)
    if why:
        raise SitlError(why)
    busy = busy_port(kind, instance)
    if busy:
        raise SitlError(f"cannot start {kind} instance {instance}: {busy} (another SITL running there?)")
    top = tools_dir()
    assert top is not None  # missing_reason checked it
    return top


def _spawn(argv: list[str], run_dir: Path, log_name: str, pid_name: str, env: dict[str, str] | None = None,
           ) -> subprocess.Popen:
    """Start ``argv`` in ``run_dir`` as our child, in its own process group, output to ``log_name``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    log = open(run_dir / log_name, "wb")  # noqa: SIM115 - handed to the child, closed below
    try:
        proc = subprocess.Popen(argv, cwd=run_dir, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    finally:
        log.close()
    _CHILDREN[proc.pid] = proc  # held, so it is not collected while it runs
    (run_dir / pid_name).write_text(f"{proc.pid}\n")
    return proc


def _wait_tcp(port: int, sitl: RealSitl) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:  # bounded by the deadline
        if not sitl.alive():
            raise SitlError(f"{sitl.kind} SITL exited; see {sitl.log}")
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                # Up only once it talks: ArduCopter sends its first HEARTBEAT at once on a new
                # connection. Returning on the bare connect left clients to race the SITL's
                # re-listen after this probe (seen: "no heartbeat" or "refused" right after).
                s.settimeout(max(min(deadline - time.monotonic(), 10.0), 0.1))
                try:
                    if s.recv(1):
                        time.sleep(0.5)  # let it notice the probe closing and listen again
                        return
                except OSError:
                    pass
        time.sleep(0.1)
    sitl.stop()
    raise SitlError(f"{sitl.kind} SITL did not listen on 127.0.0.1:{port} within {START_TIMEOUT_S:g} s")


def start_arducopter(run_dir: Path, *, home: tuple[float, float, float] | None = None,
                     speedup: float = 1.0, instance: int = 0, adsb: dict[str, float] | None = None) -> RealSitl:
    """Start ArduCopter (a fresh vehicle: stored parameters and missions wiped).

    ``home`` is (lat_deg, lon_deg, alt_amsl_m); ``speedup`` runs its clock
    faster (on 2 cores, up to about 5 is comfortable). Raises
    :class:`SitlError` when it is missing, its ports are taken or it does not
    come up.

    ``adsb``: simulated ADS-B traffic, ``SIM_ADSB_*`` parameters (e.g.
    ``{"SIM_ADSB_COUNT": 3, "SIM_ADSB_RADIUS": 1500, "SIM_ADSB_ALT": 600}``;
    the altitude is above mean sea level). ArduCopter's traffic simulator is
    a MAVLink ADS-B receiver that this build wires to SERIAL1 by itself when
    ``SIM_ADSB_COUNT`` is set at boot ("SIM-ADSB connection on SERIAL1" in
    its log; SERIAL1's TCP port is then not there), and ``ADSB_TYPE 1``
    makes the autopilot keep the aircraft it hears and pass them on as
    ADSB_VEHICLE to a ground station that asks for them. Both have to hold
    from boot, so they go in a second defaults file (``RUN_DIR/adsb.parm``):
    nothing is changed on a running vehicle and nothing persists (``-w``
    wipes the rest at every start).
    """
    top = _check("arducopter", instance)
    here = top / "arducopter-sitl"
    defaults = str(here / "copter.parm")
    if adsb is not None:
        defaults += f",{_adsb_defaults(run_dir, adsb)}"
    # What start.sh runs; "-w" wipes stored parameters and missions (a fresh vehicle).
    argv = [str(here / "arducopter"), "--model", "+", "--speedup", f"{speedup:g}", "--defaults", defaults,
            "--home", f"{home[0]:.7f},{home[1]:.7f},{home[2]:g},0" if home is not None else DEFAULT_HOME,
            "-w", "-I", str(instance), "--serial0", "tcp:0", "--serial1", "tcp:2"]
    proc = _spawn(argv, run_dir, "sitl.log", "sitl.pid")
    port = 5760 + 10 * instance
    sitl = RealSitl(kind="arducopter", pid=proc.pid, run_dir=run_dir, connect=f"tcp:127.0.0.1:{port}",
                    api_connect=None if adsb is not None else f"tcp:127.0.0.1:{port + 2}", instance=instance,
                    speedup=speedup, process=proc)
    _wait_tcp(port, sitl)
    return sitl


def _adsb_defaults(run_dir: Path, adsb: dict[str, float]) -> Path:
    """A second defaults file, ``RUN_DIR/adsb.parm``: ``ADSB_TYPE 1`` and the ``SIM_ADSB_*`` values."""
    for key in adsb:
        if not key.startswith("SIM_ADSB_"):
            raise ValueError(f"adsb takes SIM_ADSB_* parameters only (got {key!r})")
    run_dir.mkdir(parents=True, exist_ok=True)
    parm = run_dir / "adsb.parm"
    parm.write_text("\n".join(["ADSB_TYPE 1", *(f"{k} {v:g}" for k, v in adsb.items())]) + "\n")
    return parm


def _px4_command_links(tools: Path, into: Path) -> Path:
    """A bin directory whose ``px4-*`` commands run the real ``px4`` binary.

    PX4's start-up scripts call its modules as ``px4-param``, ``px4-commander``
    and so on: links to the one ``px4`` binary, which acts as a client of the
    running daemon when started under such a name. A copy of the SITL that has
    lost its symbolic links (a copy through a file system or archive that
    flattens them) holds those names as small text files naming ``px4``, and
    the start-up fails with "Permission denied". This directory restores them
    as real links, so the SITL runs from a read-only copy too.
    """
    src = tools / "px4-sitl" / "bin"
    into.mkdir(parents=True, exist_ok=True)
    binary = src / "px4"
    for entry in src.iterdir():
        link = into / entry.name
        if link.is_symlink() or link.exists():
            continue
        if entry.name.startswith("px4-") and not entry.name.endswith(".sh") and entry.stat().st_size < 64:
            link.symlink_to(binary)  # a flattened command link
        else:
            link.symlink_to(entry.resolve())
    return into


def start_px4(run_dir: Path, *, home: tuple[float, float, float] | None = None,
              instance: int = 0, speedup: float = 1.0) -> RealSitl:
    """Start PX4 with its built-in SIH quadrotor. A new ``run_dir`` is a fresh vehicle;
    PX4 keeps parameters and the stored mission in it between starts.

    ``speedup`` runs PX4's clock (its SIH simulation, controllers and every
    timer, the mission protocol's included) that many times faster than the
    wall clock (``PX4_SIM_SPEED_FACTOR``; the log says "Simulation with 3.0x
    speedup"; measured 2.95x at 3 on 2 cores).

    Runs what the SITL's ``start.sh`` runs (the same environment and
    arguments), with the command links of :func:`_px4_command_links` first on
    ``PATH``. Raises :class:`SitlError` when it is missing or its ports are taken.
    """
    tools = _check("px4", instance)
    run_dir.mkdir(parents=True, exist_ok=True)
    bin_dir = _px4_command_links(tools, run_dir / "bin")
    env = dict(os.environ, PX4_SYS_AUTOSTART="10040", PX4_SIMULATOR="sihsim", PX4_SIM_MODEL="sihsim_quadx",
               PATH=f"{bin_dir}:{os.environ.get('PATH', '')}")
    env["PX4_SIM_SPEED_FACTOR"] = f"{speedup:g}"
    if home is not None:
        env.update(PX4_HOME_LAT=f"{home[0]:.7f}", PX4_HOME_LON=f"{home[1]:.7f}", PX4_HOME_ALT=f"{home[2]:g}")
    proc = _spawn([str(tools / "px4-sitl" / "bin" / "px4"), "-i", str(instance), "-d", str(tools / "px4-sitl" / "etc"),
                   "-w", str(run_dir)], run_dir, "px4.log", "px4.pid", env)
    return RealSitl(kind="px4", pid=proc.pid, run_dir=run_dir, connect="udpin:127.0.0.1:14550",
                    api_connect=f"udpin:127.0.0.1:{px4_api_port(instance)}", instance=instance, speedup=speedup,
                    process=proc)
