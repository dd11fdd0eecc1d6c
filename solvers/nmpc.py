"""Standalone nonlinear MPC (the seed's "NMPC that maps pose error to forces/torques").

The baseline of the seed's disturbance study: no inner loop, an optimal-control
problem over the full nonlinear 6-DoF model whose inputs are the four rotor
thrusts, solved with `CasADi <https://web.casadi.org>`__ every controller period.

**Model.** :func:`casadi_dynamics` writes the equations of :mod:`mpcbench.plant`
(``_nb_derivative``) symbolically, term for term: ``X' = T v``,
``delta' = R(phi, theta) omega``, ``m v' = -m omega x v + rho + T'(G + F_d)``,
``I omega' = -omega x I omega + M_f + M_d``, with the controller's *believed*
:class:`~mpcbench.params.QuadrotorParams` (not the plant's). The disturbance
``d = [F_d (inertial, N), M_d (body, N m)]`` is an input of that function; the
predictions hold an estimate of it constant over the horizon (a parameter of
the NLP), zero when ``disturbance_estimation=False``.

**Offset-free NMPC** (``disturbance_estimation=True``, the default). Without a
disturbance model the NMPC has no integral action: a constant force or a wrong
believed mass leaves a steady-state offset (0.12 m for a (0.5, -0.3, 0.4) N force
in hover, 0.34 m for a mass believed 20 % too high). The standard remedy
(Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009; Morari & Maeder
2012 for nonlinear models) augments the model with a constant disturbance,
estimates it online and shifts the steady-state target with it:

- *estimate*: :class:`DisturbanceEstimator`, a discrete disturbance observer
  driven by the one-step prediction error of the inertial velocity and the body
  rates (from the previous measured state with the applied thrusts and the
  current estimate), first-order with time constants ``disturbance_tau_force``
  = 0.15 s and ``disturbance_tau_torque`` = 0.05 s (gains 0.28 and 0.63 per
  step at h = 0.05 s), clamped to 0.5 m g and to the rotors' torque authority;
- *prediction*: ``x_{k+1} = F(x_k, u_k, d_hat)`` over the whole horizon;
- *target*: the roll/pitch reference is the flat attitude for ``a_r - F_hat / m``,
  the thrust reference ``|m (a_r + g e_z) - F_hat| / 4`` per rotor plus the rotor
  offsets ``mixer^-1 [0, -M_hat]`` that cancel the torque estimate, so the
  cost's minimum is the disturbed steady state and a constant disturbance
  leaves no offset (measured for that force: under 1 cm from 1.4 s on, 1e-8 m
  after 6 s; the estimate is within 1 % of it after 0.7 s, 0.1 % after 1.05 s).

Under the seed's disturbance (0.5 N m torques at 2-3 rad/s, plant and model
with kappa = 0.05) the estimate lags the torques (about ``h / 2 + tau``): the
helix RMSE drops from 0.45 / 0.48 / 0.19 m to 0.12 / 0.11 / 0.015 m. The limit is
the constant-over-the-horizon model at 20 Hz, not the observer: fed the *true*
current disturbance instead, it reaches 0.06 / 0.06 / 0.009 m; a smaller
``disturbance_tau_torque`` trades noise sensitivity (there is no measurement noise
in this simulator) for less lag (0.025 s: 0.10 / 0.09 / 0.012 m).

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
disturbed steady state above). Every term is a weighted squared residual
``J = |r(w, p)|^2``, which is what the Gauss-Newton RTI uses.

*Frames.* The velocity cost is on the **inertial** velocity ``T(phi, theta, psi) v``
(the reference gives ``V_r`` in the inertial frame; the state keeps the body-frame
``v`` of the plant). *Attitude reference.* The roll/pitch reference is the
attitude that produces the reference acceleration against gravity at the
reference yaw (differential flatness, :func:`mpcbench.metrics.reference_attitude`),
weighted lightly; the body-rate reference is the reference yaw rate expressed in
the body frame at that attitude. *Yaw.* The state's yaw is the plant's
continuous (unwrapped) angle and the helix's reference yaw grows without bound
(``psi_r = 0.2 t``): each preview is shifted by the multiple of 2 pi that puts
its first sample within pi of the measured yaw, so the quadratic yaw error is
the wrapped error and stays smooth along the horizon.
*Parameters* of the NLP: ``p = [x_measured (12), u_{-1} (4), d_hat (6: force,
inertial; torque, body), r_0..r_N (13 each: position, inertial velocity, roll,
pitch, yaw, body rates, thrust reference)]``.
The NLP is built once as an SX graph (:class:`NMPCFormulation`) and called with
new parameters each step.

**Methods.** :class:`NMPCIpopt` (``nmpc-ipopt``) solves every NLP to convergence
with IPOPT (exact Hessian, MUMPS): the exact baseline. :class:`NMPCRTI`
(``nmpc-rti``) is a hand-rolled real-time iteration: one Gauss-Newton SQP step
per controller step. The QP of the linearisation (Hessian ``2 J_r' J_r``,
gradient ``2 J_r' r``, constraint Jacobian and residuals) is one CasADi Function
built once; the QP is solved by one persistent CasADi ``conic`` (``qrqp``, a
sparse active-set method, by default; ``osqp`` optional). Its first call
without a warm start (the start of a run) iterates the same SQP to convergence.

**Warm start.** Both warm-start from the previous solution shifted by one
interval (the last state propagated through the model with the last input and the disturbance held),
primal *and* dual (``lam_x``, ``lam_g``, shifted the same way; see
:meth:`NMPCFormulation.shift_duals`). IPOPT uses a second solver object, with
``warm_start_init_point`` and a small ``mu_init``, whenever duals are available,
and a cold-start object otherwise.

**Failures.** A step whose solve has no usable point (``error``, ``infeasible``)
applies the next input of the previous plan (the shifted plan) and keeps going;
from the ``N``-th consecutive failure on, or when there is no plan yet, it applies
hover thrust (of the believed parameters). After three consecutive failures the
warm start is dropped, so the next step re-initialises from the measured state.
The controller never raises.

**Defaults** (:class:`NMPCOptions`): N = 20, h = 0.05 s (1 s of preview), one RK4
step per interval; weights position 10, inertial velocity 1, yaw 20, roll/pitch 1,
body rates 0.1, thrust around hover 0.1, thrust rate 0.01, terminal factor 10;
disturbance estimation on. On the seed's helix from rest they pitch up to about
1 rad in the first second (the reference starts at 4.1 m/s) and track within
3e-6 m after 5 s (2.5e-4 m without estimation); a 1 m step in x, y, z overshoots
by under 1 %. Measured on the 2-core development machine
(``python -m mpcbench.bench_nmpc``): IPOPT about 6-12 ms per solve (1.3 iterations
on average), the RTI about 1.9 ms (median; the whole controller step, estimate and
preview included, about 2.5 ms) with the same tracking.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mpcbench.backend import Backend, Kind, RawSolution, SolveResult, Status
from mpcbench.controller import Command, Controller
from mpcbench.errors import ParameterError
from mpcbench.metrics import reference_attitude
from mpcbench.params import N_STATE, QuadrotorParams
from mpcbench.references import Reference

__all__ = ["casadi_dynamics", "casadi_rk4", "NMPCOptions", "NMPCIpoptOptions", "NMPCRTIOptions",
           "NMPCFormulation", "NMPCProblem", "reference_preview", "NMPCIpopt", "NMPCRTI", "DisturbanceEstimator",
           "NMPCController", "make_nmpc", "METHODS"]

NX, NU = N_STATE, 4
#: per-node reference layout: position (3), inertial velocity (3), roll, pitch, yaw, body rates (3), thrust
NREF = 13
#: disturbance parameters: force (3, inertial, N), torque (3, body, N m)
ND = 6


# ------------------------------------------------------------------ the model
def _rotation(phi, theta, psi):
    import casadi as ca

    cf, sf = ca.cos(phi), ca.sin(phi)
    ct, st = ca.cos(theta), ca.sin(theta)
    cp, sp = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
                      ca.horzcat(sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
                      ca.horzcat(-st, ct * sf, ct * cf))


def casadi_dynamics(params: QuadrotorParams | None = None):
    """The plant's state derivative as a CasADi SX Function ``f(x[12], u[4], d[6]) -> x'[12]``.

    The same equations as :func:`mpcbench.plant.state_derivative`: ``u`` are the rotor
    thrusts (N, used as given), ``d = [F_d (N, inertial), M_d (N m, body)]``.
    """
    import casadi as ca

    P = params or QuadrotorParams()
    x, u, d = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("d", 6)
    phi, theta, psi = x[3], x[4], x[5]
    T = _rotation(phi, theta, psi)
    v, w = x[6:9], x[9:12]
    m = P.mass
    I = ca.DM(P.inertia_matrix)
    Iinv = ca.DM(np.linalg.inv(P.inertia_matrix))
    sf, cf, ct, tt = ca.sin(phi), ca.cos(phi), ca.cos(theta), ca.tan(theta)
    pos_dot = T @ v
    att_dot = ca.vertcat(w[0] + sf * tt * w[1] + cf * tt * w[2], cf * w[1] - sf * w[2], (sf * w[1] + cf * w[2]) / ct)
    f_ext = ca.vertcat(d[0], d[1], d[2] - m * P.gravity)
    thrust = u[0] + u[1] + u[2] + u[3]
    v_dot = -ca.cross(w, v) + (T.T @ f_ext + ca.vertcat(0, 0, thrust)) / m
    l, k = P.arm_length, P.kappa
    M = ca.vertcat(l * (u[3] - u[1]), l * (u[0] - u[2]), k * (u[3] + u[1] - u[2] - u[0])) + d[3:6]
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


# ---------------------------------------------------------------- options
@dataclass(frozen=True)
class NMPCOptions:
    """The optimal-control problem (shared by both methods). Weights multiply squared SI errors."""

    believed: QuadrotorParams | None = None
    """The parameters the controller's model uses (default: the seed's airframe)."""
    horizon: int = 20
    """Number of shooting intervals N."""
    step: float = 0.05
    """Interval length h (s); also the controller period."""
    substeps: int = 1
    """RK4 steps per interval."""
    w_position: float = 10.0
    """Position weight (1/(m^2 s))."""
    w_velocity: float = 1.0
    """Inertial velocity weight (s/m^2)."""
    w_yaw: float = 20.0
    """Yaw weight (1/(rad^2 s))."""
    w_tilt: float = 1.0
    """Roll and pitch weight, against the flat attitude reference (1/(rad^2 s))."""
    w_rates: float = 0.1
    """Body-rate weight (s/rad^2)."""
    w_thrust: float = 0.1
    """Rotor thrust weight, around hover thrust (1/(N^2 s))."""
    w_thrust_rate: float = 0.01
    """Rotor thrust rate weight, (u_k - u_{k-1}) / h with u_{-1} the last applied input (s/N^2)."""
    terminal_factor: float = 10.0
    """The terminal cost is the state cost at x_N times h times this factor."""
    disturbance_estimation: bool = True
    """Offset-free NMPC: estimate a disturbance force and torque online and predict with
    them (see :class:`DisturbanceEstimator`); False gives the plain NMPC (no integral action)."""
    disturbance_tau_force: float = 0.15
    """Time constant (s) of the disturbance-force estimate (gain 1 - exp(-h / tau) per step)."""
    disturbance_tau_torque: float = 0.05
    """Time constant (s) of the disturbance-torque estimate (gain 1 - exp(-h / tau) per step)."""
    disturbance_force_limit: float = 0.5
    """Largest norm of the force estimate, as a fraction of the believed weight m g."""
    disturbance_torque_limit: float = 1.0
    """Largest magnitude of each torque-estimate component, as a fraction of the rotors'
    torque authority about that axis at hover (believed parameters)."""

    def __post_init__(self):
        if self.horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {self.horizon}")
        if not (self.step > 0 and math.isfinite(self.step)):
            raise ValueError(f"step must be positive (s), got {self.step!r}")
        if self.substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {self.substeps}")
        for f in fields(NMPCOptions):
            if f.name.startswith("w_") or f.name == "terminal_factor":
                v = getattr(self, f.name)
                if not (v >= 0 and math.isfinite(v)):
                    raise ValueError(f"{f.name} must be non-negative and finite, got {v!r}")
        for name in ("disturbance_tau_force", "disturbance_tau_torque", "disturbance_force_limit",
                     "disturbance_torque_limit"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")


@dataclass(frozen=True)
class NMPCIpoptOptions(NMPCOptions):
    """IPOPT to convergence (exact Hessian, MUMPS)."""

    tol: float = 1e-6
    """IPOPT's overall convergence tolerance."""
    max_iter: int = 100
    """IPOPT iteration budget per step."""
    mu_init_warm: float = 1e-3
    """Initial barrier parameter when warm-started (cold starts use IPOPT's 0.1)."""
    max_wall_time: float = 0.0
    """Seconds per solve; 0 means none (IPOPT's max_wall_time)."""
    print_level: int = 0
    """IPOPT's print level."""

    def __post_init__(self):
        super().__post_init__()
        if not self.tol > 0:
            raise ValueError(f"tol must be positive, got {self.tol!r}")
        if self.max_iter < 1:
            raise ValueError(f"max_iter must be at least 1, got {self.max_iter}")
        if not self.mu_init_warm > 0:
            raise ValueError(f"mu_init_warm must be positive, got {self.mu_init_warm!r}")


