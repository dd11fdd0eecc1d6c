"""The same libraries called directly, for the overhead measurement of ``bench-qp``.

Each class solves dense MPC QPs the way a user writing against the library would:
set up once, then update the values that change (H, g, bounds; A is one fixed
object in MPC) and solve, with the settings of the mpcbench backend it is
compared with. No scoring, no status mapping, no copies: the floor under
mpcbench's call.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.silence import silenced_stdout

__all__ = ["make_raw"]


def _upper_pattern(n: int):
    """Row indices, column pointers and flat dense indices of a full upper-triangular CSC."""
    cols: list[int] = []
    rows: list[int] = []
    for j in range(n):
        rows.extend(range(j + 1))
        cols.extend([j] * (j + 1))
    r, c = np.array(rows), np.array(cols)
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
    return r, indptr, r * n + c


class _Raw:
    def __init__(self, options):
        self.o = options
        self.reset()

    def reset(self):
        self.s = None


class RawOSQP(_Raw):
    def solve(self, qp):
        import osqp

        if self.s is None:
            n = qp.n
            rows, indptr, self.flat = _upper_pattern(n)  # the MPC Hessian is dense
            P = sp.csc_matrix((np.take(qp.H, self.flat), rows, indptr), shape=(n, n))
            A = sp.csc_matrix(qp.A)  # its nonzeros; A is one fixed object in MPC
            o = self.o
            self.s = osqp.OSQP()
            self.s.setup(P, qp.g, A, qp.lb, qp.ub, eps_abs=o.eps_abs, eps_rel=o.eps_rel,
                         max_iter=o.max_iter, polishing=o.polishing, rho=o.rho,
                         adaptive_rho=o.adaptive_rho, verbose=False, warm_starting=True)
        else:
            self.s.update(q=qp.g, l=qp.lb, u=qp.ub, Px=np.take(qp.H, self.flat))
        # its C code prints a note on polishing whatever `verbose` says, as the backend
        if self.o.polishing:
            with silenced_stdout():
                return self.s.solve(raise_error=False).x
        return self.s.solve(raise_error=False).x


class RawDAQP(_Raw):
    def solve(self, qp):
        import daqp

        bu, bl = np.minimum(qp.ub, 1e30), np.maximum(qp.lb, -1e30)
        if self.s is None:
            self.s = daqp.Model()
            o = self.o
            self.s.settings = {"primal_tol": o.primal_tol, "dual_tol": o.dual_tol,
                               "iter_limit": o.iter_limit, "time_limit": o.time_limit}
            self.s.setup(qp.H, qp.g, qp.A, bu, bl, np.zeros(qp.m, dtype=np.intc))
        else:
            self.s.update(H=qp.H, f=qp.g, bupper=bu, blower=bl)
        return self.s.solve()[0]


class RawProxQP(_Raw):
    def solve(self, qp):
        from proxsuite import proxqp

        if self.s is None:
            self.s = proxqp.dense.QP(qp.n, 0, qp.m)
            st, o = self.s.settings, self.o
            st.eps_abs, st.eps_rel, st.max_iter, st.verbose = \
                o.eps_abs, o.eps_rel, o.max_iter, False
            st.check_duality_gap = o.check_duality_gap
            st.eps_duality_gap_abs, st.eps_duality_gap_rel = \
                o.eps_duality_gap_abs, o.eps_duality_gap_rel
            self.s.init(qp.H, qp.g, None, None, qp.A, qp.lb, qp.ub)
            self.s.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        else:
            self.s.update(H=qp.H, g=qp.g, l=qp.lb, u=qp.ub)
            self.s.settings.initial_guess = getattr(proxqp.InitialGuess,
                                                    self.o.previous_result.upper())
        self.s.solve()
        return self.s.results.x


class RawPIQP(_Raw):
    def solve(self, qp):
        import piqp

        if self.s is None:
            self.s = piqp.DenseSolver()
            st, o = self.s.settings, self.o
            st.eps_abs, st.eps_rel, st.max_iter, st.verbose = \
                o.eps_abs, o.eps_rel, o.max_iter, False
            self.s.setup(qp.H.T, qp.g, None, None, np.asfortranarray(qp.A), qp.lb, qp.ub)
        else:
            self.s.update(P=qp.H.T, c=qp.g, h_l=qp.lb, h_u=qp.ub)
        self.s.solve()
        return self.s.result.x


class RawClarabel(_Raw):
    def solve(self, qp):
        import clarabel

        b = np.concatenate([qp.ub, -qp.lb])
        if self.s is None:
            n = qp.n
            cols_u, rows_u = np.tril_indices(n)
            self.pflat = rows_u * n + cols_u
            P = sp.csc_matrix((np.take(qp.H, self.pflat), rows_u,
                               np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])), shape=(n, n))
            A = sp.csc_matrix(np.vstack([qp.A, -qp.A]))
            s, o = clarabel.DefaultSettings(), self.o
            s.tol_gap_abs, s.tol_gap_rel, s.tol_feas, s.max_iter = \
                o.tol_gap_abs, o.tol_gap_rel, o.tol_feas, o.max_iter
            s.equilibrate_enable, s.verbose, s.presolve_enable = o.equilibrate_enable, False, False
            s.input_sparse_dropzeros = False
            self.s = clarabel.DefaultSolver(P, qp.g, A, b, [clarabel.NonnegativeConeT(2 * qp.m)], s)
        else:
            self.s.update(P=np.take(qp.H, self.pflat), q=qp.g, b=b)
        return self.s.solve().x


_RAW = {"osqp": RawOSQP, "daqp": RawDAQP, "proxqp": RawProxQP, "piqp": RawPIQP,
        "clarabel": RawClarabel}


def make_raw(name: str, options):
    """A raw runner for backend ``name`` with the backend's ``options``, or None (no native
    counterpart).

    It solves one QP with the library called directly, mirroring the backend's own use of it
    (same settings, persistent objects and updates)."""
    cls = _RAW.get(name)
    return None if cls is None else cls(options)
