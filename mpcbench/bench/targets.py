"""A benchmark's verdict against its target, printed the same way by every benchmark: a line that
states a target starts with ``PASS`` or ``MISS``, so that ``make benchmarks`` can list the
misses (``grep '^MISS'``) and a reader sees at once what held."""

from __future__ import annotations

import math

__all__ = ["MARKS", "marked", "verdict"]

MARKS = ("PASS", "MISS")


def verdict(value: float, target: float, at_most: bool = True) -> str:
    """``PASS`` when ``value`` meets ``target`` (``value <= target``, or ``>=`` with
    ``at_most=False``), ``MISS`` otherwise (a NaN misses)."""
    if not math.isfinite(value):
        return "MISS"
    ok = value <= target if at_most else value >= target
    return "PASS" if ok else "MISS"


def marked(line: str, value: float, target: float, at_most: bool = True) -> str:
    """``line`` prefixed with its verdict (``PASS line`` or ``MISS line``)."""
    return f"{verdict(value, target, at_most)} {line}"
