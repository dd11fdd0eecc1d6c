"""The NMPC's multiple-shooting NLP, built once as a CasADi SX graph, and one step's problem.

**Optimal-control problem** (direct multiple shooting, ``N`` intervals of
``h`` s, ``substeps`` RK4 steps per interval with the thrusts held)::

    w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N]      (n = 12 (N+1) + 4 N)
    min  sum_{k<N} h (l_x(x_k, r_k) + |u_k - u_hover|^2_Ru + |(u_k - u_{k-1}) / h|^2_Rd)
         + h c_N l_x(x_N, r_N)
    s.t. x_0 = x_measured,  x_{k+1} = F(x_k, u_k, d_hat),  thrust_min <= u_k <= thrust_max

with ``u_{-1}`` the input applied at the previous step and the state cost
``l_x = q_p |X - X_r|^2 + q_t |(phi, theta) - (phi_r, theta_r)|^2 + q_y (psi - psi_r)^2
+ q_v |T v - V_r|^2 + q_w |omega - omega_r|^2``, ``F`` the RK4 model with the
disturbance estimate held and ``u_hover`` the thrust target (hover thrust, or the
disturbed steady state). Every term is a weighted squared residual ``J = |r(w, p)|^2``,
which is what the Gauss-Newton RTI uses. *Parameters* of the NLP: ``p = [x_measured (12),
u_{-1} (4), d_hat (6: force, inertial; torque, body), r_0..r_N (13 each: position,
inertial velocity, roll, pitch, yaw, body rates, thrust reference)]``.

:class:`NMPCProblem` (one step: the formulation and its parameter vector) is what an NMPC
backend's ``solve`` receives; it follows :class:`mpcbench.core.qp.Problem` (``n``,
``structure_key``, ``cost``, ``violation``), so results are scored like every backend's.
"""

from __future__ import annotations

import math
import time
from dataclasses import fields
from typing import Any

import numpy as np

from mpcbench.control.nmpc.model import (
    ND,
    NREF,
    NU,
    NX,
    casadi_dynamics,
    casadi_rk4,
    casadi_rotation,
)
from mpcbench.control.nmpc.options import NMPCOptions
from mpcbench.errors import ParameterError
from mpcbench.model.params import QuadrotorParams

__all__ = ["NMPCFormulation", "NMPCProblem", "state_residual", "torque_offsets"]


def state_residual(o: NMPCOptions, x, r, scale: float):
    """The state cost's weighted residual at node state ``x`` and reference ``r`` (CasADi)."""
    import casadi as ca

    V = casadi_rotation(x[3], x[4], x[5]) @ x[6:9]
    return ca.vertcat(math.sqrt(scale * o.w_position) * (x[0:3] - r[0:3]),
                      math.sqrt(scale * o.w_tilt) * (x[3:5] - r[6:8]),
                      math.sqrt(scale * o.w_yaw) * (x[5] - r[8]),
                      math.sqrt(scale * o.w_velocity) * (V - r[3:6]),
                      math.sqrt(scale * o.w_rates) * (x[9:12] - r[9:12]))


def torque_offsets(params: QuadrotorParams, dist):
    """Rotor-thrust offsets that cancel the disturbance torque ``dist[3:6]`` at zero collective
    change (the torque part of the steady-state target; zero without a disturbance; CasADi)."""
    import casadi as ca

    return ca.DM(np.linalg.inv(params.mixer)[:, 1:4]) @ (-dist[3:6])


