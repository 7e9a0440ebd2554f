"""Upload-and-verify time: mbpf-uav against MAVProxy (``wp load``) and MAVSDK mission_raw.

All three clients talk to the same simulated ArduPilot vehicle through the
same seeded ``FaultProxy`` (loss applied each way), one cell per
(items, loss). A run is: upload N items, read them all back, compare with
``verify``; it counts only if the read-back matches. Connection set-up is not
timed. No client gets a whole-transfer retry: a run is one transfer as the
tool does it.

* mbpf-uav: ``mission_protocol.upload`` then ``download``.
* MAVSDK 4.x: ``mission_raw`` upload then download, library defaults (its
  0.5 s transfer timeout, 5 retries).
* MAVProxy: driven at its console as an operator would: ``watch
  MISSION_REQUEST`` to see the vehicle take the command, ``wp load`` (typed
  again only if the vehicle never asks for an item: MAVProxy does not resend
  a lost MISSION_COUNT), then its "Got MISSION_ACK" line; ``wp save`` (typed
  again only until "Requesting N waypoints" shows the count arrived), then
  "Saved N waypoints". MAVProxy writes 6 decimals, so its run is judged by
  what the vehicle holds.

Budget: a run that takes longer counts as failed. The default
(:func:`default_budget_s`) is per cell, several times the slowest success
measured there: 60 s lossless; 60 s + 2.4 s/item up to 10 % loss (MAVProxy,
the slowest to succeed, needs 60-80 s for 100 items, 310-400 s for 500);
600 s at 30 % (MAVProxy needs 180-200 s for 100 items; for 500 only mbpf-uav
finishes, in < 40 s). ``--budget S`` sets one budget for every cell.

``--jobs J`` runs the lossy runs J at a time (each in its own process,
longest first; default 8, so the full matrix takes about 40 min instead of
about 5 h: those runs mostly wait on the vehicle's 1 s re-request timer, and
sharing the CPU made MAVProxy 5-10 % slower in a spot check); lossless runs
always go one at a time. Progress goes to stderr.

    python -m benchmarks.bench_upload [--quick] [--runs N] [--sizes 100,500] [--losses 0,0.1,0.3]
        [--clients mbpf-uav,MAVProxy,MAVSDK] [--budget S] [--jobs J]
"""

from __future__ import annotations

import argparse
import os
import queue
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from mbpf_uav.items import Cmd, Frame, MissionItemInt

LAT0, LON0 = -353632610, 1491652300


def mission(n: int) -> list[MissionItemInt]:
    """n items for ArduPilot: home, takeoff, waypoints, RTL."""
    items = [MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, x=LAT0, y=LON0, z=584.0),
             MissionItemInt(seq=1, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF,
                            x=LAT0, y=LON0, z=10.0)]
    while len(items) < n - 1:
        k = len(items)
        items.append(MissionItemInt(seq=k, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT,
                                    x=LAT0 + 41 * k, y=LON0 + 29 * k, z=10.0 + 0.25 * (k % 40), param2=1.0))
    items.append(MissionItemInt(seq=n - 1, frame=Frame.GLOBAL_RELATIVE_ALT_INT,
                                command=Cmd.NAV_RETURN_TO_LAUNCH))
    return [replace(it, seq=i, current=int(i == 0)) for i, it in enumerate(items[:n])]


@dataclass(frozen=True, kw_only=True)
class Run:
    ok: bool
    elapsed_s: float
    why: str = ""


def run_ours(port: int, items: list[MissionItemInt], budget_s: float, sim: object = None) -> Run:
    from mbpf_uav.mavlink.link import connect

    with connect(f"udpout:127.0.0.1:{port}", sysid=250, heartbeat_timeout_s=15) as link:
        return _timed_round_trip(link, items, budget_s)


