"""Measurements and state estimation between the plant and the controllers.

A :class:`SensorModel` says what the controllers see instead of the true state: every inner
step ``k`` (the simulator's ``dt``) the sensors measure the state of step ``k - delay`` with
additive, seeded Gaussian noise per channel (position and velocity in the inertial frame, ZYX
Euler angles, body rates); an estimator turns the measurements into the 12-state the SMC and the
outer controller use.

Estimators:

- ``"kalman"``: a linear Kalman filter per inertial axis on position and velocity (a double
  integrator, state ``[p, v]``), driven by the acceleration the controller's own thrust command
  produces at the estimated attitude, ``a = T(delta_hat) [0, 0, f / m] - g e3``, with ``f`` the
  collective of the (saturated) rotor thrust commands passed through the believed motor lag. The
  process noise is piecewise-constant white acceleration of standard deviation
  ``acceleration_noise`` per step, plus ``g sigma_attitude`` on the horizontal axes (the
  acceleration error that the attitude noise makes). The filter runs at the measurement's time,
  ``k - delay``; its mean is predicted forward over the last ``delay`` steps with the stored
  acceleration inputs (delay compensation). Attitude and body rates are the measured ones.
- ``"none"``: the controllers see the (delayed, noisy) measurement itself.

Before the first delayed measurement arrives (``k < delay``) the filter holds the measurement of
the initial state. The noise of a run is drawn up front from ``numpy.random.default_rng([seed,
NOISE_STREAM])``, one row of 12 standard normals per inner step (same seed, same run).

The compiled kernels (``nb_observe``, ``nb_accel_input``) keep their state in one float array,
``SensorModel.initial_state``; the simulator calls them inside its inner loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import nb_rotation
from mpcbench.model.params import P_G, P_MASS, P_TAU
from mpcbench.model.validation import check_positive

__all__ = ["ESTIMATORS", "KS_COV", "KS_LEN", "NOISE_STREAM", "SP_LEN", "SensorModel",
           "nb_accel_input", "nb_observe"]

#: the estimators a :class:`SensorModel` can name
ESTIMATORS = ("kalman", "none")
#: second entry of the noise generator's seed sequence (the first is the run's seed)
NOISE_STREAM = 0x5E5

# packed sensor parameters: sigma (12, in the measurement layout pos | att | inertial vel |
# rates) | delay (steps) | kalman (1.0) or none (0.0) | acceleration_noise (m/s^2)
SP_SIGMA, SP_DELAY, SP_KALMAN, SP_ACC = 0, 12, 13, 14
SP_LEN = 15
# packed estimator state: filter mean p (3) | v (3) | covariance per axis (p00, p01, p11) x 3 |
# filter time index | believed rotor thrusts after the motor lag (4)
KS_P, KS_V, KS_COV, KS_T, KS_F = 0, 3, 6, 15, 16
KS_LEN = 20


@dataclass(frozen=True)
class SensorModel:
    """Noise (standard deviations per channel), delay and the estimator (see the module doc)."""

    #: position noise (m, inertial, each axis)
    position: float = 0.0
    #: velocity noise (m/s, inertial, each axis)
    velocity: float = 0.0
    #: ZYX Euler angle noise (rad, each angle)
    attitude: float = 0.0
    #: body-rate noise (rad/s, each axis)
    rates: float = 0.0
    #: measurement delay in inner steps (of the simulator's dt)
    delay: int = 0
    #: "kalman" or "none"
    estimator: str = "kalman"
    #: the Kalman filter's process noise floor (m/s^2, white acceleration per step)
    acceleration_noise: float = 0.5

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "attitude", "rates"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name),
                                                          allow_zero=True))
        if not isinstance(self.delay, (int, np.integer)) or isinstance(self.delay, bool) \
                or self.delay < 0:
            raise ParameterError(f"delay must be a non-negative integer number of steps, got "
                                 f"{self.delay!r}")
        object.__setattr__(self, "delay", int(self.delay))
        if self.estimator not in ESTIMATORS:
            raise ParameterError(f"estimator must be one of {', '.join(map(repr, ESTIMATORS))}, "
                                 f"got {self.estimator!r}")
        object.__setattr__(self, "acceleration_noise",
                           check_positive("acceleration_noise", self.acceleration_noise))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SensorModel:
        """From a study's ``sensors`` table (unknown keys: ParameterError naming them)."""
        import dataclasses

        known = {f.name for f in dataclasses.fields(cls)}
        for k, v in d.items():
            if k not in known:
                raise ParameterError(f"unknown sensor key '{k}' (keys: {', '.join(sorted(known))})")
            if k != "estimator" and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ParameterError(f"{k} must be a number, got {v!r}")
        return cls(**d)

    @property
    def sigma(self) -> np.ndarray:
        """(12,) noise standard deviations in the measurement layout pos | att | vel | rates."""
        return np.repeat([self.position, self.attitude, self.velocity, self.rates], 3)

    def as_array(self) -> np.ndarray:
        out = np.zeros(SP_LEN)
        out[SP_SIGMA:SP_SIGMA + 12] = self.sigma
        out[SP_DELAY] = self.delay
        out[SP_KALMAN] = 1.0 if self.estimator == "kalman" else 0.0
        out[SP_ACC] = self.acceleration_noise
        return out

    def noise(self, n: int, seed: int) -> np.ndarray:
        """(n, 12) measurement noise of one run, seeded (see the module doc)."""
        rng = np.random.default_rng([int(seed), NOISE_STREAM])
        return rng.standard_normal((n, 12)) * self.sigma

    def initial_state(self, hover_thrust: float) -> np.ndarray:
        """The estimator's packed state before :func:`nb_observe` at step 0."""
        ks = np.zeros(KS_LEN)
        ks[KS_T] = -1.0
        ks[KS_F:KS_F + 4] = hover_thrust
        return ks

    def describe(self) -> dict[str, Any]:
        return {"position": self.position, "velocity": self.velocity, "attitude": self.attitude,
                "rates": self.rates, "delay": self.delay, "estimator": self.estimator,
                "acceleration_noise": self.acceleration_noise}


