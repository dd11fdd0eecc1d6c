"""The seed's velocity-loop MPC, posed as one dense QP per step.

Model (the seed's kinematics, ``eta = [X; delta]``, ``vartheta = [v_body; omega]``)::

    eta' = J(eta) vartheta,   J = blkdiag(T(phi, theta, psi), R(phi, theta))

linearised about the desired operating point ``(eta_d, vartheta_d)``::

    eta_e' = A_c eta_e + B_c vartheta_e,
    A_c = d(J(eta) vartheta)/d eta  at (eta_d, vartheta_d),   B_c = J(eta_d)

with ``eta_e = eta - eta_d`` and ``vartheta_e = vartheta - vartheta_d``. Only the
attitude columns of ``A_c`` are non-zero (``J`` does not depend on the position)::

    A_c = [[0, d(T v_d)/d delta], [0, d(R omega_d)/d delta]]

``d(T v)/d phi = T (e1 x v)``, ``d(T v)/d theta = Rz Ry (e2 x Rx v)``,
``d(T v)/d psi = e3 x (T v)`` (``T = Rz(psi) Ry(theta) Rx(phi)``), and the
``R omega`` derivatives are written out in :func:`_nb_jacobian`; all analytic, a
few dozen flops per step.

**Discretisation** (zero-order hold at ``Ts``): ``expm([[A_c, B_c], [0, 0]] Ts) =
[[A, B], [0, I]]``. The default ``"series"`` method evaluates exactly this matrix
exponential as ``A = I + A_c h P``, ``B = h P B_c`` with
``P = sum_k (A_c h)^k / (k + 1)!`` (Horner), the number of terms chosen so that
the first neglected term is below 1e-17 relative, and ``h = Ts / 2^s`` with
scaling and squaring (``A <- A A``, ``B <- A B + B``) if ``||A_c Ts||_inf > 0.5``.
On the helix ``||A_c Ts|| ~ 0.04``: 7-8 terms, no squaring, agreement with
``scipy.linalg.expm`` to ~1e-16. ``"expm"`` calls scipy (slow, for checks).

**Augmented model** ``xi(k) = [eta_e(k); vartheta_e(k-1)]`` (12 states)::

    xi(k+1) = [[A, B], [0, I]] xi(k) + [[B], [I]] dU(k),    y(k) = [I 0] xi(k) = eta_e(k)

**Prediction** over ``Np`` steps with ``Nc`` moves (later increments are zero):
``Y = Psi xi + Theta dU`` with row block ``i = 1..Np`` of ``Psi`` equal to
``[A^i, S_{i-1}]`` and block ``(i, j)`` (``j = 0..Nc-1``) of ``Theta`` equal to
``S_{i-1-j}`` for ``i - 1 >= j`` (zero otherwise), ``S_k = sum_{l<=k} A^l B``.

**Cost** (the seed's J, exactly)::

    J = sum_{i=1..Np} ||eta_e(t+i)||_Q^2 + sum_{i=0..Nc-1} ||d vartheta_e(t+i)||_R^2
      = 1/2 x' H x + g' x + offset,
    H = 2 (Theta' Qbar Theta + Rbar),  g = 2 Theta' Qbar Psi xi,  offset = xi' Psi' Qbar Psi xi

so :meth:`QP.cost` returns J itself (``>= 0``). ``Theta`` and ``Psi`` are never
formed per step: the compiled builder uses ``S_k = B + A S_{k-1}``, the free
response ``e_i = A e_{i-1} + B u_prev`` (``= Psi_i xi``) and the block-Toeplitz
structure ``H_{j1,j2} = 2 sum_{n=0}^{Np-1-j2} S_{n+j2-j1}' Q S_n``.
:func:`prediction_matrices` forms them explicitly (tests, analysis).

**Constraints** ``lb <= A_inq x <= ub`` (``x = dU``, ``6 Nc`` variables), rows:

* ``6 Nc`` velocity rows ``u_prev + sum_{l<=i} dU_l`` (cumulative sums; block
  lower-triangular identity blocks), bounded by ``+-velocity_bound`` on the
  error velocity ``vartheta_e`` (``bound_on="error"``, the seed's literal text)
  or on the absolute command ``vartheta_d + vartheta_e`` (``bound_on="command"``,
  physically meaningful; ``vartheta_d`` is held over the horizon like the model).
* ``6 Nc`` increment rows (identity), ``+-increment_bound``.

The velocity-row bounds are relaxed only when the previous command already lies
outside them (which can happen with ``bound_on="command"`` when ``vartheta_d``
moves, or after a fallback): row ``i`` then admits the point reached by the
fastest admissible return, ``u_prev -+ (i + 1) increment_bound``, so the QP is
always feasible. With the previous command inside the bounds nothing changes.

Everything constant is cached by :class:`QPBuilder` (``A_inq``, the increment
bounds, the weights, the work arrays); a step is one compiled call (about 8 us for
the seed's N_p = 5, 30 us for N_p = 100) plus the :class:`~mpcbench.QP` object
(validating constructor, about 25 us, or the builder's trusted fast path).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace

import numba as nb
import numpy as np

from .errors import ParameterError
from .qp import QP

__all__ = ["MPCSettings", "QPBuilder", "kinematics_jacobians", "discretise", "prediction_matrices",
           "augmented_model", "unconstrained_gain", "closed_loop_poles", "wrap_angle"]

_jit = nb.njit(cache=True, nogil=True)
_BOUND_ON = ("error", "command")
_DISCRETISATION = ("series", "expm")
_ATT_REF = ("inner", "flat")
_VEL_FRAME = ("measured", "desired")


# --------------------------------------------------------------------------- settings
def _int_field(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if value < lo:
        raise ParameterError(f"{name} must be >= {lo}, got {value!r}")
    return int(value)


def _vec6(name: str, value, *, positive: bool, allow_inf: bool) -> tuple:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number or a 6-vector, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(6, float(arr))
    if arr.shape != (6,):
        raise ParameterError(f"{name} must be a number or a 6-vector (3 translational, 3 rotational), "
                             f"got shape {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise ParameterError(f"{name} must be {'non-NaN' if allow_inf else 'finite'}, got {arr.tolist()}")
    if positive and np.any(arr <= 0):
        raise ParameterError(f"{name} must be positive, got {arr.tolist()}")
    if not positive and np.any(arr < 0):
        raise ParameterError(f"{name} must be non-negative, got {arr.tolist()}")
    return tuple(float(a) for a in arr)


def _choice(name: str, value, allowed: tuple) -> str:
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


@dataclass(frozen=True)
class MPCSettings:
    """Settings of the velocity-loop MPC and of how the cascade uses its output.

    Vector fields take a number (all six channels) or a 6-vector ordered
    ``[vx, vy, vz, p, q, r]`` / ``[x, y, z, phi, theta, psi]``. Checked at
    construction; a bad value raises :class:`~mpcbench.ParameterError` naming the field.
    Presets: :meth:`seed` (the seed's numbers) and :meth:`tuned` (``docs/tuning.md``).
    """

    #: prediction horizon N_p (steps of ``sample_time``). Seed: 5.
    prediction_horizon: int = 5
    #: control horizon N_c (moves; 1 <= N_c <= N_p). Seed: 5. The QP has 6 N_c variables.
    control_horizon: int = 5
    #: sampling time T_s of the MPC (s). Seed: 0.01.
    sample_time: float = 0.01
    #: state weights Q on eta_e = [X_e (m); delta_e (rad)]: 1/m^2 and 1/rad^2, >= 0. Seed: (10, 10, 10, 1, 1, 1).
    q: tuple = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
    #: increment weights R on d vartheta_e: (s/m)^2 and (s/rad)^2 per step, > 0. Seed: 0.1.
    r: tuple = (0.1,) * 6
    #: velocity bound |vartheta| <= bound (m/s, m/s, m/s, rad/s, rad/s, rad/s); inf = none.
    #: Not in the seed: 6 m/s and 3 rad/s (documented choice).
    velocity_bound: tuple = (6.0, 6.0, 6.0, 3.0, 3.0, 3.0)
    #: increment bound |d vartheta_e| <= bound per step (m/s, rad/s); inf = none.
    #: Not in the seed: 1 m/s and 0.5 rad/s per step.
    increment_bound: tuple = (1.0, 1.0, 1.0, 0.5, 0.5, 0.5)
    #: what ``velocity_bound`` limits: ``"error"`` (vartheta_e, the seed's literal
    #: text) or ``"command"`` (vartheta_d + vartheta_e, the velocity actually commanded).
    bound_on: str = "error"
    #: ZOH discretisation: ``"series"`` (exact matrix-exponential series, compiled) or ``"expm"`` (scipy).
    discretisation: str = "series"
    #: use the MPC's angular channel omega_d + omega_e as the body-rate command of
    #: the rotational SMC (the seed's structure, MODE_RATES); False: the SMC's own
    #: attitude loop makes the rate command (MODE_ATTITUDE).
    rate_command: bool = True
    #: roll/pitch reference of the angular channel: ``"inner"`` (the SMC's last
    #: force-direction attitude) or ``"flat"`` (the tilt that produces m a_ref - G at the reference yaw).
    attitude_reference: str = "inner"
    #: rotation turning the body-frame velocity command into the inertial command of the SMC:
    #: ``"measured"`` (T of the measured attitude, consistent with the MPC's model X' = T(delta) v)
    #: or ``"desired"`` (T of the reference attitude delta_d).
    velocity_frame: str = "measured"

    def __post_init__(self) -> None:
        np_ = _int_field("prediction_horizon", self.prediction_horizon, 1)
        nc = _int_field("control_horizon", self.control_horizon, 1)
        if nc > np_:
            raise ParameterError(f"control_horizon ({nc}) must not exceed prediction_horizon ({np_})")
        object.__setattr__(self, "prediction_horizon", np_)
        object.__setattr__(self, "control_horizon", nc)
        try:
            ts = float(self.sample_time)
        except (TypeError, ValueError):
            raise ParameterError(f"sample_time must be a number (s), got {self.sample_time!r}") from None
        if not (math.isfinite(ts) and ts > 0):
            raise ParameterError(f"sample_time must be positive and finite (s), got {self.sample_time!r}")
        object.__setattr__(self, "sample_time", ts)
        object.__setattr__(self, "q", _vec6("q", self.q, positive=False, allow_inf=False))
        object.__setattr__(self, "r", _vec6("r", self.r, positive=True, allow_inf=False))
        object.__setattr__(self, "velocity_bound", _vec6("velocity_bound", self.velocity_bound,
                                                         positive=True, allow_inf=True))
        object.__setattr__(self, "increment_bound", _vec6("increment_bound", self.increment_bound,
                                                          positive=True, allow_inf=True))
        _choice("bound_on", self.bound_on, _BOUND_ON)
        _choice("discretisation", self.discretisation, _DISCRETISATION)
        if not isinstance(self.rate_command, (bool, np.bool_)):
            raise ParameterError(f"rate_command must be True or False, got {self.rate_command!r}")
        object.__setattr__(self, "rate_command", bool(self.rate_command))
        _choice("attitude_reference", self.attitude_reference, _ATT_REF)
        _choice("velocity_frame", self.velocity_frame, _VEL_FRAME)

    # ----------------------------------------------------------------- presets
    @classmethod
    def seed(cls, **overrides) -> "MPCSettings":
        """The seed's MPC: N_p = N_c = 5, T_s = 0.01 s, Q = diag(10, 10, 10, 1, 1, 1), R = 0.1 I,
        the angular channel as the body-rate command, bounds on the error velocity
        (the seed's text) at the documented values 6 m/s, 3 rad/s, 1 m/s and 0.5 rad/s per step."""
        return cls(**overrides)

    @classmethod
    def tuned(cls, **overrides) -> "MPCSettings":
        """Separated in bandwidth, still 30 variables and the seed's structure (``docs/tuning.md``).

        N_p = 100 (1 s), N_c = 5, Q as the seed, R = diag(100, 100, 100, 0.1, 0.1, 0.1):
        unconstrained poles at hover -1.9 and -20.5 1/s (position channel, slower than the
        SMC velocity loop) and -17 +/- 15j 1/s (attitude channel, about half the rotational
        SMC's bandwidth); bounds on the absolute command; the angular channel is the
        body-rate command; roll/pitch reference from the SMC's force direction.
        """
        base = dict(prediction_horizon=100, control_horizon=5, q=(10.0, 10.0, 10.0, 1.0, 1.0, 1.0),
                    r=(100.0, 100.0, 100.0, 0.1, 0.1, 0.1), bound_on="command", rate_command=True,
                    attitude_reference="inner", velocity_frame="measured")
        base.update(overrides)
        return cls(**base)

    # ------------------------------------------------------------------- views
    @property
    def n_variables(self) -> int:
        """Decision variables, 6 N_c."""
        return 6 * self.control_horizon

    @property
    def n_rows(self) -> int:
        """Constraint rows, 12 N_c (velocity rows, then increment rows)."""
        return 12 * self.control_horizon

    def replace(self, **changes) -> "MPCSettings":
        """A validated copy with some fields changed."""
        return replace(self, **changes)

    def describe(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


# ----------------------------------------------------------------- compiled kernels
@_jit
def _nb_wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def _nb_jacobian(phi, theta, psi, vd, A, B):
    """A_c (6x6) and B_c = J(eta_d) (6x6) of eta' = J(eta) vartheta at (eta_d, vartheta_d)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    tt = st / ct
    for i in range(6):
        for j in range(6):
            A[i, j] = 0.0
            B[i, j] = 0.0
    # B_c = blkdiag(T, R)
    B[0, 0] = cp * ct
    B[0, 1] = cp * st * sf - sp * cf
    B[0, 2] = cp * st * cf + sp * sf
    B[1, 0] = sp * ct
    B[1, 1] = sp * st * sf + cp * cf
    B[1, 2] = sp * st * cf - cp * sf
    B[2, 0] = -st
    B[2, 1] = ct * sf
    B[2, 2] = ct * cf
    B[3, 3] = 1.0
    B[3, 4] = sf * tt
    B[3, 5] = cf * tt
    B[4, 4] = cf
    B[4, 5] = -sf
    B[5, 4] = sf / ct
    B[5, 5] = cf / ct
    v0, v1, v2 = vd[0], vd[1], vd[2]
    q, r = vd[4], vd[5]
    # d(T v)/d phi = T (e1 x v), e1 x v = (0, -v2, v1)
    for i in range(3):
        A[i, 3] = -B[i, 1] * v2 + B[i, 2] * v1
    # d(T v)/d theta = Rz Ry (e2 x Rx v)
    a0 = v0
    a2 = sf * v1 + cf * v2
    b0, b1, b2 = a2, 0.0, -a0
    c0 = ct * b0 + st * b2
    c1 = b1
    c2 = -st * b0 + ct * b2
    A[0, 4] = cp * c0 - sp * c1
    A[1, 4] = sp * c0 + cp * c1
    A[2, 4] = c2
    # d(T v)/d psi = e3 x (T v)
    tv0 = B[0, 0] * v0 + B[0, 1] * v1 + B[0, 2] * v2
    tv1 = B[1, 0] * v0 + B[1, 1] * v1 + B[1, 2] * v2
    A[0, 5] = -tv1
    A[1, 5] = tv0
    A[2, 5] = 0.0
    # R(phi, theta) omega: [p + sf tt q + cf tt r, cf q - sf r, (sf q + cf r) / ct]
    A[3, 3] = cf * tt * q - sf * tt * r
    A[4, 3] = -sf * q - cf * r
    A[5, 3] = (cf * q - sf * r) / ct
    u = sf * q + cf * r
    A[3, 4] = u / (ct * ct)
    A[4, 4] = 0.0
    A[5, 4] = u * st / (ct * ct)


@_jit
def _nb_matmul(X, Y, out):
    n, k = X.shape
    m = Y.shape[1]
    for i in range(n):
        for j in range(m):
            s = 0.0
            for l in range(k):
                s += X[i, l] * Y[l, j]
            out[i, j] = s


@_jit
def _nb_zoh(Ac, Bc, ts, Ad, Bd):
    """Exact ZOH discretisation by the matrix-exponential series with scaling and squaring."""
    n = Ac.shape[0]
    nrm = 0.0
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += abs(Ac[i, j])
        nrm = max(nrm, s)
    nrm *= ts
    squarings = 0
    h = ts
    while nrm > 0.5:
        nrm *= 0.5
        h *= 0.5
        squarings += 1
    # number of series terms: first neglected term nrm^(K+1)/(K+2)! < 1e-17
    K = 0
    term = 1.0
    while K < 30:
        term *= nrm / (K + 2)
        if term < 1e-17:
            break
        K += 1
    # P = sum_{k=0}^{K} (A h)^k / (k+1)!  by Horner: P = I + Ah/2 (I + Ah/3 (I + ...))
    Ah = Ac * h
    P = np.eye(n)
    tmp = np.empty((n, n))
    for k in range(K, 0, -1):
        _nb_matmul(Ah, P, tmp)
        f = 1.0 / (k + 1)
        for i in range(n):
            for j in range(n):
                P[i, j] = (1.0 if i == j else 0.0) + f * tmp[i, j]
    _nb_matmul(Ah, P, tmp)
    for i in range(n):
        for j in range(n):
            Ad[i, j] = (1.0 if i == j else 0.0) + tmp[i, j]
    _nb_matmul(P, Bc, tmp)
    for i in range(n):
        for j in range(n):
            Bd[i, j] = h * tmp[i, j]
    for _ in range(squarings):
        # [[A, B],[0, I]]^2 = [[A A, A B + B],[0, I]]
        _nb_matmul(Ad, Bd, tmp)
        for i in range(n):
            for j in range(n):
                tmp[i, j] += Bd[i, j]
        Bd[:, :] = tmp
        _nb_matmul(Ad, Ad, tmp)
        Ad[:, :] = tmp


#: below this many terms per Toeplitz sum the compiled loops beat a BLAS call
_BLAS_MIN_TERMS = 8


@_jit
def _nb_build(Ad, Bd, eta_e, u_prev, vd, q, r, vbound, dbound, bound_cmd, Np, Nc, S, QS, QE, H, g, lb, ub):
    """H, g, lb, ub (written in place) of the seed's QP for the discrete model (Ad, Bd).

    ``S`` and ``QS`` (6 Np x 6) and ``QE`` (6 Np) are work arrays: the stacked
    ``S_k``, ``Q S_k`` and ``Q e_i``. Returns (offset, whether H, g, offset are
    finite and lb, ub free of NaN)."""
    # S_k = sum_{l<=k} A^l B = B + A S_{k-1} (rows 6k..6k+5);  QS_k = Q S_k
    for i in range(6):
        for j in range(6):
            S[i, j] = Bd[i, j]
    for k in range(1, Np):
        o, p = 6 * k, 6 * (k - 1)
        for i in range(6):
            for j in range(6):
                s = Bd[i, j]
                for l in range(6):
                    s += Ad[i, l] * S[p + l, j]
                S[o + i, j] = s
    for k in range(Np):
        for i in range(6):
            for j in range(6):
                QS[6 * k + i, j] = q[i] * S[6 * k + i, j]
    # H_{j1,j2} = 2 sum_{n=0}^{Np-1-j2} S_{n+d}' Q S_n, d = j2 - j1 (block-Toeplitz partial sums):
    # for each d the running sum C over n is recorded at n = Np-Nc .. Np-1-d (j2 = Np-1-n).
    n_var = 6 * Nc
    C = np.zeros((6, 6))
    n0 = Np - Nc  # first recorded n
    for d in range(Nc):
        if n0 + 1 >= _BLAS_MIN_TERMS:
            C[:, :] = np.dot(S[6 * d:6 * (d + n0 + 1)].T, QS[0:6 * (n0 + 1)])
            n_start = n0 + 1
            j2 = Nc - 1
            if j2 >= d:
                j1 = j2 - d
                for a in range(6):
                    for b in range(6):
                        H[6 * j1 + a, 6 * j2 + b] = 2.0 * C[a, b]
                        H[6 * j2 + b, 6 * j1 + a] = 2.0 * C[a, b]
        else:
            C[:, :] = 0.0
            n_start = 0
        for n in range(n_start, Np - d):
            o1, o2 = 6 * (n + d), 6 * n
            for a in range(6):
                for b in range(6):
                    s = 0.0
                    for l in range(6):
                        s += S[o1 + l, a] * QS[o2 + l, b]
                    C[a, b] += s
            j2 = Np - 1 - n
            if j2 <= Nc - 1 and j2 >= d:
                j1 = j2 - d
                for a in range(6):
                    for b in range(6):
                        H[6 * j1 + a, 6 * j2 + b] = 2.0 * C[a, b]
                        H[6 * j2 + b, 6 * j1 + a] = 2.0 * C[a, b]
    for j in range(Nc):
        for a in range(6):
            H[6 * j + a, 6 * j + a] += 2.0 * r[a]
    # free response e_i = Psi_i xi (i = 1..Np), QE block i-1 = Q e_i, offset = sum e_i' Q e_i
    e = np.empty(6)
    en = np.empty(6)
    Bu = np.empty(6)
    for a in range(6):
        e[a] = eta_e[a]
        s = 0.0
        for l in range(6):
            s += Bd[a, l] * u_prev[l]
        Bu[a] = s
    offset = 0.0
    for i in range(Np):
        for a in range(6):
            s = Bu[a]
            for l in range(6):
                s += Ad[a, l] * e[l]
            en[a] = s
        for a in range(6):
            e[a] = en[a]
            QE[6 * i + a] = q[a] * e[a]
            offset += q[a] * e[a] * e[a]
    # g_j = 2 sum_{k=0}^{Np-1-j} S_k' Q e_{k+j+1}
    for j in range(Nc):
        m = Np - j
        if m >= _BLAS_MIN_TERMS:
            gj = np.dot(S[0:6 * m].T, QE[6 * j:6 * Np])
            for b in range(6):
                g[6 * j + b] = 2.0 * gj[b]
        else:
            for b in range(6):
                s = 0.0
                for k in range(6 * m):
                    s += S[k, b] * QE[6 * j + k]
                g[6 * j + b] = 2.0 * s
    # bounds: velocity rows (cumulative sums), then increment rows
    for j in range(Nc):
        for a in range(6):
            lo = -vbound[a] - u_prev[a]
            hi = vbound[a] - u_prev[a]
            if bound_cmd:
                lo -= vd[a]
                hi -= vd[a]
            # feasibility: admit the fastest return of a previous command outside the bounds
            reach = (j + 1) * dbound[a]
            if hi < -reach:
                hi = -reach
            if lo > reach:
                lo = reach
            lb[6 * j + a] = lo
            ub[6 * j + a] = hi
            lb[n_var + 6 * j + a] = -dbound[a]
            ub[n_var + 6 * j + a] = dbound[a]
    # finiteness (the trusted fast path of QPBuilder relies on it)
    acc = offset
    for i in range(n_var):
        acc += g[i]
        for j in range(n_var):
            acc += H[i, j]
    for i in range(lb.shape[0]):
        if lb[i] != lb[i] or ub[i] != ub[i]:
            acc = math.nan
    return offset, math.isfinite(acc)


# ------------------------------------------------------------------- Python API
def wrap_angle(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def _vec(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} must be a finite vector of shape ({n},), got shape {np.shape(v)}")
    return a


def kinematics_jacobians(eta_d, vartheta_d) -> tuple[np.ndarray, np.ndarray]:
    """``(A_c, B_c)`` of the kinematics linearised at ``(eta_d, vartheta_d)`` (6-vectors)."""
    eta_d, vartheta_d = _vec("eta_d", eta_d, 6), _vec("vartheta_d", vartheta_d, 6)
    A, B = np.empty((6, 6)), np.empty((6, 6))
    _nb_jacobian(eta_d[3], eta_d[4], eta_d[5], vartheta_d, A, B)
    return A, B


def discretise(Ac, Bc, ts: float, method: str = "series") -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation ``(A, B)`` of ``x' = A_c x + B_c u`` at ``ts`` (s)."""
    Ac = np.ascontiguousarray(Ac, dtype=np.float64)
    Bc = np.ascontiguousarray(Bc, dtype=np.float64)
    n, m = Ac.shape[0], Bc.shape[1]
    if method == "expm":
        from scipy.linalg import expm

        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = Ac, Bc
        E = expm(M * ts)
        return E[:n, :n].copy(), E[:n, n:].copy()
    if method != "series":
        raise ParameterError(f"discretisation must be 'series' or 'expm', got {method!r}")
    if Ac.shape != (n, n) or Bc.shape != (n, n):
        raise ParameterError(f"the series discretisation needs square A_c and B_c of equal size, "
                             f"got {Ac.shape} and {Bc.shape}")
    Ad, Bd = np.empty((n, n)), np.empty((n, n))
    _nb_zoh(Ac, Bc, float(ts), Ad, Bd)
    return Ad, Bd


def augmented_model(A, B) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A~, B~, C~)`` of the model in ``xi = [eta_e; vartheta_e(k-1)]``, input the increment."""
    n, m = A.shape[0], B.shape[1]
    At = np.block([[A, B], [np.zeros((m, n)), np.eye(m)]])
    Bt = np.vstack([B, np.eye(m)])
    Ct = np.hstack([np.eye(n), np.zeros((n, m))])
    return At, Bt, Ct


def prediction_matrices(A, B, Np: int, Nc: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Psi, Theta)`` with ``Y = Psi xi + Theta dU`` (explicit powers of the augmented model)."""
    At, Bt, Ct = augmented_model(np.asarray(A, float), np.asarray(B, float))
    ny, nx, nu = Ct.shape[0], At.shape[0], Bt.shape[1]
    Psi = np.zeros((Np * ny, nx))
    Theta = np.zeros((Np * ny, Nc * nu))
    powers = [np.eye(nx)]
    for _ in range(Np):
        powers.append(powers[-1] @ At)
    for i in range(1, Np + 1):
        Psi[(i - 1) * ny:i * ny] = Ct @ powers[i]
        for j in range(min(i, Nc)):
            Theta[(i - 1) * ny:i * ny, j * nu:(j + 1) * nu] = Ct @ powers[i - 1 - j] @ Bt
    return Psi, Theta


def unconstrained_gain(A, B, settings: MPCSettings) -> np.ndarray:
    """``K`` (6 x 12) of the unconstrained receding-horizon law ``dU(t|t) = -K xi``."""
    s = settings
    Psi, Theta = prediction_matrices(A, B, s.prediction_horizon, s.control_horizon)
    Qbar = np.kron(np.eye(s.prediction_horizon), np.diag(s.q))
    Rbar = np.kron(np.eye(s.control_horizon), np.diag(s.r))
    H = Theta.T @ Qbar @ Theta + Rbar
    return np.linalg.solve(H, Theta.T @ Qbar @ Psi)[:6]


def closed_loop_poles(settings: MPCSettings, eta_d=None, vartheta_d=None) -> np.ndarray:
    """Continuous-equivalent poles ``ln(z) / T_s`` (1/s) of the unconstrained MPC
    closed on its own kinematic model (linearised at the given point, default hover)."""
    eta_d = np.zeros(6) if eta_d is None else eta_d
    vartheta_d = np.zeros(6) if vartheta_d is None else vartheta_d
    Ac, Bc = kinematics_jacobians(eta_d, vartheta_d)
    A, B = discretise(Ac, Bc, settings.sample_time)
    K = unconstrained_gain(A, B, settings)
    At, Bt, _ = augmented_model(A, B)
    z = np.linalg.eigvals(At - Bt @ K)
    return np.log(z.astype(complex)) / settings.sample_time


def _trusted_qp(H, g, A, lb, ub, offset: float) -> QP:
    """A :class:`QP` from arrays the builder made valid by construction (skips the checks).

    Sets exactly the attributes :meth:`QP.__init__` sets; ``tests/test_mpc.py``
    checks that both paths give the same attributes, so a change of the QP
    type cannot go unnoticed.
    """
    qp = QP.__new__(QP)
    qp.n = g.shape[0]
    qp.H = H
    qp.g = g
    qp.m = A.shape[0]
    qp.A = A
    qp.lb = lb
    qp.ub = ub
    qp.offset = offset
    return qp


class QPBuilder:
    """Builds the seed's QP at each step; everything constant is cached.

    Parameters
    ----------
    settings : MPCSettings
    validate : bool
        ``True`` (default): every QP goes through the validating constructor
        :class:`~mpcbench.QP` (about 25 us for the seed's 30 x 60 QP, more than the
        rest of the build). ``False``: the first QP after construction or
        :meth:`reset` does, later ones are assembled directly from the compiled
        builder's arrays, which are symmetric, shaped and ordered (``lb <= ub``)
        by construction and checked finite by the kernel (a non-finite build
        falls back to the validating constructor, which raises
        :class:`~mpcbench.ProblemError`).

    Attributes
    ----------
    A_inq : (12 N_c, 6 N_c) ndarray
        Constraint matrix, shared by every QP built (velocity rows, then increment rows).
    A, B : (6, 6) ndarray
        The discrete model of the last :meth:`build`.
    last_build_time : float
        Seconds spent in the last :meth:`build` (model, H, g, bounds and QP constructor).
    """

    def __init__(self, settings: MPCSettings | None = None, *, validate: bool = True) -> None:
        s = settings or MPCSettings.seed()
        self.settings = s
        self.validate = bool(validate)
        self._checked = False
        Np, Nc = s.prediction_horizon, s.control_horizon
        self.Np, self.Nc, self.n, self.m = Np, Nc, 6 * Nc, 12 * Nc
        cum = np.kron(np.tril(np.ones((Nc, Nc))), np.eye(6))
        self.A_inq = np.ascontiguousarray(np.vstack([cum, np.eye(6 * Nc)]))
        self._q = np.array(s.q)
        self._r = np.array(s.r)
        self._vb = np.array(s.velocity_bound)
        self._db = np.array(s.increment_bound)
        self._bound_cmd = s.bound_on == "command"
        self._series = s.discretisation == "series"
        self._ts = s.sample_time
        self._Ac = np.empty((6, 6))
        self._Bc = np.empty((6, 6))
        self.A = np.eye(6)
        self.B = np.zeros((6, 6))
        self._S = np.empty((6 * Np, 6))
        self._QS = np.empty((6 * Np, 6))
        self._QE = np.empty(6 * Np)
        self.last_build_time = float("nan")

    def reset(self) -> None:
        """Validate the next QP built (with ``validate=False``)."""
        self._checked = False

    @property
    def Qbar(self) -> np.ndarray:
        return np.kron(np.eye(self.Np), np.diag(self._q))

    @property
    def Rbar(self) -> np.ndarray:
        return np.kron(np.eye(self.Nc), np.diag(self._r))

    def linearise(self, eta_d, vartheta_d) -> tuple[np.ndarray, np.ndarray]:
        """Discrete ``(A, B)`` at ``(eta_d, vartheta_d)``, stored as :attr:`A`, :attr:`B`."""
        _nb_jacobian(float(eta_d[3]), float(eta_d[4]), float(eta_d[5]), vartheta_d, self._Ac, self._Bc)
        if self._series:
            A, B = np.empty((6, 6)), np.empty((6, 6))
            _nb_zoh(self._Ac, self._Bc, self._ts, A, B)
        else:
            A, B = discretise(self._Ac, self._Bc, self._ts, "expm")
        self.A, self.B = A, B
        return A, B

    def build(self, eta_e, u_prev, eta_d, vartheta_d) -> QP:
        """The QP in ``dU`` (6 N_c) at the current step.

        Parameters
        ----------
        eta_e : (6,) array_like
            Pose error ``eta - eta_d`` (m, rad; angles wrapped).
        u_prev : (6,) array_like
            The MPC's own previous error-velocity command ``vartheta_e(t-1)``.
        eta_d : (6,) array_like
            Desired pose (only the attitude enters the model).
        vartheta_d : (6,) array_like
            Desired body velocity and body rates (m/s, rad/s).
        """
        t0 = time.perf_counter()
        eta_e = np.asarray(eta_e, dtype=np.float64)
        u_prev = np.asarray(u_prev, dtype=np.float64)
        vd = np.asarray(vartheta_d, dtype=np.float64)
        A, B = self.linearise(eta_d, vd)
        H = np.empty((self.n, self.n))
        g = np.empty(self.n)
        lb = np.empty(self.m)
        ub = np.empty(self.m)
        offset, finite = _nb_build(A, B, eta_e, u_prev, vd, self._q, self._r, self._vb, self._db, self._bound_cmd,
                           self.Np, self.Nc, self._S, self._QS, self._QE, H, g, lb, ub)
        if self.validate or not self._checked or not finite:
            qp = QP(H, g, self.A_inq, lb, ub, offset=offset)
            self._checked = True
        else:
            qp = _trusted_qp(H, g, self.A_inq, lb, ub, offset)
        self.last_build_time = time.perf_counter() - t0
        return qp

    def prediction_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Psi, Theta)`` of the last linearisation (explicit, for checks)."""
        return prediction_matrices(self.A, self.B, self.Np, self.Nc)
