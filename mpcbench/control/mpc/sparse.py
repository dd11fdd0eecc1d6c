"""The sparse (multiple-shooting) formulation of the MPC's OCP: :class:`SparseFormulation`.

Decision vector, stage by stage (``x_k = xi_k``, 12 states; ``u_k = dU_k``, 6 inputs; no state
variable at stage 0, whose state ``xi_0`` is data)::

    z = [u_0, x_1, u_1, x_2, ..., u_{Nc-1}, x_Nc, x_{Nc+1}, ..., x_Np]      (6 Nc + 12 Np)

so ``z[:6]`` is the first move, as in the condensed form. Rows, stage ``k = 0 .. Np-1`` in order:

* 12 dynamics rows ``At x_k + Bt u_k - x_{k+1} = 0`` (``= -At xi_0`` at ``k = 0``; no ``u_k``
  term for ``k >= Nc``), the sign convention of HPIPM's OCP QP;
* for ``k < Nc``: 6 increment rows ``u_k`` and 6 velocity rows ``x_{k+1}[6:]`` (one variable each).

Cost ``1/2 z' H z`` with the constant diagonal ``H = 2 blkdiag(R, diag(Q, 0), ...)`` and no linear
term or offset: ``cost(z)`` is J itself. The sparsity pattern is fixed by ``(Np, Nc)`` (the model's
6 x 6 blocks are stored whole, so a zero in ``A`` never changes it) and built once; a step
writes the ``72 Np``-odd model entries into a copy of the constant data, sets the first stage's
right-hand side and the velocity bounds: O(N) time and memory
(``mpcbench bench-horizon`` reports it per stage).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mpcbench.control.mpc.ocp import VelocityOCP
from mpcbench.core.qp import QP

__all__ = ["SparseFormulation"]


class SparseFormulation:
    """The constant part of the sparse QP of horizons ``(Np, Nc)``, and the per-step build.

    Attributes
    ----------
    n, m : int
        Variables ``6 Nc + 12 Np`` and rows ``12 Np + 12 Nc``.
    stages : tuple
        ``(nx, nu)``: states per stage (``N + 1`` entries, the first 0) and inputs per stage
        (``N``), :meth:`mpcbench.QP.stages`.
    """

    def __init__(self, Np: int, Nc: int, q, r) -> None:
        self.Np, self.Nc = int(Np), int(Nc)
        off_u = np.empty(Nc, dtype=np.int64)
        off_x = np.empty(Np + 1, dtype=np.int64)  # off_x[0] unused (no state variable)
        pos = 0
        for k in range(Np):
            if k < Nc:
                off_u[k] = pos
                pos += 6
            off_x[k + 1] = pos
            pos += 12
        self.n = pos
        self.first_move = slice(0, 6)
        self._off_u, self._off_x = off_u, off_x
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        src: list[np.ndarray] = []  # -1: constant; 0..35: A.flat; 36..71: B.flat
        i6, j6 = np.divmod(np.arange(36), 6)
        e6 = np.arange(6)

        def put(r, c, v, s) -> None:
            rows.append(np.asarray(r, dtype=np.int64))
            cols.append(np.asarray(c, dtype=np.int64))
            vals.append(np.broadcast_to(np.asarray(v, dtype=np.float64), np.shape(r)))
            src.append(np.broadcast_to(np.asarray(s, dtype=np.int64), np.shape(r)))

        row = 0
        self._dyn0 = slice(0, 12)
        vel_rows, inc_rows = [], []
        for k in range(Np):
            if k >= 1:  # At x_k
                put(row + i6, off_x[k] + j6, 0.0, np.arange(36))
                put(row + i6, off_x[k] + 6 + j6, 0.0, 36 + np.arange(36))
                put(row + 6 + e6, off_x[k] + 6 + e6, 1.0, -1)
            if k < Nc:  # Bt u_k
                put(row + i6, off_u[k] + j6, 0.0, 36 + np.arange(36))
                put(row + 6 + e6, off_u[k] + e6, 1.0, -1)
            put(row + np.arange(12), off_x[k + 1] + np.arange(12), -1.0, -1)
            row += 12
            if k < Nc:
                put(row + e6, off_u[k] + e6, 1.0, -1)
                inc_rows.append(row + e6)
                row += 6
                put(row + e6, off_x[k + 1] + 6 + e6, 1.0, -1)
                vel_rows.append(row + e6)
                row += 6
        self.m = row
        R, C = np.concatenate(rows), np.concatenate(cols)
        V, S = np.concatenate(vals), np.concatenate(src)
        # the CSC position of every entry: convert the entries' numbers and read them back
        ids = sp.csc_matrix((np.arange(1, R.size + 1, dtype=np.float64), (R, C)),
                            shape=(self.m, self.n))
        order = ids.data.astype(np.int64) - 1
        self._indices, self._indptr = ids.indices, ids.indptr
        self._template = V[order].copy()
        var = np.flatnonzero(S[order] >= 0)
        self._var_pos, self._var_src = var, S[order][var]
        self._vel_rows = np.concatenate(vel_rows) if vel_rows else np.zeros(0, dtype=np.int64)
        self._inc_rows = np.concatenate(inc_rows) if inc_rows else np.zeros(0, dtype=np.int64)
        # the constant Hessian (diagonal) and linear term
        diag = np.zeros(self.n)
        for k in range(Nc):
            diag[off_u[k]:off_u[k] + 6] = 2.0 * np.asarray(r, dtype=np.float64)
        for k in range(1, Np + 1):
            diag[off_x[k]:off_x[k] + 6] = 2.0 * np.asarray(q, dtype=np.float64)
        self.H = sp.diags(diag, format="csc")  # diagonal: its own upper triangle
        self.g = np.zeros(self.n)
        self.stages = (tuple([0] + [12] * Np), tuple([6] * Nc + [0] * (Np - Nc)))
        self._structure_key: tuple | None = None
        self._shift_src: np.ndarray | None = None
        self._shift_zero = np.zeros(0, dtype=np.int64)
        self._lb_template = np.zeros(self.m)
        self._ub_template = np.zeros(self.m)

    def build(self, ocp: VelocityOCP, *, validate: bool) -> QP:
        """The sparse QP of ``ocp`` (validated by :class:`~mpcbench.QP` when ``validate``)."""
        AB = np.concatenate((ocp.A.reshape(-1), ocp.B.reshape(-1)))
        data = self._template.copy()
        data[self._var_pos] = AB[self._var_src]
        A = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.m, self.n))
        lb = self._lb_template.copy()
        ub = self._ub_template.copy()
        xi0 = ocp.xi0
        rhs0 = np.empty(12)
        rhs0[:6] = -(ocp.A @ xi0[:6] + ocp.B @ xi0[6:])
        rhs0[6:] = -xi0[6:]
        lb[self._dyn0] = rhs0
        ub[self._dyn0] = rhs0
        if self.Nc:
            db = np.tile(ocp.du_bound, self.Nc)
            lb[self._inc_rows] = -db
            ub[self._inc_rows] = db
            lb[self._vel_rows] = ocp.vel_lo
            ub[self._vel_rows] = ocp.vel_hi
        if validate or not (np.isfinite(AB).all() and np.isfinite(rhs0).all()
                            and not np.isnan(lb).any() and not np.isnan(ub).any()):
            # checks everything (raises on a non-finite build)
            qp = QP(self.H, self.g, A, lb, ub, stages=self.stages)
        else:
            views = {"is_sparse": True, "H_csc": self.H, "H_upper_csc": self.H, "A_csc": A}
            if self._structure_key is not None:
                views["structure_key"] = self._structure_key
            qp = QP.trusted(self.H, self.g, A, lb, ub, 0.0, self.stages, **views)
        if self._structure_key is None:
            self._structure_key = qp.structure_key
        return qp

    def shift(self, z: np.ndarray) -> np.ndarray:
        """``z`` moved one stage on (the last move and state repeated): a warm start."""
        if self._shift_src is None:  # one gather map per formulation
            src = np.full(self.n, -1, dtype=np.int64)
            Np, Nc, ou, ox = self.Np, self.Nc, self._off_u, self._off_x
            for k in range(Nc - 1):
                src[ou[k]:ou[k] + 6] = np.arange(ou[k + 1], ou[k + 1] + 6)
            for k in range(1, Np + 1):
                s = ox[min(k + 1, Np)]
                src[ox[k]:ox[k] + 12] = np.arange(s, s + 12)
            self._shift_src, self._shift_zero = np.maximum(src, 0), np.flatnonzero(src < 0)
        out = np.asarray(z, dtype=np.float64)[self._shift_src]
        out[self._shift_zero] = 0.0
        return out
