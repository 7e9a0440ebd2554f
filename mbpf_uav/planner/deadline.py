"""The planner's wall-time bound (``planner.time_limit_s``): stages check it and stop cleanly."""

from __future__ import annotations

import time


class TimeLimitReached(Exception):
    """Raised inside the planner when its time limit has passed; the pipeline turns it into a status."""


class Deadline:
    """A point in ``time.perf_counter`` time after which the planner stops."""

    def __init__(self, limit_s: float | None) -> None:
        self.limit_s = limit_s
        self._end = float("inf") if limit_s is None else time.perf_counter() + float(limit_s)

    @property
    def passed(self) -> bool:
        return time.perf_counter() > self._end

    def check(self) -> None:
        """Raise ``TimeLimitReached`` once the limit has passed."""
        if time.perf_counter() > self._end:
            raise TimeLimitReached(f"the planning time limit ({self.limit_s:g} s) was reached")


NEVER = Deadline(None)