def run_mavsdk(port: int, items: list[MissionItemInt], budget_s: float, sim: object = None) -> Run:
    from mbpf_uav.errors import MbpfError
    from mbpf_uav.mavlink import mavsdk_backend as mb
    from mbpf_uav.mavlink.verify import verify

    with mb.connect(f"udpout://127.0.0.1:{port}", sysid=249, heartbeat_timeout_s=15) as link:
        t0 = time.monotonic()
        stage = "upload"
        try:
            mb.upload(link, items, timeout_s=budget_s)
            stage = "download"
            held = mb.download(link, 0, timeout_s=max(budget_s - (time.monotonic() - t0), 1.0))
        except MbpfError as exc:
            # MAVSDK's own last warning names the mechanism ("mission_request_int: retries
            # exceeded" = the vehicle re-requested an item MAVSDK had already sent too often).
            warn = next((m.split(": ", 1)[1] for m in reversed(link.log) if m.startswith("WARN")), "")
            detail = f"{_why(exc)} ({warn})" if warn else _why(exc)
            return Run(ok=False, elapsed_s=time.monotonic() - t0, why=f"{stage}: {detail}")
        dt = time.monotonic() - t0
        bad = verify(items, held, link.autopilot)
        return Run(ok=not bad, elapsed_s=dt, why="mismatch" if bad else "")


def _why(exc: Exception) -> str:
    """The error class, plus the vehicle's MAV_MISSION_RESULT when the message names one."""
    code = re.search(r"MAV_MISSION_[A-Z_]+", str(exc))
    return f"{type(exc).__name__} {code.group(0)[12:]}" if code else type(exc).__name__


class _Console:
    """MAVProxy as a subprocess: write commands, wait for lines."""

    def __init__(self, port: int, workdir: Path) -> None:
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}",
               "--source-system=248", "--nowait", "--default-modules=wp", f"--state-basedir={workdir}"]
        self.proc = subprocess.Popen(cmd, cwd=workdir, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: queue.Queue[str] = queue.Queue()
        self._pumper = threading.Thread(target=self._pump, daemon=True)
        self._pumper.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, text: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float) -> str | None:
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=remaining)
            except queue.Empty:
                return None
            if pred(line):
                return line
        return None

    def close(self) -> None:
        try:
            self.send("exit")
            self.proc.wait(timeout=3)
        except (OSError, subprocess.TimeoutExpired, ValueError):
            self.proc.kill()
            self.proc.wait(timeout=3)
        self._pumper.join(timeout=2)  # ends at EOF once MAVProxy has exited
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe is not None:
                try:
                    pipe.close()
                except OSError:
                    pass


# MAVProxy console lines the operator reads (MAVProxy 1.8.x).
_ACK_LINE = re.compile(r"Got MISSION_ACK: TYPE_MISSION: (\w+)")  # mavproxy_link.py, on any MISSION_ACK
_REQUEST_LINE = re.compile(r"< MISSION_REQUEST \{")  # `watch MISSION_REQUEST`: the vehicle asks for an item
_SENT_LINE = re.compile(r"Loaded \d+ waypoints in [\d.]+s")  # mission_item_protocol.py: last item answered
_COUNT_LINE = re.compile(r"Requesting (\d+) waypoints")  # on MISSION_COUNT during `wp save`
START_S = 3.0  # nothing within this of a command: it (or the vehicle's first answer) was lost; type it again
SETTLE_S = 3.0  # after "Loaded ...", this long without an ACK or a request: the final ACK was lost
STALL_S = 10.0  # mid-upload, this long without a request: ArduPilot cancelled (8 s) and that ACK was lost


