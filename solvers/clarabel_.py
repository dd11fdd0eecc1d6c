"""Backend for `Clarabel <https://clarabel.org>`__ (native ``clarabel.DefaultSolver``).

Clarabel is a primal-dual interior-point method for conic programs
``min 1/2 x'Px + q'x`` s.t. ``A x + s = b``, ``s`` in a product of cones, with a
quadratic objective handled directly (no epigraph reformulation). It assumes
``P`` positive semi-definite. A two-sided row ``lb <= a'x <= ub`` becomes up to
two nonnegative-cone rows (``a'x <= ub`` and ``-a'x <= -lb``; infinite sides are
dropped) and an equality row (``lb == ub``) one zero-cone row.

**State and warm start.** Clarabel does not warm-start: an interior-point method
restarts from its own central point, whatever the previous solution. It does
have a data-update API, used here: the solver is built on the first call, and
while the structure (:attr:`QP.structure_key` and which bounds are finite or
equal) stays the same, later calls overwrite ``P``, ``q``, ``A``, ``b`` in place
(``P``/``A`` only when ``H``/``A`` are other objects than last time), keeping
the symbolic factorisation. This needs presolve off, so it is. Dense QPs are
passed with their full dense pattern so that the pattern never changes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.core.conversions import DensePattern, canonical_csc, row_gather, row_kinds


@dataclass(frozen=True)
class ClarabelOptions:
    """Clarabel settings (Clarabel's defaults)."""

    tol_gap_abs: float = 1e-8
    """Absolute duality-gap tolerance."""
    tol_gap_rel: float = 1e-8
    """Relative duality-gap tolerance."""
    tol_feas: float = 1e-8
    """Primal and dual feasibility tolerance."""
    max_iter: int = 200
    """Interior-point iteration budget."""
    time_limit: float = 0.0
    """Seconds per solve; 0 means none."""
    equilibrate_enable: bool = True
    """Rescale the problem data before solving."""
    verbose: bool = False
    """Print Clarabel's log."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     positive=("tol_gap_abs", "tol_feas"),
                     non_negative=("tol_gap_rel",),
                     at_least_one=("max_iter",))
        check_ranges(self, non_negative=("time_limit",))


class ClarabelBackend(Backend):
    name = "clarabel"
    kind = Kind.EXACT_QP
    warm_starts = False
    requires = ("clarabel",)
    distribution = "clarabel"
    extra = None
    Options = ClarabelOptions

    _STATUS: ClassVar[dict[str, Status]] = {
        "Solved": Status.OPTIMAL, "AlmostSolved": Status.INACCURATE,
        "PrimalInfeasible": Status.INFEASIBLE, "DualInfeasible": Status.INFEASIBLE,
        "AlmostPrimalInfeasible": Status.INFEASIBLE, "AlmostDualInfeasible": Status.INFEASIBLE,
        "MaxIterations": Status.ITERATION_LIMIT, "MaxTime": Status.TIME_LIMIT}

    _solver: Any  # a clarabel.DefaultSolver, or None
    _key: tuple | None
    _pat: tuple[DensePattern, Callable[[Any], bool]] | None

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """qpbenchmark's mapping: feasibility and absolute gap tolerances at the profile's, the
        relative gap tolerance 0."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"tol_feas": eps, "tol_gap_abs": eps, "tol_gap_rel": 0.0}

    @classmethod
    def time_limit_options(cls, seconds: float) -> dict[str, Any]:
        return {"time_limit": float(seconds)}

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.reset()

    def reset(self) -> None:
        self._solver = None
        self._key = self._H = self._A = self._pat = None

    def _settings(self):
        import clarabel

        s, o = clarabel.DefaultSettings(), self.options
        s.tol_gap_abs, s.tol_gap_rel, s.tol_feas = o.tol_gap_abs, o.tol_gap_rel, o.tol_feas
        s.max_iter, s.equilibrate_enable, s.verbose = o.max_iter, o.equilibrate_enable, o.verbose
        if o.time_limit > 0:
            s.time_limit = o.time_limit
        s.presolve_enable = False  # both required for data updates
        s.input_sparse_dropzeros = False
        return s

    def _build(self, qp, eq, up, lo):
        """Conic P, A and cones; sets the functions giving P's and A's values for an update."""
        import clarabel

        rows = np.concatenate([np.flatnonzero(eq), np.flatnonzero(up), np.flatnonzero(lo)])
        sign = np.concatenate([np.ones(eq.sum() + up.sum()), -np.ones(lo.sum())])
        k, n = rows.size, qp.n
        self._pat = None
        if qp.is_sparse:
            amap, tag = row_gather(canonical_csc(qp.A_csc), rows)
            asign = sign[tag.indices]
            P = qp.H_upper_csc.copy()
            self._pdata = lambda q: q.H_upper_csc.data
            self._adata = lambda q: canonical_csc(q.A_csc).data[amap] * asign
            A = sp.csc_matrix((self._adata(qp), tag.indices, tag.indptr), shape=(k, n))
        else:  # nonzero patterns (DensePattern): stored zeros would slow the KKT factorisation
            pP = DensePattern(qp.H, upper=True)
            S = qp.A[rows] * sign[:, None]
            pS = DensePattern(S)
            self._pat = (pP, lambda q: pS.fits(q.A[rows] * sign[:, None]) if rows.size else True)
            self._pdata = lambda q: pP.values(q.H)
            self._adata = lambda q: pS.values(q.A[rows] * sign[:, None])
            P, A = pP.csc(qp.H), pS.csc(S)
        self._rows, self._sign, self._neq = rows, sign, int(eq.sum())
        cones = [clarabel.ZeroConeT(self._neq)] if self._neq else []
        if k > self._neq:
            cones.append(clarabel.NonnegativeConeT(k - self._neq))
        return P, A, cones

    def _fits(self, qp) -> bool:
        """Whether a dense QP's new matrices keep the nonzero pattern of the setup."""
        if self._pat is None:
            return True
        pP, fitsA = self._pat
        return (qp.H is self._H or pP.fits(qp.H)) and (qp.A is self._A or fitsA(qp))

    def _b(self, qp):
        r, neq = self._rows, self._neq
        b = np.where(self._sign > 0, qp.ub[r], -qp.lb[r])
        b[:neq] = qp.lb[r[:neq]]
        return b

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        eq, up, lo = row_kinds(qp.lb, qp.ub)
        key = (qp.structure_key, eq.tobytes(), up.tobytes(), lo.tobytes())
        if self._solver is None or key != self._key or not self._fits(qp):
            import clarabel

            self.reset()  # a failing setup must not leave half of the new state
            P, A, cones = self._build(qp, eq, up, lo)
            self._solver = clarabel.DefaultSolver(P, qp.g, A, self._b(qp), cones, self._settings())
            self._key = key
        else:
            kw = {}
            if qp.H is not self._H:
                kw["P"] = self._pdata(qp)
            if qp.A is not self._A:
                kw["A"] = self._adata(qp)
            self._solver.update(q=qp.g, b=self._b(qp), **kw)
        self._H, self._A = qp.H, qp.A
        t1 = time.perf_counter()
        res = self._solver.solve()
        t2 = time.perf_counter()
        raw = str(res.status)
        status = self._STATUS.get(raw, Status.ERROR)
        x = y = None
        if status.has_solution:  # res.x and res.z are lists
            x = np.array(res.x)
            # the cone rows' multipliers z (P x + q + A'z = 0, z >= 0 on the nonnegative cone)
            # back on mpcbench's rows, with the sign each row was passed with
            y = np.zeros(qp.m)
            np.add.at(y, self._rows, self._sign * np.array(res.z))
        return RawSolution(x, status, int(res.iterations), t1 - t0, t2 - t1,
                           extras={"raw_status": raw}, y=y)
