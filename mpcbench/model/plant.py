"""The 6-DoF rigid-body quadrotor: kinematics, Newton-Euler dynamics, RK4.

State (12): ``X = [x, y, z]`` (m, inertial, z up), ``delta = [phi, theta, psi]``
(rad, ZYX Euler angles), ``v = [vx, vy, vz]`` (m/s, **body** frame) and
``omega = [p, q, r]`` (rad/s, body rates). With the seed's matrices:

    X'     = T(psi, theta, phi) v                      (seed's kinematics)
    delta' = R(phi, theta) omega
    m v'   = -m omega x v + rho + T' (G + F_d)         (m X'' = T rho + G + F_d)
    I w'   = -omega x I omega + M_f + M_d              (Newton-Euler, body rates)

with ``rho = [0, 0, sum F_i]``, ``G = [0, 0, -m g]``, ``F_d`` inertial (N),
``M_d`` body-frame (N m) and the seed's mixer
``M_f = [l (F4 - F2), l (F1 - F3), kappa (F4 + F2 - F3 - F1)]``.
The Newton-Euler form in body rates is used; it is equivalent to the seed's
Euler-Lagrange form ``N(delta) delta'' + C delta' = tau`` through
``delta' = R omega`` (``N = W' I W``, ``W = R^-1``), and avoids computing N and C.

Public entry points (plain Python, for cross-checking the plant):
:func:`state_derivative` and :func:`rk4_step`, and the :class:`Quadrotor`
wrapper. ``nb_derivative`` and ``nb_rk4`` are the compiled kernels the simulator
runs. The rotation and Euler-rate maths come from :mod:`mpcbench.model.kinematics`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mpcbench.errors import ParameterError
from mpcbench.model.kinematics import nb_euler_rates, nb_rotation
from mpcbench.model.params import (
    P_ARM,
    P_G,
    P_I,
    P_IINV,
    P_KAPPA,
    P_MASS,
    P_TAU,
    QuadrotorParams,
    nb_rotor_torques,
)

__all__ = ["N_DIST", "N_STATE", "X_ATT", "X_POS", "X_RATES", "X_VEL", "Quadrotor", "mix",
           "nb_derivative", "nb_rk4", "nb_step", "rk4_step", "state_derivative", "unmix"]

#: state layout: x, y, z (m, inertial) | phi, theta, psi (rad, ZYX Euler) |
#: vx, vy, vz (m/s, body frame, X' = T v) | p, q, r (rad/s, body rates)
N_STATE = 12
#: first index of each block of the state
X_POS, X_ATT, X_VEL, X_RATES = 0, 3, 6, 9
#: length of a disturbance sample: force (3, inertial, N) | torque (3, body, N m)
N_DIST = 6

_jit = nb.njit(cache=True, fastmath=False, nogil=True)


@_jit
def nb_derivative(x, F, dist, p, out):
    """State derivative for state x (12), rotor thrusts F (4), disturbance dist (6) into out
    (12)."""
    T = np.empty((3, 3))
    phi, theta, psi = x[3], x[4], x[5]
    nb_rotation(phi, theta, psi, T)
    vx, vy, vz = x[6], x[7], x[8]
    wx, wy, wz = x[9], x[10], x[11]
    m = p[P_MASS]
    # X' = T v
    for i in range(3):
        out[i] = T[i, 0] * vx + T[i, 1] * vy + T[i, 2] * vz
    # delta' = R(phi, theta) omega
    out[3], out[4], out[5] = nb_euler_rates(math.cos(phi), math.sin(phi), math.cos(theta),
                                            math.tan(theta), wx, wy, wz)
    # m v' = -m w x v + rho + T'(G + F_d)
    fx, fy, fz = dist[0], dist[1], dist[2] - m * p[P_G]
    f = F[0] + F[1] + F[2] + F[3]
    bx = T[0, 0] * fx + T[1, 0] * fy + T[2, 0] * fz
    by = T[0, 1] * fx + T[1, 1] * fy + T[2, 1] * fz
    bz = T[0, 2] * fx + T[1, 2] * fy + T[2, 2] * fz
    out[6] = -(wy * vz - wz * vy) + bx / m
    out[7] = -(wz * vx - wx * vz) + by / m
    out[8] = -(wx * vy - wy * vx) + (bz + f) / m
    # I w' = -w x I w + M_f + M_d
    l, k = p[P_ARM], p[P_KAPPA]
    I = p[P_I:P_I + 9]
    Iw0 = I[0] * wx + I[1] * wy + I[2] * wz
    Iw1 = I[3] * wx + I[4] * wy + I[5] * wz
    Iw2 = I[6] * wx + I[7] * wy + I[8] * wz
    m0, m1, m2 = nb_rotor_torques(F[0], F[1], F[2], F[3], l, k)
    t0 = m0 + dist[3] - (wy * Iw2 - wz * Iw1)
    t1 = m1 + dist[4] - (wz * Iw0 - wx * Iw2)
    t2 = m2 + dist[5] - (wx * Iw1 - wy * Iw0)
    Ii = p[P_IINV:P_IINV + 9]
    out[9] = Ii[0] * t0 + Ii[1] * t1 + Ii[2] * t2
    out[10] = Ii[3] * t0 + Ii[4] * t1 + Ii[5] * t2
    out[11] = Ii[6] * t0 + Ii[7] * t1 + Ii[8] * t2


@_jit
def nb_rk4(x, F, d0, dh, d1, dt, p, out):
    """One classical RK4 step of length dt with rotor thrusts F held, disturbance
    d0 at t, dh at t + dt/2 and d1 at t + dt. Writes the new state into out."""
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xt = np.empty(n)
    nb_derivative(x, F, d0, p, k1)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    nb_derivative(xt, F, dh, p, k2)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    nb_derivative(xt, F, dh, p, k3)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    nb_derivative(xt, F, d1, p, k4)
    for i in range(n):
        out[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@nb.njit(cache=True, fastmath=False, nogil=True, inline="always")
def nb_step(pp, Fact, x, Fc, dist, k, dt, xn, Fm):
    """One plant step at inner step ``k`` (the simulator's compiled loop): the rotors' first-order
    motor lag (acting thrusts ``Fact``, integrated exactly; ``Fm`` gets the mean thrust over the
    step, which RK4 holds), then :func:`nb_rk4` under the disturbance rows ``2k``, ``2k + 1``,
    ``2k + 2`` of ``dist`` (samples at ``t``, ``t + dt/2``, ``t + dt``)."""
    tau_m = pp[P_TAU]
    if tau_m > 0:
        lag = math.exp(-dt / tau_m)
        avg = tau_m / dt * (1.0 - lag)
        for i in range(4):
            Fm[i] = Fc[i] + (Fact[i] - Fc[i]) * avg
            Fact[i] = Fc[i] + (Fact[i] - Fc[i]) * lag
    else:
        for i in range(4):
            Fm[i] = Fc[i]
            Fact[i] = Fc[i]
    nb_rk4(x, Fm, dist[2 * k], dist[2 * k + 1], dist[2 * k + 2], dt, pp, xn)


# ----------------------------------------------------------------- Python API
def _state(state) -> np.ndarray:
    x = np.asarray(state, dtype=np.float64)
    if x.shape != (N_STATE,):
        raise ParameterError(f"state must have shape ({N_STATE},), got {x.shape}")
    return x


def _vec(name, v, n) -> np.ndarray:
    a = np.zeros(n) if v is None else np.asarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise ParameterError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def mix(params: QuadrotorParams, thrusts) -> np.ndarray:
    """Rotor thrusts (N) -> [collective thrust (N), Mx, My, Mz (N m)] by the seed's mixer."""
    return params.mixer @ _vec("thrusts", thrusts, 4)


def unmix(params: QuadrotorParams, wrench) -> np.ndarray:
    """Inverse of :func:`mix`: [collective, Mx, My, Mz] -> rotor thrusts (no saturation; the
    SMC's compiled allocation, which desaturates, is :func:`mpcbench.model.smc.nb_allocate`)."""
    return np.linalg.solve(params.mixer, _vec("wrench", wrench, 4))


def state_derivative(state, thrusts, params: QuadrotorParams | None = None, force=None,
                     torque=None) -> np.ndarray:
    """Time derivative of the 12-state.

    Parameters
    ----------
    state : (12,) array_like
        ``[x, y, z, phi, theta, psi, vx, vy, vz (body), p, q, r]``.
    thrusts : (4,) array_like
        Rotor thrusts F_1..F_4 (N), used as given (no saturation here).
    params : QuadrotorParams, optional
        Default: the seed's airframe.
    force : (3,) array_like, optional
        Disturbance force F_d in the inertial frame (N).
    torque : (3,) array_like, optional
        Disturbance torque M_d in the body frame (N m).
    """
    p = (params or QuadrotorParams()).as_array()
    out = np.empty(N_STATE)
    dist = np.concatenate([_vec("force", force, 3), _vec("torque", torque, 3)])
    nb_derivative(_state(state), _vec("thrusts", thrusts, 4), dist, p, out)
    return out


def rk4_step(state, thrusts, dt: float, params: QuadrotorParams | None = None, force=None,
             torque=None, disturbance=None, t: float = 0.0) -> np.ndarray:
    """Advance the state by ``dt`` (s) with one RK4 step, rotor thrusts held constant.

    The disturbance is either constant (``force``/``torque``) or a
    :class:`~mpcbench.model.disturbances.Disturbance` evaluated at ``t``, ``t + dt/2``
    and ``t + dt`` (the RK4 stage times).
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ParameterError(f"dt must be positive and finite, got {dt!r}")
    p = (params or QuadrotorParams()).as_array()
    if disturbance is not None:
        d = disturbance.evaluate(np.array([t, t + 0.5 * dt, t + dt]))
        d0, dh, d1 = d[0].copy(), d[1].copy(), d[2].copy()
    else:
        d0 = np.concatenate([_vec("force", force, 3), _vec("torque", torque, 3)])
        dh = d1 = d0
    out = np.empty(N_STATE)
    nb_rk4(_state(state), _vec("thrusts", thrusts, 4), d0, dh, d1, float(dt), p, out)
    return out


class Quadrotor:
    """The plant: true parameters plus ``derivative`` and ``step`` (RK4).

    >>> quad = Quadrotor()
    >>> x1 = quad.step(np.zeros(12), [quad.params.hover_thrust] * 4, 1e-3)
    """

    def __init__(self, params: QuadrotorParams | None = None) -> None:
        self.params = params or QuadrotorParams()

    def derivative(self, state, thrusts, force=None, torque=None) -> np.ndarray:
        """See :func:`state_derivative`."""
        return state_derivative(state, thrusts, self.params, force, torque)

    def step(self, state, thrusts, dt: float, force=None, torque=None, disturbance=None,
             t: float = 0.0) -> np.ndarray:
        """See :func:`rk4_step`. Thrusts are clipped to the rotor limits first."""
        F = np.clip(_vec("thrusts", thrusts, 4), self.params.thrust_min, self.params.thrust_max)
        return rk4_step(state, F, dt, self.params, force, torque, disturbance, t)

    @staticmethod
    def hover_state(position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
        """At rest, level, at ``position`` with ``yaw``."""
        x = np.zeros(N_STATE)
        x[X_POS:X_POS + 3] = position
        x[X_ATT + 2] = yaw
        return x
