"""Backend ``riccati``: a stage QP by Riccati recursions, the bounds by an interior-point method.

For a QP that carries :attr:`mpcbench.QP.stages` (the MPC's sparse formulation) whose Hessian is
block-diagonal by stage, the problem without its bounds is an LQ problem: one backward Riccati
recursion and one forward pass solve it exactly in ``O(N (n_x + n_u)^3)``. A convex QP's
minimiser without the inequality rows that satisfies them is the QP's minimiser, so that point
is returned whenever it keeps within every bound (to ``bound_tol``; ``extras["path"] =
"riccati"``). Otherwise the bounded QP is solved by a primal-dual interior-point method whose
Newton systems are LQ problems of the same structure (Mehrotra's predictor-corrector, one
factorisation and two passes per iteration; :mod:`mpcbench.backends.stage_ipm`,
``extras["path"] = "ipm"``): HPIPM's scheme, written here in numba because the HPIPM inside the
casadi wheel takes 0.57 ms per iteration at N_p = 100, this one 0.22 ms). With a warm start the
interior point also starts from the multipliers of the last QP it solved (kept between calls,
as OSQP keeps its dual iterate; forgotten by ``reset()`` and when the structure changes). A QP
without the stage structure, or one the interior-point method does not solve (iteration limit,
a stage that is not strictly convex, numerical trouble), goes to an exact solver (option
``fallback``, default ``hpipm``; ``extras["path"]`` its name). The framework checks the answer
against the QP's own violation whichever path ran; how often each runs is measured, not assumed
(``mpcbench bench-horizon``, the ``horizon`` study).

Stages are read from the QP's arrays at every call through index maps built once per structure
(:class:`mpcbench.backends.stage_layout.StageLayout`: the dynamics blocks from the stage's rows
of ``A``, whose ``x_{k+1}`` block must be ``-I``, the cost blocks from ``H``'s diagonal blocks,
one-variable rows as bounds on their variable, stages with fewer inputs padded); a QP that is
not such an LQ problem (a first stage with a state variable, a cost coupling stages, ...) goes
to the fallback, with the reason. The answer carries the QP's row multipliers: the costates on
the dynamics rows, the interior point's bound multipliers on the bound rows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.accuracy import field_tolerance
from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.options import check_ranges
from mpcbench.backends.stage_layout import StageLayout, gather_tagged, place_bounds


@dataclass(frozen=True)
class RiccatiOptions:
    """The fallback and the bound tolerance."""

    fallback: str = "hpipm"
    """The exact QP backend (a registered name, its default options) that solves a QP whose
    unconstrained optimum leaves a bound, or that has no LQ stage structure."""
    bound_tol: float = 1e-9
    """How far the unconstrained optimum may lie outside a bound and still be kept."""
    tol: float = 1e-8
    """The interior-point method's tolerance on every residual (dynamics, stationarity, bounds;
    relative to the largest term the residuals sum, at least 1: their round-off) and on the mean
    complementarity."""
    max_iter: int = 50
    """Interior-point iterations before the QP goes to the fallback."""

    def __post_init__(self) -> None:
        if not isinstance(self.fallback, str) or self.fallback == "riccati":
            raise ValueError(f"option 'fallback' must name another exact QP backend, got "
                             f"{self.fallback!r}")
        check_ranges(self, non_negative=("bound_tol",), positive=("tol",),
                     at_least_one=("max_iter",))


_PRIMED = False


def _prime() -> None:
    """Compile (or load from numba's cache) every kernel of the backend, once per process, when
    a backend is made: the warm-up of a study flies the smallest horizons, whose QPs may never
    need the interior point, and its first compilation (about a second with an empty cache)
    then fell inside a timed step of the run. A one-stage QP with bounds, the argument types of
    :meth:`RiccatiBackend._solve`."""
    global _PRIMED
    if _PRIMED:
        return
    from mpcbench.backends.riccati import lq_factor, lq_solve
    from mpcbench.backends.stage_ipm import solve_box_qp

    N, nz, nu = 1, 1, 1
    shape = (N + 1, nz + nu)
    H, J = np.eye(nz + nu)[None].copy(), np.ones((N, nz, nz + nu))
    g, b, HN, gN = np.ones((N, nz + nu)), np.zeros((N, nz)), np.eye(nz), np.zeros(nz)
    P, Y, Lc = np.empty((N + 1, nz, nz)), np.empty((N, nu, nz)), np.zeros((N, nu, nu))
    lq_factor(H, np.zeros((N, nz + nu)), J, HN, np.zeros(nz), P, Y, Lc)
    lq_solve(g, gN, b, np.zeros(nz), J, P, Y, Lc, np.zeros(shape), np.empty((N, nz)),
             np.empty(nz))
    lo, hi = np.full(shape, -0.1), np.full(shape, 0.1)
    solve_box_qp(H, g, J, b, HN, gN, lo, hi, np.ones(shape), np.ones(shape),
                 np.array([0, 2], dtype=np.int64), np.array([0, 1], dtype=np.int64),
                 np.zeros(shape), 1e-8, 20, 1.0, 1.0, np.zeros(shape), np.zeros(shape), False,
                 np.zeros((N, nz)))
    flat = np.zeros(4)
    place_bounds(np.zeros(2), np.zeros(2), np.arange(2), np.arange(2), flat, flat.copy(),
                 flat.copy(), flat.copy())
    gather_tagged(np.ones(2), np.arange(2), flat)
    _PRIMED = True


class RiccatiBackend(Backend):
    name = "riccati"
    kind = Kind.EXACT_QP
    warm_starts = True
    takes_stages = True
    warm_start_note = ("the interior point starts from it (slacks at least 0.1) and from the "
                       "last solve's multipliers (at least 1e-3): 5.4 iterations per step "
                       "against 8.2 from the point alone and 8.9 cold in the tuned-attitude "
                       "loop at N_c = N_p = 100; one on a bound skips the unconstrained "
                       "recursion")
    requires = ("numba",)
    extra = None
    Options = RiccatiOptions

    _layout: Any
    _duals: tuple[np.ndarray, np.ndarray] | None

    def __init__(self, **options) -> None:
        super().__init__(**options)
        from mpcbench.backends.registry import get_solver

        _prime()
        self._fallback = get_solver(self.options.fallback, accuracy=self.accuracy)
        if self._fallback.kind is not Kind.EXACT_QP:
            raise ValueError(f"option 'fallback' must name an exact QP backend, got "
                             f"'{self.options.fallback}' ({self._fallback.kind.value})")
        self.reset()

    @classmethod
    def accuracy_options(cls, profile: str) -> dict[str, Any] | None:
        """The interior point's tolerance (relative, scale-invariant: its docstring) at the
        profile's; the fallback is built for the same profile."""
        eps = field_tolerance(profile)
        if eps is None:
            return super().accuracy_options(profile)
        return {"tol": eps}

    def reset(self) -> None:
        self._layout = None
        self._key = None
        self._duals = None
        self._structure_error = ""
        self._fallback.reset()

    def _solve(self, qp, warm_start):
        from mpcbench.backends.riccati import lq_factor, lq_solve
        from mpcbench.backends.stage_ipm import solve_box_qp

        t0 = time.perf_counter()
        if qp.stages is not None and qp.structure_key != self._key:
            self._key, self._duals = qp.structure_key, None
            try:
                self._layout, self._structure_error = StageLayout(qp), ""
            except ValueError as exc:  # not an LQ stage structure: always the fallback
                self._layout, self._structure_error = None, str(exc)
        why = "the QP has no stages" if qp.stages is None else self._structure_error
        if qp.stages is not None and self._layout is not None:
            L = self._layout
            H, g, J, b, HN, gN, lbx, ubx = L.arrays(qp)
            N, nz, nu = L.N, L.nz, L.nu
            P, Y = np.empty((N + 1, nz, nz)), np.empty((N, nu, nz))
            Lc = np.zeros((N, nu, nu))
            Z, lam = np.zeros((N + 1, nz + nu)), np.empty((N, nz))
            t1 = time.perf_counter()
            o = self.options
            # Backend.solve passes a warm start only as a finite float64 array of shape (n,)
            warm = warm_start is not None
            # a warm start on a bound predicts a bounded optimum: straight to the interior point
            if warm:
                w = warm_start
                near = 1e-7 * (1.0 + np.abs(w))  # (no bound: an infinite distance)
                on_bound = bool(np.any(w - lbx <= near) or np.any(ubx - w <= near))
            else:
                on_bound = False
            if not on_bound:
                if lq_factor(H, np.zeros((N, nz + nu)), J, HN, np.zeros(nz), P, Y, Lc):
                    lq_solve(g, gN, b, np.zeros(nz), J, P, Y, Lc, Z, lam, np.empty(nz))
                    x = L.from_stages(Z)
                    tol = o.bound_tol
                    if np.all(x >= lbx - tol) and np.all(x <= ubx + tol):
                        self._duals = None  # no bound active: no multipliers to keep
                        return self._found(x, L.multipliers(qp, lam), "riccati", 1, t0, t1)
                else:  # a reduced Hessian is singular: the interior point starts from zero
                    Z[:] = 0.0
            s0 = l0 = 1.0  # slacks and multipliers start at least here
            if warm:
                Z, s0, l0 = L.to_stages(w), 0.1, 0.1
            # the last solve's multipliers, as OSQP keeps its duals (overwritten in place); not
            # shifted by a stage as the primal point is (the bounds active at the end of the
            # horizon stay there: 5.6 against 6.7 iterations on 983 recorded steps)
            kept = self._duals if warm else None
            dual = kept is not None
            if kept is not None:
                (ll, lu), l0 = kept, 1e-3
            else:
                ll, lu = np.zeros(Z.shape), np.zeros(Z.shape)
            lo, hi, ml, mu = L.box(lbx, ubx)
            status, iters = solve_box_qp(H, g, J, b, HN, gN, lo, hi, ml, mu, L.jptr, L.jcol, Z,
                                         o.tol, o.max_iter, s0, l0, ll, lu, dual, lam)
            self._duals = (ll, lu) if status == 0 else None
            if status == 0:
                return self._found(L.from_stages(Z), L.multipliers(qp, lam, lu - ll), "ipm",
                                   iters, t0, t1)
            why = IPM_STATUS[status]
        t1 = time.perf_counter()
        res = self._fallback.solve(qp, warm_start=warm_start)
        t2 = time.perf_counter()
        # the fallback's claim, not its certified status: certifying belongs outside the timing,
        # to whoever reads this backend's result
        return RawSolution(res.x, res.claimed_status, res.iterations, t1 - t0 + res.setup_time,
                           t2 - t1 - res.setup_time,
                           extras={**res.extras, "path": self.options.fallback,
                                   "fallback_reason": why}, y=res.y)

    @staticmethod
    def _found(x, y, path: str, iterations: int, t0: float, t1: float) -> RawSolution:
        return RawSolution(x, Status.OPTIMAL, iterations, t1 - t0, time.perf_counter() - t1,
                           extras={"raw_status": f"{path}: converged", "path": path}, y=y)


#: why the interior point handed a QP to the fallback (``extras["fallback_reason"]``), by status
IPM_STATUS = {1: "interior point: iteration limit",
               2: "a reduced Hessian is not positive definite",
               3: "interior point: numerical trouble"}
