"""Settings of the velocity-loop MPC and of how the cascade uses its output (:class:`MPCSettings`).

Presets: :meth:`MPCSettings.seed` (the seed's numbers) and :meth:`MPCSettings.tuned`
(``docs/tuning.md``). The QP these settings define is built by
:class:`mpcbench.control.mpc.builder.QPBuilder`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from mpcbench.errors import ParameterError

__all__ = ["MPCSettings"]

_BOUND_ON = ("error", "command")
_DISCRETISATION = ("series", "expm")
_ATT_REF = ("inner", "flat")
_VEL_FRAME = ("measured", "desired")


def _int_field(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if value < lo:
        raise ParameterError(f"{name} must be >= {lo}, got {value!r}")
    return int(value)


def _vec6(name: str, value, *, positive: bool, allow_inf: bool) -> tuple:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number or a 6-vector, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(6, float(arr))
    if arr.shape != (6,):
        raise ParameterError(f"{name} must be a number or a 6-vector (3 translational, 3 "
                             f"rotational), got shape {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise ParameterError(f"{name} must be {'non-NaN' if allow_inf else 'finite'}, got "
                             f"{arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise ParameterError(f"{name} must be positive, got {arr.tolist()}")
    if not positive and np.any(arr < 0):
        raise ParameterError(f"{name} must be non-negative, got {arr.tolist()}")
    return tuple(float(a) for a in arr)


def _choice(name: str, value, allowed: tuple) -> str:
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {', '.join(map(repr, allowed))}, "
                             f"got {value!r}")
    return value


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the velocity-loop MPC and of how the cascade uses its output.

    Vector fields take a number (all six channels) or a 6-vector ordered
    ``[vx, vy, vz, p, q, r]`` / ``[x, y, z, phi, theta, psi]``. Checked at
    construction; a bad value raises :class:`~mpcbench.ParameterError` naming the field.
    Presets: :meth:`seed` (the seed's numbers) and :meth:`tuned` (``docs/tuning.md``).
    """

    #: prediction horizon N_p (steps of ``sample_time``). Seed: 5.
    prediction_horizon: int = 5
    #: control horizon N_c (moves; 1 <= N_c <= N_p). Seed: 5. The QP has 6 N_c variables.
    control_horizon: int = 5
    #: sampling time T_s of the MPC (s). Seed: 0.01.
    sample_time: float = 0.01
    #: state weights Q on eta_e = [X_e (m); delta_e (rad)]: 1/m^2 and 1/rad^2, >= 0.
    #: Seed: (10, 10, 10, 1, 1, 1).
    q: tuple = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
    #: increment weights R on d vartheta_e: (s/m)^2 and (s/rad)^2 per step, > 0. Seed: 0.1.
    r: tuple = (0.1,) * 6
    #: velocity bound |vartheta| <= bound (m/s, m/s, m/s, rad/s, rad/s, rad/s); inf = none.
    #: Not in the seed: 6 m/s and 3 rad/s (documented choice).
    velocity_bound: tuple = (6.0, 6.0, 6.0, 3.0, 3.0, 3.0)
    #: increment bound |d vartheta_e| <= bound per step (m/s, rad/s); inf = none.
    #: Not in the seed: 1 m/s and 0.5 rad/s per step.
    increment_bound: tuple = (1.0, 1.0, 1.0, 0.5, 0.5, 0.5)
    #: what ``velocity_bound`` limits: ``"error"`` (vartheta_e, the seed's literal
    #: text) or ``"command"`` (vartheta_d + vartheta_e, the velocity actually commanded).
    bound_on: str = "error"
    #: ZOH discretisation: ``"series"`` (exact matrix-exponential series, compiled) or
    #: ``"expm"`` (scipy).
    discretisation: str = "series"
    #: use the MPC's angular channel omega_d + omega_e as the body-rate command of
    #: the rotational SMC (the seed's structure, MODE_RATES); False: the SMC's own
    #: attitude loop makes the rate command (MODE_ATTITUDE).
    rate_command: bool = True
    #: roll/pitch reference of the angular channel: ``"inner"`` (the SMC's last
    #: force-direction attitude) or ``"flat"`` (the tilt that produces m a_ref - G at the
    #: reference yaw).
    attitude_reference: str = "inner"
    #: rotation turning the body-frame velocity command into the inertial command of the SMC:
    #: ``"measured"`` (T of the measured attitude, consistent with the MPC's model X' = T(delta) v)
    #: or ``"desired"`` (T of the reference attitude delta_d).
    velocity_frame: str = "measured"

    def __post_init__(self) -> None:
        np_ = _int_field("prediction_horizon", self.prediction_horizon, 1)
        nc = _int_field("control_horizon", self.control_horizon, 1)
        if nc > np_:
            raise ParameterError(f"control_horizon ({nc}) must not exceed prediction_horizon "
                                 f"({np_})")
        object.__setattr__(self, "prediction_horizon", np_)
        object.__setattr__(self, "control_horizon", nc)
        try:
            ts = float(self.sample_time)
        except (TypeError, ValueError):
            raise ParameterError(f"sample_time must be a number (s), "
                                 f"got {self.sample_time!r}") from None
        if not (math.isfinite(ts) and ts > 0):
            raise ParameterError(f"sample_time must be positive and finite (s), got "
                                 f"{self.sample_time!r}")
        object.__setattr__(self, "sample_time", ts)
        object.__setattr__(self, "q", _vec6("q", self.q, positive=False, allow_inf=False))
        object.__setattr__(self, "r", _vec6("r", self.r, positive=True, allow_inf=False))
        object.__setattr__(self, "velocity_bound", _vec6("velocity_bound", self.velocity_bound,
                                                         positive=True, allow_inf=True))
        object.__setattr__(self, "increment_bound", _vec6("increment_bound", self.increment_bound,
                                                          positive=True, allow_inf=True))
        _choice("bound_on", self.bound_on, _BOUND_ON)
        _choice("discretisation", self.discretisation, _DISCRETISATION)
        if not isinstance(self.rate_command, (bool, np.bool_)):
            raise ParameterError(f"rate_command must be True or False, got {self.rate_command!r}")
        object.__setattr__(self, "rate_command", bool(self.rate_command))
        _choice("attitude_reference", self.attitude_reference, _ATT_REF)
        _choice("velocity_frame", self.velocity_frame, _VEL_FRAME)

    # ----------------------------------------------------------------- presets
    @classmethod
    def seed(cls, **overrides) -> MPCSettings:
        """The seed's MPC: N_p = N_c = 5, T_s = 0.01 s, Q = diag(10, 10, 10, 1, 1, 1), R = 0.1 I,
        the angular channel as the body-rate command, bounds on the error velocity
        (the seed's text) at the documented values 6 m/s, 3 rad/s, 1 m/s and 0.5 rad/s per step."""
        return cls(**overrides)

    @classmethod
    def tuned(cls, **overrides) -> MPCSettings:
        """Separated in bandwidth, still 30 variables and the seed's structure (``docs/tuning.md``).

        N_p = 100 (1 s), N_c = 5, Q as the seed, R = diag(100, 100, 100, 0.1, 0.1, 0.1):
        unconstrained poles at hover -1.9 and -20.5 1/s (position channel, slower than the
        SMC velocity loop) and -17 +/- 15j 1/s (attitude channel, about half the rotational
        SMC's bandwidth); bounds on the absolute command; the angular channel is the
        body-rate command; roll/pitch reference from the SMC's force direction.
        """
        base: dict[str, Any] = {"prediction_horizon": 100, "control_horizon": 5,
                                "q": (10.0, 10.0, 10.0, 1.0, 1.0, 1.0),
                                "r": (100.0, 100.0, 100.0, 0.1, 0.1, 0.1), "bound_on": "command",
                                "rate_command": True, "attitude_reference": "inner",
                                "velocity_frame": "measured"}
        base.update(overrides)
        return cls(**base)

    # ------------------------------------------------------------------- views
    @property
    def n_variables(self) -> int:
        """Decision variables, 6 N_c."""
        return 6 * self.control_horizon

    @property
    def n_rows(self) -> int:
        """Constraint rows, 12 N_c (velocity rows, then increment rows)."""
        return 12 * self.control_horizon

    def replace(self, **changes) -> MPCSettings:
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    def describe(self) -> dict[str, Any]:
        """The settings as plain data (tuples as lists), for results."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out
