"""Backend for `QPALM <https://github.com/kul-optec/QPALM>`__ (native ``qpalm.Solver``).

QPALM is a proximal augmented-Lagrangian method for convex (and nonconvex) QPs
``min 1/2 x'Qx + q'x`` s.t. ``bmin <= A x <= bmax``: mpcbench's own form, so every
row is passed as it is (equality rows as ``bmin == bmax``, infinite sides as they
are: QPALM treats bounds beyond 1e20 as absent). Its inner problems are solved by
semismooth Newton steps on a sparse LDL' factorisation (LADEL) that is updated by
low-rank modifications when the active set changes, either of the KKT matrix or
of the Schur complement ``Q + A' S A`` (option ``factorization``).

**State and warm start.** The solver is set up on the first call (the symbolic and
numeric factorisation). While :attr:`QP.structure_key` stays the same (dense QPs:
also the nonzero pattern of H and A, :class:`~mpcbench.core.conversions.DensePattern`),
later calls use the native ``update_q``, ``update_bounds`` and ``update_Q_A``
(the last only when H or A are other objects than last time), which keeps the
symbolic factorisation. A warm start ``x`` is passed with the multipliers ``y`` of
the previous usable solution of the same structure (``warm_start(x, y)``); without
one, the previous primal-dual solution is used, as OSQP does. QPALM starts from
zero otherwise (it does not warm-start by itself). Measured on the recorded seed
QPs (``mpcbench bench-qp --preset seed``), the shifted warm start cuts the median
from 19 to 14 outer iterations.

The solve runs synchronously (``solve(asynchronous=False)``): the default starts a
thread per solve to catch Ctrl-C, about 130 us per call on the seed QP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.core.conversions import DensePattern, canonical_csc

_FACTORIZATION = {"kkt": 0, "schur": 1, "auto": 2}


@dataclass(frozen=True)
class QPALMOptions:
    """QPALM settings (QPALM's defaults except the tolerances, tightened for 1e-6 agreement)."""

    eps_abs: float = 1e-9
    """Absolute tolerance on the primal and dual residuals."""
    eps_rel: float = 1e-9
    """Relative tolerance on the primal and dual residuals."""
    eps_prim_inf: float = 1e-5
    """Tolerance of the primal infeasibility certificate."""
    eps_dual_inf: float = 1e-5
    """Tolerance of the dual infeasibility certificate."""
    max_iter: int = 10_000
    """Budget of (inner) iterations."""
    inner_max_iter: int = 100
    """Budget of inner iterations per outer iteration."""
    factorization: str = "auto"
    """``"kkt"``, ``"schur"`` or ``"auto"`` (QPALM chooses; on the 30-variable seed QP it picks
    KKT, and Schur is about 25 % faster there)."""
    time_limit: float = 0.0
    """Seconds per solve; 0 means none."""
    verbose: bool = False
    """Print QPALM's log."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     positive=("eps_prim_inf", "eps_dual_inf"),
                     non_negative=("eps_abs", "eps_rel", "time_limit"),
                     at_least_one=("max_iter", "inner_max_iter"))
        if self.factorization not in _FACTORIZATION:
            raise ValueError(f"option 'factorization' must be one of {', '.join(_FACTORIZATION)}, "
                             f"got {self.factorization!r}")


class QPALMBackend(Backend):
    name = "qpalm"
    kind = Kind.EXACT_QP
    warm_starts = True
    warm_start_note = "warm start x + previous y: 19 -> 14 median iterations (seed QPs)"
    requires = ("qpalm",)
    distribution = "qpalm"
    extra = "qp"
    Options = QPALMOptions

    # qpalm.Info status values
    _STATUS: ClassVar[dict[int, Status]] = {
        1: Status.OPTIMAL, -2: Status.ITERATION_LIMIT, -3: Status.INFEASIBLE,
        -4: Status.INFEASIBLE, -5: Status.TIME_LIMIT}

    _solver: Any  # a qpalm.Solver, or None
    _pat: tuple[DensePattern, DensePattern] | None
    _x: np.ndarray | None  # the last solved primal-dual pair (the default warm start)
    _y: np.ndarray | None

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """qpbenchmark's mapping: the absolute tolerance at the profile's, the relative one 0."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"eps_abs": eps, "eps_rel": 0.0}

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any]:
        return {"time_limit": float(seconds)}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.reset()

    def reset(self) -> None:
        self._solver = None
        self._key = self._H = self._A = self._pat = None
        self._x = self._y = None

    def _settings(self):
        import qpalm

        s, o = qpalm.Settings(), self.options
        s.eps_abs, s.eps_rel = o.eps_abs, o.eps_rel
        s.eps_prim_inf, s.eps_dual_inf = o.eps_prim_inf, o.eps_dual_inf
        s.max_iter, s.inner_max_iter = o.max_iter, o.inner_max_iter
        s.factorization_method = _FACTORIZATION[o.factorization]
        s.time_limit = o.time_limit if o.time_limit > 0 else 1e20
        s.verbose = int(o.verbose)
        return s

    def _matrices(self, qp):
        """Q (upper triangle) and A as CSC, and functions giving their values for an update."""
        if qp.is_sparse:
            self._pat = None
            Q, A = canonical_csc(qp.H_upper_csc), canonical_csc(qp.A_csc)
            return (Q, A, lambda q: canonical_csc(q.H_upper_csc).data,
                    lambda q: canonical_csc(q.A_csc).data)
        pQ, pA = DensePattern(qp.H, upper=True), DensePattern(qp.A)
        self._pat = (pQ, pA)
        return pQ.csc(qp.H), pA.csc(qp.A), (lambda q: pQ.values(q.H)), (lambda q: pA.values(q.A))

    def _fits(self, qp) -> bool:
        if self._pat is None:
            return True
        pQ, pA = self._pat
        return (qp.H is self._H or pQ.fits(qp.H)) and (qp.A is self._A or pA.fits(qp.A))

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        if self._solver is None or qp.structure_key != self._key or not self._fits(qp):
            import qpalm

            self.reset()  # a failing setup must not leave half of the new state
            Q, A, self._qx, self._ax = self._matrices(qp)
            data = qpalm.Data(qp.n, qp.m)
            data.Q, data.A, data.q, data.bmin, data.bmax = Q, A, qp.g, qp.lb, qp.ub
            self._solver = qpalm.Solver(data, self._settings())
            self._key = qp.structure_key
        else:
            if qp.H is not self._H or qp.A is not self._A:
                self._solver.update_Q_A(self._qx(qp), self._ax(qp))
            self._solver.update_q(qp.g)
            self._solver.update_bounds(qp.lb, qp.ub)
        self._H, self._A = qp.H, qp.A
        x0 = warm_start if warm_start is not None else self._x
        if x0 is not None:
            self._solver.warm_start(x0, self._y)
        t1 = time.perf_counter()
        self._solver.solve(asynchronous=False)
        t2 = time.perf_counter()
        info = self._solver.info
        status = self._STATUS.get(int(info.status_val), Status.ERROR)
        x = y = None
        if status.has_solution:  # solution.x is a view of the solver's memory
            x, y = np.array(self._solver.solution.x), np.array(self._solver.solution.y)
        # the next solve starts from this one only if it was solved
        self._x, self._y = (x, y) if status is Status.OPTIMAL else (None, None)
        extras = {"raw_status": str(info.status), "outer_iterations": int(info.iter_out),
                  "library_time": float(info.solve_time)}
        # QPALM's y is mpcbench's convention (Q x + q + A'y = 0, y > 0 at bmax)
        return RawSolution(x, status, int(info.iter), t1 - t0, t2 - t1, extras=extras, y=y)
