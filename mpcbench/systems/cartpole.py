"""A pendulum on a cart: nonlinear, 4 states, 1 bounded input; acados' flagship example.

The model and numbers are those of acados' ``pendulum_on_cart`` examples (R. Verschueren et al.,
"acados: a modular open-source framework for fast embedded optimal control", Mathematical
Programming Computation 14, 147-183, 2022; ``examples/acados_python/pendulum_on_cart``): a cart of
``M = 1 kg`` with a point mass ``m = 0.1 kg`` on a massless rod of ``l = 0.8 m``, ``g = 9.81``;
the state is ``x = [p, theta, v, omega]`` with ``theta = 0`` upright, the input the force ``F`` on
the cart, ``|F| <= 80 N``; weights ``Q = diag(1e3, 1e3, 1e-2, 1e-2)``, ``R = 1e-2``, horizon 20
of 0.05 s. The equations of motion (Lagrange, the bob at ``(p - l sin theta, l cos theta)``)::

    D = M + m - m cos^2 theta
    v'     = (-m l sin theta omega^2 + m g cos theta sin theta + F) / D
    omega' = (-m l cos theta sin theta omega^2 + F cos theta + (M + m) g sin theta) / (l D)

The flight: stabilisation from ``theta = 0.4 rad`` (23 deg) with the cart at 0, then a move of the
cart to ``p = 1 m`` at 3 s. (From 0.6 rad the LTV MPC's first linearisations, along a falling
pendulum, are poor: the loop flips the pendulum over once before it catches it, and exact backends
that agree to 1e-8 per QP fly visibly different flights, so rankings there measure chaos.) The
plant integrates with 10 RK4 steps per period; the MPC's model is one RK4 step of the period,
linearised along the previous plan (LTV MPC) with CasADi.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

import casadi as ca
import numpy as np

from mpcbench.core.ocp import LinearOCP
from mpcbench.systems.base import System, rk4

__all__ = ["CartPole", "cartpole_rhs"]

M_CART, M_BOB, LENGTH, GRAVITY = 1.0, 0.1, 0.8, 9.81


def cartpole_rhs(x, u, lib=np):
    """``x'`` of the cart-pole (numpy arrays with ``lib=np``, CasADi expressions with
    ``lib=ca``)."""
    M, m, l, g = M_CART, M_BOB, LENGTH, GRAVITY
    th, v, om = x[1], x[2], x[3]
    F = u[0]
    s, c = lib.sin(th), lib.cos(th)
    D = M + m - m * c * c
    dv = (-m * l * s * om * om + m * g * c * s + F) / D
    dom = (-m * l * c * s * om * om + F * c + (M + m) * g * s) / (l * D)
    if lib is np:
        return np.array([v, om, dv, dom])
    return ca.vertcat(v, om, dv, dom)


def _model(dt: float):
    """The MPC's model: one RK4 step of ``dt`` of :func:`cartpole_rhs`, in CasADi."""
    return lambda x, u: rk4(lambda a, b: cartpole_rhs(a, b, ca), x, u, dt)


@functools.lru_cache(maxsize=16)
def _linearisation(N: int, dt: float) -> ca.Function:
    """``(x0, U) -> (Xbar, A, B)``: the model's rollout from ``x0`` under ``U`` (``(1, N)``) and
    its Jacobians along it; one CasADi function per horizon and period, shared by every run of
    a process (built by :meth:`CartPole.prepare`, outside the timed steps)."""
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 1)
    f = _model(dt)(x, u)
    step = ca.Function("step", [x, u], [f, ca.jacobian(f, x), ca.jacobian(f, u)])
    x0, U = ca.SX.sym("x0", 4), ca.SX.sym("U", 1, N)
    xs, As, Bs = [x0], [], []
    for k in range(N):
        xn, Ak, Bk = step(xs[-1], U[:, k])
        xs.append(xn)
        As.append(Ak)
        Bs.append(Bk)
    return ca.Function("lin", [x0, U], [ca.horzcat(*xs), ca.horzcat(*As), ca.horzcat(*Bs)])


class CartPole(System):
    name = "cartpole"
    description = "pendulum on a cart, nonlinear, 4 states, 1 input (acados' example)"
    source = ("R. Verschueren et al., acados: a modular open-source framework for fast embedded "
              "optimal control, Math. Program. Comput. 14, 147-183, 2022 (pendulum_on_cart)")
    state_names = ("p", "theta", "v", "omega")
    input_names = ("F",)
    dt = 0.05
    duration = 6.0
    horizon = 20
    time_invariant = False
    tracked = ("p", "theta")
    metrics: ClassVar[Mapping[str, str]] = MappingProxyType({
        "cart_rmse": "RMS error of the cart position (m)",
        "angle_final": "|theta| at the end of the flight (rad)"})

    @classmethod
    def parameters(cls):
        return {"theta0": 0.4, "cart_step": 1.0, "switch_time": 3.0, "F_max": 80.0,
                "plant_substeps": 10}

    def __init__(self, **params) -> None:
        super().__init__(**params)
        self.Q = np.diag([1e3, 1e3, 1e-2, 1e-2])
        self.R = np.array([[1e-2]])

    def initial_state(self):
        return np.array([0.0, float(self.params["theta0"]), 0.0, 0.0])

    def input_bounds(self):
        F = float(self.params["F_max"])
        return np.array([-F]), np.array([F])

    def plant_step(self, x, u, w):
        x = rk4(cartpole_rhs, np.asarray(x, dtype=np.float64), u, self.dt,
                int(self.params["plant_substeps"]))
        if w.size:
            x = x + w
        return x

    def diverged(self, x) -> bool:
        return not bool(np.all(np.isfinite(x))) or abs(float(x[0])) > 100.0

    def reference(self, t):
        x = np.zeros(4)
        x[0] = float(self.params["cart_step"]) if t >= float(self.params["switch_time"]) else 0.0
        return x, np.zeros(1)

    def casadi_dynamics(self):
        return _model(self.dt)

    def prepare(self, horizon: int) -> None:
        _linearisation(int(horizon), self.dt)

    def linear_ocp(self, t, x, guess, horizon):
        N = int(horizon)
        U = np.zeros((1, N)) if guess is None else np.asarray(guess, dtype=np.float64).reshape(1, N)
        Xb, As, Bs = (np.asarray(v) for v in _linearisation(N, self.dt)(x, U))
        A = As.reshape(4, N, 4).transpose(1, 0, 2)
        B = Bs.reshape(4, N, 1).transpose(1, 0, 2)
        Xb = Xb.T  # (N + 1, 4)
        c = Xb[1:] - np.einsum("kij,kj->ki", A, Xb[:-1]) - np.einsum("kij,kj->ki", B, U.T)
        refs = [self.reference(t + k * self.dt) for k in range(N + 1)]
        x_ref = np.array([r[0] for r in refs])
        u_lo, u_hi = self.input_bounds()
        return LinearOCP(A, B, x, self.Q, self.R, N, c=c, x_ref=x_ref, u_lo=u_lo, u_hi=u_hi,
                         time_invariant=False)

    def own_metrics(self, t, x, u):
        p_ref = np.array([self.reference(float(tk))[0][0] for tk in t])
        e = x[1:, 0] - p_ref
        return {"cart_rmse": float(np.sqrt(np.mean(e * e))),
                "angle_final": float(abs(x[-1, 1]))}