_jit = nb.njit(cache=True, nogil=True)


@_jit
def _measure(xlog, noise, j, z):
    """Measurement of step j into z (12: pos | att | inertial vel | rates)."""
    T = np.empty((3, 3))
    x = xlog[j]
    nb_rotation(x[3], x[4], x[5], T)
    for i in range(3):
        z[i] = x[i] + noise[j, i]
        z[3 + i] = x[3 + i] + noise[j, 3 + i]
        z[6 + i] = T[i, 0] * x[6] + T[i, 1] * x[7] + T[i, 2] * x[8] + noise[j, 6 + i]
        z[9 + i] = x[9 + i] + noise[j, 9 + i]


@_jit
def _predict(ks, a, dt, q):
    """One Kalman prediction over dt with accelerations a (3) and process noise variances q (3)."""
    for i in range(3):
        ks[KS_P + i] += dt * ks[KS_V + i] + 0.5 * dt * dt * a[i]
        ks[KS_V + i] += dt * a[i]
        c = KS_COV + 3 * i
        p00, p01, p11 = ks[c], ks[c + 1], ks[c + 2]
        ks[c] = p00 + 2.0 * dt * p01 + dt * dt * p11 + q[i] * dt ** 4 / 4.0
        ks[c + 1] = p01 + dt * p11 + q[i] * dt ** 3 / 2.0
        ks[c + 2] = p11 + q[i] * dt * dt


@_jit
def _update(ks, z, rp, rv):
    """Kalman update with position z[0:3] and velocity z[6:9] (variances rp, rv)."""
    for i in range(3):
        c = KS_COV + 3 * i
        p00, p01, p11 = ks[c], ks[c + 1], ks[c + 2]
        s00, s01, s11 = p00 + rp, p01, p11 + rv
        det = s00 * s11 - s01 * s01
        i00, i01, i11 = s11 / det, -s01 / det, s00 / det
        # K = P S^-1
        k00 = p00 * i00 + p01 * i01
        k01 = p00 * i01 + p01 * i11
        k10 = p01 * i00 + p11 * i01
        k11 = p01 * i01 + p11 * i11
        ep, ev = z[i] - ks[KS_P + i], z[6 + i] - ks[KS_V + i]
        ks[KS_P + i] += k00 * ep + k01 * ev
        ks[KS_V + i] += k10 * ep + k11 * ev
        # P <- (I - K) P
        ks[c] = (1.0 - k00) * p00 - k01 * p01
        ks[c + 1] = (1.0 - k00) * p01 - k01 * p11
        ks[c + 2] = -k10 * p01 + (1.0 - k11) * p11


