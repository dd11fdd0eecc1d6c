"""The equality-constrained stage QP solved by a Riccati recursion (numba, cached on disk).

Shared by the NMPC's real-time iteration and the ``riccati`` QP backend. The stage QP (for the
RTI: its QP on the stage-structured form, :mod:`mpcbench.control.nmpc.structured`) is::

    min  sum_{k<N} ( [dz_k; du_k]' H_k [dz_k; du_k] / 2 + g_k' [dz_k; du_k] )
         + dz_N' H_N dz_N / 2 + g_N' dz_N
    s.t. dz_0 = e_0,   dz_{k+1} = A_k dz_k + B_k du_k + b_k,   lb_k <= du_k <= ub_k

Without the bounds it is an LQ problem, solved exactly by one backward Riccati recursion and one
forward pass (``O(N (n_z + n_u)^3)``; Rawlings, Mayne & Diehl 2017, section 8.8). A convex QP's
unconstrained minimiser that satisfies the bounds is its minimiser, so :func:`solve_lq` is the
whole QP solver whenever no thrust bound is active at the solution (the helix after its first
second); when a bound is violated, or a stage's reduced Hessian is not positive definite, it
says so and the caller solves the bounded QP with HPIPM. The multipliers are returned with
CasADi's signs (``grad f + A' lam_a + lam_x = 0``): the gap multipliers are the value
function's gradients ``P_{k+1} dz_{k+1} + p_{k+1}``, the initial state's
``-(P_0 dz_0 + p_0)``.

:func:`lq_factor` (the backward factorisation, with an optional diagonal added to the stage
Hessians) and :func:`lq_solve` (the backward pass of the linear terms and the forward pass)
are its two halves, also the Newton step of the ``riccati`` backend's interior-point method
(:mod:`mpcbench.backends.stage_ipm`), which refactorises with new diagonals and solves twice
per factorisation.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["lq_factor", "lq_solve", "solve_lq"]


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@numba.njit(cache=True, fastmath=True, boundscheck=False)
def lq_factor(H, D, J, HN, DN, P, Y, L):  # pragma: no cover - compiled  # noqa: C901
    """Backward Riccati factorisation of the LQ problem with stage Hessians ``H_k + diag(D_k)``.

    With ``M_k = H_k + D_k + J_k' P_{k+1} J_k`` and ``M_uu = L_k L_k'`` (Cholesky), writes
    ``L`` (N, nu, nu), ``Y`` (N, nu, nz) ``= L_k^{-1} M_ux`` and ``P`` (N+1, nz, nz),
    ``P_k = M_xx - Y_k' Y_k`` (the feedback ``K_k = -L_k^{-T} Y_k`` is never formed: one
    triangular solve per stage instead of two); returns False when an ``M_uu`` is not positive
    definite. The three products per stage go to BLAS (``np.dot`` into preallocated arrays:
    115 us at N = 100 against 155 us for the best loops written here).
    """
    N, nz, ny = J.shape
    nu = ny - nz
    PJ = np.empty((nz, ny))
    M = np.empty((ny, ny))
    P[N] = HN
    for i in range(nz):
        P[N, i, i] += DN[i]
    for k in range(N - 1, -1, -1):
        np.dot(P[k + 1], J[k], PJ)  # M = H_k + D_k + J_k' P_{k+1} J_k
        np.dot(J[k].T, PJ, M)
        M += H[k]
        for a in range(ny):
            M[a, a] += D[k, a]
        Lk = L[k]
        for j in range(nu):  # Cholesky of M_uu
            s = M[nz + j, nz + j]
            for m in range(j):
                s -= Lk[j, m] * Lk[j, m]
            if not s > 1e-13 * max(1.0, abs(M[nz + j, nz + j])):
                return False
            Lk[j, j] = np.sqrt(s)
            for i in range(j + 1, nu):
                s = M[nz + i, nz + j]
                for m in range(j):
                    s -= Lk[i, m] * Lk[j, m]
                Lk[i, j] = s / Lk[j, j]
        Yk = Y[k]
        for i in range(nu):  # Y = L^{-1} M_ux, forward substitution
            for c in range(nz):
                Yk[i, c] = M[nz + i, c]
            for m in range(i):
                v = Lk[i, m]
                for c in range(nz):
                    Yk[i, c] -= v * Yk[m, c]
            v = 1.0 / Lk[i, i]
            for c in range(nz):
                Yk[i, c] *= v
        np.dot(Yk.T, Yk, P[k])  # P_k = M_xx - Y' Y
        for i in range(nz):
            for c in range(nz):
                P[k, i, c] = M[i, c] - P[k, i, c]
    return True


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@numba.njit(cache=True, fastmath=True, boundscheck=False)
def lq_solve(q, qN, c, x0, J, P, Y, L, Z, nu_dyn, nu0):  # pragma: no cover - compiled  # noqa: C901
    """Solve the factorised LQ problem for the linear terms ``q`` (N, ny), ``qN`` (nz), the
    dynamics offsets ``c`` (N, nz) (``x_{k+1} = J_k z_k + c_k``) and the initial state ``x0``:
    writes ``Z`` (N+1, ny; stage N's inputs zero), the dynamics' multipliers ``nu_dyn`` (N, nz;
    ``P_{k+1} x_{k+1} + p_{k+1}``) and the value function's gradient at the initial state
    ``nu0`` (``P_0 x_0 + p_0``). With ``m_k = q_k + J_k' (p_{k+1} + P_{k+1} c_k)`` and
    ``w_k = L_k^{-1} m_u``: ``p_k = m_x - Y_k' w_k`` and ``u_k = -L_k^{-T} (w_k + Y_k x_k)``.
    Products as sums of rows (``P`` is symmetric): contiguous inner loops, vectorised."""
    N, nz, ny = J.shape
    nu = ny - nz
    p = np.empty((N + 1, nz))
    w = np.empty((N, nu))
    s = np.empty(nz)
    m = np.empty(ny)
    t = np.empty(nu)
    for i in range(nz):
        p[N, i] = qN[i]
    for k in range(N - 1, -1, -1):
        Pn = P[k + 1]
        Jk = J[k]
        for i in range(nz):
            s[i] = p[k + 1, i]
        for j in range(nz):  # s = p_{k+1} + P_{k+1} c_k
            v = c[k, j]
            if v != 0.0:
                for i in range(nz):
                    s[i] += Pn[j, i] * v
        for a in range(ny):
            m[a] = q[k, a]
        for j in range(nz):  # m = q_k + J_k' s
            v = s[j]
            for a in range(ny):
                m[a] += Jk[j, a] * v
        Lk = L[k]
        for i in range(nu):  # w = L^{-1} m_u
            v = m[nz + i]
            for j in range(i):
                v -= Lk[i, j] * w[k, j]
            w[k, i] = v / Lk[i, i]
        for i in range(nz):
            p[k, i] = m[i]
        for j in range(nu):  # p_k = m_x - Y' w
            v = w[k, j]
            for i in range(nz):
                p[k, i] -= Y[k, j, i] * v
    for i in range(nz):
        Z[0, i] = x0[i]
        v = p[0, i]
        for j in range(nz):
            v += P[0, i, j] * x0[j]
        nu0[i] = v
    for k in range(N):
        Jk = J[k]
        Lk = L[k]
        for i in range(nu):  # t = w + Y x
            v = w[k, i]
            for j in range(nz):
                v += Y[k, i, j] * Z[k, j]
            t[i] = v
        for i in range(nu - 1, -1, -1):  # u = -L^{-T} t
            v = -t[i]
            for j in range(i + 1, nu):
                v -= Lk[j, i] * Z[k, nz + j]
            Z[k, nz + i] = v / Lk[i, i]
        for j in range(nz):
            v = c[k, j]
            for a in range(ny):
                v += Jk[j, a] * Z[k, a]
            Z[k + 1, j] = v
        Pn = P[k + 1]
        for i in range(nz):
            nu_dyn[k, i] = p[k + 1, i]
        for j in range(nz):  # nu_k = p_{k+1} + P_{k+1} x_{k+1}
            v = Z[k + 1, j]
            for i in range(nz):
                nu_dyn[k, i] += Pn[j, i] * v
    for i in range(nu):
        Z[N, nz + i] = 0.0


@numba.njit(cache=True)
def solve_lq(H, g, J, b, HN, gN, e0, lb, ub, tol):
    """The LQ problem of the module doc; ``(status, dz, du, lam_gap, lam_z0)``.

    ``H`` (N, nz+nu, nz+nu), ``g`` (N, nz+nu), ``J`` (N, nz, nz+nu) = ``[A_k B_k]``,
    ``b`` (N, nz), ``HN`` (nz, nz), ``gN`` (nz,), ``e0`` (nz,), ``lb``/``ub`` (N, nu) the
    bounds on ``du``. ``status`` 0: the solution, within the bounds up to ``tol``; 1: a bound
    is violated (the arrays are the unconstrained minimiser); 2: a reduced Hessian is not
    positive definite (the arrays are zeros).
    """
    N, ny = g.shape
    nz = b.shape[1]
    nu = ny - nz
    Hc, Jc = np.ascontiguousarray(H), np.ascontiguousarray(J)  # BLAS takes contiguous blocks
    P = np.empty((N + 1, nz, nz))
    Y = np.empty((N, nu, nz))
    L = np.zeros((N, nu, nu))
    Z = np.zeros((N + 1, ny))
    lam = np.zeros((N, nz))
    lam0 = np.zeros(nz)
    if not lq_factor(Hc, np.zeros((N, ny)), Jc, np.ascontiguousarray(HN), np.zeros(nz), P, Y,
                     L):
        return 2, np.zeros((N + 1, nz)), np.zeros((N, nu)), lam, lam0
    lq_solve(np.ascontiguousarray(g), np.ascontiguousarray(gN), np.ascontiguousarray(b),
             np.ascontiguousarray(e0), Jc, P, Y, L, Z, lam, lam0)
    du = Z[:N, nz:].copy()
    status = 0
    for k in range(N):
        for i in range(nu):
            if du[k, i] < lb[k, i] - tol or du[k, i] > ub[k, i] + tol:
                status = 1
    return status, Z[:, :nz].copy(), du, lam, -lam0
