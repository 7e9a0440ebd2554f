"""Upload-and-verify time: mbpf-uav against MAVProxy (``wp load``) and MAVSDK mission_raw.

All three clients talk to the same simulated ArduPilot vehicle through the
same seeded ``FaultProxy`` (loss applied each way), one cell per
(items, loss). A run is: upload N items, read them all back, compare with
``verify``; it counts only if the read-back matches. Connection set-up is not
timed. MAVProxy is driven through its console (``wp load`` then ``wp save``);
MAVSDK through ``mission_raw`` (upload, download).

    python -m benchmarks.bench_upload [--quick] [--runs N] [--sizes 100,500] [--losses 0,0.1,0.3]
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
    from mbpf_uav.errors import MbpfError
    from mbpf_uav.mavlink import mission_protocol as mp
    from mbpf_uav.mavlink.link import connect
    from mbpf_uav.mavlink.verify import verify

    with connect(f"udpout:127.0.0.1:{port}", sysid=250, heartbeat_timeout_s=15) as link:
        t0 = time.monotonic()
        try:
            mp.upload(link, items)
            held = mp.download(link, 0)
        except MbpfError as exc:
            return Run(ok=False, elapsed_s=time.monotonic() - t0, why=type(exc).__name__)
        dt = time.monotonic() - t0
        bad = verify(items, held, link.autopilot)
        return Run(ok=not bad and dt <= budget_s, elapsed_s=dt, why="mismatch" if bad else "")


def run_mavsdk(port: int, items: list[MissionItemInt], budget_s: float, sim: object = None) -> Run:
    from mbpf_uav.errors import MbpfError
    from mbpf_uav.mavlink import mavsdk_backend as mb
    from mbpf_uav.mavlink.verify import verify

    with mb.connect(f"udpout://127.0.0.1:{port}", sysid=249, heartbeat_timeout_s=15) as link:
        t0 = time.monotonic()
        try:
            mb.upload(link, items, timeout_s=budget_s)
            held = mb.download(link, 0, timeout_s=max(budget_s - (time.monotonic() - t0), 1.0))
        except MbpfError as exc:
            return Run(ok=False, elapsed_s=time.monotonic() - t0, why=type(exc).__name__)
        dt = time.monotonic() - t0
        bad = verify(items, held, link.autopilot)
        return Run(ok=not bad, elapsed_s=dt, why="mismatch" if bad else "")


class _Console:
    """MAVProxy as a subprocess: write commands, wait for lines."""

    def __init__(self, port: int, workdir: Path) -> None:
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}",
               "--source-system=248", "--nowait", "--default-modules=wp", f"--state-basedir={workdir}"]
        self.proc = subprocess.Popen(cmd, cwd=workdir, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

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


def run_mavproxy(port: int, items: list[MissionItemInt], budget_s: float, sim: object = None) -> Run:
    from mbpf_uav.formats.wpl import waypoints_text
    from mbpf_uav.mavlink.verify import verify

    with tempfile.TemporaryDirectory(prefix="bench-mavproxy-") as tmp:
        work = Path(tmp)
        src, back = work / "up.waypoints", work / "back.waypoints"
        src.write_text(waypoints_text(items))
        con = _Console(port, work)
        try:
            if con.wait_for(lambda s: "online system" in s or "Detected vehicle" in s, 20.0) is None:
                return Run(ok=False, elapsed_s=0.0, why="no-connect")
            t0 = time.monotonic()
            con.send(f"wp load {src}")
            if con.wait_for(lambda s: re.search(r"Loaded \d+ waypoints in [\d.]+s", s) is not None,
                            budget_s) is None:
                return Run(ok=False, elapsed_s=time.monotonic() - t0, why="upload-timeout")
            # MAVProxy prints "Loaded" when the last item is sent; its ACK arrives after.
            # MAVProxy never re-sends MISSION_REQUEST_LIST when the count is lost: repeat
            # the command every few seconds, as an operator would.
            saved = None
            while saved is None and (left := budget_s - (time.monotonic() - t0)) > 0:
                con.send(f"wp save {back}")
                saved = con.wait_for(lambda s: "Saved" in s and str(back) in s, min(left, 5.0))
            if saved is None:
                return Run(ok=False, elapsed_s=time.monotonic() - t0, why="download-timeout")
            dt = time.monotonic() - t0
        finally:
            con.close()
        # MAVProxy saves only 6 decimals (~0.1 m): judge it by what the vehicle holds instead.
        held = [MissionItemInt(**d) for d in sim.stored_items(mission_type=0)]  # type: ignore[attr-defined]
        bad = verify(items, held, "ardupilot")
        return Run(ok=not bad, elapsed_s=dt, why="mismatch" if bad else "")


CLIENTS: dict[str, Callable[..., Run]] = {
    "mbpf-uav": run_ours, "MAVProxy": run_mavproxy, "MAVSDK": run_mavsdk,
}


def cell(client: str, n: int, loss: float, runs: int, budget_s: float) -> list[Run]:
    from sitl_fixtures import FaultProxy, SimVehicle

    out = []
    for i in range(runs):
        with SimVehicle(autopilot="ardupilot", port=0, seed=i) as sim, \
                FaultProxy(target_port=sim.port, loss=loss, seed=1000 + i) as proxy:
            try:
                out.append(CLIENTS[client](proxy.port, mission(n), budget_s, sim))
            except Exception as exc:  # noqa: BLE001  (a peer crashing is a failed run, not a crash)
                out.append(Run(ok=False, elapsed_s=budget_s, why=type(exc).__name__))
    return out


def summarise(runs: Sequence[Run]) -> tuple[str, float | None]:
    ok = [r.elapsed_s for r in runs if r.ok]
    rate = f"{len(ok)}/{len(runs)}"
    if not ok:
        return f"— ({rate})", None
    med = statistics.median(ok)
    return f"{med:.2f} s ({rate})", med


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_upload", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 runs per cell instead of 20")
    ap.add_argument("--runs", type=int, default=None, help="runs per cell (default 20, --quick 3)")
    ap.add_argument("--sizes", default="100,500", help="mission sizes (default 100,500)")
    ap.add_argument("--losses", default="0,0.1,0.3", help="loss each way (default 0,0.1,0.3)")
    ap.add_argument("--clients", default=",".join(CLIENTS), help="which clients (default all)")
    ap.add_argument("--budget", type=float, default=None, help="seconds per run before it counts as failed"
                    " (default 30 + 0.5 s per item)")
    args = ap.parse_args(list(argv) if argv is not None else None)
    runs = args.runs or (3 if args.quick else 20)
    sizes = [int(s) for s in args.sizes.split(",")]
    losses = [float(x) for x in args.losses.split(",")]
    clients = [c for c in args.clients.split(",") if c]
    print(f"Upload + read back + verify, simulated ArduPilot (1 s re-request), loss each way;"
          f" median of successful runs (successes/runs), {runs} seeded runs per cell.\n")
    header = "| items | loss | " + " | ".join(clients) + " | ours vs faster peer |"
    print(header)
    failures: list[str] = []
    print("|" + "---|" * (len(clients) + 3))
    for n in sizes:
        for loss in losses:
            budget = args.budget or 30.0 + 0.5 * n
            cells, meds = [], {}
            for c in clients:
                results = cell(c, n, loss, runs, budget)
                text, med = summarise(results)
                cells.append(text)
                meds[c] = med
                whys = sorted({r.why for r in results if not r.ok and r.why})
                if whys:
                    failures.append(f"{n} items, {loss:.0%}, {c}: {', '.join(whys)}")
            peers = [m for c, m in meds.items() if c != "mbpf-uav" and m is not None]
            ours = meds.get("mbpf-uav")
            if ours and peers:
                ratio = f"{min(peers) / ours:.1f}x faster"
            elif ours and len(meds) > 1:
                ratio = "peers failed every run"
            else:
                ratio = "—"
            print(f"| {n} | {loss:.0%} | " + " | ".join(cells) + f" | {ratio} |", flush=True)
    if failures:
        print("\nFailed runs: " + "; ".join(failures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
