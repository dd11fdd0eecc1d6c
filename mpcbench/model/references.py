"""Reference trajectories with analytic derivatives.

Every reference is vectorised over time: ``reference.evaluate(t)`` takes an
array of times (s) and returns a :class:`RefSample` with position and its first
three derivatives, yaw and its first two derivatives. The controllers and the
metrics evaluate references only through this method.
"""

from __future__ import annotations

import abc
import math
import numbers
from dataclasses import dataclass, fields
from typing import Any, TypeGuard

import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.named import make_named

__all__ = ["REFERENCES", "Helix", "Hover", "Lemniscate", "RefSample", "Reference", "Step",
           "make_reference"]


@dataclass(frozen=True)
class RefSample:
    """A reference sampled at ``t`` (n,): positions (n, 3) in m and derivatives, yaw (n,) in rad."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acc: np.ndarray

    def head(self, n: int) -> RefSample:
        """The first ``n`` samples."""
        return RefSample(*(getattr(self, f.name)[:n] for f in fields(self)))


class Reference(abc.ABC):
    """A smooth desired trajectory (position and yaw)."""

    name: str = "reference"

    @abc.abstractmethod
    def evaluate(self, t) -> RefSample:
        """Sample the reference at the times ``t`` (s, scalar or array)."""

    def describe(self) -> dict:
        return {"name": self.name}


def _t(t) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=np.float64))


def _is_real(v: Any) -> TypeGuard[float]:
    """A real number (Python or numpy), not a boolean."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _check_number(ref: str, field: str, v, *, positive: bool = False) -> None:
    """ParameterError naming the field unless ``v`` is a finite (positive) real number."""
    if not _is_real(v) or not math.isfinite(v) or (positive and not v > 0):
        raise ParameterError(f"{ref} {field} must be a {'positive' if positive else 'finite'} "
                             f"{'finite ' if positive else ''}number, got {v!r}")


def _check_vec3(ref: str, field: str, v) -> tuple[float, float, float]:
    """A finite 3-vector of real numbers as a tuple of floats (ParameterError naming the field)."""
    items = list(v) if isinstance(v, (list, tuple, np.ndarray)) else None
    if items is None or len(items) != 3 or not all(_is_real(a) and math.isfinite(a)
                                                   for a in items):
        raise ParameterError(f"{ref} {field} must be a finite 3-vector, got {v!r}")
    return float(items[0]), float(items[1]), float(items[2])


@dataclass(frozen=True)
class Helix(Reference):
    """The seed's helix ``x = R sin(w t), y = R - R cos(w t), z = c t, psi = w t``.

    Seed values: R = 20 m, w = 0.2 rad/s, c = 1 m/s. It starts at the origin
    with velocity (R w, 0, c) = (4, 0, 1) m/s, about 4.1 m/s.
    """

    radius: float = 20.0
    omega: float = 0.2
    climb: float = 1.0
    yaw_follows: bool = True
    name: str = "helix"

    def __post_init__(self):
        _check_number("helix", "radius", self.radius, positive=True)
        _check_number("helix", "omega", self.omega)
        _check_number("helix", "climb", self.climb)
        if not isinstance(self.yaw_follows, (bool, np.bool_)):
            raise ParameterError(f"helix yaw_follows must be true or false, got "
                                 f"{self.yaw_follows!r}")

    def evaluate(self, t) -> RefSample:
        t = _t(t)
        R, w = self.radius, self.omega
        s, c = np.sin(w * t), np.cos(w * t)
        z0 = np.zeros_like(t)
        pos = np.stack([R * s, R - R * c, self.climb * t], axis=1)
        vel = np.stack([R * w * c, R * w * s, self.climb + z0], axis=1)
        acc = np.stack([-R * w**2 * s, R * w**2 * c, z0], axis=1)
        jerk = np.stack([-R * w**3 * c, -R * w**3 * s, z0], axis=1)
        if self.yaw_follows:
            yaw, yaw_rate = w * t, w + z0
        else:
            yaw, yaw_rate = z0, z0
        return RefSample(t, pos, vel, acc, jerk, yaw, yaw_rate, z0.copy())

    def describe(self) -> dict:
        return {"name": self.name, "radius": self.radius, "omega": self.omega, "climb": self.climb}


