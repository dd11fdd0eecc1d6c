"""Backend for `PIQP <https://predict-epfl.github.io/piqp/>`__ (native ``piqp`` solver objects).

PIQP is a proximal interior-point method for convex QPs
``min 1/2 x'Px + c'x`` s.t. ``A x = b``, ``h_l <= G x <= h_u``, ``x_l <= x <= x_u``.
It assumes ``P`` positive semi-definite; the proximal terms make it robust to
degenerate and rank-deficient constraints. mpcbench's equality rows
(``lb == ub``) go into ``A x = b``, free rows (both bounds infinite) are dropped,
all other rows go into ``G`` with their two bounds (infinite sides allowed).
Dense QPs use ``DenseSolver``, sparse ones ``SparseSolver``.

**State and warm start.** PIQP does not warm-start (an interior-point method
restarts from its own initial point). The solver is set up on the first call;
while the structure (:attr:`QP.structure_key` and which rows are equality or
free) stays the same, later calls use the native ``update(...)`` (``P``/``A``/``G``
only when ``H``/``A`` are other objects than last time), which reuses the
symbolic factorisation.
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
from mpcbench.core.conversions import canonical_csc, row_gather, row_kinds


@dataclass(frozen=True)
class PIQPOptions:
    """PIQP settings (PIQP's defaults)."""

    eps_abs: float = 1e-8
    """Absolute tolerance on residuals and duality gap."""
    eps_rel: float = 1e-9
    """Relative tolerance on residuals and duality gap."""
    check_duality_gap: bool = True
    """Also require the duality gap within ``eps_duality_gap_abs/rel`` to stop."""
    eps_duality_gap_abs: float = 1e-8
    """Absolute duality-gap tolerance."""
    eps_duality_gap_rel: float = 1e-9
    """Relative duality-gap tolerance."""
    max_iter: int = 250
    """Interior-point iteration budget."""
    verbose: bool = False
    """Print PIQP's log."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     non_negative=("eps_abs", "eps_rel", "eps_duality_gap_abs",
                                   "eps_duality_gap_rel"),
                     at_least_one=("max_iter",))


class PIQPBackend(Backend):
    name = "piqp"
    kind = Kind.EXACT_QP
    warm_starts = False
    requires = ("piqp",)
    distribution = "piqp"
    extra = "qp"
    Options = PIQPOptions

    _STATUS: ClassVar[dict[str, Status]] = {
        "PIQP_SOLVED": Status.OPTIMAL, "PIQP_MAX_ITER_REACHED": Status.ITERATION_LIMIT,
        "PIQP_PRIMAL_INFEASIBLE": Status.INFEASIBLE, "PIQP_DUAL_INFEASIBLE": Status.INFEASIBLE}

    _solver: Any  # a piqp solver, or None
    _key: tuple | None

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """qpbenchmark's mapping: absolute residual and duality-gap tolerances at the profile's,
        the relative ones 0, the gap checked."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"eps_abs": eps, "eps_rel": 0.0, "check_duality_gap": True,
                "eps_duality_gap_abs": eps, "eps_duality_gap_rel": 0.0}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.reset()

    def reset(self) -> None:
        self._solver = None
        self._key = self._H = self._A = None

    @staticmethod
    def _row_selector(qp, rows):
        """A function giving rows ``rows`` (None: all) of a QP's A in PIQP's layout."""
        if rows is None:
            if qp.is_sparse:
                return lambda q: canonical_csc(q.A_csc)
            return lambda q: np.asfortranarray(q.A)
        if rows.size == 0:
            return lambda q: None
        if not qp.is_sparse:
            return lambda q: np.asfortranarray(q.A[rows])
        amap, tag = row_gather(canonical_csc(qp.A_csc), rows)
        ind, ptr, shape = tag.indices, tag.indptr, tag.shape
        return lambda q: sp.csc_matrix((canonical_csc(q.A_csc).data[amap], ind, ptr), shape=shape)

    @staticmethod
    def _P(qp):
        if qp.is_sparse:
            return qp.H_upper_csc
        return qp.H.T if qp.H.flags.c_contiguous else np.asfortranarray(qp.H)  # H is symmetric

    def _vectors(self, qp):
        """``b``, ``h_l``, ``h_u`` (None where there are no such rows)."""
        b = qp.lb[self._eq] if self._eq.size else None
        if self._in is None:
            return b, qp.lb, qp.ub
        if self._in.size == 0:
            return b, None, None
        return b, qp.lb[self._in], qp.ub[self._in]

    def _setup(self, qp, eq, ineq):
        import piqp

        solver = piqp.SparseSolver() if qp.is_sparse else piqp.DenseSolver()
        s, o = solver.settings, self.options
        s.eps_abs, s.eps_rel, s.max_iter, s.verbose = o.eps_abs, o.eps_rel, o.max_iter, o.verbose
        s.check_duality_gap = o.check_duality_gap
        s.eps_duality_gap_abs, s.eps_duality_gap_rel = o.eps_duality_gap_abs, o.eps_duality_gap_rel
        self._eq = np.flatnonzero(eq)
        self._in = None if ineq.size and ineq.all() else np.flatnonzero(ineq)
        self._rowsA = self._row_selector(qp, self._eq)
        self._rowsG = self._row_selector(qp, self._in)
        b, hl, hu = self._vectors(qp)
        solver.setup(self._P(qp), qp.g, self._rowsA(qp), b, self._rowsG(qp), hl, hu)
        return solver

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        eq, up, lo = row_kinds(qp.lb, qp.ub)
        ineq = up | lo
        key = (qp.structure_key, eq.tobytes(), ineq.tobytes())
        if self._solver is None or key != self._key:
            self.reset()  # a failing setup must not leave half of the new state
            self._solver = self._setup(qp, eq, ineq)
            self._key = key
        else:
            new_A = qp.A is not self._A
            b, hl, hu = self._vectors(qp)
            self._solver.update(P=self._P(qp) if qp.H is not self._H else None, c=qp.g,
                                A=self._rowsA(qp) if new_A else None, b=b,
                                G=self._rowsG(qp) if new_A else None, h_l=hl, h_u=hu)
        self._H, self._A = qp.H, qp.A
        t1 = time.perf_counter()
        st = self._solver.solve()
        t2 = time.perf_counter()
        res = self._solver.result
        status = self._STATUS.get(st.name, Status.ERROR)
        x = y = None
        if status.has_solution:  # res.x, res.y, ... are views of the solver's memory
            x = res.x.copy()
            # P x + c + A'y + G'(z_u - z_l) = 0 (z_l, z_u >= 0): mpcbench's y on every row
            y = np.zeros(qp.m)
            if self._eq.size:
                y[self._eq] = res.y
            if self._in is None:
                y[:] = res.z_u - res.z_l
            elif self._in.size:
                y[self._in] = res.z_u - res.z_l
        return RawSolution(x, status, int(res.info.iter), t1 - t0, t2 - t1,
                           extras={"raw_status": st.name}, y=y)
