"""The real ArduCopter and PX4 SITLs for the tests: the start/stop code lives in ``sitl_fixtures.real``.

``MBPF_SITL_TOOLS`` names the directory with ``arducopter-sitl/`` and
``px4-sitl/``; ``.ci/run`` sets it where CI keeps them. Without it the tests
that need a real autopilot are skipped with the reason
:func:`missing_reason` gives. The tests run PX4 at :data:`PX4_SPEEDUP` unless
they ask otherwise.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from sitl_fixtures import real
from sitl_fixtures.real import (  # noqa: F401 - the tests' API
    START_TIMEOUT_S,
    STOP_TIMEOUT_S,
    TOOLS_ENV,
    RealSitl,
    SitlError,
    busy_port,
    missing_reason,
    start_arducopter,
    tools_dir,
)

PX4_SPEEDUP = 3.0  # PX4 SIH's clock x wall clock in the tests (measured: 2.95x at 3 on 2 cores)


def start_px4(run_dir: Path, *, home: tuple[float, float, float] | None = None,
              instance: int = 0, speedup: float = PX4_SPEEDUP) -> RealSitl:
    """:func:`sitl_fixtures.real.start_px4`, at the tests' speed-up by default."""
    return real.start_px4(run_dir, home=home, instance=instance, speedup=speedup)


@contextmanager
def arducopter_or_skip(run_dir: Path, **kwargs: Any) -> Iterator[RealSitl]:
    """A started ArduCopter SITL (:func:`start_arducopter` with ``kwargs``), stopped on the way out;
    the test is skipped, with the reason, when there is none to start."""
    why = missing_reason("arducopter")
    if why:
        pytest.skip(why)
    sitl = start_arducopter(run_dir, **kwargs)
    try:
        yield sitl
    finally:
        sitl.stop()