def run_mavproxy(port: int, items: list[MissionItemInt], budget_s: float, sim: object = None) -> Run:
    """MAVProxy driven as an operator at its console would.

    ``watch MISSION_REQUEST`` shows whether the vehicle took the command. MAVProxy
    never resends a lost MISSION_COUNT or MISSION_REQUEST_LIST, so a command that
    draws no answer within START_S is typed again; once the vehicle answers, the
    transfer is left to MAVProxy (typing ``wp save`` again would restart a download
    that is still making progress). The upload ends on MAVProxy's "Got MISSION_ACK"
    line; any result but ACCEPTED (or ArduPilot's recoverable INVALID_SEQUENCE) is a
    failed run, not retried, as for the other clients.
    """
    from mbpf_uav.formats.wpl import waypoints_text
    from mbpf_uav.mavlink.verify import verify

    with tempfile.TemporaryDirectory(prefix="bench-mavproxy-") as tmp:
        work = Path(tmp)
        src, back = work / "up.waypoints", work / "back.waypoints"
        src.write_text(waypoints_text(items, autopilot="ardupilot"))
        con = _Console(port, work)
        try:
            if con.wait_for(lambda s: "online system" in s or "Detected vehicle" in s, 20.0) is None:
                return Run(ok=False, elapsed_s=0.0, why="no-connect")
            con.send("watch MISSION_REQUEST")
            if con.wait_for(lambda s: "Watching" in s, 5.0) is None:
                return Run(ok=False, elapsed_s=0.0, why="no-console")
            t0 = time.monotonic()
            why = _mavproxy_upload(con, src, t0 + budget_s)
            if why:
                return Run(ok=False, elapsed_s=time.monotonic() - t0, why=why)
            why = _mavproxy_download(con, back, len(items), t0 + budget_s)
            if why:
                return Run(ok=False, elapsed_s=time.monotonic() - t0, why=why)
            dt = time.monotonic() - t0
        finally:
            con.close()
        # MAVProxy saves only 6 decimals (~0.1 m): judge it by what the vehicle holds instead.
        held = [MissionItemInt(**d) for d in sim.stored_items(mission_type=0)]  # type: ignore[attr-defined]
        bad = verify(items, held, "ardupilot")
        return Run(ok=not bad, elapsed_s=dt, why="mismatch" if bad else "")


def _mavproxy_upload(con: _Console, src: Path, deadline: float) -> str:
    """``wp load`` until the vehicle answers it; then wait for the final ACK. '' on success."""
    con.send(f"wp load {src}")
    started = sent_all = False
    last = time.monotonic()  # the command, the latest request or "Loaded"
    while (now := time.monotonic()) < deadline:
        quiet = now - last
        if not started and quiet > START_S:
            con.send(f"wp load {src}")  # MISSION_COUNT (or every request for seq 0) lost
            last = now
            continue
        if sent_all and quiet > SETTLE_S:
            return ""  # the vehicle went quiet after the last item: its ACK was lost; verify judges
        if started and quiet > STALL_S:
            return "upload-stalled"  # ArduPilot gave up after 8 s without an item; its ACK was lost
        line = con.wait_for(lambda s: bool(_ACK_LINE.search(s) or _REQUEST_LINE.search(s)
                                           or _SENT_LINE.search(s)), min(0.25, deadline - now))
        if line is None:
            continue
        if (ack := _ACK_LINE.search(line)) is not None:
            if ack.group(1) == "ACCEPTED":
                return ""
            if ack.group(1) != "INVALID_SEQUENCE":
                return f"upload-{ack.group(1).lower()}"
            continue
        last = time.monotonic()
        if _SENT_LINE.search(line):
            sent_all = True
        else:
            started = True
    return "upload-timeout"


