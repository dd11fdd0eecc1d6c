"""A stage-structured QP (:attr:`mpcbench.QP.stages`) as the arrays of the Riccati recursion.

The ``riccati`` backend (:mod:`solvers.riccati_`) solves a QP with stages by the recursion of
:mod:`mpcbench.backends.riccati` and the interior point of :mod:`mpcbench.backends.stage_ipm`,
which take per-stage arrays: ``H_k`` (N, nz+nu, nz+nu), ``g_k``, ``J_k = [A_k B_k]``, ``b_k``,
the terminal ``H_N``, ``g_N``, and the bounds of every ``z_k = [x_k; u_k]``. :class:`StageLayout`
builds, once per structure, the index maps from the QP's CSC arrays to those stage arrays (and
back, for the point and its multipliers), checking that the QP is an LQ problem: a first stage
without states, a next state entering its dynamics rows as ``-I``, a Hessian block-diagonal by
stage, every other row on one variable. Stages with fewer inputs than the largest are padded
with inputs that have no effect (zero ``B`` columns, unbounded, a cost equal to the largest
entry of ``H``): their optimum is exactly zero. A QP that is not such an LQ problem makes the
constructor raise ``ValueError`` saying why (the backend then hands it to its fallback).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import scipy.sparse as sp

from mpcbench.core.conversions import BoundRows, csc_positions

__all__ = ["StageLayout", "gather_tagged", "place_bounds"]


class StageLayout:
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
        tagA, tagH = csc_positions(Ac).tocsr(), csc_positions(Hc).tocsr()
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
        # a bound row's multiplier from the stage array of the bounds' multipliers, when every
        # variable has one bound row at most (the MPC's): one gather and one division
        flat_of = np.full(qp.n, -1, dtype=np.int64)
        flat_of[self.z_src] = self.z_pos
        br = self.brows
        self.bound_pos = flat_of[br.cols] if br.single and np.all(flat_of[br.cols] >= 0) \
            else None
        # the dynamics rows' multipliers: row r of stage k is entry (k, i) of the costates
        self.y_pos = np.concatenate([k * nz + np.arange(nx[k + 1]) for k in range(N)]
                                    ).astype(np.int64)
        self.n = qp.n
        self._H_of: Any = None
        self._HH: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))

    def box(self, lbx, ubx):
        """Bounds of the stage array (``lo``, ``hi``, ``ml``, ``mu``; 0 where none)."""
        shape = (self.N + 1, self.nz + self.nu)
        lo, hi, ml, mu = (np.zeros(shape) for _ in range(4))
        place_bounds(lbx, ubx, self.z_pos, self.z_src, lo.reshape(-1), hi.reshape(-1),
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

    def multipliers(self, qp, nu_dyn, zx=None) -> np.ndarray:
        """The QP's row multipliers (mpcbench's convention) from the costates ``nu_dyn``
        (N, nz; the dynamics rows' multipliers, as the rows are ``A x + B u - x_next``) and the
        stage array of the bounds' multipliers ``zx`` (``lu - ll``; None: no bound active)."""
        y = np.zeros(qp.m)
        y[self.dyn] = nu_dyn.reshape(-1)[self.y_pos]
        br = self.brows
        if zx is not None and br.rows.size:
            if self.bound_pos is not None:
                y[br.rows] = zx.reshape(-1)[self.bound_pos] / br.coef
            else:
                y[br.rows] = br.row_multipliers(self.from_stages(zx), qp.lb, qp.ub)
        return y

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
        gather_tagged(qp.A_csc.data, self.iJ.reshape(-1), J.reshape(-1))
        if qp.H is not self._H_of:
            h = np.concatenate(([0.0], sp.csc_matrix(qp.H_csc).data))
            H = h[self.iH]
            if self.pad.size:  # padded inputs: no effect, unbounded, a cost on the data's scale
                # (the largest |H_ij|: a unit cost would set the interior point's scales)
                top = float(np.abs(h).max())
                H[self.pad[:, 0], self.pad[:, 1], self.pad[:, 1]] = top if top > 0.0 else 1.0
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
def place_bounds(lbx, ubx, pos, src, lo, hi, ml, mu):  # pragma: no cover - compiled
    """The finite bounds of the variables ``src`` at the flat stage positions ``pos`` (one pass;
    the fancy-indexed NumPy version took 60 us at N_p = 100)."""
    for t in range(pos.size):
        p, s = pos[t], src[t]
        if np.isfinite(lbx[s]):
            lo[p], ml[p] = lbx[s], 1.0
        if np.isfinite(ubx[s]):
            hi[p], mu[p] = ubx[s], 1.0


@numba.njit(cache=True)
def gather_tagged(data, tags, out):  # pragma: no cover - compiled
    """``out[i] = data[tags[i] - 1]``, 0 where ``tags[i]`` is 0 (a structural zero)."""
    for i in range(tags.size):
        t = tags[i]
        out[i] = data[t - 1] if t > 0 else 0.0
