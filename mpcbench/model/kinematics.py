"""The one definition of the quadrotor's kinematic maths: rotation, Euler rates, flat attitude.

ZYX Euler angles ``delta = (phi, theta, psi)`` (roll, pitch, yaw), the seed's matrices:

- ``T(psi, theta, phi) = Rz(psi) Ry(theta) Rx(phi)``: body to inertial (:func:`rotation_entries`);
- ``R(phi, theta)``: body rates to Euler-angle rates, ``delta' = R omega``
  (:func:`euler_rate_entries` for the matrix, :func:`euler_rates` for the product as the
  plant integrates it), and its inverse ``omega = R^-1 delta'`` (:func:`body_rates`);
- :func:`wrap_angle`: an angle wrapped to ``[-pi, pi)``;
- :func:`tilt_from_force`: the roll and pitch whose thrust axis points along a force at a
  given yaw (differential flatness, ``phi = asin((Fx s - Fy c)/|F|)``,
  ``theta = atan2(Fx c + Fy s, Fz)``), :func:`reference_attitude` for a reference
  acceleration, :func:`flat_attitude` with the exact rates.

Each formula is written once, in plain arithmetic and ``numpy`` functions, so that the same
Python function serves scalars, numpy arrays and CasADi expressions (the NMPC's model);
the ``nb_*`` names are the same functions compiled with numba for the compiled plant, SMC
and MPC kernels (numba evaluates ``np.arcsin`` on a scalar exactly as ``math.asin``).
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

__all__ = ["body_rates", "euler_rate_entries", "euler_rate_matrix", "euler_rates", "flat_attitude",
           "nb_body_rates", "nb_euler_rate_entries", "nb_euler_rates", "nb_rotation",
           "nb_rotation_entries", "nb_tilt_from_force", "nb_wrap_angle", "reference_attitude",
           "rotation_entries", "rotation_matrix", "tilt_from_force", "wrap_angle"]

_jit = nb.njit(cache=True, nogil=True)


def rotation_entries(cf: Any, sf: Any, ct: Any, st: Any, cp: Any, sp: Any) -> tuple:
    """The nine entries of ``T(psi, theta, phi)``, row by row, from the cosines and sines of
    ``phi`` (``cf, sf``), ``theta`` (``ct, st``) and ``psi`` (``cp, sp``)."""
    return (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf,
            sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf,
            -st, ct * sf, ct * cf)


def euler_rate_entries(cf: Any, sf: Any, ct: Any, tt: Any) -> tuple:
    """The entries ``(R01, R02, R11, R12, R21, R22)`` of ``R(phi, theta)`` (``R00 = 1``,
    ``R10 = R20 = 0``), from ``cos phi, sin phi, cos theta, tan theta``."""
    return sf * tt, cf * tt, cf, -sf, sf / ct, cf / ct


def euler_rates(cf: Any, sf: Any, ct: Any, tt: Any, wx: Any, wy: Any, wz: Any) -> tuple:
    """``delta' = R(phi, theta) omega`` for body rates ``(wx, wy, wz)``, evaluated as the plant
    integrates it (the last row as ``(sf wy + cf wz) / ct``)."""
    return wx + sf * tt * wy + cf * tt * wz, cf * wy - sf * wz, (sf * wy + cf * wz) / ct


def body_rates(cf: Any, sf: Any, ct: Any, st: Any, dphi: Any, dtheta: Any, dpsi: Any) -> tuple:
    """``omega = R(phi, theta)^-1 delta'`` for Euler-angle rates ``(dphi, dtheta, dpsi)``."""
    return dphi - st * dpsi, cf * dtheta + sf * ct * dpsi, -sf * dtheta + cf * ct * dpsi