@dataclass(frozen=True)
class NMPCRTIOptions(NMPCOptions):
    """Real-time iteration: one Gauss-Newton SQP step per call."""

    qpsol: str = "qrqp"
    """CasADi conic plugin for the QP: "qrqp" (active set) or "osqp"."""
    init_iterations: int = 50
    """SQP iterations of a call without a warm start (the start of a run)."""
    init_tol: float = 1e-6
    """Stop those iterations when the step's infinity norm is below this."""

    def __post_init__(self):
        super().__post_init__()
        if self.qpsol not in ("qrqp", "osqp"):
            raise ValueError(f"qpsol must be 'qrqp' or 'osqp', got {self.qpsol!r}")
        if self.init_iterations < 1:
            raise ValueError(f"init_iterations must be at least 1, got {self.init_iterations}")


# ------------------------------------------------------------ formulation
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
        w = []
        for k in range(N):
            w += [X[k], U[k]]
        w.append(X[N])
        w = ca.vertcat(*w)
        x_meas, u_prev = ca.SX.sym("x_meas", NX), ca.SX.sym("u_prev", NU)
        dist = ca.SX.sym("dist", ND)
        R = ca.SX.sym("ref", NREF, N + 1)
        p = ca.vertcat(x_meas, u_prev, dist, ca.vec(R))
        # rotor-thrust offsets that cancel the disturbance torque at zero collective change
        # (the torque part of the steady-state target; zero without a disturbance)
        counter = ca.DM(np.linalg.inv(P.mixer)[:, 1:4]) @ (-dist[3:6])

        def state_residual(x, r, scale):
            V = _rotation(x[3], x[4], x[5]) @ x[6:9]
            return ca.vertcat(math.sqrt(scale * o.w_position) * (x[0:3] - r[0:3]),
                              math.sqrt(scale * o.w_tilt) * (x[3:5] - r[6:8]),
                              math.sqrt(scale * o.w_yaw) * (x[5] - r[8]),
                              math.sqrt(scale * o.w_velocity) * (V - r[3:6]),
                              math.sqrt(scale * o.w_rates) * (x[9:12] - r[9:12]))

        res, g = [], [X[0] - x_meas]
        su, sd = math.sqrt(h * o.w_thrust), math.sqrt(h * o.w_thrust_rate) / h
        for k in range(N):
            r = R[:, k]
            res += [state_residual(X[k], r, h), su * (U[k] - r[12] - counter),
                    sd * (U[k] - (u_prev if k == 0 else U[k - 1]))]
            g.append(self.Fd(X[k], U[k], dist) - X[k + 1])
        res.append(state_residual(X[N], R[:, N], h * o.terminal_factor))
        r_all = ca.vertcat(*res)
        g = ca.vertcat(*g)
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
        self._lin = None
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
            self._lin = ca.Function("nmpc_gn_qp", [self.w_sym, self.p_sym], [H, grad, A, self.g_sym],
                                    ["w", "p"], ["H", "g", "A", "c"])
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
        d = np.zeros(ND) if disturbance is None else np.asarray(disturbance, dtype=np.float64).reshape(ND)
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
        and the disturbance held over the horizon (6: force, inertial; torque, body; default zero)."""
        preview = np.asarray(preview, dtype=np.float64)
        if preview.shape != (self.N + 1, NREF):
            raise ParameterError(f"preview must have shape ({self.N + 1}, {NREF}), got {preview.shape}")
        d = np.zeros(ND) if disturbance is None else np.asarray(disturbance, dtype=np.float64)
        if d.shape != (ND,) or not np.all(np.isfinite(d)):
            raise ParameterError(f"disturbance must be a finite vector of shape ({ND},), got {np.shape(disturbance)}")
        return np.concatenate([np.asarray(x_meas, dtype=np.float64).reshape(NX),
                               np.asarray(u_prev, dtype=np.float64).reshape(NU), d, preview.ravel()])

    def problem(self, x_meas, preview: np.ndarray, u_prev, lam_x0: np.ndarray | None = None,
                lam_g0: np.ndarray | None = None, disturbance=None) -> "NMPCProblem":
        """The problem of one step (see :class:`NMPCProblem`)."""
        return NMPCProblem(self, self.parameters(x_meas, preview, u_prev, disturbance), lam_x0, lam_g0)

    def describe(self) -> dict[str, Any]:
        d = {f.name: getattr(self.options, f.name) for f in fields(NMPCOptions) if f.name != "believed"}
        return {**d, "n": self.n, "believed_mass": self.params.mass}


class NMPCProblem:
    """One step's NLP: a formulation plus its parameter vector (and optional dual warm start).

    What every backend gets and what :meth:`Backend.solve` scores: ``n`` (decision
    size), ``cost(x)`` (the NLP objective, by a CasADi Function) and ``violation(x)``
    (largest dynamics / initial-state defect or thrust-bound excess).
    """

    def __init__(self, formulation: NMPCFormulation, p: np.ndarray, lam_x0: np.ndarray | None = None,
                 lam_g0: np.ndarray | None = None) -> None:
        self.formulation = formulation
        self.p = np.asarray(p, dtype=np.float64)
        if self.p.shape != (formulation.n_par,):
            raise ParameterError(f"p must have shape ({formulation.n_par},), got {self.p.shape}")
        ok = lambda a, n: a is not None and np.shape(a) == (n,) and np.all(np.isfinite(a))  # noqa: E731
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

    def cost(self, x) -> float:
        return float(self.formulation.cost_fn(np.asarray(x, dtype=np.float64), self.p))

    def violation(self, x) -> float:
        f = self.formulation
        x = np.asarray(x, dtype=np.float64)
        g = np.asarray(f.g_fn(x, self.p)).reshape(-1)
        bound = max(float(np.max(f.lbw - x)), float(np.max(x - f.ubw)), 0.0)
        return max(float(np.max(np.abs(g))), bound)


def reference_preview(reference: Reference, t: float, formulation: NMPCFormulation,
                      yaw_now: float | None = None, force=None) -> np.ndarray:
    """The reference sampled at ``t + k h``, k = 0..N, as the NLP's (N+1, 13) preview.

    Yaw is shifted by the multiple of 2 pi that puts its first sample within pi of
    ``yaw_now``; roll/pitch come from the reference acceleration (flatness), the
    body rates are the reference yaw rate at that attitude, the thrust reference is hover.

    With ``force`` (a disturbance-force estimate, inertial, N) the roll/pitch and thrust
    references are the steady-state target of offset-free MPC: the attitude and the
    per-rotor thrust ``|m (a_r + g e_z) - force| / 4`` whose thrust vector produces the
    reference acceleration against gravity *and* that force (flatness with
    ``a_r - force / m``). ``force=None`` is the plain NMPC's preview.
    """
    N, h, P = formulation.N, formulation.h, formulation.params
    s = reference.evaluate(t + h * np.arange(N + 1))
    yaw = np.asarray(s.yaw, dtype=np.float64)
    if yaw_now is not None and math.isfinite(yaw_now):
        yaw = yaw + 2 * math.pi * round((yaw_now - yaw[0]) / (2 * math.pi))
    acc = np.asarray(s.acc, dtype=np.float64)
    if force is not None:
        acc = acc - np.asarray(force, dtype=np.float64).reshape(1, 3) / P.mass
    att = reference_attitude(acc, yaw, P.gravity)
    phi, theta = att[:, 0], att[:, 1]
    out = np.empty((N + 1, NREF))
    out[:, 0:3] = s.pos
    out[:, 3:6] = s.vel
    out[:, 6] = phi
    out[:, 7] = theta
    out[:, 8] = yaw
    r = s.yaw_rate
    out[:, 9] = -np.sin(theta) * r
    out[:, 10] = np.sin(phi) * np.cos(theta) * r
    out[:, 11] = np.cos(phi) * np.cos(theta) * r
    if force is None:
        out[:, 12] = P.hover_thrust
    else:
        out[:, 12] = 0.25 * P.mass * np.linalg.norm(acc + np.array([0.0, 0.0, P.gravity]), axis=1)
    return out


# ---------------------------------------------------------------- backends
class _NMPCBackend(Backend):
    kind = Kind.OTHER
    warm_starts = True
    requires = ("casadi",)
    distribution = "casadi"
    Options = NMPCOptions

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self._formulation: NMPCFormulation | None = None
        self._built_for: NMPCFormulation | None = None

    @property
    def formulation(self) -> NMPCFormulation:
        """The formulation given by this backend's options (built on first use)."""
        if self._formulation is None:
            self._formulation = NMPCFormulation(self.options)
        return self._formulation

    def _ensure(self, formulation: NMPCFormulation) -> float:
        """Build the solver for ``formulation`` if not yet done; return the seconds spent."""
        if formulation is self._built_for:
            return 0.0
        t0 = time.perf_counter()
        self._build(formulation)
        self._built_for = formulation
        return time.perf_counter() - t0

    def _build(self, formulation: NMPCFormulation) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class NMPCIpopt(_NMPCBackend):
    """The NMPC's NLP solved to convergence by IPOPT (exact Hessian, MUMPS); the exact baseline."""

    name = "nmpc-ipopt"
    Options = NMPCIpoptOptions

    _STATUS = {"Solve_Succeeded": Status.OPTIMAL, "Solved_To_Acceptable_Level": Status.INACCURATE,
               "Maximum_Iterations_Exceeded": Status.ITERATION_LIMIT,
               "Infeasible_Problem_Detected": Status.INFEASIBLE,
               "Maximum_CpuTime_Exceeded": Status.TIME_LIMIT, "Maximum_WallTime_Exceeded": Status.TIME_LIMIT}

    @classmethod
    def map_status(cls, return_status: str) -> Status:
        """IPOPT's ``return_status`` as a :class:`Status` (unknown strings: ERROR)."""
        s = cls._STATUS.get(return_status)
        if s is None:
            s = Status.INFEASIBLE if "Infeasible" in return_status else Status.ERROR
        return s

    def _ipopt_options(self, warm: bool) -> dict:
        o = self.options
        ip = {"print_level": o.print_level, "sb": "yes", "tol": o.tol, "max_iter": o.max_iter,
              "hessian_approximation": "exact", "linear_solver": "mumps"}
        if o.max_wall_time > 0:
            ip["max_wall_time"] = o.max_wall_time
        if warm:
            ip.update(warm_start_init_point="yes", mu_init=o.mu_init_warm, warm_start_bound_push=1e-6,
                      warm_start_bound_frac=1e-6, warm_start_slack_bound_push=1e-6,
                      warm_start_slack_bound_frac=1e-6, warm_start_mult_bound_push=1e-6)
        return {"expand": True, "print_time": False, "error_on_fail": False, "ipopt": ip}

    def _build(self, formulation):
        import casadi as ca

        self._cold = ca.nlpsol("nmpc_ipopt_cold", "ipopt", formulation.nlp, self._ipopt_options(False))
        self._warm = ca.nlpsol("nmpc_ipopt_warm", "ipopt", formulation.nlp, self._ipopt_options(True))

    def _solve(self, problem: NMPCProblem, warm_start):
        f = problem.formulation
        setup = self._ensure(f)
        args = {"p": problem.p, "lbx": f.lbw, "ubx": f.ubw, "lbg": 0.0, "ubg": 0.0}
        if warm_start is not None and problem.lam_g0 is not None:
            solver = self._warm
            args.update(x0=warm_start, lam_g0=problem.lam_g0,
                        lam_x0=problem.lam_x0 if problem.lam_x0 is not None else np.zeros(f.n))
        else:
            solver = self._cold
            args["x0"] = warm_start if warm_start is not None else problem.initial_guess()
        t0 = time.perf_counter()
        sol = solver(**args)
        t1 = time.perf_counter()
        stats = solver.stats()
        raw = str(stats.get("return_status", "unknown"))
        x = np.asarray(sol["x"]).reshape(-1)
        return RawSolution(x, self.map_status(raw), int(stats.get("iter_count", 0)), setup, t1 - t0,
                           extras={"raw_status": raw, "warm": solver is self._warm,
                                   "lam_x": np.asarray(sol["lam_x"]).reshape(-1),
                                   "lam_g": np.asarray(sol["lam_g"]).reshape(-1)})