@dataclass(frozen=True)
class Hover(Reference):
    """Hold a fixed position and yaw."""

    position: tuple = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    name: str = "hover"

    def __post_init__(self):
        object.__setattr__(self, "position", _check_vec3("hover", "position", self.position))
        _check_number("hover", "yaw", self.yaw)

    def evaluate(self, t) -> RefSample:
        t = _t(t)
        z = np.zeros((t.size, 3))
        pos = np.tile(np.asarray(self.position), (t.size, 1))
        z1 = np.zeros(t.size)
        return RefSample(t, pos, z, z.copy(), z.copy(), z1 + self.yaw, z1, z1.copy())

    def describe(self) -> dict:
        return {"name": self.name, "position": list(self.position), "yaw": self.yaw}


@dataclass(frozen=True)
class Step(Reference):
    """Hover at ``start``, then at ``end`` from ``t_step`` on (a position step; derivatives
    zero)."""

    start: tuple = (0.0, 0.0, 0.0)
    end: tuple = (1.0, 1.0, 1.0)
    t_step: float = 1.0
    yaw: float = 0.0
    name: str = "step"

    def __post_init__(self):
        for key in ("start", "end"):
            object.__setattr__(self, key, _check_vec3("step", key, getattr(self, key)))
        _check_number("step", "t_step", self.t_step)
        _check_number("step", "yaw", self.yaw)

    def evaluate(self, t) -> RefSample:
        t = _t(t)
        after = (t >= self.t_step)[:, None]
        pos = np.where(after, np.asarray(self.end), np.asarray(self.start))
        z = np.zeros((t.size, 3))
        z1 = np.zeros(t.size)
        return RefSample(t, pos, z, z.copy(), z.copy(), z1 + self.yaw, z1, z1.copy())

    def describe(self) -> dict:
        return {"name": self.name, "start": list(self.start), "end": list(self.end),
                "t_step": self.t_step}


@dataclass(frozen=True)
class Lemniscate(Reference):
    """Lemniscate of Gerono at constant height: ``x = a sin(w t), y = (a/2) sin(2 w t), z = h``,
    yaw fixed. ``height`` 0 by default: like the helix, it starts where the vehicle rests (the
    origin), so the first second is tracking a moving point, not a 2 m climb at 4 m/s that the
    tuned cascades answered with a tilt past 1.4 rad (diverged at 4.7 s and 2.5 s with DAQP)."""

    amplitude: float = 10.0
    omega: float = 0.3
    height: float = 0.0
    yaw: float = 0.0
    name: str = "lemniscate"

    def __post_init__(self):
        _check_number("lemniscate", "amplitude", self.amplitude, positive=True)
        for key in ("omega", "height", "yaw"):
            _check_number("lemniscate", key, getattr(self, key))

    def evaluate(self, t) -> RefSample:
        t = _t(t)
        a, w = self.amplitude, self.omega
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2 * w * t), np.cos(2 * w * t)
        z0 = np.zeros_like(t)
        pos = np.stack([a * s1, 0.5 * a * s2, z0 + self.height], axis=1)
        vel = np.stack([a * w * c1, a * w * c2, z0], axis=1)
        acc = np.stack([-a * w**2 * s1, -2 * a * w**2 * s2, z0], axis=1)
        jerk = np.stack([-a * w**3 * c1, -4 * a * w**3 * c2, z0], axis=1)
        return RefSample(t, pos, vel, acc, jerk, z0 + self.yaw, z0.copy(), z0.copy())

    def describe(self) -> dict:
        return {"name": self.name, "amplitude": self.amplitude, "omega": self.omega,
                "height": self.height}


REFERENCES: dict[str, type[Reference]] = {"helix": Helix, "hover": Hover, "step": Step,
                                          "lemniscate": Lemniscate}


def make_reference(name: str, **params) -> Reference:
    """Build a reference by name (``helix``, ``hover``, ``step``, ``lemniscate``) with keyword
    parameters."""
    return make_named("reference", REFERENCES, name, params)