def wrap_angle(a: Any) -> Any:
    """Angle(s) wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def tilt_from_force(fx: Any, fy: Any, fz: Any, s: Any, c: Any) -> tuple:
    """``(phi, theta)`` whose thrust axis ``b3`` is parallel to the force ``(fx, fy, fz)`` at a
    yaw with sine ``s`` and cosine ``c`` (the ``asin`` argument clipped to [-1, 1])."""
    fn = np.sqrt(fx * fx + fy * fy + fz * fz)
    phi = np.arcsin(np.minimum(np.maximum((fx * s - fy * c) / fn, -1.0), 1.0))
    theta = np.arctan2(fx * c + fy * s, fz)
    return phi, theta


nb_rotation_entries = _jit(rotation_entries)
nb_euler_rate_entries = _jit(euler_rate_entries)
nb_euler_rates = _jit(euler_rates)
nb_body_rates = _jit(body_rates)
nb_wrap_angle = _jit(wrap_angle)
nb_tilt_from_force = _jit(tilt_from_force)


@_jit
def nb_rotation(phi: float, theta: float, psi: float, T: np.ndarray) -> None:
    """``T(psi, theta, phi)`` written into the (3, 3) array ``T`` (compiled)."""
    e = nb_rotation_entries(math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                            math.cos(psi), math.sin(psi))
    for k in range(9):
        T[k // 3, k % 3] = e[k]


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """The seed's ``T(psi, theta, phi)``: body-to-inertial rotation (ZYX Euler angles)."""
    T = np.empty((3, 3))
    nb_rotation(float(phi), float(theta), float(psi), T)
    return T


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """The seed's ``R(phi, theta)``: maps body rates omega to Euler-angle rates delta'."""
    r01, r02, r11, r12, r21, r22 = euler_rate_entries(math.cos(phi), math.sin(phi), math.cos(theta),
                                                      math.tan(theta))
    return np.array([[1.0, r01, r02], [0.0, r11, r12], [0.0, r21, r22]])


def reference_attitude(acc: np.ndarray, yaw: np.ndarray, gravity: float = 9.81) -> np.ndarray:
    """(n, 3) roll, pitch, yaw that produce the accelerations ``acc`` (n, 3) at ``yaw`` (n,):
    the flat attitude, thrust along ``acc + g e3``."""
    f = acc + np.array([0.0, 0.0, gravity])
    phi, theta = tilt_from_force(f[:, 0], f[:, 1], f[:, 2], np.sin(yaw), np.cos(yaw))
    return np.stack([phi, theta, yaw], axis=1)


def flat_attitude(acc, jerk, yaw: float, yaw_rate: float, gravity: float = 9.81
                  ) -> tuple[float, float, float, float]:
    """Roll/pitch (and their rates) whose thrust direction gives ``acc`` at ``yaw``.

    ``F = acc + g e3`` (per unit mass), angles by :func:`tilt_from_force`; the rates are
    the exact time derivatives with ``F' = jerk``.

    Returns
    -------
    (phi, theta, phi_rate, theta_rate) : tuple of float
    """
    fx, fy, fz = float(acc[0]), float(acc[1]), float(acc[2]) + gravity
    dfx, dfy, dfz = float(jerk[0]), float(jerk[1]), float(jerk[2])
    s, c = math.sin(yaw), math.cos(yaw)
    phi, theta = nb_tilt_from_force(fx, fy, fz, s, c)
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    dfn = (fx * dfx + fy * dfy + fz * dfz) / fn
    num = fx * s - fy * c
    dnum = dfx * s + fx * c * yaw_rate - dfy * c + fy * s * yaw_rate
    u = min(max(num / fn, -1.0), 1.0)
    du = (dnum * fn - num * dfn) / (fn * fn)
    phi_rate = du / math.sqrt(max(1.0 - u * u, 1e-12))
    n2 = fx * c + fy * s
    dn2 = dfx * c - fx * s * yaw_rate + dfy * s + fy * c * yaw_rate
    theta_rate = (dn2 * fz - n2 * dfz) / (n2 * n2 + fz * fz)
    return float(phi), float(theta), phi_rate, theta_rate
