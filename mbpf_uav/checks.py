"""One check of a number read from a user's file, shared by every reader of mission files."""

from __future__ import annotations

import math
from typing import Any


def kind_name(value: Any) -> str:
    """What a YAML/JSON value is, in the words of a mission file's author."""
    return {dict: "mapping", list: "list", str: "text", type(None): "nothing"}.get(type(value), type(value).__name__)


def short_repr(value: Any) -> str:
    text = repr(value)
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
