"""One check of a number read from a user's file, shared by every reader of mission files."""

from __future__ import annotations

import math
import reprlib
from typing import Any


def kind_name(value: Any) -> str:
    """What a YAML/JSON value is, in the words of a mission file's author."""
    return {dict: "mapping", list: "list", str: "text", type(None): "nothing"}.get(type(value), type(value).__name__)


def short_repr(value: Any) -> str:
    """At most about 60 characters of ``value``, built without expanding it (deep or huge values too)."""
    rp = reprlib.Repr()
    rp.maxlevel, rp.maxlist, rp.maxdict, rp.maxstring, rp.maxother, rp.maxlong = 2, 4, 4, 40, 40, 40
    text = rp.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def checked_number(value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    """``value`` as a finite float; ValueError saying what is wrong with it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"must be a number (got {kind_name(value)} {short_repr(value)})")
    try:
        v = float(value)
    except OverflowError:
        raise ValueError(f"must be finite (got a number with {len(str(value))} digits)") from None
    if not math.isfinite(v):
        raise ValueError(f"must be finite (got {value!r})")
    if positive and v <= 0:
        raise ValueError(f"must be > 0 (got {value!r})")
    if nonneg and v < 0:
        raise ValueError(f"must be >= 0 (got {value!r})")
    return v


class Reader:
    """Typed access to a parsed mission file; every error is a ScenarioError naming the file and the key.

    The one reader of every section of a mission file (the world, ``planner``,
    ``vehicle``, ``fence``, ``rally``): ``where`` is the dotted key path, e.g.
    ``obstacles[3].radius_m``.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, msg: str):
        from mbpf_uav.errors import ScenarioError

        return ScenarioError(f"{self.source}: {where}: {msg}" if where else f"{self.source}: {msg}")

    def mapping(self, value: Any, where: str, allowed: set[str] | frozenset[str],
                required: set[str] | frozenset[str] = frozenset()) -> Any:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a mapping (got {kind_name(value)})")
        for key in value:
            if key not in allowed:
                known = ", ".join(sorted(allowed))
                raise self.fail(join_key(where, str(key)), f"unknown key (known: {known})")
        for key in sorted(required):
            if key not in value:
                raise self.fail(join_key(where, key), "is required")
        return value

    def number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False,
               maximum: float | None = None, minimum: float | None = None) -> float:
        try:
            v = checked_number(value, positive=positive, nonneg=nonneg)
        except ValueError as exc:
            raise self.fail(where, str(exc)) from None
        low = minimum is not None and v < minimum
        high = maximum is not None and v > maximum
        if (low or high) and minimum is not None and maximum is not None:
            raise self.fail(where, f"must be within [{minimum:g}, {maximum:g}] (got {short_repr(value)})")
        if low:
            raise self.fail(where, f"must be >= {minimum:g} (got {short_repr(value)})")
        if high:
            raise self.fail(where, f"must be <= {maximum:g} (got {short_repr(value)})")
        return v

    def vector(self, value: Any, where: str, n: int):
        import numpy as np

        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.fail(where, f"must be a list of {n} numbers (got {short_repr(value)})")
        return np.array([self.number(v, f"{where}[{i}]") for i, v in enumerate(value)])

    def integer(self, value: Any, where: str, *, minimum: int, maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be a whole number (got {short_repr(value)})")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum} (got {short_repr(value)})")
        if maximum is not None and value > maximum:
            raise self.fail(where, f"must be <= {maximum} (got {short_repr(value)}; the mission file limit)")
        return value

    def boolean(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(where, f"must be true or false (got {short_repr(value)})")
        return value

    def choice(self, value: Any, where: str, options: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in options:
            listed = ", ".join(repr(o) for o in options)
            raise self.fail(where, f"must be one of {listed} (got {short_repr(value)})")
        return value

    def text(self, value: Any, where: str, *, max_chars: int = 200) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"must be non-empty text (got {short_repr(value)})")
        if len(value) > max_chars:
            raise self.fail(where, f"must be at most {max_chars} characters (got {len(value)})")
        return value

    def items(self, value: Any, where: str, *, what: str, most: int, limit_name: str) -> list:
        """A list of at most ``most`` entries (``limit_name`` names the limit in the error)."""
        if not isinstance(value, list):
            raise self.fail(where, f"must be a list of {what} (got {kind_name(value)})")
        if len(value) > most:
            raise self.fail(where, f"has {len(value)} entries; the mission file limit {limit_name} is {most}")
        return value


def join_key(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key