class NMPCRTI(_NMPCBackend):
    """Real-time iteration: one Gauss-Newton SQP step per call, QP by a persistent CasADi conic."""

    name = "nmpc-rti"
    Options = NMPCRTIOptions

    def _build(self, formulation):
        import casadi as ca

        lin = formulation.gauss_newton_qp()
        self._lin = lin
        H, A = lin.sparsity_out(0), lin.sparsity_out(2)
        if self.options.qpsol == "qrqp":
            opts = {"print_iter": False, "print_header": False, "print_info": False}
        else:
            opts = {"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True,
                             "max_iter": 20000}, "warm_start_primal": True, "warm_start_dual": True}
        opts.update(error_on_fail=False, print_time=False)
        self._qp = ca.conic("nmpc_rti_qp", self.options.qpsol, {"h": H, "a": A}, opts)

    def _solve(self, problem: NMPCProblem, warm_start):
        f = problem.formulation
        setup = self._ensure(f)
        o = self.options
        cold = warm_start is None
        w = problem.initial_guess() if cold else warm_start.copy()
        lam_x = problem.lam_x0 if problem.lam_x0 is not None else np.zeros(f.n)
        lam_g = problem.lam_g0 if problem.lam_g0 is not None else np.zeros(f.ng)
        n_iter = o.init_iterations if cold else 1
        t_lin = t_qp = 0.0
        step = math.inf
        qp_iters = 0
        status = Status.ITERATION_LIMIT if cold else Status.OPTIMAL
        raw = ""
        t0 = time.perf_counter()
        it = 0
        for it in range(1, n_iter + 1):
            ta = time.perf_counter()
            H, grad, A, c = self._lin(w, problem.p)
            c = np.asarray(c).reshape(-1)
            tb = time.perf_counter()
            sol = self._qp(h=H, g=grad, a=A, lba=-c, uba=-c, lbx=f.lbw - w, ubx=f.ubw - w,
                           x0=np.zeros(f.n), lam_x0=lam_x, lam_a0=lam_g)
            tc = time.perf_counter()
            t_lin += tb - ta
            t_qp += tc - tb
            st = self._qp.stats()
            raw = str(st.get("return_status", ""))
            qp_iters += int(st.get("iter_count", 0) or 0)
            dw = np.asarray(sol["x"]).reshape(-1)
            if not st.get("success", False) or not np.all(np.isfinite(dw)):
                status = Status.ERROR
                break
            w = w + dw
            lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            lam_g = np.asarray(sol["lam_a"]).reshape(-1)
            step = float(np.max(np.abs(dw)))
            if cold and step < o.init_tol:
                status = Status.OPTIMAL
                break
        t1 = time.perf_counter()
        return RawSolution(w if status is not Status.ERROR else None, status, it, setup, t1 - t0,
                           extras={"raw_status": raw, "step_norm": step, "qp_iterations": qp_iters,
                                   "linearise_time": t_lin, "qp_time": t_qp, "cold": cold,
                                   "lam_x": lam_x, "lam_g": lam_g})