def _mavproxy_download(con: _Console, back: Path, n: int, deadline: float) -> str:
    """``wp save`` until the vehicle answers with its count; then wait for "Saved". '' on success."""
    asked_at = None
    counted = False
    while (now := time.monotonic()) < deadline:
        if not counted and (asked_at is None or now - asked_at > START_S):
            con.send(f"wp save {back}")  # MISSION_REQUEST_LIST or the MISSION_COUNT lost
            asked_at = now
        line = con.wait_for(lambda s: bool(_COUNT_LINE.search(s) or _ACK_LINE.search(s)
                                           or ("Saved" in s and str(back) in s)),
                            min(0.25, deadline - now))
        if line is None:
            continue
        if _COUNT_LINE.search(line):
            counted = True  # MAVProxy now fetches the items and re-requests lost ones itself
        elif (ack := _ACK_LINE.search(line)) is not None and ack.group(1) == "DENIED":
            asked_at = time.monotonic()  # ArduPilot still receiving an upload: ask again later
        elif "Saved" in line:
            got = re.search(r"Saved (\d+) waypoints", line)
            return "" if got and int(got.group(1)) == n else "download-short"
    return "download-timeout"


CLIENTS: dict[str, Callable[..., Run]] = {
    "mbpf-uav": run_ours, "MAVProxy": run_mavproxy, "MAVSDK": run_mavsdk,
}


def one_run(client: str, n: int, loss: float, i: int, budget_s: float) -> Run:
    """Run ``i`` of a cell: a fresh vehicle (seed i) behind a fresh proxy (seed 1000 + i)."""
    from sitl_fixtures import FaultProxy, SimVehicle

    with SimVehicle(autopilot="ardupilot", port=0, seed=i) as sim, \
            FaultProxy(target_port=sim.port, loss=loss, seed=1000 + i) as proxy:
        try:
            return CLIENTS[client](proxy.port, mission(n), budget_s, sim)
        except Exception as exc:  # noqa: BLE001  (a peer crashing is a failed run, not a crash)
            return Run(ok=False, elapsed_s=budget_s, why=type(exc).__name__)


def default_budget_s(n: int, loss: float) -> float:
    """Seconds a run may take before it counts as failed: several times the slowest success.

    Calibrated on this simulator (ArduPilot's 1 s re-request and 8 s cancel):
    lossless, every client needs < 5 s: 60 s. Up to 10 % loss MAVProxy is the
    slowest client that succeeds (60-80 s for 100 items, 310-400 s for 500):
    60 s + 2.4 s per item (300 s, 1260 s). Above that, 600 s: MAVProxy needed
    180-200 s for 100 items; for 500 items only mbpf-uav finished (in < 40 s)
    and MAVProxy, at its pace, would need about 1400 s, while ArduPilot's 8 s
    cancel ends about 90 % of its uploads first.
    """
    if loss <= 0.0:
        return 60.0
    if loss <= 0.1:
        return 60.0 + 2.4 * n
    return 600.0


def summarise(runs: Sequence[Run]) -> tuple[str, float | None]:
    ok = [r.elapsed_s for r in runs if r.ok]
    rate = f"{len(ok)}/{len(runs)}"
    if not ok:
        return f"— ({rate})", None
    med = statistics.median(ok)
    return f"{med:.2f} s ({rate})", med


def _run_all(tasks: list[tuple[str, int, float, int, float]], jobs: int) -> dict[tuple, Run]:
    """Every (client, n, loss, i, budget) task: lossless ones one at a time (the fast clients'
    sub-second times must not share the CPU), lossy ones ``jobs`` at a time, each in its own
    process, longest first. Lossy runs wait on the vehicle's 1 s re-request and the clients'
    own timers (0.1-4 s), which sharing the CPU barely stretches; it can only slow a run down."""
    out: dict[tuple, Run] = {}
    serial = [t for t in tasks if jobs <= 1 or t[2] <= 0.0]
    pooled = [t for t in tasks if t not in serial]
    for k, t in enumerate(serial, 1):
        out[t] = one_run(*t)
        _progress(k, len(tasks), t, out[t])
    if pooled:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        cost = {"MAVProxy": 100.0, "MAVSDK": 1.0, "mbpf-uav": 2.0}  # rough s per item and loss
        pooled.sort(key=lambda t: -cost.get(t[0], 1.0) * t[1] * t[2])
        # spawn, not fork: MAVSDK's native threads do not survive a fork
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(one_run, *t): t for t in pooled}
            for k, fut in enumerate(as_completed(futures), len(serial) + 1):
                t = futures[fut]
                out[t] = fut.result()
                _progress(k, len(tasks), t, out[t])
    return out


