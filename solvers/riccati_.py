"""Backend ``riccati``: a stage QP's equality-constrained optimum by one Riccati recursion,
kept when it satisfies the bounds, else HPIPM.

For a QP that carries :attr:`mpcbench.QP.stages` (the MPC's sparse formulation) whose Hessian is
block-diagonal by stage, the problem without its bounds is an LQ problem: one backward Riccati
recursion and one forward pass solve it exactly in ``O(N (n_x + n_u)^3)``
(:func:`mpcbench.backends.riccati.solve_lq`, compiled). A convex QP's minimiser without the
inequality rows that satisfies them is the QP's minimiser, so that point is returned whenever it
keeps within every bound (to 1e-9); otherwise, and for any QP without the stage structure, the
QP goes to an exact solver (option ``fallback``, default ``hpipm``, the structure-exploiting
interior-point method). ``extras["path"]`` says which ran (``"riccati"`` or the fallback's
name), and the framework checks the answer against the QP's own violation either way. In the
tracking MPC the bounds are inactive after the start transient, so the recursion is the whole
solver on most steps; how often, is measured, not assumed (``mpcbench bench-horizon``, the
``horizon`` study).

Stages are read from the QP's arrays at every call (index maps built once per structure): the
dynamics blocks ``A_k``, ``B_k`` from the stage's rows of ``A`` (whose ``x_{k+1}`` block must be
``-I``), the cost blocks from ``H``'s diagonal blocks, one-variable rows as bounds on their
variable. Stages with fewer inputs than the largest are padded with inputs that have no effect
(zero ``B`` columns, unit cost, fixed at zero): their optimum is exactly zero.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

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

    def __post_init__(self) -> None:
        if not isinstance(self.fallback, str) or self.fallback == "riccati":
            raise ValueError(f"option 'fallback' must name another exact QP backend, got "
                             f"{self.fallback!r}")
        check_ranges(self, non_negative=("bound_tol",))


class _Layout:
    """Index maps from a stage QP's arrays to the recursion's stage arrays (one structure)."""

    def __init__(self, qp) -> None:
        nx, nu = (list(v) for v in qp.stages)
        N = len(nu)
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
        # positions of A's and H's entries in their CSC data (+1; 0: a structural zero)
        tagA = sp.csc_matrix((np.arange(1.0, qp.A_csc.nnz + 1), qp.A_csc.indices,
                              qp.A_csc.indptr), shape=qp.A_csc.shape).toarray()
        Hc = sp.csc_matrix(qp.H_csc)
        tagH = sp.csc_matrix((np.arange(1.0, Hc.nnz + 1), Hc.indices, Hc.indptr),
                             shape=Hc.shape).toarray()
        nz, nuu = self.nz, self.nu
        self.iJ = np.zeros((N, nz, nz + nuu), dtype=np.int64)
        self.iH = np.zeros((N, nz + nuu, nz + nuu), dtype=np.int64)
        self.iHN = np.zeros((nz, nz), dtype=np.int64)
        covered = np.zeros(Hc.shape, dtype=bool)
        row = 0
        for k in range(N):
            rows = dyn[row:row + nx[k + 1]]
            row += nx[k + 1]
            xs = np.arange(off_x[k], off_x[k] + nx[k])
            us = np.arange(off_u[k], off_u[k] + nu[k])
            xn = np.arange(off_x[k + 1], off_x[k + 1] + nx[k + 1])
            block = tagA[np.ix_(rows, np.r_[xs, us])]
            self.iJ[k, :nx[k + 1], :nx[k]] = block[:, :nx[k]]
            self.iJ[k, :nx[k + 1], nz:nz + nu[k]] = block[:, nx[k]:]
            self._check_minus_identity(qp, tagA[np.ix_(rows, xn)])
            other = np.ones(qp.n, dtype=bool)
            other[np.r_[xs, us, xn]] = False
            if tagA[np.ix_(rows, np.flatnonzero(other))].any():
                raise ValueError(f"stage {k}'s dynamics rows touch another stage")
            idx = np.r_[xs, us]
            hb = tagH[np.ix_(idx, idx)]
            place = np.r_[np.arange(nx[k]), nz + np.arange(nu[k])]
            self.iH[k][np.ix_(place, place)] = hb
            covered[np.ix_(idx, idx)] = True
        xN = np.arange(off_x[N], off_x[N] + nx[N])
        self.iHN[:nx[N], :nx[N]] = tagH[np.ix_(xN, xN)]
        covered[np.ix_(xN, xN)] = True
        if tagH[~covered].any():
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
        self.u_pos = np.concatenate([k * nuu + np.arange(nu[k]) for k in range(N)]).astype(
            np.int64)
        self.u_src = np.concatenate([off_u[k] + np.arange(nu[k]) for k in range(N)]).astype(
            np.int64)
        self.x_src = np.concatenate([k * nz + np.arange(nx[k]) for k in range(N + 1)]).astype(
            np.int64)
        self.x_dst = np.concatenate([off_x[k] + np.arange(nx[k]) for k in range(N + 1)]).astype(
            np.int64)
        self.n = qp.n

    @staticmethod
    def _check_minus_identity(qp, tags) -> None:
        vals = np.where(tags > 0, qp.A_csc.data[np.maximum(tags.astype(np.int64) - 1, 0)], 0.0)
        if tags.shape[0] != tags.shape[1] or not np.array_equal(vals, -np.eye(tags.shape[0])):
            raise ValueError("a stage's next state does not enter its dynamics rows as -I")

    def arrays(self, qp):
        """The recursion's arguments for ``qp`` and the bounds of every variable."""
        a = np.concatenate(([0.0], qp.A_csc.data))
        h = np.concatenate(([0.0], sp.csc_matrix(qp.H_csc).data))
        J = a[self.iJ]
        H = h[self.iH]
        HN = h[self.iHN]
        N, nz, nuu = self.N, self.nz, self.nu
        if self.pad.size:  # padded inputs: unit cost, no effect, fixed at zero
            H[self.pad[:, 0], self.pad[:, 1], self.pad[:, 1]] = 1.0
        b = np.zeros((N, nz))
        b.flat[self.b_pos] = -qp.lb[self.dyn]  # rows A_k x_k + B_k u_k - x_{k+1} = rhs
        g = np.zeros((N, nz + nuu))
        g.flat[self.g_pos] = qp.g[self.g_src]
        gN = np.zeros(nz)
        gN[:self.gN_src.size] = qp.g[self.gN_src]
        lbx, ubx = self.brows.bounds(qp.lb, qp.ub, qp.n)
        lu = np.zeros((N, nuu))
        uu = np.zeros((N, nuu))
        lu.flat[self.u_pos] = lbx[self.u_src]
        uu.flat[self.u_pos] = ubx[self.u_src]
        return H, g, J, b, HN, gN, lu, uu, lbx, ubx

    def assemble(self, dz, du) -> np.ndarray:
        x = np.empty(self.n)
        x[self.x_dst] = dz.reshape(-1)[self.x_src]
        x[self.u_src] = du.reshape(-1)[self.u_pos]
        return x