class NMPCFormulation:
    """The multiple-shooting NLP, built once as an SX graph, and its CasADi Functions.

    Parameters
    ----------
    options : NMPCOptions
        Horizon, step, weights and believed parameters (extra fields of the
        method-specific subclasses are ignored).
    """

    def __init__(self, options: NMPCOptions | None = None) -> None:
        import casadi as ca

        t0 = time.perf_counter()
        o = options or NMPCOptions()
        self.options = o
        self.params = o.believed or QuadrotorParams()
        P = self.params
        N, h = o.horizon, o.step
        self.N, self.h, self.nx, self.nu = N, h, NX, NU
        self.n = NX * (N + 1) + NU * N
        self.ng = NX * (N + 1)
        self.F = casadi_rk4(P, h, o.substeps)
        self.Fd = casadi_rk4(P, h, o.substeps, disturbance=True)
        self.ode = casadi_dynamics(P)

        X = [ca.SX.sym(f"x{k}", NX) for k in range(N + 1)]
        U = [ca.SX.sym(f"u{k}", NU) for k in range(N)]
        parts = []
        for k in range(N):
            parts += [X[k], U[k]]
        parts.append(X[N])
        w = ca.vertcat(*parts)
        x_meas, u_prev = ca.SX.sym("x_meas", NX), ca.SX.sym("u_prev", NU)
        dist = ca.SX.sym("dist", ND)
        R = ca.SX.sym("ref", NREF, N + 1)
        p = ca.vertcat(x_meas, u_prev, dist, ca.vec(R))
        counter = torque_offsets(P, dist)

        res, defects = [], [X[0] - x_meas]
        su, sd = math.sqrt(h * o.w_thrust), math.sqrt(h * o.w_thrust_rate) / h
        for k in range(N):
            r = R[:, k]
            res += [state_residual(o, X[k], r, h), su * (U[k] - r[12] - counter),
                    sd * (U[k] - (u_prev if k == 0 else U[k - 1]))]
            defects.append(self.Fd(X[k], U[k], dist) - X[k + 1])
        res.append(state_residual(o, X[N], R[:, N], h * o.terminal_factor))
        r_all = ca.vertcat(*res)
        g = ca.vertcat(*defects)
        J = ca.sumsqr(r_all)
        self.w_sym, self.p_sym, self.r_sym, self.g_sym, self.J_sym = w, p, r_all, g, J
        self.n_par = p.shape[0]
        self.cost_fn = ca.Function("nmpc_cost", [w, p], [J], ["w", "p"], ["J"])
        self.g_fn = ca.Function("nmpc_g", [w, p], [g], ["w", "p"], ["g"])

        lbw, ubw = np.full(self.n, -np.inf), np.full(self.n, np.inf)
        self.u_index = np.array([[k * (NX + NU) + NX + i for i in range(NU)] for k in range(N)])
        self.x_index = np.array([[k * (NX + NU) + i for i in range(NX)] for k in range(N + 1)])
        lbw[self.u_index] = P.thrust_min
        ubw[self.u_index] = P.thrust_max
        self.lbw, self.ubw = lbw, ubw
        self._lin: Any = None
        self.build_time = time.perf_counter() - t0

    # ------------------------------------------------------------ helpers
    @property
    def nlp(self) -> dict:
        """The NLP as ``nlpsol`` takes it: ``{"x", "p", "f", "g"}`` (SX)."""
        return {"x": self.w_sym, "p": self.p_sym, "f": self.J_sym, "g": self.g_sym}

    def gauss_newton_qp(self):
        """Function ``(w, p) -> (H, g, A, c)``: the Gauss-Newton QP of the NLP at ``w``
        (``H = 2 J_r' J_r``, ``g = 2 J_r' r``, ``A = dg/dw``, ``c = g(w, p)``), built once."""
        if self._lin is None:
            import casadi as ca

            Jr = ca.jacobian(self.r_sym, self.w_sym)
            H = 2 * ca.mtimes(Jr.T, Jr)
            grad = 2 * ca.mtimes(Jr.T, self.r_sym)
            A = ca.jacobian(self.g_sym, self.w_sym)
            self._lin = ca.Function("nmpc_gn_qp", [self.w_sym, self.p_sym],
                                    [H, grad, A, self.g_sym], ["w", "p"], ["H", "g", "A", "c"])
        return self._lin

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Split a decision vector into states (N+1, 12) and rotor thrusts (N, 4)."""
        w = np.asarray(w, dtype=np.float64)
        return w[self.x_index], w[self.u_index]

    def initial_guess(self, x_meas, thrust: np.ndarray | None = None) -> np.ndarray:
        """A cold-start point: the measured state at every node, hover thrust (or ``thrust``)."""
        w = np.empty(self.n)
        w[self.x_index] = np.asarray(x_meas, dtype=np.float64)
        w[self.u_index] = self.params.hover_thrust if thrust is None else thrust
        return w

    def shift(self, w: np.ndarray, disturbance=None) -> np.ndarray:
        """The plan advanced by one interval; the last input is held and the last state
        propagated through the model (with ``disturbance`` (6,) held, default none)."""
        s = NX + NU
        out = np.empty(self.n)
        out[:-s] = w[s:]
        u_last = w[-s:-NX]
        out[-s:-NX] = u_last
        d = np.zeros(ND) if disturbance is None \
            else np.asarray(disturbance, dtype=np.float64).reshape(ND)
        out[-NX:] = np.asarray(self.Fd(w[-NX:], u_last, d)).reshape(-1)
        return out

    def shift_duals(self, lam_x: np.ndarray, lam_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers advanced by one interval.

        ``lam_x`` shifts like ``w``. ``lam_g`` is ``[init (12), dyn_0, ..., dyn_{N-1}]``
        for ``g = [x_0 - x_meas, F(x_k, u_k) - x_{k+1}]``: the new initial-state multiplier
        is minus the old ``dyn_0`` one (the costate of node 1, with the sign of the
        ``x_0 - x_meas`` row), the dynamics multipliers move down by one and the last is held.
        """
        s = NX + NU
        lx = np.empty(self.n)
        lx[:-s] = lam_x[s:]
        lx[-s:] = lam_x[-s:]
        lg = np.empty(self.ng)
        lg[:NX] = -lam_g[NX:2 * NX]
        lg[NX:-NX] = lam_g[2 * NX:]
        lg[-NX:] = lam_g[-NX:]
        return lx, lg

    def parameters(self, x_meas, preview: np.ndarray, u_prev, disturbance=None) -> np.ndarray:
        """The NLP parameter vector for a measured state, a preview (N+1, 13), the last input
        and the disturbance held over the horizon (6: force, inertial; torque, body; default
        zero)."""
        preview = np.asarray(preview, dtype=np.float64)
        if preview.shape != (self.N + 1, NREF):
            raise ParameterError(f"preview must have shape ({self.N + 1}, {NREF}), got "
                                 f"{preview.shape}")
        d = np.zeros(ND) if disturbance is None else np.asarray(disturbance, dtype=np.float64)
        if d.shape != (ND,) or not np.all(np.isfinite(d)):
            raise ParameterError(f"disturbance must be a finite vector of shape ({ND},), got "
                                 f"{np.shape(disturbance)}")
        return np.concatenate([np.asarray(x_meas, dtype=np.float64).reshape(NX),
                               np.asarray(u_prev, dtype=np.float64).reshape(NU), d,
                               preview.ravel()])

    def problem(self, x_meas, preview: np.ndarray, u_prev, lam_x0: np.ndarray | None = None,
                lam_g0: np.ndarray | None = None, disturbance=None) -> NMPCProblem:
        """The problem of one step (see :class:`NMPCProblem`)."""
        return NMPCProblem(self, self.parameters(x_meas, preview, u_prev, disturbance), lam_x0,
                           lam_g0)

    def describe(self) -> dict[str, Any]:
        d = {f.name: getattr(self.options, f.name) for f in fields(NMPCOptions)
             if f.name != "believed"}
        return {**d, "n": self.n, "believed_mass": self.params.mass}


