"""The MPC's operating point on the reference: the desired pose and velocity of one step.

:func:`operating_point` turns one sample of the reference (position, velocity, acceleration,
jerk, yaw, yaw rate) into the cascade's ``(X_ref, V_ref, a_ref, delta_d, vartheta_d, psi_d')``
(``mpcbench.control.cascade``, module doc item 1); :func:`_pose_error` is the MPC's error
state; :class:`_ReferenceCache` samples a reference on the controller's time grid in chunks.
"""

from __future__ import annotations

import math

import numpy as np

from mpcbench.model.kinematics import body_rates, flat_attitude, nb_rotation, nb_wrap_angle
from mpcbench.model.references import Reference, RefSample

__all__ = ["operating_point"]


def operating_point(sample: tuple, gravity: float, attitude: tuple[float, float] | None,
                    Td: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """``(X_ref, V_ref, a_ref, delta_d, vartheta_d, psi_d')`` of one step (module doc, item 1).

    ``sample`` is ``(pos, vel, acc, jerk, yaw, yaw_rate)`` of the reference; ``attitude`` the
    roll/pitch reference, or None for the flat attitude; ``Td`` (3, 3) receives
    ``T(delta_d)``.
    """
    pos, vel, acc, jerk, psi, dpsi = sample
    phi_f, theta_f, dphi, dtheta = flat_attitude(acc, jerk, psi, dpsi, gravity)
    phi_d, theta_d = (phi_f, theta_f) if attitude is None else attitude
    delta_d = np.array([phi_d, theta_d, psi])
    nb_rotation(phi_d, theta_d, psi, Td)
    vd = np.empty(6)
    vd[:3] = Td.T @ vel
    vd[3:] = body_rates(math.cos(phi_d), math.sin(phi_d), math.cos(theta_d), math.sin(theta_d),
                        dphi, dtheta, dpsi)
    return pos, vel, acc, delta_d, vd, dpsi


def _pose_error(state: np.ndarray, pos: np.ndarray, delta_d: np.ndarray) -> np.ndarray:
    """``eta_e = [X - X_ref; wrap(delta - delta_d)]``."""
    eta_e = np.empty(6)
    eta_e[:3] = state[:3] - pos
    for i in range(3):
        eta_e[3 + i] = nb_wrap_angle(state[3 + i] - delta_d[i])
    return eta_e


class _ReferenceCache:
    """Samples of a reference on the controller's time grid, evaluated in chunks.

    ``Reference.evaluate`` is vectorised; calling it once per step for one time
    costs more than the QP build. Times off the grid ``k * period`` are
    evaluated directly.
    """

    def __init__(self, period: float, chunk: int = 1000) -> None:
        self.period = period
        self.chunk = chunk
        self.reference: Reference | None = None
        self.k0 = 0
        self.sample: RefSample | None = None

    def reset(self, reference: Reference) -> None:
        self.reference = reference
        self.sample = None

    def __call__(self, t: float, reference: Reference):
        """(pos, vel, acc, jerk, yaw, yaw_rate) at ``t``."""
        k = round(t / self.period)
        if reference is not self.reference or abs(k * self.period - t) > 1e-9 * max(1.0, abs(t)):
            r = reference.evaluate(t)
            return r.pos[0], r.vel[0], r.acc[0], r.jerk[0], float(r.yaw[0]), float(r.yaw_rate[0])
        if self.sample is None or not (self.k0 <= k < self.k0 + self.chunk):
            self.k0 = k
            self.sample = reference.evaluate((k + np.arange(self.chunk)) * self.period)
        i = k - self.k0
        r = self.sample
        return r.pos[i], r.vel[i], r.acc[i], r.jerk[i], float(r.yaw[i]), float(r.yaw_rate[i])
