"""Physical parameters of the quadrotor, and their packed layout for the compiled kernels.

A plain frozen dataclass with the unit beside every number, checked when built.
The plant's true parameters and the parameters a controller believes in are two
separate :class:`QuadrotorParams` objects (the seed's robustness study changes
only the latter, see :meth:`QuadrotorParams.scaled`).

Values the seed gives: m, I, l, g. Values it does not give (documented choices,
see ``docs/deviations.md``): kappa, k, the rotor thrust limits and the motor
time constant.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, cast

import numba as nb
import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.validation import check_positive

__all__ = ["PARAMS_LEN", "P_ARM", "P_FMAX", "P_FMIN", "P_G", "P_I", "P_IINV", "P_KAPPA", "P_MASS",
           "P_TAU", "QuadrotorParams"]

# Layout of QuadrotorParams.as_array(), the parameters the compiled kernels read:
# mass | inertia (3x3, row-major) | inverse inertia (3x3) | arm, kappa, gravity,
# thrust_min, thrust_max, motor_time_constant
P_MASS, P_I, P_IINV, P_ARM, P_KAPPA, P_G, P_FMIN, P_FMAX, P_TAU = 0, 1, 10, 19, 20, 21, 22, 23, 24
PARAMS_LEN = 25


def rotor_torques(f1: Any, f2: Any, f3: Any, f4: Any, l: Any, k: Any) -> tuple:
    """The seed's mixer: body torques ``(l (F4 - F2), l (F1 - F3), kappa (F4 + F2 - F3 - F1))``
    of rotor thrusts ``F1..F4`` with arm ``l`` and drag-to-thrust ratio ``k`` (plain arithmetic:
    it serves floats, numpy arrays and CasADi expressions; ``nb_rotor_torques`` is compiled)."""
    return l * (f4 - f2), l * (f1 - f3), k * (f4 + f2 - f3 - f1)


nb_rotor_torques = nb.njit(cache=True, nogil=True)(rotor_torques)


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
    #: (principal moments) or a 3x3 symmetric positive-definite matrix.
    #: Seed: diag(0.03, 0.03, 0.04).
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
        check_positive("mass", self.mass)
        object.__setattr__(self, "inertia", self._check_inertia(self.inertia))
        check_positive("arm_length", self.arm_length)
        check_positive("gravity", self.gravity, allow_zero=True)
        check_positive("kappa", self.kappa)
        check_positive("thrust_coefficient", self.thrust_coefficient)
        check_positive("thrust_min", self.thrust_min, allow_zero=True)
        thrust_max = self.thrust_max
        if thrust_max is None:
            thrust_max = 2.5 * self.mass * self.gravity / 4.0
            object.__setattr__(self, "thrust_max", thrust_max)
        check_positive("thrust_max", thrust_max)
        if thrust_max <= self.thrust_min:
            raise ParameterError(f"thrust_max ({thrust_max:g} N) must exceed thrust_min "
                                 f"({self.thrust_min:g} N)")
        check_positive("motor_time_constant", self.motor_time_constant, allow_zero=True)
        for name in ("mass", "arm_length", "gravity", "kappa", "thrust_coefficient", "thrust_min",
                     "thrust_max", "motor_time_constant"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @staticmethod
    def _check_inertia(value) -> tuple:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape == (3,):
            arr = np.diag(arr)
        if arr.shape != (3, 3):
            raise ParameterError(f"inertia must be a 3-vector or a 3x3 matrix (kg m^2), got shape "
                                 f"{arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ParameterError("inertia must be finite")
        if np.max(np.abs(arr - arr.T)) > 1e-12 * max(1.0, np.max(np.abs(arr))):
            raise ParameterError("inertia must be symmetric")
        eig = np.linalg.eigvalsh(arr)
        if eig[0] <= 0:
            raise ParameterError(f"inertia must be positive definite, smallest eigenvalue "
                                 f"{eig[0]:g}")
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
        """4x4 map from rotor thrusts (N) to [collective thrust (N), Mx, My, Mz (N m)]
        (:func:`rotor_torques` applied to each rotor alone)."""
        l, k = self.arm_length, self.kappa
        cols = [rotor_torques(e[0], e[1], e[2], e[3], l, k) for e in np.eye(4)]
        return np.vstack([np.ones(4), np.array(cols).T])

    def yaw_authority(self, collective: float | None = None) -> float:
        """Largest |Mz| (N m) available at ``collective`` thrust (default hover) with zero
        roll/pitch torque."""
        f = self.mass * self.gravity if collective is None else float(collective)
        # Mz = kappa (b - a) with b = F2 + F4, a = F1 + F3, a + b = f, each pair in
        # [2 Fmin, 2 Fmax].
        b = min(f - 2 * self.thrust_min, 2 * cast(float, self.thrust_max))  # float after init
        return self.kappa * max(2 * b - f, 0.0)

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> QuadrotorParams:
        """A copy with the mass and the inertia multiplied by the given factors (e.g. 1.2 for
        +20 %)."""
        return dataclasses.replace(self, mass=self.mass * mass,
                                   inertia=tuple(tuple(v * inertia for v in row)
                                                 for row in self.inertia),
                                   thrust_max=self.thrust_max)

    def rotor_speeds(self, thrusts) -> np.ndarray:
        """Rotor speeds H_i = sqrt(F_i / k) (rad/s) for rotor thrusts F_i (N)."""
        return np.sqrt(np.maximum(np.asarray(thrusts, dtype=np.float64), 0.0)
                       / self.thrust_coefficient)

    def as_array(self) -> np.ndarray:
        """Packed float64 array for the compiled kernels (layout: the ``P_*`` offsets above)."""
        I = self.inertia_matrix
        out = np.empty(PARAMS_LEN)
        out[P_MASS] = self.mass
        out[P_I:P_I + 9] = I.ravel()
        out[P_IINV:P_IINV + 9] = np.linalg.inv(I).ravel()
        out[P_ARM], out[P_KAPPA], out[P_G] = self.arm_length, self.kappa, self.gravity
        out[P_FMIN], out[P_FMAX], out[P_TAU] = (self.thrust_min, self.thrust_max,
                                                self.motor_time_constant)
        return out