def _progress(k: int, total: int, task: tuple, run: Run) -> None:
    client, n, loss, i, _ = task
    _said(f"{k}/{total}", f"{client} {n} items {loss:.0%} run {i}", run)


def _said(tag: str, what: str, run: Run) -> None:
    """One progress line on stderr: ``[tag] what: seconds ok|FAILED why``."""
    state = "ok" if run.ok else f"FAILED {run.why}"
    print(f"[{tag}] {what}: {run.elapsed_s:.2f} s {state}", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_upload", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 runs per cell instead of 20")
    ap.add_argument("--runs", type=int, default=None, help="runs per cell (default 20, --quick 3)")
    ap.add_argument("--sizes", default="100,500", help="mission sizes (default 100,500)")
    ap.add_argument("--losses", default="0,0.1,0.3", help="loss each way (default 0,0.1,0.3)")
    ap.add_argument("--clients", default=",".join(CLIENTS), help="which clients (default all)")
    ap.add_argument("--budget", type=float, default=None, help="seconds per run before it counts as"
                    " failed, every cell (default: default_budget_s, per cell)")
    ap.add_argument("--real", choices=("auto", "only", "no"), default="auto",
                    help="also time mbpf-uav on the real PX4 / ArduCopter SITL (auto: when"
                         " MBPF_SITL_TOOLS is set; only: nothing else)")
    ap.add_argument("--real-runs", type=int, default=None, help="runs per real-SITL cell (default 5, --quick 2)")
    ap.add_argument("--real-sizes", default="100", help="mission sizes on the real SITLs (default 100)")
    ap.add_argument("--real-losses", default="0,0.1", help="loss each way on the real SITLs (default 0,0.1)")
    ap.add_argument("--sitl-instance", type=int, default=7, help="real SITL instance (its ports; default 7)")
    ap.add_argument("--jobs", type=int, default=8, help="lossy runs at once, each in its own process"
                    " (default 8: they mostly wait on the vehicle's timers; lossless runs always one at a time)")
    args = ap.parse_args(list(argv) if argv is not None else None)
    runs = args.runs or (3 if args.quick else 20)
    sizes = [int(s) for s in args.sizes.split(",")]
    losses = [float(x) for x in args.losses.split(",")]
    clients = [c for c in args.clients.split(",") if c]
    budgets = {(n, loss): args.budget or default_budget_s(n, loss) for n in sizes for loss in losses}
    tasks = [(c, n, loss, i, budgets[n, loss]) for n in sizes for loss in losses for c in clients
             for i in range(runs)]
    t0 = time.monotonic()
    if args.real != "no" and (args.real == "only" or os.environ.get("MBPF_SITL_TOOLS")):
        print_real([int(s) for s in args.real_sizes.split(",")], [float(x) for x in args.real_losses.split(",")],
                   args.real_runs or (2 if args.quick else 5), args.sitl_instance)
        if args.real == "only":
            return 0
        print()
    results = _run_all(tasks, args.jobs)
    print(f"Upload + read back + verify, simulated ArduPilot (1 s re-request, 8 s cancel), loss each"
          f" way; median of successful runs (successes/runs), {runs} seeded runs per cell;"
          f" lossy runs {args.jobs} at a time.\n")
    header = "| items | loss | budget | " + " | ".join(clients) + " | ours vs faster peer |"
    print(header)
    print("|" + "---|" * (len(clients) + 4))
    failures: list[str] = []
    for n in sizes:
        for loss in losses:
            budget = budgets[n, loss]
            cells, meds = [], {}
            for c in clients:
                rs = [results[(c, n, loss, i, budget)] for i in range(runs)]
                text, med = summarise(rs)
                cells.append(text)
                meds[c] = med
                whys = Counter(r.why or "?" for r in rs if not r.ok)
                if whys:
                    failures.append(f"{n} items, {loss:.0%}, {c}: "
                                    + ", ".join(f"{w} x{k}" for w, k in whys.most_common()))
            peers = [m for c, m in meds.items() if c != "mbpf-uav" and m is not None]
            ours = meds.get("mbpf-uav")
            if ours and peers:
                r = min(peers) / ours
                ratio = f"{r:.1f}x faster" if r >= 1 else f"{1 / r:.1f}x slower"
            elif ours and len(meds) > 1:
                ratio = "peers failed every run"
            else:
                ratio = "—"
            print(f"| {n} | {loss:.0%} | {budget:.0f} s | " + " | ".join(cells) + f" | {ratio} |")
    if failures:
        print("\nFailed runs:\n" + "\n".join(f"- {f}" for f in failures))
    print(f"\nWall time {time.monotonic() - t0:.0f} s.", flush=True)
    return 0



