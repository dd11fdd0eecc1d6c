"""Backend for `ProxQP <https://github.com/Simple-Robotics/proxsuite>`__ (native ``proxqp`` models).

ProxQP is a primal-dual proximal augmented-Lagrangian method for convex QPs
``min 1/2 x'Hx + g'x`` s.t. ``A x = b``, ``l <= C x <= u``. It assumes ``H``
positive semi-definite. All of mpcbench's rows go into ``C`` with their two
bounds (ProxQP accepts infinite bounds as given, and an equality row as
``l == u``), so no row is ever copied or reordered. Dense QPs use
``proxqp.dense.QP``, sparse ones ``proxqp.sparse.QP``.

**State and warm start.** The model is initialised on the first call; while
:attr:`QP.structure_key` stays the same, later calls use the native
``update(...)`` (``H``/``C`` only when they are other objects than last time) and
start from the previous primal-dual result with reset proximal parameters
(``InitialGuess.COLD_START_WITH_PREVIOUS_RESULT``, option ``previous_result``).
ProxQP's ``WARM_START_WITH_PREVIOUS_RESULT``, which also keeps the proximal
parameters, is available but not the default: measured on random feasible QPs
(n = 30, m = 60) it claimed primal infeasibility on 5 of 15 and ran into the
iteration limit on others. Whatever the mode, a claim of infeasibility after a
warm start is checked by one cold solve, and the duality gap is part of the
stopping test (see ``check_duality_gap``).
``solve(qp, warm_start=x)`` starts from ``x`` (``InitialGuess.WARM_START``; no
multipliers are passed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.core.conversions import canonical_csc

#: ProxQP's ``InitialGuess`` names (lower case), the values of option ``previous_result``
_GUESSES = ("cold_start_with_previous_result", "warm_start_with_previous_result",
            "equality_constrained_initial_guess", "no_initial_guess")


@dataclass(frozen=True)
class ProxQPOptions:
    """ProxQP settings (tighter than ProxQP's defaults: 1e-6 agreement with an exact solver)."""

    eps_abs: float = 1e-9
    """Absolute tolerance on the primal and dual residuals (ProxQP's default is 1e-5)."""
    eps_rel: float = 0.0
    """Relative tolerance on the residuals."""
    max_iter: int = 10_000
    """Outer iteration budget."""
    check_duality_gap: bool = True
    """Also require a small duality gap to stop (ProxQP's default is off). Without it a
    start from the previous result can stop at once on stale multipliers: measured
    here, after an update that freed all rows, 0 iterations and the old point."""
    eps_duality_gap_abs: float = 1e-9
    """Absolute duality-gap tolerance (with ``check_duality_gap``)."""
    eps_duality_gap_rel: float = 0.0
    """Relative duality-gap tolerance (with ``check_duality_gap``)."""
    update_preconditioner: bool = False
    """Recompute the equilibration when ``H`` or ``C`` change (else keep the first one)."""
    previous_result: str = "cold_start_with_previous_result"
    """Initial guess after an update: ``"cold_start_with_previous_result"``,
    ``"warm_start_with_previous_result"``, ``"equality_constrained_initial_guess"`` or
    ``"no_initial_guess"`` (ProxQP's ``InitialGuess`` names, lower case)."""
    verbose: bool = False
    """Print ProxQP's log."""

    def __post_init__(self) -> None:
        check_ranges(self,
                     non_negative=("eps_abs", "eps_rel", "eps_duality_gap_abs",
                                   "eps_duality_gap_rel"),
                     at_least_one=("max_iter",))
        if self.previous_result not in _GUESSES:
            raise ValueError(f"option 'previous_result' must be one of {', '.join(_GUESSES)}, got "
                             f"{self.previous_result!r}")


class ProxQPBackend(Backend):
    name = "proxqp"
    kind = Kind.EXACT_QP
    warm_starts = True
    requires = ("proxsuite",)
    distribution = "proxsuite"
    extra = None
    Options = ProxQPOptions

    _STATUS: ClassVar[dict[str, Status]] = {
        "PROXQP_SOLVED": Status.OPTIMAL, "PROXQP_MAX_ITER_REACHED": Status.ITERATION_LIMIT,
        "PROXQP_PRIMAL_INFEASIBLE": Status.INFEASIBLE, "PROXQP_DUAL_INFEASIBLE": Status.INFEASIBLE,
        "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": Status.INFEASIBLE}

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
        self._model = None
        self._key = self._H = self._A = None

    def _init(self, qp):
        from proxsuite import proxqp

        self._guess = proxqp.InitialGuess
        if qp.is_sparse:
            model = proxqp.sparse.QP(qp.n, 0, qp.m)
            H, A = canonical_csc(qp.H_csc), canonical_csc(qp.A_csc)
        else:
            model = proxqp.dense.QP(qp.n, 0, qp.m)
            H, A = qp.H, qp.A
        s, o = model.settings, self.options
        s.eps_abs, s.eps_rel, s.max_iter = o.eps_abs, o.eps_rel, o.max_iter
        s.check_duality_gap, s.verbose = o.check_duality_gap, o.verbose
        s.eps_duality_gap_abs, s.eps_duality_gap_rel = o.eps_duality_gap_abs, o.eps_duality_gap_rel
        model.init(H, qp.g, None, None, A, qp.lb, qp.ub)
        self._sparse = qp.is_sparse
        return model

    def _solve(self, qp, warm_start):
        t0 = time.perf_counter()
        if self._model is None or qp.structure_key != self._key:
            self.reset()  # a failing setup must not leave half of the new state
            self._model = model = self._init(qp)
            self._key = qp.structure_key
            guess = self._guess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        else:
            model = self._model
            kw = {}
            if qp.H is not self._H:
                kw["H"] = canonical_csc(qp.H_csc) if self._sparse else qp.H
            if qp.A is not self._A:
                kw["C"] = canonical_csc(qp.A_csc) if self._sparse else qp.A
            if kw and self.options.update_preconditioner:
                kw["update_preconditioner"] = True
            model.update(g=qp.g, l=qp.lb, u=qp.ub, **kw)
            guess = getattr(self._guess, self.options.previous_result.upper())
        self._H, self._A = qp.H, qp.A
        if warm_start is not None:
            guess = self._guess.WARM_START
        model.settings.initial_guess = guess
        t1 = time.perf_counter()
        if warm_start is not None:
            model.solve(warm_start, None, None)
        else:
            model.solve()
        raw = model.results.info.status.name
        cold = self._guess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        if raw == "PROXQP_PRIMAL_INFEASIBLE" and guess != cold:
            model.settings.initial_guess = cold
            model.solve()  # a warm start can fake an infeasibility certificate: check cold
            raw = model.results.info.status.name
        t2 = time.perf_counter()
        res = model.results
        status = self._STATUS.get(raw, Status.ERROR)
        x = y = None
        if status.has_solution:  # res.x and res.z are views of the solver's memory
            # every row is a row of C: its z is mpcbench's y (H x + g + C'z = 0, z > 0 at u)
            x, y = res.x.copy(), res.z.copy()
        return RawSolution(x, status, int(res.info.iter), t1 - t0, t2 - t1,
                           extras={"raw_status": raw}, y=y)
