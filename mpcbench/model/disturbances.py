"""External disturbance force (inertial frame, N) and torque (body frame, N m).

A disturbance depends on time only. ``disturbance.evaluate(t)`` takes an array
of times and returns an (n, 6) array ``[Fx, Fy, Fz, Mx, My, Mz]``; the simulator
samples it once on the half-step grid of the integrator, so any vectorised
Python function can be used without slowing the compiled inner loop.
"""

from __future__ import annotations

import abc
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeGuard

import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.named import make_named

__all__ = ["CHANNELS", "ConstantDisturbance", "Disturbance", "FunctionDisturbance", "NoDisturbance",
           "SeedDisturbance", "SumOfTerms", "make_disturbance"]

CHANNELS = ("fx", "fy", "fz", "mx", "my", "mz")


class Disturbance(abc.ABC):
    name: str = "disturbance"

    @abc.abstractmethod
    def evaluate(self, t) -> np.ndarray:
        """(n, 6) array of [F (N, inertial), M (N m, body)] at the times ``t`` (s)."""

    def describe(self) -> dict:
        return {"name": self.name}


def _t(t):
    return np.atleast_1d(np.asarray(t, dtype=np.float64))


def _window(t, t_start, t_end):
    return ((t >= t_start) & (t <= t_end)).astype(np.float64)[:, None]