# ---------------------------------------------------- disturbance estimate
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
        roll_pitch = 2.0 * P.arm_length * min(hover - P.thrust_min, P.thrust_max - hover)
        self.torque_max = o.disturbance_torque_limit * np.array([roll_pitch, roll_pitch, P.yaw_authority()])
        self.reset()

    def reset(self) -> None:
        """Zero the estimate and forget the previous sample."""
        self.estimate = np.zeros(ND)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None

    def update(self, t: float, state: np.ndarray) -> np.ndarray:
        """The estimate at ``t`` from the measured ``state`` (and the sample recorded last step)."""
        from mpcbench.plant import rotation_matrix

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
        self._prev = (float(t), np.array(state, dtype=np.float64), np.array(thrusts, dtype=np.float64))


# -------------------------------------------------------------- controller
METHODS = {"ipopt": NMPCIpopt, "rti": NMPCRTI}


class NMPCController(Controller):
    """Standalone NMPC commanding the four rotor thrusts (no inner loop).

    Parameters
    ----------
    believed : QuadrotorParams, optional
        The parameters of the controller's model (default: the seed's airframe).
    method : {"ipopt", "rti"}
        :class:`NMPCIpopt` (to convergence) or :class:`NMPCRTI` (one SQP step).
    **options
        Options of that backend (:class:`NMPCIpoptOptions` / :class:`NMPCRTIOptions`),
        e.g. ``horizon``, ``step``, weights. Unknown names raise ``OptionError``.

    The period is the NMPC step ``h`` (default 0.05 s; it must be a multiple of the
    simulator's ``dt``). Per step it logs (``Command.info``) ``fallback`` (1 if the
    shifted previous plan was applied), ``plan_thrust_min``/``plan_thrust_max`` (of the
    planned inputs used) and ``cost``; with ``disturbance_estimation`` (the default)
    also the estimate used by that step's predictions, ``dist_fx``, ``dist_fy``,
    ``dist_fz`` (N, inertial), ``dist_mx``, ``dist_my``, ``dist_mz`` (N m, body), and
    ``dist_force_norm`` (see :class:`DisturbanceEstimator`).
    """

    inner = None

    def __init__(self, believed: QuadrotorParams | None = None, method: str = "ipopt", **options: Any) -> None:
        if method not in METHODS:
            raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        self.method = method
        self.backend: _NMPCBackend = METHODS[method](believed=believed, **options)
        self.formulation = self.backend.formulation
        self.params = self.formulation.params
        self.period = self.formulation.h
        self.name = f"nmpc-{method}"
        self.estimator = DisturbanceEstimator(self.formulation) \
            if self.formulation.options.disturbance_estimation else None
        self._clear()

    def _clear(self) -> None:
        self._w: np.ndarray | None = None          # warm start (shifted previous solution)
        self._lam: tuple | None = None             # shifted duals
        self._plan: np.ndarray | None = None       # remaining planned inputs (k, 4)
        self._u_prev = np.full(NU, self.params.hover_thrust)
        self._failures = 0
        self.last_result: SolveResult | None = None
        if self.estimator is not None:
            self.estimator.reset()

    def reset(self, reference: Reference, state0: np.ndarray) -> None:
        self._clear()

    def step(self, t: float, state: np.ndarray, reference: Reference) -> Command:
        f = self.formulation
        P = self.params
        est = self.estimator
        d = None
        if est is not None:
            try:
                d = est.update(t, state).copy()
            except Exception:  # noqa: BLE001 - keep the last estimate
                d = est.estimate.copy()
        try:
            preview = reference_preview(reference, t, f, float(state[5]), None if d is None else d[:3])
            lam_x, lam_g = self._lam if self._lam is not None else (None, None)
            problem = f.problem(state, preview, self._u_prev, lam_x, lam_g, d)
            res = self.backend.solve(problem, warm_start=self._w)
        except Exception as exc:  # noqa: BLE001 - a failing step falls back, never raises
            res = SolveResult(None, Status.ERROR, math.nan, math.inf, 0, 0.0, 0.0, 0.0,
                              extras={"error": f"{type(exc).__name__}: {exc}"})
        self.last_result = res
        info: dict[str, float] = {}
        if res.ok:
            X, U = f.unpack(res.x)
            self._plan = U
            self._failures = 0
            try:
                self._w = f.shift(res.x, d)
                lx, lg = res.extras.get("lam_x"), res.extras.get("lam_g")
                self._lam = f.shift_duals(lx, lg) if lx is not None and lg is not None else None
            except Exception:  # noqa: BLE001
                self._w, self._lam = None, None
            info.update(fallback=0.0, cost=res.cost)
        else:
            self._failures += 1
            if self._plan is not None and len(self._plan) > 1:
                self._plan = self._plan[1:]
            else:
                self._plan = np.full((1, NU), P.hover_thrust)
            if self._w is not None:
                self._w = f.shift(self._w, d) if self._failures < 3 else None
            self._lam = None
            info.update(fallback=1.0, cost=math.nan)
        u = np.clip(self._plan[0], P.thrust_min, P.thrust_max)
        info.update(plan_thrust_min=float(np.min(self._plan)), plan_thrust_max=float(np.max(self._plan)))
        self._u_prev = u
        if "step_norm" in res.extras:
            info["step_norm"] = float(res.extras["step_norm"])
        if est is not None:
            est.record(t, state, u)
            info.update(zip(("dist_fx", "dist_fy", "dist_fz", "dist_mx", "dist_my", "dist_mz"), map(float, d)))
            info["dist_force_norm"] = float(np.linalg.norm(d[:3]))
        return Command(thrusts=u, solve=res, info=info)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "period": self.period, "method": self.method, **self.formulation.describe()}


def make_nmpc(method: str = "ipopt", believed: QuadrotorParams | None = None, **options: Any) -> NMPCController:
    """A standalone NMPC controller: ``make_nmpc("rti", horizon=20, step=0.05)``.

    ``method`` is ``"ipopt"`` (IPOPT to convergence) or ``"rti"`` (real-time
    iteration); ``options`` are the backend's (see :class:`NMPCIpoptOptions`,
    :class:`NMPCRTIOptions`).
    """
    return NMPCController(believed=believed, method=method, **options)
