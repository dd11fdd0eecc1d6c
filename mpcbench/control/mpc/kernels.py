"""The compiled kernels of the seed's velocity-loop MPC: linearisation, ZOH, and the QP build.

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
``R omega`` derivatives are written out in :func:`nb_jacobian`; all analytic, a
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
:func:`mpcbench.control.mpc.analysis.prediction_matrices` forms them explicitly (tests, analysis).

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

Everything constant is cached by :class:`~mpcbench.control.mpc.builder.QPBuilder`
(``A_inq``, the increment bounds, the weights, the work arrays); a step is one compiled
call (about 8 us for the seed's N_p = 5, 30 us for N_p = 100) plus the
:class:`~mpcbench.QP` object (validating constructor, about 25 us, or the builder's
trusted fast path).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mpcbench.model.kinematics import nb_euler_rate_entries, nb_rotation_entries

__all__ = ["nb_build", "nb_jacobian", "nb_velocity_rows", "nb_zoh"]

_jit = nb.njit(cache=True, nogil=True)


@_jit
def nb_jacobian(phi, theta, psi, vd, A, B):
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
    e = nb_rotation_entries(cf, sf, ct, st, cp, sp)
    for k in range(9):
        B[k // 3, k % 3] = e[k]
    B[3, 3] = 1.0
    B[3, 4], B[3, 5], B[4, 4], B[4, 5], B[5, 4], B[5, 5] = nb_euler_rate_entries(cf, sf, ct, tt)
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


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@_jit
def nb_zoh(Ac, Bc, ts, Ad, Bd):  # noqa: C901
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
        # copied by loops: a slice assignment compiles numba's shape-mismatch messages, 4 s of a
        # first run
        for i in range(n):
            for j in range(n):
                Bd[i, j] = tmp[i, j] + Bd[i, j]
        _nb_matmul(Ad, Ad, tmp)
        for i in range(n):
            for j in range(n):
                Ad[i, j] = tmp[i, j]


@_jit
def nb_velocity_rows(u_prev, vd, vbound, dbound, bound_cmd, Nc, lo, hi):
    """Bounds ``lo[6 j + a] <= sum_{l<=j} dU_l[a] <= hi[6 j + a]`` (``j < Nc``) of the velocity
    rows: ``+-vbound - u_prev`` (``- vd`` for bounds on the command), relaxed to the fastest
    admissible return ``-+(j + 1) dbound`` when the previous command lies outside them. Written
    into the first ``6 Nc`` entries of ``lo`` and ``hi``; both formulations use it."""
    for j in range(Nc):
        for a in range(6):
            low = -vbound[a] - u_prev[a]
            high = vbound[a] - u_prev[a]
            if bound_cmd:
                low -= vd[a]
                high -= vd[a]
            # feasibility: admit the fastest return of a previous command outside the bounds
            reach = (j + 1) * dbound[a]
            if high < -reach:
                high = -reach
            if low > reach:
                low = reach
            lo[6 * j + a] = low
            hi[6 * j + a] = high


#: below this many terms per Toeplitz sum the compiled loops beat a BLAS call
_BLAS_MIN_TERMS = 8


@_jit
def _nb_prediction(Ad, Bd, q, Np, S, QS):
    """``S_k = sum_{l<=k} A^l B = B + A S_{k-1}`` (rows 6k..6k+5) and ``QS_k = Q S_k``."""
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


@_jit
def _nb_put_block(H, C, j1, j2):
    """``H``'s blocks (j1, j2) and (j2, j1) from the running sum ``C``."""
    for a in range(6):
        for b in range(6):
            H[6 * j1 + a, 6 * j2 + b] = 2.0 * C[a, b]
            H[6 * j2 + b, 6 * j1 + a] = 2.0 * C[a, b]


@_jit
def _nb_hessian(S, QS, r, Np, Nc, H):
    """``H_{j1,j2} = 2 sum_{n=0}^{Np-1-j2} S_{n+d}' Q S_n``, ``d = j2 - j1`` (block-Toeplitz
    partial sums: for each d the running sum C over n is recorded at n = Np-Nc .. Np-1-d, j2 =
    Np-1-n), plus ``2 R`` on the diagonal."""
    C = np.zeros((6, 6))
    n0 = Np - Nc  # first recorded n
    for d in range(Nc):
        if n0 + 1 >= _BLAS_MIN_TERMS:
            D = np.dot(S[6 * d:6 * (d + n0 + 1)].T, QS[0:6 * (n0 + 1)])
            for a in range(6):  # copied by a loop (see nb_zoh)
                for b in range(6):
                    C[a, b] = D[a, b]
            n_start = n0 + 1
            j2 = Nc - 1
            if j2 >= d:
                _nb_put_block(H, C, j2 - d, j2)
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
                _nb_put_block(H, C, j2 - d, j2)
    for j in range(Nc):
        for a in range(6):
            H[6 * j + a, 6 * j + a] += 2.0 * r[a]


@_jit
def _nb_free_response(Ad, Bd, eta_e, u_prev, q, Np, QE):
    """The free response ``e_i = Psi_i xi`` (i = 1..Np): ``QE`` block i-1 = ``Q e_i``; returns
    the offset ``sum e_i' Q e_i``."""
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
    return offset


@_jit
def _nb_gradient(S, QE, Np, Nc, g):
    """``g_j = 2 sum_{k=0}^{Np-1-j} S_k' Q e_{k+j+1}``."""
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


@_jit
def _nb_finite(offset, H, g, lb, ub, n_var):
    """Whether ``H``, ``g`` and the offset are finite and ``lb``, ``ub`` free of NaN (the trusted
    fast path of QPBuilder relies on it)."""
    acc = offset
    for i in range(n_var):
        acc += g[i]
        for j in range(n_var):
            acc += H[i, j]
    for i in range(lb.shape[0]):
        if lb[i] != lb[i] or ub[i] != ub[i]:
            acc = math.nan
    return math.isfinite(acc)


@_jit
def nb_build(Ad, Bd, eta_e, u_prev, vd, q, r, vbound, dbound, bound_cmd, Np, Nc, S, QS, QE,
             H, g, lb, ub):
    """H, g, lb, ub (written in place) of the seed's QP for the discrete model (Ad, Bd).

    ``S`` and ``QS`` (6 Np x 6) and ``QE`` (6 Np) are work arrays: the stacked
    ``S_k``, ``Q S_k`` and ``Q e_i``. Returns (offset, whether H, g, offset are
    finite and lb, ub free of NaN)."""
    n_var = 6 * Nc
    _nb_prediction(Ad, Bd, q, Np, S, QS)
    _nb_hessian(S, QS, r, Np, Nc, H)
    offset = _nb_free_response(Ad, Bd, eta_e, u_prev, q, Np, QE)
    _nb_gradient(S, QE, Np, Nc, g)
    # bounds: velocity rows (cumulative sums), then increment rows
    nb_velocity_rows(u_prev, vd, vbound, dbound, bound_cmd, Nc, lb, ub)
    for j in range(Nc):
        for a in range(6):
            lb[n_var + 6 * j + a] = -dbound[a]
            ub[n_var + 6 * j + a] = dbound[a]
    return offset, _nb_finite(offset, H, g, lb, ub, n_var)