class RiccatiBackend(Backend):
    name = "riccati"
    kind = Kind.EXACT_QP
    warm_starts = False
    warm_start_note = "none: a direct method (the fallback's own, if it has one)"
    requires = ("numba",)
    extra = None
    Options = RiccatiOptions

    _layout: Any

    def __init__(self, **options) -> None:
        super().__init__(**options)
        from mpcbench.backends.registry import get_solver

        self._fallback = get_solver(self.options.fallback)
        if self._fallback.kind is not Kind.EXACT_QP:
            raise ValueError(f"option 'fallback' must name an exact QP backend, got "
                             f"'{self.options.fallback}' ({self._fallback.kind.value})")
        self.reset()

    def reset(self) -> None:
        self._layout = None
        self._key = None
        self._why = ""
        self._fallback.reset()

    def _solve(self, qp, warm_start):
        from mpcbench.backends.riccati import solve_lq

        t0 = time.perf_counter()
        if qp.stages is not None and qp.structure_key != self._key:
            self._key = qp.structure_key
            try:
                self._layout = _Layout(qp)
            except ValueError as exc:  # not an LQ stage structure: always the fallback
                self._layout, self._why = None, str(exc)
        if qp.stages is not None and self._layout is not None:
            L = self._layout
            H, g, J, b, HN, gN, lu, uu, lbx, ubx = L.arrays(qp)
            t1 = time.perf_counter()
            tol = self.options.bound_tol
            status, dz, du, _lam, _lam0 = solve_lq(H, g, J, b, HN, gN, np.zeros(L.nz), lu, uu,
                                                   tol)
            if status == 0:
                x = L.assemble(dz, du)
                if np.all(x >= lbx - tol) and np.all(x <= ubx + tol):
                    t2 = time.perf_counter()
                    return RawSolution(x, Status.OPTIMAL, 1, t1 - t0, t2 - t1,
                                       extras={"raw_status": "riccati", "path": "riccati"})
        t1 = time.perf_counter()
        res = self._fallback.solve(qp, warm_start=warm_start)
        t2 = time.perf_counter()
        return RawSolution(res.x, res.status, res.iterations, t1 - t0 + res.setup_time,
                           t2 - t1 - res.setup_time,
                           extras={**res.extras, "path": self.options.fallback})
