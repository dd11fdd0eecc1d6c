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
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["solve_lq"]


@numba.njit(cache=True)
def _chol_solve(L, b):
    """Solve ``L L' x = b`` (``L`` lower triangular) for the columns of ``b``."""
    n, m = b.shape
    x = b.copy()
    for c in range(m):
        for i in range(n):
            s = x[i, c]
            for j in range(i):
                s -= L[i, j] * x[j, c]
            x[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = x[i, c]
            for j in range(i + 1, n):
                s -= L[j, i] * x[j, c]
            x[i, c] = s / L[i, i]
    return x


@numba.njit(cache=True)
def _cholesky(M):
    """Lower Cholesky factor of ``M``, or an empty array when ``M`` is not positive definite."""
    n = M.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 1e-14 * max(1.0, abs(M[j, j])):
            return np.zeros((0, 0))
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    return L


@numba.njit(cache=True)
def solve_lq(H, g, J, b, HN, gN, e0, lb, ub, tol):
    """The LQ problem of the module doc; ``(status, dz, du, lam_gap, lam_z0)``.

    ``H`` (N, nz+nu, nz+nu), ``g`` (N, nz+nu), ``J`` (N, nz, nz+nu) = ``[A_k B_k]``,
    ``b`` (N, nz), ``HN`` (nz, nz), ``gN`` (nz,), ``e0`` (nz,), ``lb``/``ub`` (N, nu) the
    bounds on ``du``. ``status`` 0: the solution, within the bounds up to ``tol``; 1: a bound
    is violated (the arrays are the unconstrained minimiser); 2: a reduced Hessian is not
    positive definite (the arrays are zeros). Written as loops over preallocated arrays (small
    matrix products through NumPy allocate and call BLAS: three times slower here).
    """
    N, ny = g.shape
    nz = b.shape[1]
    nu = ny - nz
    P = np.empty((N + 1, nz, nz))
    p = np.empty((N + 1, nz))
    K = np.empty((N, nu, nz))
    kff = np.empty((N, nu))
    P[N] = HN
    p[N] = gN
    dz = np.zeros((N + 1, nz))
    du = np.zeros((N, nu))
    lam = np.zeros((N, nz))
    lam0 = np.zeros(nz)
    PJ = np.empty((nz, ny))       # P_{k+1} [A B]
    M = np.empty((ny, ny))        # H_k + [A B]' P [A B]
    s = np.empty(nz)
    m = np.empty(ny)
    rhs = np.empty((nu, nz + 1))
    for k in range(N - 1, -1, -1):
        Pn = P[k + 1]
        Jk = J[k]
        for i in range(nz):
            t = p[k + 1, i]
            for j in range(nz):
                t += Pn[i, j] * b[k, j]
            s[i] = t
        for i in range(nz):
            for c in range(ny):
                t = 0.0
                for j in range(nz):
                    t += Pn[i, j] * Jk[j, c]
                PJ[i, c] = t
        for r in range(ny):
            t = g[k, r]
            for j in range(nz):
                t += Jk[j, r] * s[j]
            m[r] = t
            for c in range(r, ny):
                t = H[k, r, c]
                for j in range(nz):
                    t += Jk[j, r] * PJ[j, c]
                M[r, c] = t
                M[c, r] = t
        L = _cholesky(np.ascontiguousarray(M[nz:, nz:]))
        if L.shape[0] == 0:
            return 2, dz, du, lam, lam0
        rhs[:, :nz] = M[nz:, :nz]
        rhs[:, nz] = m[nz:]
        X = _chol_solve(L, rhs)
        for i in range(nu):
            kff[k, i] = -X[i, nz]
            for j in range(nz):
                K[k, i, j] = -X[i, j]
        for i in range(nz):
            t = m[i]
            for q in range(nu):
                t += M[nz + q, i] * kff[k, q]
            p[k, i] = t
            for j in range(i, nz):
                t = M[i, j]
                for q in range(nu):
                    t += M[nz + q, i] * K[k, q, j]
                P[k, i, j] = t
                P[k, j, i] = t
    dz[0] = e0
    status = 0
    for k in range(N):
        Jk = J[k]
        for i in range(nu):
            t = kff[k, i]
            for j in range(nz):
                t += K[k, i, j] * dz[k, j]
            du[k, i] = t
            if t < lb[k, i] - tol or t > ub[k, i] + tol:
                status = 1
        for i in range(nz):
            t = b[k, i]
            for j in range(nz):
                t += Jk[i, j] * dz[k, j]
            for j in range(nu):
                t += Jk[i, nz + j] * du[k, j]
            dz[k + 1, i] = t
        for i in range(nz):
            t = p[k + 1, i]
            for j in range(nz):
                t += P[k + 1, i, j] * dz[k + 1, j]
            lam[k, i] = t
    for i in range(nz):
        t = p[0, i]
        for j in range(nz):
            t += P[0, i, j] * dz[0, j]
        lam0[i] = -t
    return status, dz, du, lam, lam0