def _is_real(v: Any) -> TypeGuard[float]:
    """A real number (Python or numpy), not a boolean."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _check_times(what: str, t_start, t_end) -> None:
    """ParameterError naming the field unless both are real numbers (not NaN; +-inf allowed)
    with ``t_end >= t_start``."""
    for key, v in (("t_start", t_start), ("t_end", t_end)):
        if not _is_real(v) or math.isnan(v):
            raise ParameterError(f"{what} {key} must be a number (s), got {v!r}")
    if not t_end >= t_start:
        raise ParameterError(f"{what} t_end ({t_end}) must be >= t_start ({t_start})")


@dataclass(frozen=True)
class NoDisturbance(Disturbance):
    name: str = "none"

    def evaluate(self, t) -> np.ndarray:
        return np.zeros((_t(t).size, 6))


@dataclass(frozen=True)
class ConstantDisturbance(Disturbance):
    """A constant force and torque, active for ``t_start <= t <= t_end``."""

    force: tuple = (0.0, 0.0, 0.0)
    torque: tuple = (0.0, 0.0, 0.0)
    t_start: float = 0.0
    t_end: float = math.inf
    name: str = "constant"

    def __post_init__(self):
        for key in ("force", "torque"):
            v = getattr(self, key)
            items = list(v) if isinstance(v, (list, tuple, np.ndarray)) else None
            if items is None or len(items) != 3 or not all(_is_real(a) and math.isfinite(a)
                                                           for a in items):
                raise ParameterError(f"constant disturbance {key} must be a finite 3-vector, got "
                                     f"{v!r}")
            object.__setattr__(self, key, tuple(float(a) for a in items))
        _check_times("constant disturbance", self.t_start, self.t_end)

    def evaluate(self, t) -> np.ndarray:
        t = _t(t)
        return _window(t, self.t_start, self.t_end) * np.asarray(self.force + self.torque)[None, :]

    def describe(self) -> dict:
        return {"name": self.name, "force": list(self.force), "torque": list(self.torque),
                "t_start": self.t_start, "t_end": self.t_end}


@dataclass(frozen=True)
class SeedDisturbance(Disturbance):
    """The seed's disturbance, exactly as written, active for 10 s <= t <= 60 s::

        F_d = [0.5 (step), 0.2 cos 5t - 0.2 sin 5t, 0.2 sin 5t] N
        M_d = [0.5 cos 2t, 0.5 sin 3t - 0.1 cos 2t, 0.5 sin 2t] N m

    with t the absolute simulation time. ``scale`` multiplies all of it.
    """

    t_start: float = 10.0
    t_end: float = 60.0
    scale: float = 1.0
    name: str = "seed"

    def __post_init__(self):
        _check_times("seed disturbance", self.t_start, self.t_end)
        if not _is_real(self.scale) or not math.isfinite(self.scale):
            raise ParameterError(f"seed disturbance scale must be a finite number, got "
                                 f"{self.scale!r}")

    def evaluate(self, t) -> np.ndarray:
        t = _t(t)
        s5, c5, s2, c2, s3 = (np.sin(5 * t), np.cos(5 * t), np.sin(2 * t), np.cos(2 * t),
                              np.sin(3 * t))
        d = np.stack([0.5 + 0 * t, 0.2 * c5 - 0.2 * s5, 0.2 * s5,
                      0.5 * c2, 0.5 * s3 - 0.1 * c2, 0.5 * s2], axis=1)
        return self.scale * _window(t, self.t_start, self.t_end) * d

    def describe(self) -> dict:
        return {"name": self.name, "t_start": self.t_start, "t_end": self.t_end,
                "scale": self.scale}


@dataclass(frozen=True)
class SumOfTerms(Disturbance):
    """A user-defined disturbance: per channel, a sum of terms ``a * sin(w t + p)``
    plus constants, each term optionally windowed.

    ``terms`` is a sequence of mappings with keys ``channel`` (one of fx, fy, fz,
    mx, my, mz), ``amplitude``, and optional ``omega`` (rad/s, 0 = constant),
    ``phase`` (rad), ``t_start``, ``t_end`` (s). This is what a study file defines.
    """

    terms: tuple = ()
    name: str = "terms"

    def __post_init__(self):
        parsed = []
        allowed = {"channel", "amplitude", "omega", "phase", "t_start", "t_end"}
        if not isinstance(self.terms, (list, tuple)):
            raise ParameterError(f"disturbance terms must be a list of tables (keys "
                                 f"{', '.join(sorted(allowed))}), got {self.terms!r}")
        for i, term in enumerate(self.terms):
            if not isinstance(term, Mapping):
                raise ParameterError(f"disturbance term {i} must be a table (keys "
                                     f"{', '.join(sorted(allowed))}), got {term!r}")
            term = dict(term)
            unknown = sorted(set(term) - allowed)
            if unknown:
                raise ParameterError(f"disturbance term {i}: unknown key '{unknown[0]}' (keys: "
                                     f"{', '.join(sorted(allowed))})")
            ch = term.get("channel")
            if ch not in CHANNELS:
                raise ParameterError(f"disturbance term {i}: channel must be one of "
                                     f"{', '.join(CHANNELS)}, got {ch!r}")
            if "amplitude" not in term:
                raise ParameterError(f"disturbance term {i}: missing key 'amplitude'")
            vals = []
            for key, default in (("amplitude", None), ("omega", 0.0), ("phase", math.pi / 2),
                                 ("t_start", 0.0), ("t_end", math.inf)):
                v = term.get(key, default)
                if not _is_real(v) or math.isnan(v) or (key in ("amplitude", "omega", "phase")
                                                        and not math.isfinite(v)):
                    what = "a finite number" if key in ("amplitude", "omega", "phase") \
                        else "a number"
                    raise ParameterError(f"disturbance term {i}: '{key}' must be {what}, got "
                                         f"{v!r}")
                vals.append(float(v))
            if vals[4] < vals[3]:
                raise ParameterError(f"disturbance term {i}: t_end must be >= t_start")
            parsed.append((CHANNELS.index(ch), *vals))
        object.__setattr__(self, "terms", tuple(parsed))

    def evaluate(self, t) -> np.ndarray:
        t = _t(t)
        out = np.zeros((t.size, 6))
        for ch, a, w, p, t0, t1 in self.terms:
            # default phase pi/2 with omega 0 gives a constant amplitude
            out[:, ch] += a * np.sin(w * t + p) * ((t >= t0) & (t <= t1))
        return out

    def describe(self) -> dict:
        keys = ("channel", "amplitude", "omega", "phase", "t_start", "t_end")
        return {"name": self.name,
                "terms": [dict(zip(keys, (CHANNELS[c], *v), strict=True)) for c, *v in self.terms]}


@dataclass(frozen=True)
class FunctionDisturbance(Disturbance):
    """Wrap a vectorised function ``f(t: ndarray) -> (n, 6) ndarray``."""

    # required in practice: with the default None, evaluate fails (kept: public signature)
    function: Callable = field(default=None)  # type: ignore[assignment]
    name: str = "function"

    def evaluate(self, t) -> np.ndarray:
        t = _t(t)
        out = np.asarray(self.function(t), dtype=np.float64)
        if out.shape != (t.size, 6):
            raise ParameterError(f"disturbance function must return shape ({t.size}, 6), got "
                                 f"{out.shape}")
        return out


DISTURBANCES: dict[str, type[Disturbance]] = {"none": NoDisturbance,
                                              "constant": ConstantDisturbance,
                                              "seed": SeedDisturbance, "terms": SumOfTerms}


def make_disturbance(name: str, **params) -> Disturbance:
    """Build a disturbance by name (``none``, ``constant``, ``seed``, ``terms``)."""
    return make_named("disturbance", DISTURBANCES, name, params)
