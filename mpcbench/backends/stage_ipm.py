"""A bounded stage QP solved by a primal-dual interior-point method on a Riccati recursion.

The QP (the ``riccati`` backend's, :mod:`solvers.riccati_`; the MPC's sparse formulation)::

    min  sum_{k<N} ( z_k' H_k z_k / 2 + g_k' z_k ) + x_N' H_N x_N / 2 + g_N' x_N
    s.t. x_0 = 0,   x_{k+1} = J_k z_k + b_k,   lo_k <= z_k <= hi_k,   lo_N <= x_N <= hi_N

with ``z_k = [x_k; u_k]`` (``n_z`` states, ``n_u`` inputs; ``J_k = [A_k B_k]``). The method is
Mehrotra's predictor-corrector on the bounds (slacks and multipliers per finite bound; the
dynamics' multipliers are the recursion's costates), the structure-exploiting scheme of HPIPM
(Frison & Diehl 2020): every Newton system is an LQ problem whose stage Hessians are
``H_k + D_k`` (``D_k`` diagonal, the bounds' barrier), solved by one backward Riccati
factorisation (``O(N (n_z + n_u)^3)``, :func:`mpcbench.backends.riccati.lq_factor`) and, for
the predictor and the corrector, one backward and forward pass each
(:func:`~mpcbench.backends.riccati.lq_solve`). The residuals are linear in the iterate, so a
step of length ``a`` scales them by ``1 - a``: they are computed once and then only to confirm
convergence. The residuals' products with ``J_k`` skip its structural zeros
(``jptr``/``jcol``, one pattern for every stage).

Why by hand: HPIPM itself is the library for this, but the build inside the casadi wheel takes
0.57 ms per iteration at ``N = 100`` (``n_z = 12``, ``n_u = 6``) and 11-12 iterations per MPC
step (the one native build on PyPI, inside ``comma-deps-acados``, installs its own casadi over
the project's: not used); this one 0.22 ms per iteration (factorisation 0.10 ms, each pass
0.03 ms) and, warm-started in primal and dual, 5-6 iterations. Status codes: 0 converged,
1 iteration limit, 2 a reduced Hessian not positive definite (a non-convex or singular stage),
3 a step that left the interior (numerical trouble): the caller then solves the QP elsewhere.
"""

from __future__ import annotations

import numba
import numpy as np

from mpcbench.backends.riccati import lq_factor, lq_solve

__all__ = ["solve_box_qp"]

#: the relative round-off of the stationarity residual's products (terms of size ``max|H| x``)
_ROUND = 1e-13


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@numba.njit(cache=True, boundscheck=False)
def _residuals(H, g, J, b, HN, gN, jptr, jcol, Z, nu_dyn, ll, lu, rp, rd):  # pragma: no cover  # noqa: C901
    """Dynamics residuals ``rp`` (N, nz) and stationarity residuals ``rd`` (N+1, ny); returns the
    sizes of the terms they sum, ``(primal, dual)`` (states' and gradients' units), and of the
    objective's terms ``max(|z'Hz|, |g'z|, sum |b nu|)`` (the scales of the stopping tests)."""
    N, nz, ny = J.shape
    sp = 0.0
    sd = 0.0
    zhz = 0.0
    gz = 0.0
    bnu = 0.0
    jn = np.empty(ny)
    for k in range(N):
        Jk = J[k]
        for i in range(nz):
            rp[k, i] = b[k, i] - Z[k + 1, i]
            sp = max(sp, abs(b[k, i]), abs(Z[k + 1, i]))
            bnu += abs(b[k, i] * nu_dyn[k, i])
        for j in range(nz):
            for t in range(jptr[j], jptr[j + 1]):
                a = jcol[t]
                rp[k, j] += Jk[j, a] * Z[k, a]
        for a in range(ny):
            v = 0.0
            for c in range(ny):
                v += H[k, a, c] * Z[k, c]
            zhz += v * Z[k, a]
            gz += g[k, a] * Z[k, a]
            sd = max(sd, abs(v), abs(g[k, a]), ll[k, a], lu[k, a])
            rd[k, a] = v + g[k, a] - ll[k, a] + lu[k, a]
            jn[a] = 0.0
        for j in range(nz):
            sd = max(sd, abs(nu_dyn[k, j]))
            for t in range(jptr[j], jptr[j + 1]):
                a = jcol[t]
                jn[a] += Jk[j, a] * nu_dyn[k, j]
        for a in range(ny):
            rd[k, a] += jn[a]
            sd = max(sd, abs(jn[a]))
        if k > 0:
            for i in range(nz):
                rd[k, i] -= nu_dyn[k - 1, i]
    for i in range(nz):
        rd[0, i] = 0.0  # x_0 is data
    for i in range(ny):
        rd[N, i] = 0.0
    for i in range(nz):
        v = 0.0
        for j in range(nz):
            v += HN[i, j] * Z[N, j]
        zhz += v * Z[N, i]
        gz += gN[i] * Z[N, i]
        sd = max(sd, abs(v), abs(gN[i]), ll[N, i], lu[N, i])
        rd[N, i] = v + gN[i] - ll[N, i] + lu[N, i] - nu_dyn[N - 1, i]
    return sp, sd, max(abs(zhz), abs(gz), bnu)