@_jit
def nb_observe(k, xlog, noise, ulog, sp, pb, dt, ks, est):
    """The estimate of step ``k`` (12-state, body velocity) into ``est``; rows ``0..k`` of
    ``xlog`` are the true states, rows ``0..k-1`` of ``ulog`` the acceleration inputs."""
    z = np.empty(12)
    j = k - int(sp[SP_DELAY])
    if j < 0:
        j = 0
    kalman = sp[SP_KALMAN] > 0.5
    # measurement variances, floored at (1e-6)^2 so that the filter stays well defined without
    # noise (its process noise has rank one per axis)
    rp, rv = max(sp[SP_SIGMA] ** 2, 1e-12), max(sp[SP_SIGMA + 6] ** 2, 1e-12)
    if kalman:
        ga = pb[P_G] * sp[SP_SIGMA + 3]
        qa = sp[SP_ACC] ** 2
        gz = ga * sp[SP_SIGMA + 3]
        q = np.array([qa + ga * ga, qa + ga * ga, qa + gz * gz])
        if ks[KS_T] < 0:  # first measurement: the filter starts at it
            _measure(xlog, noise, 0, z)
            for i in range(3):
                ks[KS_P + i], ks[KS_V + i] = z[i], z[6 + i]
                ks[KS_COV + 3 * i], ks[KS_COV + 3 * i + 1], ks[KS_COV + 3 * i + 2] = rp, 0.0, rv
            ks[KS_T] = 0.0
        ft = int(ks[KS_T])
        while ft < j:
            _predict(ks, ulog[ft], dt, q)
            ft += 1
            _measure(xlog, noise, ft, z)
            _update(ks, z, rp, rv)
        ks[KS_T] = ft
    _measure(xlog, noise, j, z)
    for i in range(3):
        est[3 + i] = z[3 + i]
        est[9 + i] = z[9 + i]
    V = np.empty(3)
    if kalman:
        p = np.empty(3)
        for i in range(3):
            p[i], V[i] = ks[KS_P + i], ks[KS_V + i]
        for m in range(j, k):  # predict the mean over the delay
            for i in range(3):
                p[i] += dt * V[i] + 0.5 * dt * dt * ulog[m, i]
                V[i] += dt * ulog[m, i]
        for i in range(3):
            est[i] = p[i]
    else:
        for i in range(3):
            est[i], V[i] = z[i], z[6 + i]
    T = np.empty((3, 3))
    nb_rotation(est[3], est[4], est[5], T)
    for i in range(3):  # body velocity v = T' V
        est[6 + i] = T[0, i] * V[0] + T[1, i] * V[1] + T[2, i] * V[2]


@_jit
def nb_accel_input(k, Fc, est, pb, dt, ks, ulog, sp_att):
    """Row ``k`` of ``ulog``: the inertial acceleration the thrust commands ``Fc`` (4) give at the
    estimated attitude, through the believed motor lag (state in ``ks``); ``sp_att`` is the
    attitude noise's standard deviation (rad)."""
    tau = pb[P_TAU]
    f = 0.0
    if tau > 0:
        lag = math.exp(-dt / tau)
        avg = tau / dt * (1.0 - lag)
        for i in range(4):
            f += Fc[i] + (ks[KS_F + i] - Fc[i]) * avg
            ks[KS_F + i] = Fc[i] + (ks[KS_F + i] - Fc[i]) * lag
    else:
        for i in range(4):
            f += Fc[i]
            ks[KS_F + i] = Fc[i]
    T = np.empty((3, 3))
    nb_rotation(est[3], est[4], est[5], T)
    m = pb[P_MASS]
    for i in range(3):
        ulog[k, i] = T[i, 2] * f / m
    # the attitude noise tilts the modelled thrust: cos of a noisy angle is on average
    # exp(-sigma^2 / 2) smaller, corrected to first order in sigma^2 (two angles)
    s2 = sp_att * sp_att
    ulog[k, 2] += pb[P_G] * s2 - pb[P_G]
