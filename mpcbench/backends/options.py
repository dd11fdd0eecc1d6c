"""Backend options: a frozen dataclass per backend, checked by name and type when a backend is
built."""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.errors import OptionError

__all__ = ["NoOptions", "check_ranges", "parse_options"]


@dataclass(frozen=True)
class NoOptions:
    """A backend without options."""


def _check_option_type(backend: str, f: dataclasses.Field, value: Any, hints: dict) -> Any:
    """Check (and lightly coerce) one option value against its declared type."""
    tp = hints.get(f.name, f.type)
    origin = typing.get_origin(tp)
    allowed = typing.get_args(tp) if origin in (typing.Union, types.UnionType) else (tp,)
    for a in allowed:
        if a is type(None) and value is None:
            return value
        if a is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if a is int and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
            return int(value)
        if a is bool and isinstance(value, (bool, np.bool_)):
            return bool(value)
        if a is str and isinstance(value, str):
            return value
        if a not in (float, int, bool, str, type(None)) and not isinstance(a, str):
            try:
                if isinstance(value, a):
                    return value
            except TypeError:  # parametrised generics: accept
                return value
    names = " or ".join(getattr(a, "__name__", str(a)) for a in allowed)
    raise OptionError(f"backend '{backend}': option '{f.name}' must be {names}, got "
                      f"{type(value).__name__} {value!r}")


def parse_options(backend: str, options_cls: type, options: dict[str, Any]) -> Any:
    """``options_cls(**options)`` for backend ``backend``: unknown names and wrong types are
    rejected with an :class:`~mpcbench.errors.OptionError` naming the option (and, for an
    unknown one, listing the known ones); ``ValueError``/``TypeError`` raised by the
    dataclass's own checks become ``OptionError`` too."""
    fields = {f.name: f for f in dataclasses.fields(options_cls)}
    unknown = sorted(set(options) - set(fields))
    if unknown:
        known = ", ".join(fields) or "none"
        raise OptionError(f"backend '{backend}' has no option '{unknown[0]}' (options: {known})")
    hints = typing.get_type_hints(options_cls)
    checked = {k: _check_option_type(backend, fields[k], v, hints) for k, v in options.items()}
    try:
        return options_cls(**checked)
    except (ValueError, TypeError) as exc:
        raise OptionError(f"backend '{backend}': {exc}") from None


def check_ranges(options: Any, *, positive: tuple[str, ...] = (),
                 non_negative: tuple[str, ...] = (), at_least_one: tuple[str, ...] = ()) -> None:
    """``ValueError`` naming the first option of ``options`` (a dataclass instance, called from its
    ``__post_init__``) outside its range: ``positive`` finite and > 0, ``non_negative`` finite
    and >= 0, ``at_least_one`` an iteration budget >= 1 (a budget of 0 makes every solve fail)."""
    for names, ok, want in ((positive, lambda v: np.isfinite(v) and v > 0, "finite and > 0"),
                            (non_negative, lambda v: np.isfinite(v) and v >= 0, "finite and >= 0"),
                            (at_least_one, lambda v: v >= 1, ">= 1")):
        for name in names:
            value = getattr(options, name)
            if not ok(value):
                raise ValueError(f"option '{name}' must be {want}, got {value!r}")
