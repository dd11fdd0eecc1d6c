"""Online estimate of a disturbance force and torque for offset-free NMPC."""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from mpcbench.control.nmpc.formulation import NMPCFormulation
from mpcbench.control.nmpc.model import ND
from mpcbench.model.kinematics import rotation_matrix

__all__ = ["DisturbanceEstimator"]


class DisturbanceEstimator:
    """Online estimate of a disturbance force (inertial) and torque (body) for offset-free NMPC.

    The augmented prediction model is the NMPC's own one-interval model with a
    constant disturbance, ``x+ = F(x, u, d)``, ``d+ = d`` (the "input disturbance"
    model of offset-free MPC: Pannocchia & Rawlings, *Disturbance models for
    offset-free model-predictive control*, AIChE J. 49(2), 2003; Maeder, Borrelli &
    Morari, *Linear offset-free model predictive control*, Automatica 45(10), 2009;
    for the nonlinear case Morari & Maeder, *Nonlinear offset-free model predictive
    control*, Automatica 48(9), 2012). The full state is measured, so the state
    estimate is the measurement and only ``d`` is observed, by the one-step
    prediction error of the velocities (a discrete disturbance observer)::

        x_pred = F(x_{k-1}, u_{k-1}, d_{k-1})
        F_d <- F_d + g_F m (T(x_k) v_k - T(x_pred) v_pred) / h      (inertial velocity error)
        M_d <- M_d + g_M I (omega_k - omega_pred) / h                (body-rate error)

    with the believed ``m`` and ``I``. The inertial velocity depends on the force
    as ``h / m`` over one interval, so for a constant disturbance the force error
    shrinks by ``1 - g_F`` per step (to first order in ``h`` for the torque): a
    first-order low-pass of the generalised force implied by the prediction error,
    with gain ``g = 1 - exp(-h / tau)``, i.e. time constant ``tau``
    (``disturbance_tau_force`` 0.15 s and ``disturbance_tau_torque`` 0.05 s by
    default: 3 NMPC steps and 1, gains 0.28 and 0.63 at h = 0.05 s; the torque is
    the fast channel, and its lag dominates the error under the seed's
    2-3 rad/s torques: tau_torque 0.1 s gives 0.17 m of RMSE there, 0.05 s 0.12 m). The estimate
    lumps everything the model misses (forces, torques, a wrong believed mass or
    inertia, discretisation error). It is clamped: ``|F_d| <= disturbance_force_limit m g``
    (norm, default 0.5) and ``|M_d,i| <= disturbance_torque_limit`` times the
    torque the rotors can produce about axis ``i`` at hover (roll/pitch
    ``2 l min(F_hover - F_min, F_max - F_hover)``, yaw
    :meth:`QuadrotorParams.yaw_authority`). An update needs the previous sample
    exactly one interval ``h`` before (otherwise, e.g. at the first step, the
    estimate is held).
    """

    def __init__(self, formulation: NMPCFormulation) -> None:
        o, P, h = formulation.options, formulation.params, formulation.h
        self.formulation = formulation
        self.h = h
        self.gain_force = 1.0 - math.exp(-h / o.disturbance_tau_force)
        self.gain_torque = 1.0 - math.exp(-h / o.disturbance_tau_torque)
        self.mass = P.mass
        self.inertia = P.inertia_matrix
        self.force_max = o.disturbance_force_limit * P.mass * P.gravity
        hover = P.hover_thrust
        roll_pitch = 2.0 * P.arm_length * min(hover - P.thrust_min,
                                              cast(float, P.thrust_max) - hover)
        self.torque_max = o.disturbance_torque_limit * np.array([roll_pitch, roll_pitch,
                                                                 P.yaw_authority()])
        self.reset()

    def reset(self) -> None:
        """Zero the estimate and forget the previous sample."""
        self.estimate = np.zeros(ND)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None

    def update(self, t: float, state: np.ndarray) -> np.ndarray:
        """The estimate at ``t`` from the measured ``state`` (and the sample recorded last step)."""
        x = np.asarray(state, dtype=np.float64)
        prev, self._prev = self._prev, None
        if prev is None or not np.all(np.isfinite(x)):
            return self.estimate
        t0, x0, u0 = prev
        if abs(t - t0 - self.h) > 1e-6 * max(1.0, self.h):
            return self.estimate
        xp = np.asarray(self.formulation.Fd(x0, u0, self.estimate)).reshape(-1)
        if not np.all(np.isfinite(xp)):
            return self.estimate
        dV = rotation_matrix(*x[3:6]) @ x[6:9] - rotation_matrix(*xp[3:6]) @ xp[6:9]
        dw = x[9:12] - xp[9:12]
        F = self.estimate[:3] + self.gain_force * self.mass * dV / self.h
        M = self.estimate[3:] + self.gain_torque * (self.inertia @ dw) / self.h
        nF = float(np.linalg.norm(F))
        if nF > self.force_max:
            F = F * (self.force_max / nF)
        M = np.clip(M, -self.torque_max, self.torque_max)
        self.estimate = np.concatenate([F, M])
        return self.estimate

    def record(self, t: float, state: np.ndarray, thrusts: np.ndarray) -> None:
        """Remember the measured state at ``t`` and the thrusts applied from then on."""
        self._prev = (float(t), np.array(state, dtype=np.float64),
                      np.array(thrusts, dtype=np.float64))
