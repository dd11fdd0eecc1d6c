"""Physical parameters of the quadrotor and gains of the SMC inner loop.

Plain frozen dataclasses with the unit beside every number, checked when built.
The plant's true parameters and the parameters a controller believes in are two
separate :class:`QuadrotorParams` objects (the seed's robustness study changes
only the latter, see :meth:`QuadrotorParams.scaled`).

Values the seed gives: m, I, l, g. Values it does not give (documented choices,
see ``docs/deviations.md``): kappa, k, the rotor thrust limits and the motor
time constant.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .errors import ParameterError

__all__ = ["QuadrotorParams", "SMCGains", "N_STATE"]

#: state layout: x, y, z (m, inertial) | phi, theta, psi (rad, ZYX Euler) |
#: vx, vy, vz (m/s, body frame, X' = T v) | p, q, r (rad/s, body rates)
N_STATE = 12


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ParameterError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite, got {value!r}")
    return v


def _vec3(name: str, value, *, positive: bool = False, allow_zero: bool = True) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ParameterError(f"{name} must be a scalar or a 3-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    if positive and (np.any(arr < 0) or (not allow_zero and np.any(arr == 0))):
        raise ParameterError(f"{name} must be {'non-negative' if allow_zero else 'positive'}, got {arr.tolist()}")
    return tuple(float(a) for a in arr)


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body quadrotor in the seed's '+' layout.

    The seed's mixer ``M_f = [l (F4 - F2), l (F1 - F3), kappa (F4 + F2 - F3 - F1)]``
    places rotor 1 at (-l, 0), rotor 2 at (0, -l), rotor 3 at (+l, 0) and rotor 4
    at (0, +l) in the body x-y plane (z up), rotors 2 and 4 spinning so that
    their drag torque is +kappa F about body z.
    """

    #: mass (kg). Seed: 1.44.
    mass: float = 1.44
    #: inertia about the centre of mass in the body frame (kg m^2): a 3-vector
    #: (principal moments) or a 3x3 symmetric positive-definite matrix. Seed: diag(0.03, 0.03, 0.04).
    inertia: tuple = (0.03, 0.03, 0.04)
    #: arm length, centre to rotor axis (m). Seed: 0.2.
    arm_length: float = 0.2
    #: gravitational acceleration (m/s^2). Seed: 9.81.
    gravity: float = 9.81
    #: rotor drag-to-thrust ratio (m): yaw torque per newton of thrust. Not in the
    #: seed; 0.016 m is typical of 10-inch propellers (yaw authority ~0.23 N m at hover).
    kappa: float = 0.016
    #: thrust coefficient k in F_i = k H_i^2 (N s^2/rad^2). Not in the seed; 3e-6
    #: puts hover at about 1085 rad/s (10,400 rpm).
    thrust_coefficient: float = 3.0e-6
    #: minimum rotor thrust (N). Not in the seed: rotors do not reverse.
    thrust_min: float = 0.0
    #: maximum rotor thrust (N). Not in the seed; None means 2.5 m g / 4
    #: (thrust-to-weight ratio 2.5), i.e. 8.83 N for the seed's mass.
    thrust_max: float | None = None
    #: first-order motor time constant (s); 0 disables the lag (the seed has none).
    motor_time_constant: float = 0.0

    def __post_init__(self) -> None:
        _positive("mass", self.mass)
        object.__setattr__(self, "inertia", self._check_inertia(self.inertia))
        _positive("arm_length", self.arm_length)
        _positive("gravity", self.gravity, allow_zero=True)
        _positive("kappa", self.kappa)
        _positive("thrust_coefficient", self.thrust_coefficient)
        _positive("thrust_min", self.thrust_min, allow_zero=True)
        if self.thrust_max is None:
            object.__setattr__(self, "thrust_max", 2.5 * self.mass * self.gravity / 4.0)
        _positive("thrust_max", self.thrust_max)
        if self.thrust_max <= self.thrust_min:
            raise ParameterError(f"thrust_max ({self.thrust_max:g} N) must exceed thrust_min ({self.thrust_min:g} N)")
        _positive("motor_time_constant", self.motor_time_constant, allow_zero=True)
        for name in ("mass", "arm_length", "gravity", "kappa", "thrust_coefficient", "thrust_min",
                     "thrust_max", "motor_time_constant"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @staticmethod
    def _check_inertia(value) -> tuple:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape == (3,):
            arr = np.diag(arr)
        if arr.shape != (3, 3):
            raise ParameterError(f"inertia must be a 3-vector or a 3x3 matrix (kg m^2), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ParameterError("inertia must be finite")
        if np.max(np.abs(arr - arr.T)) > 1e-12 * max(1.0, np.max(np.abs(arr))):
            raise ParameterError("inertia must be symmetric")
        eig = np.linalg.eigvalsh(arr)
        if eig[0] <= 0:
            raise ParameterError(f"inertia must be positive definite, smallest eigenvalue {eig[0]:g}")
        return tuple(tuple(float(v) for v in row) for row in arr)

    # ------------------------------------------------------------------ views
    @property
    def inertia_matrix(self) -> np.ndarray:
        """Inertia as a 3x3 array (kg m^2)."""
        return np.array(self.inertia)

    @property
    def hover_thrust(self) -> float:
        """Thrust per rotor at hover, m g / 4 (N)."""
        return self.mass * self.gravity / 4.0

    @property
    def mixer(self) -> np.ndarray:
        """4x4 map from rotor thrusts (N) to [collective thrust (N), Mx, My, Mz (N m)]."""
        l, k = self.arm_length, self.kappa
        return np.array([[1.0, 1.0, 1.0, 1.0],
                         [0.0, -l, 0.0, l],
                         [l, 0.0, -l, 0.0],
                         [-k, k, -k, k]])

    def yaw_authority(self, collective: float | None = None) -> float:
        """Largest |Mz| (N m) available at ``collective`` thrust (default hover) with zero roll/pitch torque."""
        f = self.mass * self.gravity if collective is None else float(collective)
        # Mz = kappa (b - a) with b = F2 + F4, a = F1 + F3, a + b = f, each pair in [2 Fmin, 2 Fmax].
        b = min(f - 2 * self.thrust_min, 2 * self.thrust_max)
        return self.kappa * max(2 * b - f, 0.0)

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> "QuadrotorParams":
        """A copy with the mass and the inertia multiplied by the given factors (e.g. 1.2 for +20 %)."""
        return dataclasses.replace(self, mass=self.mass * mass,
                                   inertia=tuple(tuple(v * inertia for v in row) for row in self.inertia),
                                   thrust_max=self.thrust_max)

    def rotor_speeds(self, thrusts) -> np.ndarray:
        """Rotor speeds H_i = sqrt(F_i / k) (rad/s) for rotor thrusts F_i (N)."""
        return np.sqrt(np.maximum(np.asarray(thrusts, dtype=np.float64), 0.0) / self.thrust_coefficient)

    def as_array(self) -> np.ndarray:
        """Packed float64 array for the compiled kernels (layout in :mod:`mpcbench.plant`)."""
        I = self.inertia_matrix
        return np.concatenate([[self.mass], I.ravel(), np.linalg.inv(I).ravel(),
                               [self.arm_length, self.kappa, self.gravity, self.thrust_min,
                                self.thrust_max, self.motor_time_constant]])


Switching = Literal["sat", "sign"]


@dataclass(frozen=True)
class SMCGains:
    """Gains of the sliding-mode inner loop (see ``docs/deviations.md`` for the law).

    Translational channel (inertial velocity V = T v, error e_v = V_d - V):
    ``s_v = e_v + Lambda_v int e_v``,
    ``F_des = m (a_d + Lambda_v e_v + K_v sw(s_v)) - G``.
    Rotational channel (body rates, error e_w = w_d - w):
    ``s_w = e_w + Lambda_w int e_w``,
    ``M = I (Lambda_w e_w + K_w sw(s_w)) + w x I w``,
    with ``sw(s) = sat(s / Phi)`` or ``sign(s)``.
    """

    #: translational surface slope Lambda_v (1/s)
    lambda_v: tuple = (2.0, 2.0, 2.0)
    #: translational switching gain K_v (m/s^2 of robust authority, multiplied by m)
    k_v: tuple = (5.0, 5.0, 5.0)
    #: translational boundary layer Phi_v (m/s)
    phi_v: tuple = (0.1, 0.1, 0.1)
    #: rotational surface slope Lambda_w (1/s)
    lambda_w: tuple = (2.0, 2.0, 2.0)
    #: rotational switching gain K_w (rad/s^2, multiplied by I)
    k_w: tuple = (5.0, 5.0, 5.0)
    #: rotational boundary layer Phi_w (rad/s)
    phi_w: tuple = (0.1, 0.1, 0.1)
    #: switching function: "sat" (boundary layer) or "sign" (discontinuous)
    switching: str = "sat"
    #: proportional attitude loop (roll, pitch, yaw) producing the body-rate command (1/s)
    attitude_gain: tuple = (15.0, 15.0, 15.0)
    #: largest tilt the translational loop may demand (rad)
    max_tilt: float = 0.6
    #: bound on |int e_v| per axis (m): anti-windup of the translational integral
    integral_limit_v: float = 2.0
    #: bound on |int e_w| per axis (rad): anti-windup of the rotational integral
    integral_limit_w: float = 0.5

    def __post_init__(self) -> None:
        for name in ("lambda_v", "k_v", "lambda_w", "k_w", "attitude_gain"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name), positive=True))
        for name in ("phi_v", "phi_w"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name), positive=True, allow_zero=False))
        if self.switching not in ("sat", "sign"):
            raise ParameterError(f"switching must be 'sat' or 'sign', got {self.switching!r}")
        mt = _positive("max_tilt", self.max_tilt)
        if mt >= math.pi / 2:
            raise ParameterError(f"max_tilt must be below pi/2 rad, got {self.max_tilt!r}")
        object.__setattr__(self, "max_tilt", mt)
        object.__setattr__(self, "integral_limit_v", _positive("integral_limit_v", self.integral_limit_v, allow_zero=True))
        object.__setattr__(self, "integral_limit_w", _positive("integral_limit_w", self.integral_limit_w, allow_zero=True))

    @classmethod
    def seed(cls, **overrides) -> "SMCGains":
        """The seed's gains exactly: Lambda = 2, K = 5, Phi = 0.1 in both loops."""
        return cls(**overrides)

    @classmethod
    def tuned(cls, **overrides) -> "SMCGains":
        """Gains separated in bandwidth (see ``docs/tuning.md``)."""
        base = dict(lambda_v=1.0, k_v=4.0, phi_v=2.0, lambda_w=2.0, k_w=20.0, phi_w=0.5,
                    attitude_gain=(15.0, 15.0, 8.0))
        base.update(overrides)
        return cls(**base)

    def as_array(self) -> np.ndarray:
        """Packed float64 array for the compiled kernels (layout in :mod:`mpcbench.smc`)."""
        return np.concatenate([self.lambda_v, self.k_v, self.phi_v, self.lambda_w, self.k_w, self.phi_w,
                               self.attitude_gain,
                               [1.0 if self.switching == "sign" else 0.0, self.max_tilt,
                                self.integral_limit_v, self.integral_limit_w]])
