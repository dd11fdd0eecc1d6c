"""Backend for `HiGHS <https://highs.dev>`__'s QP solver (native ``highspy.Highs``).

HiGHS solves LPs, MIPs and convex QPs ``min 1/2 x'Qx + c'x`` s.t.
``row_lower <= A x <= row_upper``, ``col_lower <= x <= col_upper``; its QP solver
(QUASS, "qpasm") is a primal active-set method on a null-space factorisation,
started from a feasible point found by an LP phase 1. Every mpcbench row becomes
a HiGHS row with its two sides (infinite sides and equality rows as they are);
the columns are free. Q is passed as its lower triangle, column-wise
(``HessianFormat.kTriangular``). HiGHS picks the QP solver for a model with a
Hessian whatever the option ``solver`` says.

**State and warm start.** The model is passed once (``passModel``); while
:attr:`QP.structure_key` stays the same, later calls change it in place:
``changeColsCost`` (g), ``changeRowsBounds`` (lb, ub) and ``passHessian`` (only when
H is another object than last time); a new A object means passing the model again.
**No warm start by default** (``warm_starts = False``): measured on 150 recorded seed
QPs (30 variables, 60 rows), the QP solver ignores a supplied solution and a basis
alone (60 iterations either way), and with its hot start switched on
(``qp_allow_hot_start``, option ``hot_start``) and the previous solution and basis
supplied it takes 1-4 iterations but returns ``Optimal`` at points that are not
optimal: relative cost gaps up to 3e-4 on 78 of 150 QPs, with HiGHS's own KKT
failure counts at zero (HiGHS 1.16.1). The option is kept for such measurements;
the conformance tests run the default.

HiGHS prints a banner and a log unless ``output_flag`` is off; it is off unless
``verbose``, and the construction of the solver object is silenced at the file
descriptor as well (older versions print from the constructor).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.silence import silenced_stdout


@dataclass(frozen=True)
class HiGHSOptions:
    """HiGHS settings (HiGHS's defaults)."""

    primal_feasibility_tolerance: float = 1e-7
    """Primal feasibility tolerance."""
    dual_feasibility_tolerance: float = 1e-7
    """Dual feasibility tolerance."""
    qp_iteration_limit: int = 2_147_483_647
    """Iteration budget of the active-set QP solver."""
    qp_regularization_value: float = 1e-7
    """Regularisation HiGHS adds to the Hessian in the active-set QP solver."""
    time_limit: float = 0.0
    """Seconds per solve; 0 means none."""
    hot_start: bool = False
    """Supply the previous solution (or the warm start) and basis with ``qp_allow_hot_start``
    on; measured to return non-optimal points as ``Optimal`` (module docstring)."""
    verbose: bool = False
    """Print HiGHS's banner and log."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     positive=("primal_feasibility_tolerance", "dual_feasibility_tolerance"),
                     non_negative=("qp_regularization_value", "time_limit"),
                     at_least_one=("qp_iteration_limit",))


def _lower_csc(qp) -> sp.csc_matrix:
    """The lower triangle of H, column-wise, canonical (sorted, no duplicates)."""
    L = sp.tril(qp.H_csc if qp.is_sparse else sp.csc_matrix(qp.H), format="csc")
    L.sum_duplicates()
    L.sort_indices()
    return L


class HiGHSBackend(Backend):
    name = "highs"
    kind = Kind.EXACT_QP
    warm_starts = False
    warm_start_note = "none: a given solution/basis is ignored; its hot start gave wrong optima"
    requires = ("highspy",)
    distribution = "highspy"
    extra = "qp"
    Options = HiGHSOptions

    _STATUS: ClassVar[dict[str, Status]] = {
        "kOptimal": Status.OPTIMAL, "kInfeasible": Status.INFEASIBLE,
        "kUnboundedOrInfeasible": Status.INFEASIBLE, "kUnbounded": Status.INFEASIBLE,
        "kIterationLimit": Status.ITERATION_LIMIT, "kTimeLimit": Status.TIME_LIMIT}

    _h: Any  # a highspy.Highs, or None
    _x: np.ndarray | None  # the last optimal point and its basis (hot_start only)
    _basis: Any

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """qpbenchmark's mapping: primal and dual feasibility tolerances at the profile's (HiGHS
        keeps primal feasibility rather than reaching it, so the first matters little)."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"primal_feasibility_tolerance": eps, "dual_feasibility_tolerance": eps}

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any]:
        return {"time_limit": float(seconds)}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.reset()

    def reset(self) -> None:
        self._h = None
        self._key = self._H = self._A = None
        self._x = self._basis = None

    def _new_solver(self):
        import highspy

        with silenced_stdout():
            h = highspy.Highs()
        o = self.options
        for key, value in (("output_flag", o.verbose),
                           ("primal_feasibility_tolerance", o.primal_feasibility_tolerance),
                           ("dual_feasibility_tolerance", o.dual_feasibility_tolerance),
                           ("qp_iteration_limit", o.qp_iteration_limit),
                           ("qp_regularization_value", o.qp_regularization_value),
                           ("time_limit", o.time_limit if o.time_limit > 0 else np.inf)):
            h.setOptionValue(key, value)
        if o.hot_start:
            h.setOptionValue("qp_allow_hot_start", True)
        return h

    def _hessian(self, qp):
        import highspy

        L = _lower_csc(qp)
        hs = highspy.HighsHessian()
        hs.dim_, hs.format_ = qp.n, highspy.HessianFormat.kTriangular
        hs.start_, hs.index_, hs.value_ = L.indptr, L.indices, L.data
        return hs

    def _model(self, qp):
        import highspy

        n, m = qp.n, qp.m
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n, m
        lp.col_cost_ = qp.g
        lp.col_lower_, lp.col_upper_ = np.full(n, -np.inf), np.full(n, np.inf)
        lp.row_lower_, lp.row_upper_ = qp.lb, qp.ub
        A = qp.A_csc.copy()
        A.sum_duplicates()
        A.sort_indices()
        a = lp.a_matrix_
        a.format_, a.num_col_, a.num_row_ = highspy.MatrixFormat.kColwise, n, m
        a.start_, a.index_, a.value_ = A.indptr, A.indices, A.data
        model = highspy.HighsModel()
        model.lp_, model.hessian_ = lp, self._hessian(qp)
        return model

    def _hot_start(self, qp, warm_start) -> None:
        import highspy

        x0 = warm_start if warm_start is not None else self._x
        if x0 is None or self._basis is None:
            return
        s = highspy.HighsSolution()
        s.col_value, s.value_valid = list(x0), True
        self._h.setSolution(s)
        self._h.setBasis(self._basis)

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        if self._h is None or qp.structure_key != self._key:
            self.reset()  # a failing setup must not leave half of the new state
            self._h = self._new_solver()
            self._h.passModel(self._model(qp))
            self._key = qp.structure_key
            self._cols = np.arange(qp.n, dtype=np.int32)
            self._rows = np.arange(qp.m, dtype=np.int32)
        elif qp.A is not self._A:  # no bulk update of A's values: pass the model again
            self._h.passModel(self._model(qp))
        else:
            self._h.changeColsCost(qp.n, self._cols, qp.g)
            if qp.m:
                self._h.changeRowsBounds(qp.m, self._rows, qp.lb, qp.ub)
            if qp.H is not self._H:
                self._h.passHessian(self._hessian(qp))
        self._H, self._A = qp.H, qp.A
        if self.options.hot_start:
            self._hot_start(qp, warm_start)
        t1 = time.perf_counter()
        self._h.run()
        t2 = time.perf_counter()
        h = self._h
        raw = h.getModelStatus().name
        status = self._STATUS.get(raw, Status.ERROR)
        info = h.getInfo()
        x = y = None
        if status.has_solution and info.primal_solution_status == 2:  # a feasible point
            sol = h.getSolution()
            x = np.array(sol.col_value)
            if info.dual_solution_status == 2 and qp.m:  # HiGHS: Q x + c - A'row_dual = 0
                y = -np.array(sol.row_dual)
        if status is Status.OPTIMAL:
            self._x, self._basis = x, h.getBasis()
        else:
            self._x = self._basis = None
        return RawSolution(x, status, max(0, int(info.qp_iteration_count)), t1 - t0, t2 - t1,
                           extras={"raw_status": raw}, y=y if qp.m else np.zeros(0))
