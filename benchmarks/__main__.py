"""``python -m benchmarks [--quick]``: every benchmark in turn, each printing its own table.

The planner benchmark runs first, then ``bench_upload``, ``bench_offboard`` and ``bench_moving``
when those modules exist. Each is imported lazily; one that fails prints its
error and the runner goes on, exiting non-zero at the end.
"""

from __future__ import annotations

import importlib
import sys
import traceback

BENCHMARKS = ("benchmarks.bench_planner", "benchmarks.bench_upload", "benchmarks.bench_offboard",
              "benchmarks.bench_maps",
              "benchmarks.bench_moving")


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    passthrough = ["--quick"] if "--quick" in args else []
    failed: list[str] = []
    for name in BENCHMARKS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                print(f"# {name}: not present, skipped", file=sys.stderr)
                continue
            failed.append(name)
            traceback.print_exc()
            continue
        print(f"\n# {name}\n", flush=True)
        try:
            rc = int(module.main(passthrough) or 0)
        except SystemExit as exc:  # argparse and friends
            rc = exc.code if isinstance(exc.code, int) else 1
        except Exception:  # noqa: BLE001 - one failing benchmark must not stop the others
            traceback.print_exc()
            rc = 1
        sys.stdout.flush()
        if rc:
            print(f"# {name}: exit {rc}", file=sys.stderr, flush=True)
            failed.append(name)
    if failed:
        print(f"# failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
