"""Seeded QP generators and an independent reference solver, for tests and benchmarks.

Every generator takes a :class:`numpy.random.Generator`, so a test reads
``random_qp(30, 60, np.random.default_rng(0))`` and is reproducible. The QPs are
strictly convex and feasible by construction (the bounds are drawn around a
known feasible point ``x0``), and with ``active=True`` the unconstrained
minimiser lies far outside the feasible set, so several rows are active at the
optimum. Rows come in every flavour a backend has to handle: two-sided,
one-sided (upper only and lower only), equality (``lb == ub``) and free
(both bounds infinite).

:func:`reference_solution` solves a QP independently of mpcbench's backends
(quadprog through qpsolvers if installed, else or when quadprog's answer fails its
certificate, Clarabel through qpsolvers with tight tolerances) and is what conformance tests
compare against. :func:`random_stage_qp` makes optimal-control QPs with a stage structure.
:func:`synthetic_mpc_qps` makes MPC-like QPs in the seed's increment form.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mpcbench.core.qp import QP
from mpcbench.core.reference import REFERENCE_TOLERANCE, reference_solution

__all__ = ["REFERENCE_TOLERANCE", "ill_conditioned_qp", "infeasible_qp", "random_box_qp",
           "random_qp", "random_qp_sequence", "random_stage_qp", "reference_solution",
           "synthetic_mpc_qps"]


def _dense_spd(n: int, rng: np.random.Generator) -> np.ndarray:
    M = rng.standard_normal((n, n))
    H = M @ M.T / n + 0.1 * np.eye(n)
    return 0.5 * (H + H.T)


def _sparse_pattern(n: int, m: int, rng: np.random.Generator, density: float):
    """Index pattern of a sparse symmetric H (upper off-diagonal part) and of A."""
    hi, hj = np.triu_indices(n, 1)
    keep = rng.random(hi.size) < density
    h_pattern = (hi[keep], hj[keep])
    a_mask = rng.random((m, n)) < max(density, 2.0 / max(n, 1))
    a_mask[np.arange(m), rng.integers(0, n, m)] = True  # no empty row
    return h_pattern, np.nonzero(a_mask)


def _sparse_values(n: int, m: int, h_pattern, a_pattern, rng: np.random.Generator):
    """A strictly diagonally dominant (hence positive definite) H and an A on fixed patterns."""
    hi, hj = h_pattern
    off = rng.uniform(-1.0, 1.0, hi.size)
    rowsum = np.zeros(n)
    np.add.at(rowsum, hi, np.abs(off))
    np.add.at(rowsum, hj, np.abs(off))
    diag = rowsum + rng.uniform(0.1, 1.0, n)
    d = np.arange(n)
    H = sp.csc_matrix((np.concatenate([diag, off, off]),
                       (np.concatenate([d, hi, hj]), np.concatenate([d, hj, hi]))), shape=(n, n))
    ai, aj = a_pattern
    vals = rng.standard_normal(ai.size)
    vals += np.where(vals >= 0, 0.1, -0.1)  # keep entries away from zero
    A = sp.csc_matrix((vals, (ai, aj)), shape=(m, n))
    H.sort_indices()
    A.sort_indices()
    return H, A


def _row_kinds(m: int, n: int, rng: np.random.Generator, *, free_rows: bool = True,
               equality: bool = True) -> np.ndarray:
    """Per row: 0 two-sided, 1 upper only, 2 lower only, 3 free, 4 equality."""
    u = rng.random(m)
    kinds = np.zeros(m, dtype=np.int8)
    kinds[u < 0.15] = 1
    kinds[(u >= 0.15) & (u < 0.30)] = 2
    if free_rows:
        kinds[(u >= 0.30) & (u < 0.33)] = 3
    if equality:
        kinds[rng.permutation(m)[:min(m // 10, n // 3)]] = 4
    return kinds


def _bounds(A, x0: np.ndarray, rng: np.random.Generator, kinds: np.ndarray):
    """Row bounds around ``A x0`` of the given kinds (see :func:`_row_kinds`)."""
    m = A.shape[0]
    r = np.asarray(A @ x0).reshape(-1)
    lb = r - rng.uniform(0.1, 1.0, m)
    ub = r + rng.uniform(0.1, 1.0, m)
    lb[(kinds == 1) | (kinds == 3)] = -np.inf
    ub[(kinds == 2) | (kinds == 3)] = np.inf
    eq = kinds == 4
    lb[eq] = ub[eq] = r[eq]
    return lb, ub


def _gradient(H, x0: np.ndarray, rng: np.random.Generator, active: bool,
              scale: float) -> np.ndarray:
    n = x0.size
    if not active:
        return rng.standard_normal(n)
    # unconstrained minimiser x_u = x0 + d with |d| large: g = -H x_u
    d = rng.standard_normal(n)
    d *= scale * np.sqrt(n) / np.linalg.norm(d)
    return -np.asarray(H @ (x0 + d)).reshape(-1)


def random_qp(n: int, m: int, rng: np.random.Generator, *, sparse: bool = False,
              active: bool = True, density: float = 0.2, scale: float = 0.3) -> QP:
    """A strictly convex, feasible QP with ``n`` variables and ``m`` rows.

    Parameters
    ----------
    n, m : int
        Number of variables and of constraint rows.
    rng : numpy.random.Generator
        Source of randomness.
    sparse : bool
        Return CSC matrices (random patterns of the given ``density``) instead of dense arrays.
    active : bool
        Put the unconstrained minimiser far (``scale * sqrt(n)``) outside the
        feasible region, so that several constraints are active at the optimum.
    """
    x0 = rng.uniform(-1.0, 1.0, n)
    if sparse:
        hp, ap = _sparse_pattern(n, m, rng, density)
        H, A = _sparse_values(n, m, hp, ap, rng)
    else:
        H, A = _dense_spd(n, rng), rng.standard_normal((m, n))
    lb, ub = _bounds(A, x0, rng, _row_kinds(m, n, rng))
    return QP(H, _gradient(H, x0, rng, active, scale), A, lb, ub, offset=float(rng.normal()))


def random_qp_sequence(n: int, m: int, count: int, rng: np.random.Generator, *,
                       sparse: bool = False, vary_matrices: bool = True,
                       equality: bool = True) -> list[QP]:
    """``count`` QPs sharing one :attr:`QP.structure_key` (an update path in a test).

    With ``vary_matrices`` the values of ``H`` and ``A`` change from QP to QP (on
    the same sparsity pattern when ``sparse``); otherwise all share the very same
    ``H`` and ``A`` objects and only ``g``, ``lb`` and ``ub`` change, as in MPC.
    Which rows are two-sided, one-sided or equality rows is the same in every QP
    (as in MPC); free rows never occur; ``equality=False`` leaves out equality rows.
    """
    if sparse:
        hp, ap = _sparse_pattern(n, m, rng, 0.2)
        new = lambda: _sparse_values(n, m, hp, ap, rng)  # noqa: E731
    else:
        new = lambda: (_dense_spd(n, rng), rng.standard_normal((m, n)))  # noqa: E731
    H, A = new()
    kinds = _row_kinds(m, n, rng, free_rows=False, equality=equality)
    qps: list[QP] = []
    for _ in range(count):
        if vary_matrices and qps:
            H, A = new()
        x0 = rng.uniform(-1.0, 1.0, n)
        lb, ub = _bounds(A, x0, rng, kinds)
        qps.append(QP(H, _gradient(H, x0, rng, True, 0.3), A, lb, ub))
    return qps


def ill_conditioned_qp(rng: np.random.Generator, n: int = 20, m: int = 40, *,
                       condition: float = 1e8, gradient: float = 1e2) -> QP:
    """A feasible, poorly conditioned QP with active constraints: the eigenvalues of ``H``
    log-spaced over ``condition`` (largest 1e2), random rotations; rows of unit norm bounded
    around ``A x0`` (two-sided, a tenth one-sided); a linear term of size ``gradient`` whose
    unconstrained minimiser lies far outside, so that several rows are active at the optimum."""
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    eig = 1e2 * np.logspace(-np.log10(condition), 0.0, n)
    H = Q @ np.diag(eig) @ Q.T
    H = 0.5 * (H + H.T)
    A = rng.standard_normal((m, n))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    r = A @ rng.uniform(-1.0, 1.0, n)
    lb, ub = r - rng.uniform(0.05, 0.5, m), r + rng.uniform(0.05, 0.5, m)
    one_sided = rng.random(m) < 0.1
    lb[one_sided] = -np.inf
    return QP(H, gradient * rng.standard_normal(n), A, lb, ub)


def random_box_qp(n: int, rng: np.random.Generator, *, sparse: bool = False) -> QP:
    """A strictly convex QP with box rows only (``A = I``), optimum on the box boundary."""
    H = _dense_spd(n, rng)
    lo = -rng.uniform(0.5, 1.5, n)
    hi = rng.uniform(0.5, 1.5, n)
    x_u = rng.standard_normal(n) * 3.0
    A = sp.identity(n, format="csc") if sparse else np.eye(n)
    return QP(sp.csc_matrix(H) if sparse else H, -H @ x_u, A, lo, hi)


def infeasible_qp(rng: np.random.Generator, n: int = 6, *, sparse: bool = False) -> QP:
    """A QP whose rows cannot all hold: ``x1 + x2 >= 1`` and ``x1 + x2 <= -1`` (two rows),
    plus a few random feasible two-sided rows."""
    H = _dense_spd(n, rng)
    A = np.vstack([np.r_[1.0, 1.0, np.zeros(n - 2)], np.r_[1.0, 1.0, np.zeros(n - 2)],
                   rng.standard_normal((3, n))])
    lb = np.r_[1.0, -np.inf, -np.ones(3) * 5.0]
    ub = np.r_[np.inf, -1.0, np.ones(3) * 5.0]
    g = rng.standard_normal(n)
    if sparse:
        return QP(sp.csc_matrix(H), g, sp.csc_matrix(A), lb, ub)
    return QP(H, g, A, lb, ub)


def random_stage_qp(rng: np.random.Generator, N: int = 6, *, max_states: int = 4,
                    max_inputs: int = 3, cross: bool = True, cost_scale: float = 1.0,
                    infeasible: bool = False) -> QP:
    """A random optimal-control QP with the stage structure :attr:`QP.stages` declares.

    ``N`` stages with random sizes (``n_x`` in ``[1, max_states]`` per stage after the first,
    whose state is data, ``n_u`` in ``[0, max_inputs]`` with at least one input at stage 0);
    stage costs ``[x; u]' H_k [x; u] / 2 + g_k' [x; u]`` with positive definite ``H_k``
    (with ``cross``, the state-input blocks are nonzero), all scaled by ``cost_scale``; the
    dynamics rows ``A_k x_k + B_k u_k - x_{k+1} = -c_k`` of each stage, followed by its
    bound rows (one variable each: two-sided, one-sided or none, drawn around a feasible
    trajectory); the linear terms pull the unconstrained optimum far outside the bounds, so
    state and input bounds are active at the optimum. ``infeasible=True`` bounds a state of
    stage 1 beyond what stage 0's bounded inputs can reach.
    """
    nx = [0] + [int(v) for v in rng.integers(1, max_states + 1, N)]
    nu = [int(v) for v in rng.integers(0, max_inputs + 1, N)]
    nu[0] = max(nu[0], 1)
    off_x, off_u, pos = [], [], 0
    for k in range(N + 1):
        off_x.append(pos)
        pos += nx[k]
        if k < N:
            off_u.append(pos)
            pos += nu[k]
    n = pos
    H = np.zeros((n, n))
    rows, lo, hi = [], [], []
    x_ref, u_ref = [np.zeros(0)], []
    for k in range(N):
        u_ref.append(rng.uniform(-1.0, 1.0, nu[k]))
        Ak = 0.9 * rng.standard_normal((nx[k + 1], nx[k])) / max(1, nx[k]) ** 0.5
        Bk = rng.standard_normal((nx[k + 1], nu[k]))
        ck = 0.1 * rng.standard_normal(nx[k + 1])
        x_ref.append(Ak @ x_ref[k] + Bk @ u_ref[k] + ck)
        for i in range(nx[k + 1]):
            r = np.zeros(n)
            r[off_x[k]:off_x[k] + nx[k]] = Ak[i]
            r[off_u[k]:off_u[k] + nu[k]] = Bk[i]
            r[off_x[k + 1] + i] = -1.0
            rows.append(r)
            lo.append(-ck[i])
            hi.append(-ck[i])
        # the stage's cost block (states and inputs of stage k)
        idx = np.r_[off_x[k]:off_x[k] + nx[k], off_u[k]:off_u[k] + nu[k]]
        M = rng.standard_normal((idx.size, idx.size))
        Hk = M @ M.T / max(1, idx.size) + 0.2 * np.eye(idx.size)
        if not cross:
            Hk[:nx[k], nx[k]:] = 0.0
            Hk[nx[k]:, :nx[k]] = 0.0
        H[np.ix_(idx, idx)] = Hk
        # bound rows of the stage's inputs and of the next state, around the trajectory
        for j, ref in [(off_u[k] + i, u_ref[k][i]) for i in range(nu[k])] \
                + [(off_x[k + 1] + i, x_ref[k + 1][i]) for i in range(nx[k + 1])]:
            kind = rng.integers(0, 4)  # two-sided, upper, lower, none
            if kind == 3:
                continue
            r = np.zeros(n)
            a = rng.choice([-2.0, -1.0, 0.5, 1.0, 3.0])
            r[j] = a
            b_lo, b_hi = a * ref - rng.uniform(0.1, 1.0), a * ref + rng.uniform(0.1, 1.0)
            rows.append(r)
            lo.append(b_lo if kind in (0, 2) else -np.inf)
            hi.append(b_hi if kind in (0, 1) else np.inf)
    idx = np.arange(off_x[N], off_x[N] + nx[N])
    M = rng.standard_normal((idx.size, idx.size))
    H[np.ix_(idx, idx)] = M @ M.T / idx.size + 0.2 * np.eye(idx.size)
    A = np.vstack(rows)
    lb, ub = np.array(lo), np.array(hi)
    if infeasible:
        # x_1[0] = A_0 x_0 + B_0 u_0 + c_0 with |u_0| <= 1: bound it out of reach
        r0 = A[0]
        reach = float(np.abs(r0[off_u[0]:off_u[0] + nu[0]]).sum() + abs(lb[0]) + 1.0)
        bound = np.zeros(n)
        bound[off_x[1]] = 1.0
        box = np.zeros((nu[0], n))
        box[np.arange(nu[0]), off_u[0] + np.arange(nu[0])] = 1.0
        A = np.vstack([A, bound, box])
        lb = np.r_[lb, reach, -np.ones(nu[0])]
        ub = np.r_[ub, reach + 1.0, np.ones(nu[0])]
    z_ref = np.zeros(n)
    for k in range(N):
        z_ref[off_u[k]:off_u[k] + nu[k]] = u_ref[k]
        z_ref[off_x[k + 1]:off_x[k + 1] + nx[k + 1]] = x_ref[k + 1]
    d = rng.standard_normal(n)
    g = -H @ (z_ref + 3.0 * d)  # the unconstrained optimum is far from the trajectory
    return QP(sp.csc_matrix(cost_scale * H), cost_scale * g, sp.csc_matrix(A), lb, ub,
              stages=(tuple(nx), tuple(nu)))


def synthetic_mpc_qps(n_qps: int = 30, seed: int = 0, *, n_inputs: int = 6, n_moves: int = 5,
                      n_predict: int = 10, ts: float = 0.05, far_fraction: float = 0.5) -> list[QP]:
    """MPC-like QPs in the increment form of the seed (``x = Delta U``).

    Each QP is one MPC step of a random stable, integrator-like system
    ``e(k+1) = A e(k) + B u(k)`` with ``A = I + ts S`` (``S`` small random, spectral
    radius of ``A`` scaled to <= 1), ``B = ts (I + 0.1 N)``, the input
    ``u(k) = u_prev + sum_{j <= min(k, n_moves-1)} Delta u_j`` held after the control
    horizon, and the seed's cost
    ``J = sum_{k=1..n_predict} ||e(k)||_Q^2 + sum_j ||Delta u_j||_R^2`` with random
    ``Q = diag(U[1, 10])`` and ``R = r I``, ``r`` log-uniform in [0.01, 1]. Then
    ``H = 2 (Theta' Qbar Theta + Rbar)``, ``g = 2 Theta' Qbar f`` and ``offset = f' Qbar f``
    (``f`` the free response), so ``qp.cost(x) = J >= 0``.

    Rows (``m = 2 n_moves n_inputs``): first the cumulative sums
    ``kron(tril(ones), I) Delta U`` bounded to ``[-u_max - u_prev, u_max - u_prev]``
    (input bounds), then the identity bounded to ``[-du_max, du_max]`` (increment
    bounds); ``u_max ~ U[2, 6]``, ``du_max ~ U[0.3, 1]``, ``u_prev ~ U(-u_max/2, u_max/2)``.
    A fraction ``far_fraction`` of the QPs start far from the origin (``|e| ~ 2..5``,
    so input and increment bounds are active and the optimum is far from 0), the
    others near it (``|e| ~ 0.05..0.3``).
    """
    rng = np.random.default_rng(seed)
    nu, nc, npred = n_inputs, n_moves, n_predict
    n = nu * nc
    cum = np.kron(np.tril(np.ones((nc, nc))), np.eye(nu))
    A_rows = np.vstack([cum, np.eye(n)])
    qps = []
    for k in range(n_qps):
        S = 0.3 * rng.normal(size=(nu, nu))
        A = np.eye(nu) + ts * S
        rho = max(abs(np.linalg.eigvals(A)))
        if rho > 1.0:
            A = A / rho
        B = ts * (np.eye(nu) + 0.1 * rng.normal(size=(nu, nu)))
        far = k < round(far_fraction * n_qps)
        e0 = rng.uniform(2.0, 5.0, nu) if far else rng.uniform(0.05, 0.3, nu)
        e0 *= rng.choice([-1.0, 1.0], nu)
        u_max = rng.uniform(2.0, 6.0)
        du_max = rng.uniform(0.3, 1.0)
        u_prev = rng.uniform(-0.5 * u_max, 0.5 * u_max, nu)
        q = rng.uniform(1.0, 10.0, nu)
        r = 10.0 ** rng.uniform(-2.0, 0.0)
        # free response f (Delta U = 0) and the response Theta to each increment
        f = np.empty((npred, nu))
        theta = np.zeros((npred, nu, n))
        e = e0.copy()
        resp = np.zeros((nu, n))           # d e(k) / d Delta U
        for i in range(npred):
            e = A @ e + B @ u_prev
            du_sel = np.zeros((nu, n))     # d u(i) / d Delta U
            for j in range(min(i, nc - 1) + 1):
                du_sel[:, j * nu:(j + 1) * nu] = np.eye(nu)
            resp = A @ resp + B @ du_sel
            f[i] = e
            theta[i] = resp
        Th = theta.reshape(npred * nu, n)
        fv = f.reshape(-1)
        Qbar = np.tile(q, npred)
        H = 2.0 * (Th.T @ (Qbar[:, None] * Th) + r * np.eye(n))
        H = 0.5 * (H + H.T)
        g = 2.0 * Th.T @ (Qbar * fv)
        offset = float(fv @ (Qbar * fv))
        lb = np.r_[np.tile(-u_max - u_prev, nc), -du_max * np.ones(n)]
        ub = np.r_[np.tile(u_max - u_prev, nc), du_max * np.ones(n)]
        qps.append(QP(H, g, A_rows, lb, ub, offset=offset))
    return qps
