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

from mpcbench.backends.accuracy import PROFILES
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.silence import silenced_stdout
from mpcbench.core.conversions import BoundRows, canonical_csc, csc_positions, row_gather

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


def _symmetric_gather(U: sp.csc_matrix):
    """The full symmetric pattern of a canonical upper-triangular CSC ``U`` and, for each of its
    entries, the position in ``U.data`` that holds its value."""
    tag = csc_positions(U)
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
    _brows: BoundRows | None  # the bound rows of the current A (None: not computed yet)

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

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """Nothing to set at any profile: qpOASES is an exact active-set method whose one
        accuracy knob, the relative termination tolerance of its homotopy (about 1.1e-9), does
        not make it more accurate when lowered (1e-12: the same certificates, within 1e-15, on
        the 62 exported seed QPs and 30 random ones) and makes it stop short when raised (1e-3:
        one of those 30 random QPs then fails even the low profile's 1e-3, a dual residual of
        4e-4 relative)."""
        return {} if profile in PROFILES else None

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any]:
        return {"cpu_time_limit": float(seconds)}

    def reset(self) -> None:
        self._fn = self._buf = self._trigger = None
        self._key = self._H = self._A = self._bmask = self._brows = None
        self._t_solver = 0.0

    # ----------------------------------------------------------------- rows
    def _bound_mask(self, qp) -> tuple[np.ndarray, BoundRows | None]:
        """Rows with one entry (:class:`~mpcbench.core.conversions.BoundRows`: one nonzero of a
        dense A, one stored entry of a sparse one; all False with ``bound_rows`` off) and
        those rows."""
        if not self.options.bound_rows or qp.m == 0:
            return np.zeros(qp.m, dtype=bool), None
        brows = BoundRows(qp.A_csc if qp.is_sparse else qp.A)
        mask = np.zeros(qp.m, dtype=bool)
        mask[brows.rows] = True
        return mask, brows

    def _layout(self, qp, bmask):
        """Fix the rows' layout for this structure: bound rows (column, coefficient source)
        and general rows; the sparsities of H and of the general rows of A."""
        import casadi as ca

        n = qp.n
        self._bound = np.flatnonzero(bmask)
        self._grows = np.flatnonzero(~bmask)
        self._all_general = self._grows.size == qp.m
        ng = self._grows.size
        if qp.is_sparse:
            U = canonical_csc(qp.H_upper_csc)
            self._hmap, full = _symmetric_gather(U)
            self._amap, sub = row_gather(canonical_csc(qp.A_csc), self._grows)
            sph = ca.Sparsity(n, n, full.indptr.tolist(), full.indices.tolist())
            spa = ca.Sparsity(ng, n, sub.indptr.tolist(), sub.indices.tolist())
        else:
            sph, spa = ca.Sparsity.dense(n, n), ca.Sparsity.dense(ng, n)
        return sph, spa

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

    def _vectors(self, qp) -> None:
        n = qp.n
        if self._all_general:
            self._lba, self._uba = np.ascontiguousarray(qp.lb), np.ascontiguousarray(qp.ub)
        else:
            self._lba = np.ascontiguousarray(qp.lb[self._grows])
            self._uba = np.ascontiguousarray(qp.ub[self._grows])
        if self._bound.size and self._brows is not None:
            self._lbx, self._ubx = self._brows.bounds(qp.lb, qp.ub, n)
        else:
            self._lbx, self._ubx = np.full(n, -np.inf), np.full(n, np.inf)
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
        self._lam_a = np.zeros(spa.size1())
        self._lam_x = np.zeros(n)
        for i, arr in ((0, self._x), (2, self._lam_a), (3, self._lam_x)):
            self._buf.set_res(i, arr.data)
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
        if qp.A is not self._A or self._bmask is None:
            bmask, brows = self._bound_mask(qp)
        else:
            bmask, brows = self._bmask, self._brows
        hot = not (self._fn is None or qp.structure_key != self._key
                   or not np.array_equal(bmask, self._bmask))
        if not hot:
            self.reset()  # a failing setup must not leave half of the new state
            sph, spa = self._layout(qp, bmask)
            self._a = None
            self._build(sph, spa, qp.n)
            self._key, self._bmask = qp.structure_key, bmask
        self._brows = brows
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
        x = y = None
        if status.has_solution:
            x = self._x.copy()
            # CasADi's multipliers: grad + A'lam_a + lam_x = 0, positive at an upper side
            y = np.zeros(qp.m)
            y[self._grows] = self._lam_a
            if self._bound.size and self._brows is not None:
                y[self._bound] = self._brows.row_multipliers(self._lam_x, qp.lb, qp.ub)
        return RawSolution(x, status, iterations, setup, solve, extras=extras, y=y)