@numba.njit(cache=True, boundscheck=False)
def _newton_rhs(rd, rlp, rup, sl, su, ll, lu, ml, mu_, sig_mu, dsl_a, dsu_a, dll_a, dlu_a, q,
                rlc, ruc):  # pragma: no cover - compiled
    """The Newton system's linear term ``q`` and complementarity residuals ``rlc``/``ruc``
    (``sig_mu`` the centring target; the ``d*_a`` the predictor's step: Mehrotra's term)."""
    for k in range(q.shape[0]):
        for i in range(q.shape[1]):
            v = rd[k, i]
            a = 0.0
            if ml[k, i] != 0.0:
                a = sig_mu - sl[k, i] * ll[k, i] - dsl_a[k, i] * dll_a[k, i]
                v -= (a - ll[k, i] * rlp[k, i]) / sl[k, i]
            rlc[k, i] = a
            a = 0.0
            if mu_[k, i] != 0.0:
                a = sig_mu - su[k, i] * lu[k, i] - dsu_a[k, i] * dlu_a[k, i]
                v += (a - lu[k, i] * rup[k, i]) / su[k, i]
            ruc[k, i] = a
            q[k, i] = v


@numba.njit(cache=True, boundscheck=False)
def _bound_steps(dZ, rlp, rup, sl, su, ll, lu, ml, mu_, rlc, ruc, dsl, dsu, dll,
                 dlu, tau):  # pragma: no cover - compiled
    """The slacks' and bound multipliers' steps from ``dZ``; the largest step length in (0, 1]
    that keeps them above ``1 - tau`` of their values."""
    a = 1.0
    for k in range(dZ.shape[0]):
        for i in range(dZ.shape[1]):
            if ml[k, i] != 0.0:
                d = dZ[k, i] + rlp[k, i]
                e = (rlc[k, i] - ll[k, i] * d) / sl[k, i]
                dsl[k, i], dll[k, i] = d, e
                if d < 0.0:
                    a = min(a, -tau * sl[k, i] / d)
                if e < 0.0:
                    a = min(a, -tau * ll[k, i] / e)
            if mu_[k, i] != 0.0:
                d = rup[k, i] - dZ[k, i]
                e = (ruc[k, i] - lu[k, i] * d) / su[k, i]
                dsu[k, i], dlu[k, i] = d, e
                if d < 0.0:
                    a = min(a, -tau * su[k, i] / d)
                if e < 0.0:
                    a = min(a, -tau * lu[k, i] / e)
    return a


