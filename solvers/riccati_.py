"""Backend ``riccati``: a stage QP by Riccati recursions, the bounds by an interior-point method.

For a QP that carries :attr:`mpcbench.QP.stages` (the MPC's sparse formulation) whose Hessian is
block-diagonal by stage, the problem without its bounds is an LQ problem: one backward Riccati
recursion and one forward pass solve it exactly in ``O(N (n_x + n_u)^3)``. A convex QP's
minimiser without the inequality rows that satisfies them is the QP's minimiser, so that point
is returned whenever it keeps within every bound (to ``bound_tol``; ``extras["path"] =
"riccati"``). Otherwise the bounded QP is solved by a primal-dual interior-point method whose
Newton systems are LQ problems of the same structure (Mehrotra's predictor-corrector, one
factorisation and two passes per iteration; :mod:`mpcbench.backends.stage_ipm`,
``extras["path"] = "ipm"``): HPIPM's scheme, written here in numba because the HPIPM inside the
casadi wheel takes 0.57 ms per iteration at N_p = 100, this one 0.22 ms). With a warm start the
interior point also starts from the multipliers of the last QP it solved (kept between calls,
as OSQP keeps its dual iterate; forgotten by ``reset()`` and when the structure changes). A QP
without the stage structure, or one the interior-point method does not solve (iteration limit,
a stage that is not strictly convex, numerical trouble), goes to an exact solver (option
``fallback``, default ``hpipm``; ``extras["path"]`` its name). The framework checks the answer
against the QP's own violation whichever path ran; how often each runs is measured, not assumed
(``mpcbench bench-horizon``, the ``horizon`` study).

Stages are read from the QP's arrays at every call (index maps built once per structure): the
dynamics blocks ``A_k``, ``B_k`` from the stage's rows of ``A`` (whose ``x_{k+1}`` block must be
``-I``), the cost blocks from ``H``'s diagonal blocks, one-variable rows as bounds on their
variable. Stages with fewer inputs than the largest are padded with inputs that have no effect
(zero ``B`` columns, unit cost, unbounded): their optimum is exactly zero. A first stage with a
state variable (an initial state that is a decision variable) is not an LQ stage structure here:
such a QP goes to the fallback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.core.conversions import BoundRows


@dataclass(frozen=True)
class RiccatiOptions:
    """The fallback and the bound tolerance."""

    fallback: str = "hpipm"
    """The exact QP backend (a registered name, its default options) that solves a QP whose
    unconstrained optimum leaves a bound, or that has no LQ stage structure."""
    bound_tol: float = 1e-9
    """How far the unconstrained optimum may lie outside a bound and still be kept."""
    tol: float = 1e-8
    """The interior-point method's tolerance on every residual (dynamics, stationarity, bounds;
    relative to the largest term the residuals sum, at least 1: their round-off) and on the mean
    complementarity."""
    max_iter: int = 50
    """Interior-point iterations before the QP goes to the fallback."""

    def __post_init__(self) -> None:
        if not isinstance(self.fallback, str) or self.fallback == "riccati":
            raise ValueError(f"option 'fallback' must name another exact QP backend, got "
                             f"{self.fallback!r}")
        check_ranges(self, non_negative=("bound_tol",), positive=("tol",),
                     at_least_one=("max_iter",))


class _Layout:
    """Index maps from a stage QP's arrays to the recursion's stage arrays (one structure)."""

    def __init__(self, qp) -> None:
        nx, nu = (list(v) for v in qp.stages)
        N = len(nu)
        if nx[0] != 0:
            raise ValueError("the first stage has state variables (an initial state to choose)")
        self.N, self.nz, self.nu = N, max(nx), max(nu) if nu else 0
        off_x, off_u, pos = [], [], 0
        for k in range(N + 1):
            off_x.append(pos)
            pos += nx[k]
            if k < N:
                off_u.append(pos)
                pos += nu[k]
        self.nx, self.nuk, self.off_x, self.off_u = nx, nu, off_x, off_u
        self.brows = BoundRows(qp.A_csc)
        dyn = self.brows.general
        if dyn.size != sum(nx[1:]):
            raise ValueError("rows other than the dynamics touch several variables")
        self.dyn = dyn
        # positions of A's and H's entries in their CSC data (+1; 0: a structural zero), kept
        # sparse and sliced by stage (a dense copy is m x n: 0.7 s and 140 MB at N_p = 200)
        Ac, Hc = qp.A_csc, sp.csc_matrix(qp.H_csc)
        tagA = sp.csc_matrix((np.arange(1.0, Ac.nnz + 1), Ac.indices, Ac.indptr),
                             shape=Ac.shape).tocsr()
        tagH = sp.csc_matrix((np.arange(1.0, Hc.nnz + 1), Hc.indices, Hc.indptr),
                             shape=Hc.shape).tocsr()
        nz, nuu = self.nz, self.nu
        self.iJ = np.zeros((N, nz, nz + nuu), dtype=np.int64)
        self.iH = np.zeros((N, nz + nuu, nz + nuu), dtype=np.int64)
        self.iHN = np.zeros((nz, nz), dtype=np.int64)
        in_blocks = 0  # entries of H inside the stage blocks
        row = 0
        for k in range(N):
            rows = dyn[row:row + nx[k + 1]]
            row += nx[k + 1]
            xs = np.arange(off_x[k], off_x[k] + nx[k])
            us = np.arange(off_u[k], off_u[k] + nu[k])
            xn = np.arange(off_x[k + 1], off_x[k + 1] + nx[k + 1])
            stage_rows = tagA[rows]
            block = stage_rows[:, np.r_[xs, us, xn]].toarray()
            if np.count_nonzero(block) != stage_rows.nnz:
                raise ValueError(f"stage {k}'s dynamics rows touch another stage")
            self.iJ[k, :nx[k + 1], :nx[k]] = block[:, :nx[k]]
            self.iJ[k, :nx[k + 1], nz:nz + nu[k]] = block[:, nx[k]:nx[k] + nu[k]]
            self._check_minus_identity(qp, block[:, nx[k] + nu[k]:])
            idx = np.r_[xs, us]
            hb = tagH[idx][:, idx].toarray()
            in_blocks += int(np.count_nonzero(hb))
            place = np.r_[np.arange(nx[k]), nz + np.arange(nu[k])]
            self.iH[k][np.ix_(place, place)] = hb
        xN = np.arange(off_x[N], off_x[N] + nx[N])
        hN = tagH[xN][:, xN].toarray()
        in_blocks += int(np.count_nonzero(hN))
        self.iHN[:nx[N], :nx[N]] = hN
        if in_blocks != Hc.nnz:
            raise ValueError("H couples different stages")
        # flat positions in the stage arrays of every vector entry (filled without Python loops)
        W = nz + nuu
        self.pad = np.array([(k, nz + j) for k in range(N) for j in range(nu[k], nuu)],
                            dtype=np.int64).reshape(-1, 2)
        self.b_pos = np.concatenate([k * nz + np.arange(nx[k + 1]) for k in range(N)])
        gx = [(k * W + np.arange(nx[k]), off_x[k] + np.arange(nx[k])) for k in range(N)]
        gu = [(k * W + nz + np.arange(nu[k]), off_u[k] + np.arange(nu[k])) for k in range(N)]
        self.g_pos = np.concatenate([p for p, _ in gx + gu]).astype(np.int64)
        self.g_src = np.concatenate([q for _, q in gx + gu]).astype(np.int64)
        self.gN_src = off_x[N] + np.arange(nx[N])
        # one sparsity pattern of J_k = [A_k B_k] for every stage (the union of theirs), by rows
        used = np.asarray((self.iJ > 0).any(axis=0), dtype=bool)
        self.jptr = np.concatenate(([0], np.cumsum(used.sum(axis=1)))).astype(np.int64)
        self.jcol = np.concatenate([np.flatnonzero(r) for r in used]).astype(np.int64)
        # every variable's place in the (N+1, nz+nu) stage array z_k = [x_k; u_k]
        zx = [(k * W + np.arange(nx[k]), off_x[k] + np.arange(nx[k])) for k in range(1, N + 1)]
        zu = [(k * W + nz + np.arange(nu[k]), off_u[k] + np.arange(nu[k])) for k in range(N)]
        self.z_pos = np.concatenate([p for p, _ in zx + zu]).astype(np.int64)
        self.z_src = np.concatenate([q for _, q in zx + zu]).astype(np.int64)
        self.n = qp.n
        self._H_of: Any = None
        self._HH: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))

    def box(self, lbx, ubx):
        """Bounds of the stage array (``lo``, ``hi``, ``ml``, ``mu``; 0 where none)."""
        shape = (self.N + 1, self.nz + self.nu)
        lo, hi, ml, mu = (np.zeros(shape) for _ in range(4))
        _place_bounds(lbx, ubx, self.z_pos, self.z_src, lo.reshape(-1), hi.reshape(-1),
                      ml.reshape(-1), mu.reshape(-1))
        return lo, hi, ml, mu

    def to_stages(self, x) -> np.ndarray:
        Z = np.zeros((self.N + 1, self.nz + self.nu))
        Z.reshape(-1)[self.z_pos] = x[self.z_src]
        return Z

    def from_stages(self, Z) -> np.ndarray:
        x = np.empty(self.n)
        x[self.z_src] = Z.reshape(-1)[self.z_pos]
        return x

    @staticmethod
    def _check_minus_identity(qp, tags) -> None:
        vals = np.where(tags > 0, qp.A_csc.data[np.maximum(tags.astype(np.int64) - 1, 0)], 0.0)
        if tags.shape[0] != tags.shape[1] or not np.array_equal(vals, -np.eye(tags.shape[0])):
            raise ValueError("a stage's next state does not enter its dynamics rows as -I")

    def arrays(self, qp):
        """The recursion's arguments for ``qp`` and the bounds of every variable (the cost
        blocks gathered again only when ``qp.H`` is another object: the sparse formulation
        hands every step the same constant Hessian)."""
        J = np.empty(self.iJ.shape)
        _gather_tagged(qp.A_csc.data, self.iJ.reshape(-1), J.reshape(-1))
        if qp.H is not self._H_of:
            h = np.concatenate(([0.0], sp.csc_matrix(qp.H_csc).data))
            H = h[self.iH]
            if self.pad.size:  # padded inputs: unit cost, no effect, unbounded
                H[self.pad[:, 0], self.pad[:, 1], self.pad[:, 1]] = 1.0
            self._H_of, self._HH = qp.H, (H, h[self.iHN])
        H, HN = self._HH
        N, nz, nuu = self.N, self.nz, self.nu
        b = np.zeros((N, nz))
        b.flat[self.b_pos] = -qp.lb[self.dyn]  # rows A_k x_k + B_k u_k - x_{k+1} = rhs
        g = np.zeros((N, nz + nuu))
        g.flat[self.g_pos] = qp.g[self.g_src]
        gN = np.zeros(nz)
        gN[:self.gN_src.size] = qp.g[self.gN_src]
        lbx, ubx = self.brows.bounds(qp.lb, qp.ub, qp.n)
        return H, g, J, b, HN, gN, lbx, ubx


@numba.njit(cache=True)
def _place_bounds(lbx, ubx, pos, src, lo, hi, ml, mu):  # pragma: no cover - compiled
    """The finite bounds of the variables ``src`` at the flat stage positions ``pos`` (one pass;
    the fancy-indexed NumPy version took 60 us at N_p = 100)."""
    for t in range(pos.size):
        p, s = pos[t], src[t]
        if np.isfinite(lbx[s]):
            lo[p], ml[p] = lbx[s], 1.0
        if np.isfinite(ubx[s]):
            hi[p], mu[p] = ubx[s], 1.0


@numba.njit(cache=True)
def _gather_tagged(data, tags, out):  # pragma: no cover - compiled
    """``out[i] = data[tags[i] - 1]``, 0 where ``tags[i]`` is 0 (a structural zero)."""
    for i in range(tags.size):
        t = tags[i]
        out[i] = data[t - 1] if t > 0 else 0.0


_PRIMED = False


def _prime() -> None:
    """Compile (or load from numba's cache) every kernel of the backend, once per process, when
    a backend is made: the warm-up of a study flies the smallest horizons, whose QPs may never
    need the interior point, and its first compilation (about a second with an empty cache)
    then fell inside a timed step of the run. A one-stage QP with bounds, the argument types of
    :meth:`RiccatiBackend._solve`."""
    global _PRIMED
    if _PRIMED:
        return
    from mpcbench.backends.riccati import lq_factor, lq_solve
    from mpcbench.backends.stage_ipm import solve_box_qp

    N, nz, nu = 1, 1, 1
    shape = (N + 1, nz + nu)
    H, J = np.eye(nz + nu)[None].copy(), np.ones((N, nz, nz + nu))
    g, b, HN, gN = np.ones((N, nz + nu)), np.zeros((N, nz)), np.eye(nz), np.zeros(nz)
    P, Y, Lc = np.empty((N + 1, nz, nz)), np.empty((N, nu, nz)), np.zeros((N, nu, nu))
    lq_factor(H, np.zeros((N, nz + nu)), J, HN, np.zeros(nz), P, Y, Lc)
    lq_solve(g, gN, b, np.zeros(nz), J, P, Y, Lc, np.zeros(shape), np.empty((N, nz)),
             np.empty(nz))
    lo, hi = np.full(shape, -0.1), np.full(shape, 0.1)
    solve_box_qp(H, g, J, b, HN, gN, lo, hi, np.ones(shape), np.ones(shape),
                 np.array([0, 2], dtype=np.int64), np.array([0, 1], dtype=np.int64),
                 np.zeros(shape), 1e-8, 20, 1.0, 1.0, np.zeros(shape), np.zeros(shape), False)
    flat = np.zeros(4)
    _place_bounds(np.zeros(2), np.zeros(2), np.arange(2), np.arange(2), flat, flat.copy(),
                  flat.copy(), flat.copy())
    _gather_tagged(np.ones(2), np.arange(2), flat)
    _PRIMED = True


class RiccatiBackend(Backend):
    name = "riccati"
    kind = Kind.EXACT_QP
    warm_starts = True
    warm_start_note = ("the interior point starts from it (slacks at least 0.1) and from the "
                       "last solve's multipliers (at least 1e-3): 5.4 iterations per step "
                       "against 8.2 from the point alone and 8.9 cold in the tuned-attitude "
                       "loop at N_c = N_p = 100; one on a bound skips the unconstrained "
                       "recursion")
    requires = ("numba",)
    extra = None
    Options = RiccatiOptions

    _layout: Any
    _duals: tuple[np.ndarray, np.ndarray] | None

    def __init__(self, **options) -> None:
        super().__init__(**options)
        from mpcbench.backends.registry import get_solver

        _prime()
        self._fallback = get_solver(self.options.fallback)
        if self._fallback.kind is not Kind.EXACT_QP:
            raise ValueError(f"option 'fallback' must name an exact QP backend, got "
                             f"'{self.options.fallback}' ({self._fallback.kind.value})")
        self.reset()

    def reset(self) -> None:
        self._layout = None
        self._key = None
        self._duals = None
        self._structure_error = ""
        self._fallback.reset()

    def _solve(self, qp, warm_start):
        from mpcbench.backends.riccati import lq_factor, lq_solve
        from mpcbench.backends.stage_ipm import solve_box_qp

        t0 = time.perf_counter()
        if qp.stages is not None and qp.structure_key != self._key:
            self._key, self._duals = qp.structure_key, None
            try:
                self._layout, self._structure_error = _Layout(qp), ""
            except ValueError as exc:  # not an LQ stage structure: always the fallback
                self._layout, self._structure_error = None, str(exc)
        why = "the QP has no stages" if qp.stages is None else self._structure_error
        if qp.stages is not None and self._layout is not None:
            L = self._layout
            H, g, J, b, HN, gN, lbx, ubx = L.arrays(qp)
            N, nz, nu = L.N, L.nz, L.nu
            P, Y = np.empty((N + 1, nz, nz)), np.empty((N, nu, nz))
            Lc = np.zeros((N, nu, nu))
            Z, lam = np.zeros((N + 1, nz + nu)), np.empty((N, nz))
            t1 = time.perf_counter()
            o = self.options
            # Backend.solve passes a warm start only as a finite float64 array of shape (n,)
            warm = warm_start is not None
            # a warm start on a bound predicts a bounded optimum: straight to the interior point
            if warm:
                w = warm_start
                near = 1e-7 * (1.0 + np.abs(w))  # (no bound: an infinite distance)
                on_bound = bool(np.any(w - lbx <= near) or np.any(ubx - w <= near))
            else:
                on_bound = False
            if not on_bound:
                if lq_factor(H, np.zeros((N, nz + nu)), J, HN, np.zeros(nz), P, Y, Lc):
                    lq_solve(g, gN, b, np.zeros(nz), J, P, Y, Lc, Z, lam, np.empty(nz))
                    x = L.from_stages(Z)
                    tol = o.bound_tol
                    if np.all(x >= lbx - tol) and np.all(x <= ubx + tol):
                        self._duals = None  # no bound active: no multipliers to keep
                        return self._found(x, "riccati", 1, t0, t1)
                else:  # a reduced Hessian is singular: the interior point starts from zero
                    Z[:] = 0.0
            s0 = l0 = 1.0  # slacks and multipliers start at least here
            if warm:
                Z, s0, l0 = L.to_stages(w), 0.1, 0.1
            # the last solve's multipliers, as OSQP keeps its duals (overwritten in place); not
            # shifted by a stage as the primal point is (the bounds active at the end of the
            # horizon stay there: 5.6 against 6.7 iterations on 983 recorded steps)
            kept = self._duals if warm else None
            dual = kept is not None
            if kept is not None:
                (ll, lu), l0 = kept, 1e-3
            else:
                ll, lu = np.zeros(Z.shape), np.zeros(Z.shape)
            lo, hi, ml, mu = L.box(lbx, ubx)
            status, iters = solve_box_qp(H, g, J, b, HN, gN, lo, hi, ml, mu, L.jptr, L.jcol, Z,
                                         o.tol, o.max_iter, s0, l0, ll, lu, dual)
            self._duals = (ll, lu) if status == 0 else None
            if status == 0:
                return self._found(L.from_stages(Z), "ipm", iters, t0, t1)
            why = _IPM_STATUS[status]
        t1 = time.perf_counter()
        res = self._fallback.solve(qp, warm_start=warm_start)
        t2 = time.perf_counter()
        return RawSolution(res.x, res.status, res.iterations, t1 - t0 + res.setup_time,
                           t2 - t1 - res.setup_time,
                           extras={**res.extras, "path": self.options.fallback,
                                   "fallback_reason": why})

    @staticmethod
    def _found(x, path: str, iterations: int, t0: float, t1: float) -> RawSolution:
        return RawSolution(x, Status.OPTIMAL, iterations, t1 - t0, time.perf_counter() - t1,
                           extras={"raw_status": f"{path}: converged", "path": path})


_IPM_STATUS = {1: "interior point: iteration limit",
               2: "a reduced Hessian is not positive definite",
               3: "interior point: numerical trouble"}