# ------------------------------------------------------------------------------ the real autopilots


def px4_mission(n: int) -> list[MissionItemInt]:
    """n items PX4 takes: takeoff, then waypoints (frame 6), no home item."""
    items = [MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF,
                            x=LAT0, y=LON0, z=10.0, current=1)]
    for k in range(1, n):
        items.append(MissionItemInt(seq=k, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT,
                                    x=LAT0 + 41 * k, y=LON0 + 29 * k, z=10.0 + 0.25 * (k % 40)))
    return items


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def real_px4_runs(sizes: Sequence[int], losses: Sequence[float], runs: int, instance: int,
                  budget_s: float) -> dict[tuple[int, float], list[Run]]:
    """mbpf-uav against the real PX4 SITL, through the fault proxy on its UDP API link.

    PX4 sends its API link to 127.0.0.1:14540+instance (14549 above 9): the proxy listens
    there and forwards to our ``udpin`` port, and our answers go back through
    it to PX4's own socket (14580+instance), so every datagram each way
    crosses the proxy. One PX4 for every run (a fresh run directory, stopped
    at the end); each run replaces the whole mission, so the vehicle's stored
    mission does not carry over.
    """
    from mbpf_uav.mavlink.link import connect
    from sitl_fixtures import FaultProxy
    from sitl_fixtures.real import px4_api_port, start_px4

    out: dict[tuple[int, float], list[Run]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-px4-") as tmp:
        sitl = start_px4(Path(tmp), instance=instance)
        try:
            for loss in losses:
                for n in sizes:
                    items = px4_mission(n)
                    cell = out.setdefault((n, loss), [])
                    for i in range(runs):
                        ours = _free_udp_port()
                        with FaultProxy(target_port=ours, loss=loss, seed=2000 + i,
                                        listen_port=px4_api_port(instance)) as _proxy, \
                                connect(f"udpin:127.0.0.1:{ours}", sysid=250, heartbeat_timeout_s=30) as link:
                            cell.append(_timed_round_trip(link, items, budget_s))
                        _said("real PX4", f"{n} items {loss:.0%} run {i}", cell[-1])
        finally:
            sitl.stop()
    return out


def _timed_round_trip(link, items: list[MissionItemInt], budget_s: float) -> Run:
    """Upload ``items`` and download them back over ``link``, timed and verified (ours, on the
    simulated vehicle through the fault proxy or on a real SITL)."""
    from mbpf_uav.errors import MbpfError
    from mbpf_uav.mavlink import mission_protocol as mp
    from mbpf_uav.mavlink.verify import verify

    t0 = time.monotonic()
    stage = "upload"
    try:
        mp.upload(link, items)
        stage = "download"
        held = mp.download(link, 0)
    except MbpfError as exc:
        return Run(ok=False, elapsed_s=time.monotonic() - t0, why=f"{stage}: {_why(exc)}")
    dt = time.monotonic() - t0
    bad = verify(items, held, link.autopilot)
    why = "mismatch" if bad else ("over budget" if dt > budget_s else "")
    return Run(ok=not bad and dt <= budget_s, elapsed_s=dt, why=why)


def real_arducopter_runs(sizes: Sequence[int], runs: int, instance: int,
                         budget_s: float) -> dict[tuple[int, float], list[Run]]:
    """mbpf-uav against the real ArduCopter SITL, lossless only: its links are TCP
    (``start.sh``: SERIAL0/1 ``tcp:``) and the fault proxy carries UDP only."""
    from mbpf_uav.errors import MbpfError
    from mbpf_uav.mavlink.link import connect
    from sitl_fixtures.real import start_arducopter

    out: dict[tuple[int, float], list[Run]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-arducopter-") as tmp:
        sitl = start_arducopter(Path(tmp), instance=instance)
        try:
            link = None
            for _ in range(3):  # its TCP port may reset the first connection after start
                try:
                    link = connect(sitl.connect, sysid=250, heartbeat_timeout_s=30)
                    break
                except (MbpfError, ConnectionError):
                    time.sleep(0.5)
            if link is None:
                raise RuntimeError(f"no heartbeat from {sitl.connect}")
            with link:
                _wait_until_it_takes_a_mission(link)
                for n in sizes:
                    items = mission(n)
                    cell = out.setdefault((n, 0.0), [])
                    for i in range(runs):
                        cell.append(_timed_round_trip(link, items, budget_s))
                        _said("real ArduCopter", f"{n} items run {i}", cell[-1])
        finally:
            sitl.stop()
    return out


def _wait_until_it_takes_a_mission(link, timeout_s: float = 30.0) -> None:
    """A just-started ArduCopter answers NO_SPACE for a few seconds (its storage is not ready):
    upload a 3-item mission, untimed, until it is taken (bounded by ``timeout_s``)."""
    from mbpf_uav.errors import MissionRejected
    from mbpf_uav.mavlink import mission_protocol as mp

    deadline = time.monotonic() + timeout_s
    while True:  # bounded by the deadline
        try:
            mp.upload(link, mission(3))
            return
        except MissionRejected:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def print_real(sizes: Sequence[int], losses: Sequence[float], runs: int, instance: int) -> None:
    """The real-autopilot table, when MBPF_SITL_TOOLS names the SITLs (else one line saying so)."""
    from sitl_fixtures.real import missing_reason

    print("\n## Upload + read back + verify on the real autopilots (mbpf-uav)\n")
    rows: list[str] = []
    for kind in ("px4", "arducopter"):
        why = missing_reason(kind)
        if why:
            print(f"- {kind}: skipped ({why})")
            continue
        budget = max(default_budget_s(max(sizes), max(losses)), 60.0)
        cells = (real_px4_runs(sizes, losses, runs, instance, budget) if kind == "px4"
                 else real_arducopter_runs(sizes, runs, instance, budget))
        name = "PX4 v1.16.0 SITL (UDP API link)" if kind == "px4" else "ArduCopter V4.7.0-dev SITL (TCP)"
        for n in sizes:
            texts = []
            for loss in losses:
                rs = cells.get((n, loss))
                if rs is None:
                    texts.append("n/a (TCP: the proxy is UDP only)")
                    continue
                text, _ = summarise(rs)
                whys = Counter(r.why for r in rs if not r.ok)
                texts.append(text + (f" [{', '.join(f'{w} x{k}' for w, k in whys.items())}]" if whys else ""))
            rows.append(f"| {name} | {n} | " + " | ".join(texts) + " |")
    if rows:
        print("| vehicle | items | " + " | ".join(f"{x:.0%} loss" for x in losses) + " |")
        print("|---|---|" + "---|" * len(losses))
        print("\n".join(rows))


if __name__ == "__main__":
    raise SystemExit(main())
