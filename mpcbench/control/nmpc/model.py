"""The NMPC's model: the plant's equations written symbolically in CasADi, and RK4 on them.

:func:`casadi_dynamics` writes the equations of :mod:`mpcbench.model.plant` term for term
(the rotation and Euler-rate maths from :mod:`mpcbench.model.kinematics`, the same Python
functions evaluated on CasADi expressions): ``X' = T v``, ``delta' = R(phi, theta) omega``,
``m v' = -m omega x v + rho + T'(G + F_d)``, ``I omega' = -omega x I omega + M_f + M_d``,
with the controller's *believed* :class:`~mpcbench.model.params.QuadrotorParams`. The
disturbance ``d = [F_d (inertial, N), M_d (body, N m)]`` is an input of that function.
"""

from __future__ import annotations

import numpy as np

from mpcbench.model.kinematics import euler_rates, rotation_entries
from mpcbench.model.params import QuadrotorParams, rotor_torques
from mpcbench.model.plant import N_DIST, N_STATE

__all__ = ["ND", "NREF", "NU", "NX", "casadi_dynamics", "casadi_rk4", "casadi_rotation"]

NX, NU = N_STATE, 4
#: per-node reference layout: position (3), inertial velocity (3), roll, pitch, yaw,
#: body rates (3), thrust
NREF = 13
#: disturbance parameters: force (3, inertial, N), torque (3, body, N m)
ND = N_DIST


def casadi_rotation(phi, theta, psi):
    """``T(psi, theta, phi)`` as a 3x3 CasADi expression."""
    import casadi as ca

    e = rotation_entries(ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi),
                         ca.sin(psi))
    return ca.vertcat(ca.horzcat(*e[0:3]), ca.horzcat(*e[3:6]), ca.horzcat(*e[6:9]))


def casadi_dynamics(params: QuadrotorParams | None = None):
    """The plant's state derivative as a CasADi SX Function ``f(x[12], u[4], d[6]) -> x'[12]``.

    The same equations as :func:`mpcbench.model.plant.state_derivative`: ``u`` are the rotor
    thrusts (N, used as given), ``d = [F_d (N, inertial), M_d (N m, body)]``.
    """
    import casadi as ca

    P = params or QuadrotorParams()
    x, u, d = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("d", 6)
    phi, theta, psi = x[3], x[4], x[5]
    T = casadi_rotation(phi, theta, psi)
    v, w = x[6:9], x[9:12]
    m = P.mass
    I = ca.DM(P.inertia_matrix)
    Iinv = ca.DM(np.linalg.inv(P.inertia_matrix))
    pos_dot = T @ v
    att_dot = ca.vertcat(*euler_rates(ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.tan(theta),
                                      w[0], w[1], w[2]))
    f_ext = ca.vertcat(d[0], d[1], d[2] - m * P.gravity)
    thrust = u[0] + u[1] + u[2] + u[3]
    v_dot = -ca.cross(w, v) + (T.T @ f_ext + ca.vertcat(0, 0, thrust)) / m
    l, k = P.arm_length, P.kappa
    M = ca.vertcat(*rotor_torques(u[0], u[1], u[2], u[3], l, k)) + d[3:6]
    w_dot = Iinv @ (M - ca.cross(w, I @ w))
    return ca.Function("quadrotor_ode", [x, u, d], [ca.vertcat(pos_dot, att_dot, v_dot, w_dot)],
                       ["x", "u", "d"], ["xdot"])


def casadi_rk4(params: QuadrotorParams | None = None, step: float = 0.05, substeps: int = 1,
               disturbance: bool = False):
    """``F(x, u) -> x(t + step)``: ``substeps`` classical RK4 steps, thrusts held, no disturbance.

    With ``disturbance=True`` the Function is ``F(x, u, d) -> x(t + step)`` with the
    disturbance ``d = [F_d (inertial), M_d (body)]`` held over the step.
    """
    import casadi as ca

    f = casadi_dynamics(params)
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    d = ca.SX.sym("d", 6) if disturbance else ca.DM.zeros(6)
    dt = step / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u, d)
        k2 = f(xk + 0.5 * dt * k1, u, d)
        k3 = f(xk + 0.5 * dt * k2, u, d)
        k4 = f(xk + dt * k3, u, d)
        xk = xk + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    if disturbance:
        return ca.Function("rk4_d", [x, u, d], [xk], ["x", "u", "d"], ["x_next"])
    return ca.Function("rk4", [x, u], [xk], ["x", "u"], ["x_next"])
