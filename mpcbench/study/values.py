"""The value checks a study file is read with: each failure one :class:`~mpcbench.errors.StudyError`
line naming the file, the key and what was expected (used by :mod:`mpcbench.study.parse`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from mpcbench.errors import StudyError
from mpcbench.study.schema import NAME_RULE, is_safe_name

__all__ = ["Ctx", "check_keys", "distinct", "is_number", "named_table", "number", "safe_name",
           "str_list", "string", "sweep_table", "time_window"]


class Ctx:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, expected: str, got: Any = None) -> None:
        found = "" if got is None else f", got {got!r}"
        raise StudyError(f"{self.path}: {key}: expected {expected}{found}")


def did_you_mean(word: str, known) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``known`` (difflib's ratio >= 0.6), else
    ``""``."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1)
    return f"; did you mean '{close[0]}'?" if close else ""


def check_keys(ctx: Ctx, table: Any, where: str, keys: tuple[set[str], set[str]]) -> None:
    allowed, required = keys
    if not isinstance(table, dict):
        ctx.fail(where, "a table", table)
    for k in table:
        if k not in allowed:
            ctx.fail(f"{where}.{k}" if where else k,
                     f"one of the keys {', '.join(sorted(allowed))} (unknown key"
                     f"{did_you_mean(k, allowed)})")
    for k in sorted(required):
        if k not in table:
            raise StudyError(f"{ctx.path}: {where + '.' if where else ''}{k}: missing required key")


def number(ctx, key, v, *, positive=False, nonneg=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        ctx.fail(key, "a finite number", v)
    if positive and not v > 0:
        ctx.fail(key, "a positive number", v)
    if nonneg and v < 0:
        ctx.fail(key, "a non-negative number", v)
    return float(v)


def string(ctx, key, v):
    if not isinstance(v, str) or not v:
        ctx.fail(key, "a non-empty string", v)
    return v


def safe_name(ctx, key, v):
    """A study, scenario or table name: a safe slug (:data:`~mpcbench.study.schema.NAME_RULE`),
    since names become folder and file names."""
    if not is_safe_name(v):
        ctx.fail(key, NAME_RULE, v)
    return v


def distinct(ctx, key, values, what: str):
    seen: set = set()
    for v in values:
        if v in seen:
            ctx.fail(key, f"distinct {what} ('{v}' is listed twice)", list(values))
        seen.add(v)


def is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def str_list(ctx, key, v, *, allow_empty=False):
    if not isinstance(v, list) or (not v and not allow_empty) \
            or not all(isinstance(s, str) and s for s in v):
        ctx.fail(key, "a non-empty list of strings", v)
    return tuple(v)


def time_window(ctx, key, v, duration: float):
    if not isinstance(v, list) or len(v) != 2:
        ctx.fail(key, "a list [start, end] of two numbers", v)
    a, b = (number(ctx, key, x, nonneg=True) for x in v)
    if b <= a:
        ctx.fail(key, "end > start", v)
    if a >= duration:
        ctx.fail(key, f"a window starting before the duration ({duration} s)", v)
    if b > duration:
        ctx.fail(key, f"a window ending at or before the duration ({duration} s)", v)
    return (a, b)


def named_table(ctx, key, v, default_name=None):
    if isinstance(v, str):
        return {"name": v}
    if isinstance(v, dict):
        if "name" not in v:
            raise StudyError(f"{ctx.path}: {key}.name: missing required key")
        string(ctx, f"{key}.name", v["name"])
        return dict(v)
    ctx.fail(key, "a name or a table with a 'name' key", v)


#: the most runs-per-backend points a sweep may define
SWEEP_MAX_POINTS = 1000
#: the most plant steps one flight may take (duration / dt): its log holds about 40 numbers per
#: step, so 2 million steps (2000 s at 1 ms) are about 0.6 GB
MAX_PLANT_STEPS = 2_000_000


def seed_list(ctx: Ctx, key: str, seeds: Any) -> list[int]:
    """``[study] seeds``: distinct non-negative integers, at most as many as a sweep's points."""
    if not isinstance(seeds, list) or not seeds \
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        ctx.fail(key, "a non-empty list of non-negative integers", seeds)
    if len(set(seeds)) != len(seeds):
        ctx.fail(key, "distinct seeds", seeds)
    if len(seeds) > SWEEP_MAX_POINTS:  # a grid axis, as a sweep's: at most 1000
        ctx.fail(key, f"at most {SWEEP_MAX_POINTS} seeds", len(seeds))
    return seeds


def sweep_table(ctx: Ctx, key: str, sweep: Any, ctype) -> dict[str, tuple]:
    """A ``[[controllers]] sweep``: option name -> a non-empty list of distinct scalar values."""
    if sweep is None:
        return {}
    if not ctype.backend_kinds:
        ctx.fail(f"{key}.sweep", f"no sweep for an {ctype.name} controller (it has no backends)",
                 sweep)
    if not isinstance(sweep, dict) or not sweep:
        ctx.fail(f"{key}.sweep", "a table of option name -> array of values", sweep)
    out: dict[str, tuple] = {}
    n = 1
    for name, values in sweep.items():
        if not isinstance(values, list) or not values or not all(
                isinstance(v, (bool, int, float, str)) for v in values):
            ctx.fail(f"{key}.sweep.{name}", "a non-empty array of numbers, booleans or strings",
                     values)
        distinct(ctx, f"{key}.sweep.{name}", values, "values")
        out[name] = tuple(values)
        n *= len(values)
    if n > SWEEP_MAX_POINTS:
        ctx.fail(f"{key}.sweep", f"at most {SWEEP_MAX_POINTS} points (the product of the value "
                                 f"counts)", n)
    return out


def settings_table(ctx: Ctx, key: str, settings: Any, ctype) -> dict[str, Any]:
    """A ``[[controllers]] settings`` table: the controller type's own settings, scalar values
    (checked against the backends and presets by ``ControllerType.check_settings``)."""
    if not isinstance(settings, dict):
        ctx.fail(f"{key}.settings", "a table of the controller's own settings", settings)
    for name, value in settings.items():
        if name not in ctype.settings:
            known = ", ".join(ctype.settings) or "none"
            ctx.fail(f"{key}.settings.{name}", f"a setting of an {ctype.name} controller "
                     f"(known: {known})")
        if not isinstance(value, (bool, int, float, str)):
            ctx.fail(f"{key}.settings.{name}", "a number, boolean or string", value)
    return dict(settings)


def expand_backends(raw, aliases) -> list[str]:
    """The backend names of a study entry, each alias (name -> a backend ``Kind``) expanded to
    every installed backend of that kind."""
    from mpcbench.backends.registry import available_solvers, solver_class

    out: list[str] = []
    for name in raw:
        if name in aliases:
            for n in available_solvers():
                if solver_class(n).kind is aliases[name] and n not in out:
                    out.append(n)
        elif name not in out:
            out.append(name)
    return out
