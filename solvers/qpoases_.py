"""Backend for `qpOASES <https://github.com/coin-or/qpOASES>`__, through ``casadi.conic``.

qpOASES is the online active-set strategy for parametric QPs of MPC
(``min 1/2 x'Hx + g'x`` s.t. ``lbA <= A x <= ubA``, ``lb <= x <= ub``): it moves
along a homotopy from the previous QP's solution to the new one, updating the
active set as it goes, so a sequence of nearby MPC QPs costs a few working-set
changes each. It ships inside the casadi wheel as a conic plugin; the casadi
interface builds an ``SQProblem`` (dense matrices, or sparse ones with option
``sparse``), calls its ``init`` on the first solve and its ``hotstart`` (with the
new H and A) on every later one.

**Rows.** A row with exactly one nonzero ``a`` in column j becomes the variable bound
``lb/a <= x_j <= ub/a`` (sides swapped for ``a < 0``; several on one variable are
intersected), which qpOASES handles without the constraint factorisation (the MPC
QP's 30 identity increment rows: half the rows, about half the solver time); the
other rows are passed as ``lbA <= A x <= ubA``. Option ``bound_rows = false``
passes every row as a row.

**State and warm start.** The casadi function (and the qpOASES object in its memory)
is built on the first call and kept while :attr:`QP.structure_key` and the set of
bound rows stay the same; every later solve is a qpOASES hot start from the previous
QP's active set and factorisations (``warm_starts = True``). A supplied warm start
is ignored: casadi's qpOASES interface does not read ``x0``, ``lam_x0`` or
``lam_a0``. A hot start that fails (after an infeasible QP, for instance) is
followed by a cold solve on a new function, counted in the times, iterations
and ``extras["cold_retry"]``; ``reset()`` drops the function, so the next call
starts cold (about 0.2 ms to build the function).

**CasADi's overhead.** A ``casadi.Function`` called from Python costs about 200 us
here on the seed QP (the call converts every argument and result to ``DM``);
this backend calls the function through its ``FunctionBuffer`` instead (arguments
and results as memory views on numpy arrays), about 10-15 us over the solver.
``extras["library_time"]`` holds qpOASES's own time per call (casadi's
``t_wall_solver``), which ``mpcbench bench-qp`` reports beside the wall time.
qpOASES prints a banner when its object is created: creating the function is
silenced (Python's stdout and the file descriptor); the solves print nothing with
``printLevel`` none.
"""

from __future__ import annotations

import contextlib
import io
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.silence import silenced_stdout
from mpcbench.core.conversions import canonical_csc

_HESSIAN_TYPES = ("unknown", "posdef", "semidef", "zero", "identity")


@dataclass(frozen=True)
class QPOASESOptions:
    """qpOASES settings (qpOASES's defaults as casadi sets them)."""

    sparse: bool = False
    """Pass H and A as sparse matrices (qpOASES's factorisations stay dense)."""
    hessian_type: str = "unknown"
    """``"unknown"`` (qpOASES finds out), ``"posdef"``, ``"semidef"``, ``"zero"`` or
    ``"identity"``."""
    max_working_set_changes: int = 0
    """qpOASES's ``nWSR`` per solve; 0: casadi's default, 5 (n + rows)."""
    cpu_time_limit: float = 0.0
    """qpOASES's ``CPUtime`` limit per solve in seconds; 0 means none."""
    termination_tolerance: float = 0.0
    """Relative termination tolerance of the homotopy; 0: qpOASES's default (about 1.1e-9)."""
    enable_regularisation: bool = False
    """Regularise a semi-definite H automatically."""
    bound_rows: bool = True
    """Pass rows with one nonzero as variable bounds."""
    verbose: bool = False
    """Print qpOASES's log (``printLevel`` medium)."""

    def __post_init__(self) -> None:
        check_ranges(self, non_negative=("max_working_set_changes", "cpu_time_limit",
                                         "termination_tolerance"))
        if self.hessian_type not in _HESSIAN_TYPES:
            raise ValueError(f"option 'hessian_type' must be one of {', '.join(_HESSIAN_TYPES)}, "
                             f"got {self.hessian_type!r}")


def _gather(M: sp.csc_matrix, rows: np.ndarray):
    """The submatrix of rows ``rows`` of a canonical CSC ``M``: its pattern and, for each of
    its entries (CSC order), the position of that entry in ``M.data``."""
    tag = sp.csc_matrix((np.arange(1.0, M.nnz + 1), M.indices, M.indptr), shape=M.shape)
    tag = tag.tocsr()[rows].tocsc()
    tag.sort_indices()
    return tag.data.astype(np.int64) - 1, tag