# kept whole (C901): a numba kernel, one compiled loop; its results are pinned bit for
# bit by the committed studies, and a split would only add calls for LLVM to inline
@numba.njit(cache=True)
def solve_box_qp(H, g, J, b, HN, gN, lo, hi, ml, mu_, jptr, jcol, Z, tol,  # noqa: C901
                 max_iter, s0, l0, ll, lu, dual, nu_dyn):  # pragma: no cover - compiled
    """The QP of the module doc from the start ``Z`` (N+1, ny; overwritten with the solution),
    slacks from the bounds' distances, at least ``s0``; the bounds' multipliers ``ll``/``lu``
    (N+1, ny; overwritten with the solution's) start at ``l0``, or with ``dual`` at their given
    values, at least ``l0`` (a warm start of the duals); the dynamics' multipliers ``nu_dyn``
    (N, nz) start at 0 and are overwritten with the solution's.

    ``lo``/``hi`` (N+1, ny) the bounds of ``z_k`` (stage N: ``x_N`` then unused inputs), with
    ``ml``/``mu_`` 1.0 where a lower/upper bound exists (0.0: none; the bound's value is then
    ignored). Returns ``(status, iterations)``: 0 converged (every test below within ``tol``),
    1 ``max_iter`` reached, 2 a reduced Hessian not positive definite, 3 numerical trouble (a
    non-finite step, or a slack or multiplier that reached 0).

    The stopping tests are scale-invariant (a cost or a variable scaled by any factor stops at
    the same iterate): the primal residuals (dynamics, bounds) within ``tol`` of the largest
    state, right-hand side, bound or slack they sum; the stationarity residual within ``tol`` of
    the largest gradient term it sums; and the total complementarity ``sum s lambda`` (the
    duality gap) within ``tol`` of the largest objective term ``|z'Hz|``, ``|g'z|``,
    ``sum |b nu|`` or ``sum lambda |bound|``. The last two have a floor at the round-off of their
    products, 1e-13 ``max|H| x_scale`` and 1e-13 ``max|H| x_scale^2`` (``x_scale`` the largest
    state or right-hand side), for QPs whose terms vanish at the optimum.
    """
    N, nz, ny = J.shape
    nu = ny - nz
    nb = ml.sum() + mu_.sum()
    P = np.empty((N + 1, nz, nz))
    Y = np.empty((N, nu, nz))
    L = np.zeros((N, nu, nu))
    nu_dyn[:] = 0.0
    hmax = 0.0  # the largest |H_ij| (loops: an array per stage would cost a microsecond each)
    for i in range(nz):
        for j in range(nz):
            hmax = max(hmax, abs(HN[i, j]))
    for k in range(N):
        for i in range(ny):
            for j in range(ny):
                hmax = max(hmax, abs(H[k, i, j]))
    rp = np.empty((N, nz))
    shape = (N + 1, ny)
    rd, dZ, q, D = np.empty(shape), np.empty(shape), np.empty(shape), np.empty(shape)
    rlp, rup, rlc, ruc = np.zeros(shape), np.zeros(shape), np.zeros(shape), np.zeros(shape)
    dsl, dsu, dll, dlu = np.zeros(shape), np.zeros(shape), np.zeros(shape), np.zeros(shape)
    asl, asu, all_, alu = np.zeros(shape), np.zeros(shape), np.zeros(shape), np.zeros(shape)
    dnu = np.empty((N, nz))
    x0, nu0 = np.zeros(nz), np.empty(nz)  # x_0 = 0 is data
    # slacks and multipliers: 1 and 0 where there is no bound (every product below vanishes)
    sl, su = np.ones(shape), np.ones(shape)
    for k in range(N + 1):
        for i in range(ny):
            if ml[k, i] != 0.0:
                sl[k, i] = max(Z[k, i] - lo[k, i], s0)
                ll[k, i] = max(ll[k, i], l0) if dual else l0
            else:
                ll[k, i] = 0.0
            if mu_[k, i] != 0.0:
                su[k, i] = max(hi[k, i] - Z[k, i], s0)
                lu[k, i] = max(lu[k, i], l0) if dual else l0
            else:
                lu[k, i] = 0.0
    fresh = True  # the residuals below are computed (not scaled from the last ones)
    tol_p = tol_d = tol_c = 0.0
    a = 0.0
    it = 0
    while True:
        # The residuals are linear in the iterate and the Newton step zeroes their
        # linearisation: a step of length a scales them by (1 - a) exactly, so they are
        # recomputed only when that estimate says converged (then checked on the real ones).
        if fresh:  # every tolerance relative to its terms' scale (the docstring's tests)
            sp, sd, so = _residuals(H, g, J, b, HN, gN, jptr, jcol, Z, nu_dyn, ll, lu, rp, rd)
            hs = _ROUND * hmax * sp  # the round-off of the gradient's products
            tol_d = max(tol * sd, hs)
            sb = sp  # the bound residuals' terms: bounds, slacks
            for k in range(N + 1):
                for i in range(ny):
                    if ml[k, i] != 0.0:
                        sb = max(sb, abs(lo[k, i]), sl[k, i])
                        so = max(so, ll[k, i] * abs(lo[k, i]))
                    if mu_[k, i] != 0.0:
                        sb = max(sb, abs(hi[k, i]), su[k, i])
                        so = max(so, lu[k, i] * abs(hi[k, i]))
            tol_p = tol * sb
            tol_c = max(tol * so, hs * sp)
        else:
            rp *= 1.0 - a
            rd *= 1.0 - a
        res_p = np.abs(rp).max() if N > 0 else 0.0
        res_d = 0.0
        comp = 0.0
        for k in range(N + 1):
            for i in range(ny):
                res_d = max(res_d, abs(rd[k, i]))
                D[k, i] = 0.0
                if ml[k, i] != 0.0:
                    if fresh:
                        rlp[k, i] = Z[k, i] - lo[k, i] - sl[k, i]
                    else:
                        rlp[k, i] *= 1.0 - a
                    res_p = max(res_p, abs(rlp[k, i]))
                    comp += sl[k, i] * ll[k, i]
                    D[k, i] += ll[k, i] / sl[k, i]
                if mu_[k, i] != 0.0:
                    if fresh:
                        rup[k, i] = hi[k, i] - Z[k, i] - su[k, i]
                    else:
                        rup[k, i] *= 1.0 - a
                    res_p = max(res_p, abs(rup[k, i]))
                    comp += su[k, i] * lu[k, i]
                    D[k, i] += lu[k, i] / su[k, i]
        mu = comp / nb if nb > 0 else 0.0
        if not (np.isfinite(res_p) and np.isfinite(res_d) and np.isfinite(comp)):
            return 3, it
        if res_p <= tol_p and res_d <= tol_d and comp <= tol_c:
            if fresh:
                return 0, it
            fresh = True  # confirm on the computed residuals, at the same iterate
            continue
        if it == max_iter:
            return 1, it
        fresh = False
        if not lq_factor(H, D, J, HN, D[N, :nz], P, Y, L):
            return 2, it
        # predictor (affine scaling), then Mehrotra's corrector with the same factorisation
        asl[:], asu[:], all_[:], alu[:] = 0.0, 0.0, 0.0, 0.0
        _newton_rhs(rd, rlp, rup, sl, su, ll, lu, ml, mu_, 0.0, asl, asu, all_, alu, q, rlc,
                    ruc)
        lq_solve(q, q[N, :nz].copy(), rp, x0, J, P, Y, L, dZ, dnu, nu0)
        a = _bound_steps(dZ, rlp, rup, sl, su, ll, lu, ml, mu_, rlc, ruc, asl, asu, all_, alu,
                         1.0)
        mu_aff = 0.0
        for k in range(N + 1):
            for i in range(ny):
                if ml[k, i] != 0.0:
                    mu_aff += (sl[k, i] + a * asl[k, i]) * (ll[k, i] + a * all_[k, i])
                if mu_[k, i] != 0.0:
                    mu_aff += (su[k, i] + a * asu[k, i]) * (lu[k, i] + a * alu[k, i])
        sig_mu = (mu_aff / nb / mu) ** 3 * mu if mu > 0.0 else 0.0
        _newton_rhs(rd, rlp, rup, sl, su, ll, lu, ml, mu_, sig_mu, asl, asu, all_, alu, q, rlc,
                    ruc)
        lq_solve(q, q[N, :nz].copy(), rp, x0, J, P, Y, L, dZ, dnu, nu0)
        # fraction to the boundary: 1 - (the complementarity relative to its scale) once that
        # is small, but never the boundary itself (1 - 1e-8 at most: at a relative gap below
        # 1e-16, 1 minus it is 1.0 and a slack became exactly 0, a division by zero)
        cs = max(so, hs * sp / tol)  # the complementarity's scale (tol_c / tol)
        frac = 0.99 if not cs > 0.0 else min(max(0.99, 1.0 - comp / cs), 1.0 - 1e-8)
        a = _bound_steps(dZ, rlp, rup, sl, su, ll, lu, ml, mu_, rlc, ruc, dsl, dsu, dll, dlu,
                         frac)
        if not np.isfinite(a) or a <= 0.0:
            return 3, it
        smallest = np.inf
        for k in range(N + 1):
            for i in range(ny):
                Z[k, i] += a * dZ[k, i]
                sl[k, i] += a * dsl[k, i]
                su[k, i] += a * dsu[k, i]
                ll[k, i] += a * dll[k, i]
                lu[k, i] += a * dlu[k, i]
                smallest = min(smallest, sl[k, i], su[k, i])
                if ml[k, i] != 0.0:
                    smallest = min(smallest, ll[k, i])
                if mu_[k, i] != 0.0:
                    smallest = min(smallest, lu[k, i])
        if not smallest > 0.0:  # left the interior (round-off): numerical trouble
            return 3, it
        for k in range(N):
            for i in range(nz):
                nu_dyn[k, i] += a * dnu[k, i]
        it += 1