class NMPCProblem:
    """One step's NLP: a formulation plus its parameter vector (and optional dual warm start).

    What every backend gets and what :meth:`Backend.solve` scores: ``n`` (decision
    size), ``cost(x)`` (the NLP objective, by a CasADi Function) and ``violation(x)``
    (largest dynamics / initial-state defect or thrust-bound excess).
    """

    def __init__(self, formulation: NMPCFormulation, p: np.ndarray,
                 lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None) -> None:
        self.formulation = formulation
        self.p = np.asarray(p, dtype=np.float64)
        if self.p.shape != (formulation.n_par,):
            raise ParameterError(f"p must have shape ({formulation.n_par},), got {self.p.shape}")
        def ok(a, n):
            return a is not None and np.shape(a) == (n,) and np.all(np.isfinite(a))
        self.lam_x0 = np.asarray(lam_x0, dtype=np.float64) if ok(lam_x0, formulation.n) else None
        self.lam_g0 = np.asarray(lam_g0, dtype=np.float64) if ok(lam_g0, formulation.ng) else None

    @property
    def n(self) -> int:
        return self.formulation.n

    @property
    def structure_key(self) -> int:
        return id(self.formulation)

    @property
    def x_meas(self) -> np.ndarray:
        return self.p[:NX]

    @property
    def disturbance(self) -> np.ndarray:
        """The disturbance [F (inertial), M (body)] the predictions hold over the horizon."""
        return self.p[NX + NU:NX + NU + ND]

    def initial_guess(self) -> np.ndarray:
        return self.formulation.initial_guess(self.x_meas)

    def _point(self, x) -> np.ndarray | None:
        """``x`` as a float array if it is a finite decision vector of this problem, else None."""
        if x is None:
            return None
        x = np.asarray(x, dtype=np.float64)
        return x if x.shape == (self.n,) and np.all(np.isfinite(x)) else None

    def cost(self, x) -> float:
        """The NLP objective at ``x`` (NaN for a missing, mis-shaped or non-finite point)."""
        w = self._point(x)
        return math.nan if w is None else float(self.formulation.cost_fn(w, self.p))

    def violation(self, x) -> float:
        """Largest dynamics / initial-state defect or thrust-bound excess at ``x`` (inf for a
        missing, mis-shaped or non-finite point)."""
        f = self.formulation
        x = self._point(x)
        if x is None:
            return math.inf
        g = np.asarray(f.g_fn(x, self.p)).reshape(-1)
        bound = max(float(np.max(f.lbw - x)), float(np.max(x - f.ubw)), 0.0)
        return max(float(np.max(np.abs(g))), bound)