def _symmetric_gather(U: sp.csc_matrix):
    """The full symmetric pattern of a canonical upper-triangular CSC ``U`` and, for each of its
    entries, the position in ``U.data`` that holds its value."""
    tag = sp.csc_matrix((np.arange(1.0, U.nnz + 1), U.indices, U.indptr), shape=U.shape)
    full = (tag + sp.triu(tag, k=1).T).tocsc()
    full.sort_indices()
    return full.data.astype(np.int64) - 1, full


class QPOASESBackend(Backend):
    name = "qpoases"
    kind = Kind.EXACT_QP
    warm_starts = True
    warm_start_note = "hot start from the previous active set; a given point is ignored"
    requires = ("casadi",)
    distribution = "casadi"
    extra = None
    Options = QPOASESOptions

    _fn: Any  # the casadi conic, or None
    _buf: Any  # its FunctionBuffer, and the callable that evaluates it
    _trigger: Any
    _bmask: Any  # bound rows of the current layout (bool array), or None
    _a: Any  # values of the general rows of A, casadi's order, or None
    _bcol: Any  # column of every bound row, or None

    def __init__(self, **options) -> None:
        super().__init__(**options)
        o = self.options
        self._opts: dict[str, Any] = {"printLevel": "medium" if o.verbose else "none",
                                      "error_on_fail": False, "sparse": o.sparse,
                                      "hessian_type": o.hessian_type,
                                      "enableRegularisation": o.enable_regularisation}
        if o.max_working_set_changes:
            self._opts["nWSR"] = o.max_working_set_changes
        if o.cpu_time_limit > 0:
            self._opts["CPUtime"] = o.cpu_time_limit
        if o.termination_tolerance > 0:
            self._opts["terminationTolerance"] = o.termination_tolerance
        self.reset()

    def reset(self) -> None:
        self._fn = self._buf = self._trigger = None
        self._key = self._H = self._A = self._bmask = None
        self._t_solver = 0.0

    # ----------------------------------------------------------------- rows
    def _bound_mask(self, qp) -> np.ndarray:
        """Rows with exactly one nonzero value (all False with ``bound_rows`` off)."""
        if not self.options.bound_rows or qp.m == 0:
            return np.zeros(qp.m, dtype=bool)
        if qp.is_sparse:
            A = qp.A_csc
            return np.bincount(A.indices[A.data != 0], minlength=qp.m) == 1
        return np.count_nonzero(qp.A, axis=1) == 1

    def _layout(self, qp, bmask):
        """Fix the rows' layout for this structure: bound rows (column, coefficient source)
        and general rows; the sparsities of H and of the general rows of A."""
        import casadi as ca

        n = qp.n
        self._brows = np.flatnonzero(bmask)
        self._grows = np.flatnonzero(~bmask)
        self._all_general = self._grows.size == qp.m
        ng = self._grows.size
        if qp.is_sparse:
            U = canonical_csc(qp.H_upper_csc)
            self._hmap, full = _symmetric_gather(U)
            A = canonical_csc(qp.A_csc)
            self._amap, sub = _gather(A, self._grows)
            sph = ca.Sparsity(n, n, full.indptr.tolist(), full.indices.tolist())
            spa = ca.Sparsity(ng, n, sub.indptr.tolist(), sub.indices.tolist())
        else:
            sph, spa = ca.Sparsity.dense(n, n), ca.Sparsity.dense(ng, n)
        return sph, spa

    def _bound_columns(self, qp):
        """Column and coefficient of every bound row (a new A object only)."""
        if qp.is_sparse:
            A = canonical_csc(qp.A_csc).tocsr()
            A.eliminate_zeros()
            sub = A[self._brows]
            return sub.indices.copy(), sub.data.copy()
        sub = qp.A[self._brows]
        col = np.argmax(sub != 0, axis=1)
        return col, sub[np.arange(col.size), col]

    def _matrices(self, qp) -> None:
        """h and a values in casadi's (column-major) order; bound-row columns."""
        if qp.is_sparse:
            self._h = np.ascontiguousarray(canonical_csc(qp.H_upper_csc).data[self._hmap])
            if qp.A is not self._A or self._a is None:
                self._a = np.ascontiguousarray(canonical_csc(qp.A_csc).data[self._amap])
        else:
            self._h = np.ravel(qp.H, order="F")
            if qp.A is not self._A or self._a is None:
                G = qp.A if self._all_general else qp.A[self._grows]
                self._a = np.ravel(G, order="F")
        if self._brows.size and (qp.A is not self._A or self._bcol is None):
            self._bcol, self._bcoef = self._bound_columns(qp)
            self._bunique = np.unique(self._bcol).size == self._bcol.size

    def _vectors(self, qp) -> None:
        n = qp.n
        if self._all_general:
            self._lba, self._uba = np.ascontiguousarray(qp.lb), np.ascontiguousarray(qp.ub)
        else:
            self._lba = np.ascontiguousarray(qp.lb[self._grows])
            self._uba = np.ascontiguousarray(qp.ub[self._grows])
        self._lbx, self._ubx = np.full(n, -np.inf), np.full(n, np.inf)
        if self._brows.size:
            a = self._bcoef
            lo, hi = qp.lb[self._brows] / a, qp.ub[self._brows] / a
            lo, hi = np.where(a > 0, lo, hi), np.where(a > 0, hi, lo)
            if self._bunique:
                self._lbx[self._bcol], self._ubx[self._bcol] = lo, hi
            else:
                np.maximum.at(self._lbx, self._bcol, lo)
                np.minimum.at(self._ubx, self._bcol, hi)
        self._g = np.ascontiguousarray(qp.g)

    # ----------------------------------------------------------------- casadi
    def _build(self, sph, spa, n: int) -> None:
        import casadi as ca

        opts = self._opts
        if opts["sparse"] and spa.size1() == 0:  # casadi refuses sparse qpOASES without rows
            opts = {**opts, "sparse": False}
        with silenced_stdout(), contextlib.redirect_stdout(io.StringIO()):  # qpOASES's banner
            self._fn = ca.conic("qpoases", "qpoases", {"h": sph, "a": spa}, opts)
            self._buf, self._trigger = self._fn.buffer()
        self._x = np.zeros(n)
        self._buf.set_res(0, self._x.data)
        self._t_solver = 0.0

    def _call(self):
        buf = self._buf
        for i, arr in enumerate((self._h, self._g, self._a, self._lba, self._uba, self._lbx,
                                 self._ubx)):
            buf.set_arg(i, arr.data)
        t0 = time.perf_counter()
        self._trigger()
        t1 = time.perf_counter()
        stats = buf.stats()
        library = float(stats["t_wall_solver"]) - self._t_solver
        self._t_solver = float(stats["t_wall_solver"])
        return t1 - t0, stats, library

    @staticmethod
    def _status(stats) -> Status:
        unified = str(stats.get("unified_return_status", ""))
        raw = str(stats.get("return_status", "")).lower()
        if unified == "SOLVER_RET_SUCCESS":
            return Status.OPTIMAL
        if unified == "SOLVER_RET_INFEASIBLE" or "infeasib" in raw:
            return Status.INFEASIBLE
        if unified == "SOLVER_RET_LIMITED":
            return Status.ITERATION_LIMIT
        return Status.ERROR

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        new_A = qp.A is not self._A
        bmask = self._bound_mask(qp) if (new_A or self._bmask is None) else self._bmask
        hot = not (self._fn is None or qp.structure_key != self._key
                   or not np.array_equal(bmask, self._bmask))
        if not hot:
            self.reset()  # a failing setup must not leave half of the new state
            sph, spa = self._layout(qp, bmask)
            self._a = self._bcol = None
            self._build(sph, spa, qp.n)
            self._key, self._bmask = qp.structure_key, bmask
        self._matrices(qp)
        self._vectors(qp)
        self._H, self._A = qp.H, qp.A
        setup = time.perf_counter() - t0
        solve, stats, library = self._call()
        iterations = int(stats.get("iter_count", 0))
        status = self._status(stats)
        extras: dict[str, Any] = {"raw_status": str(stats.get("return_status", "")),
                                  "cold_retry": False}
        if status is not Status.OPTIMAL and hot:  # a failed hot start: once more, cold
            t1 = time.perf_counter()
            sph, spa = self._layout(qp, bmask)
            self._build(sph, spa, qp.n)
            setup += time.perf_counter() - t1
            s2, stats, lib2 = self._call()
            solve, library = solve + s2, library + lib2
            iterations += int(stats.get("iter_count", 0))
            status = self._status(stats)
            extras.update(raw_status=str(stats.get("return_status", "")), cold_retry=True)
        if status is not Status.OPTIMAL:
            self._fn = None  # qpOASES cannot hot-start from a failed solve: set up again
        extras["library_time"] = library
        x = self._x.copy() if status.has_solution else None
        return RawSolution(x, status, iterations, setup, solve, extras=extras)
