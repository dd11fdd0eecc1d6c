"""Shared machinery of the population-based (metaheuristic) backends: a base class for plugins.

The built-in ``ssa``, ``ga`` and ``pso`` backends, and the ``mealpy:<algorithm>`` adapter,
all search the QP variable ``x`` (in MPC: the increment sequence Delta U) and rank
candidates by the same *penalised fitness*; this module turns a :class:`~mpcbench.QP`
into that search problem. A metaheuristic plugin derives from :class:`PopulationBackend`
and implements ``_run`` on a :class:`SearchProblem` (see ``docs/backends.md``); it then
treats constraints, seeds and warm starts exactly as the built-in ones do.

Box bounds
    Every row of ``A`` with exactly one nonzero entry ``a`` (in column ``j``) is a bound
    on ``x_j``: ``lb/a <= x_j <= ub/a`` (swapped when ``a < 0``). All such rows are
    intersected into per-variable bounds ``[lo, hi]``. Every candidate the algorithms
    produce is clipped to this box, so box rows are satisfied by construction. A box
    emptied by contradictory rows (``lo_j > hi_j``) is collapsed to its midpoint; the
    violation that remains is reported, not hidden.
Search box
    A variable without a finite bound on one side gets, on that side, the bound
    ``c_j -/+ search_radius``, where ``c`` is the origin, or the warm start when
    ``use_warm_start`` is on and one is given (``c`` is first clipped to the finite
    bounds). The initial population is drawn uniformly in this search box, and all
    candidates are clipped to it.
General rows
    Every other row (two or more nonzeros, or none) is handled by a penalty::

        fitness(x) = 1/2 x'Hx + g'x + mu * sum_i p(v_i),
        v_i = max(0, lb_i - a_i x, a_i x - ub_i),
        p(v) = v**2  (penalty="quadratic")   or   p(v) = v  (penalty="l1", exact penalty),
        mu = penalty_weight * max_ij |H_ij|   (penalty_weight alone if H = 0),

    so that ``penalty_weight`` is relative to the curvature of the objective and the
    penalty is invariant to a rescaling of the cost. With the quadratic penalty the
    penalised minimiser violates active rows by about ``lambda_i / (2 mu)``; the L1
    penalty is exact once ``mu`` exceeds the largest multiplier. The fitness omits the
    constant ``qp.offset`` (it changes no ranking); ``extras["fitness"]`` adds it back.
    mpcbench's wrapper reports ``qp.cost`` and ``qp.violation`` of the returned point.

Randomness
    Each backend instance creates one ``numpy.random.Generator`` from its ``seed`` option
    (``np.random.default_rng(seed)``) and passes it into the compiled kernels, which draw
    every random number from it. The generator advances across calls, so a closed-loop
    run (a sequence of solves) is reproducible from the seed; :meth:`reset` re-creates it,
    after which the same sequence of QPs gives the same results again.

Warm start
    With ``use_warm_start=True``, ``solve(qp, warm_start=x0)`` puts ``clip(x0)`` into the
    initial population in place of the first random individual (and centres the search
    box of unbounded variables on it). With ``use_warm_start=False`` (the default, as in
    the seed paper, which re-initialises the swarm at every MPC step) it is ignored.

Speed
    The whole optimisation loop of each algorithm is one ``numba.njit(cache=True)``
    kernel; the population's fitness is one batched product (``X @ H``, ``X @ A_g'``)
    per generation, never a Python loop over individuals. Caveat of numba's on-disk
    cache: a kernel in a backend module (``solvers/ssa.py``, ...) that calls a jitted helper of
    this module is not recompiled when only this module changes; after editing a helper here,
    delete the backend modules' ``__pycache__/*.nbi`` and ``*.nbc``.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numba
import numpy as np

from mpcbench.backends.base import Backend, Kind, RawSolution, Status
from mpcbench.backends.kernels import (  # re-exported: plugins' kernels import them from here
    DEADLINE_RESERVE,
    argmax,
    argmin,
    clock,
    copy_row,
    past_deadline,
    randint,
    sample_without_replacement,
    start_clock,
)
from mpcbench.core.conversions import BoundRows
from mpcbench.core.qp import QP

__all__ = ["DEADLINE_RESERVE", "DEFAULT_EVALUATIONS", "PopulationBackend", "PopulationOptions",
           "SearchProblem", "argmax", "argmin", "clip_row", "clock", "copy_row", "evaluate",
           "init_population",
           "past_deadline", "penalised_fitness", "prepare", "randint",
           "sample_without_replacement", "start_clock"]

PENALTIES = ("quadratic", "l1")


#: the default budget of every population-based backend, in objective evaluations: the seed's
#: SSA (20 sparrows, 50 iterations, 2 scouts per iteration) makes 20 + 50 * (20 + 2) = 1120, and
#: a generational algorithm with 20 individuals reaches exactly 1120 in 55 generations, so every
#: built-in metaheuristic gets the same number of evaluations by default
DEFAULT_EVALUATIONS = 1120


@dataclass(frozen=True)
class PopulationOptions:
    """Options shared by every population-based backend.

    The budget is a number of objective (penalised-fitness) evaluations, ``evaluations``
    (default :data:`DEFAULT_EVALUATIONS`); the number of iterations is the largest whose
    evaluations fit into it (:meth:`evaluations_for`). Giving ``iterations`` instead fixes the
    iterations (the budget is then what they cost); giving both requires them to agree.
    After construction both fields hold the resolved values.
    """

    seed: int = 0
    """Seed of the backend's ``numpy.random.Generator`` (created once, advanced by every call)."""
    population: int = 20
    """Number of individuals (>= 2). Seed paper: 20."""
    evaluations: int | None = None
    """Budget in objective evaluations per solve (default 1120, the seed's SSA budget); the
    iterations are the most that fit. Equal for every metaheuristic by default."""
    iterations: int | None = None
    """Iterations (generations) after the initial population (>= 0), instead of a budget in
    evaluations. Seed paper: 50 (for SSA, 1120 evaluations)."""
    use_warm_start: bool = False
    """Inject ``warm_start`` (clipped to the box) into the initial population."""
    search_radius: float = 10.0
    """Half-width of the search interval of a variable side without a finite bound (units of x)."""
    penalty: str = "quadratic"
    """Penalty on general rows: ``"quadratic"`` (sum of squared violations) or ``"l1"`` (exact)."""
    penalty_weight: float = 1e6
    """Penalty weight relative to ``max |H_ij|``: ``mu = penalty_weight * max |H_ij|`` (> 0)."""
    time_limit: float = 0.0
    """Seconds per solve, counted from the start of the call (0 = none): the deadline mode. The
    search stops before an iteration that, as long as the one before it, would not leave a
    reserve (one more such iteration, at least 50 us) for returning by the limit, and returns
    its best point with status ``TIME_LIMIT``."""

    def evaluations_for(self, iterations: int) -> int:
        """Objective evaluations of one solve with ``iterations`` iterations: the initial
        population, then ``population`` per iteration (a generational algorithm). Backends
        whose iterations cost otherwise override this."""
        return self.population * (iterations + 1)

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"option 'population' must be >= 2, got {self.population}")
        if self.iterations is not None and self.iterations < 0:
            raise ValueError(f"option 'iterations' must be >= 0, got {self.iterations}")
        if self.evaluations is not None and self.evaluations < 1:
            raise ValueError(f"option 'evaluations' must be >= 1, got {self.evaluations}")
        if not (np.isfinite(self.search_radius) and self.search_radius > 0):
            raise ValueError(f"option 'search_radius' must be finite and > 0, got "
                             f"{self.search_radius}")
        if self.penalty not in PENALTIES:
            raise ValueError(f"option 'penalty' must be one of {PENALTIES}, got {self.penalty!r}")
        if not (np.isfinite(self.penalty_weight) and self.penalty_weight > 0):
            raise ValueError(f"option 'penalty_weight' must be finite and > 0, got "
                             f"{self.penalty_weight}")
        if not (np.isfinite(self.time_limit) and self.time_limit >= 0):
            raise ValueError(f"option 'time_limit' must be finite and >= 0, got "
                             f"{self.time_limit}")
        self._resolve_budget()

    def _most_iterations(self, budget: int) -> int:
        """The largest ``k`` with ``evaluations_for(k) <= budget`` (``evaluations_for(0)`` fits),
        by doubling and bisection: ``evaluations_for`` grows with ``k``, and a deadline-mode
        budget of 1e7 evaluations would take half a million calls one by one."""
        lo, hi = 0, 1
        while hi <= budget and self.evaluations_for(hi) <= budget:
            lo, hi = hi, 2 * hi
        while hi - lo > 1:  # evaluations_for(lo) fits, hi does not (or exceeds the budget)
            mid = (lo + hi) // 2
            if self.evaluations_for(mid) <= budget:
                lo = mid
            else:
                hi = mid
        return lo

    def _resolve_budget(self) -> None:
        """Fill ``iterations`` and ``evaluations`` from whichever was given (see the class doc)."""
        if self.iterations is None:
            budget = DEFAULT_EVALUATIONS if self.evaluations is None else self.evaluations
            if self.evaluations_for(0) > budget:
                raise ValueError(f"option 'evaluations' = {budget} does not cover the initial "
                                 f"population ({self.evaluations_for(0)} evaluations)")
            object.__setattr__(self, "iterations", self._most_iterations(budget))
            object.__setattr__(self, "evaluations", budget)
            return
        spent = self.evaluations_for(self.iterations)
        if self.evaluations is None:
            object.__setattr__(self, "evaluations", spent)
        elif not spent <= self.evaluations < self.evaluations_for(self.iterations + 1):
            raise ValueError(f"options 'iterations' = {self.iterations} ({spent} evaluations) and "
                             f"'evaluations' = {self.evaluations} disagree: give one of them")


class SearchProblem(NamedTuple):
    """A QP as the population-based kernels see it (all arrays C-contiguous float64)."""

    H: np.ndarray          # (n, n)
    g: np.ndarray          # (n,)
    AgT: np.ndarray        # (n, m_g) general rows, transposed
    lg: np.ndarray         # (m_g,)
    ug: np.ndarray         # (m_g,)
    mu: float              # absolute penalty weight
    l1: bool               # exact L1 penalty instead of quadratic
    lo: np.ndarray         # (n,) search box (finite)
    hi: np.ndarray         # (n,)
    x0: np.ndarray         # (n,) warm start clipped to the box (zeros if none)
    has_x0: bool           # whether x0 is injected
    n_box_rows: int        # rows turned into bounds
    n_general_rows: int    # rows handled by the penalty


# --------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def _search_box(lo, hi, center, radius):  # pragma: no cover - compiled
    """The finite search box from the rows' bounds ``lo``, ``hi`` (in place; see the module doc):
    an empty box collapsed to its midpoint, infinite sides at ``radius`` from the centre."""
    for j in range(lo.shape[0]):
        # an empty box is collapsed to its midpoint
        if lo[j] > hi[j] and np.isfinite(lo[j]) and np.isfinite(hi[j]):
            mid = 0.5 * (lo[j] + hi[j])
            lo[j] = mid
            hi[j] = mid
        c = center[j]
        if np.isfinite(lo[j]) and c < lo[j]:
            c = lo[j]
        if np.isfinite(hi[j]) and c > hi[j]:
            c = hi[j]
        if not np.isfinite(lo[j]):
            lo[j] = c - radius
        if not np.isfinite(hi[j]):
            hi[j] = c + radius
        if lo[j] > hi[j]:  # only with an infinite lower bound of +inf or the like
            mid = 0.5 * (lo[j] + hi[j])
            lo[j] = mid
            hi[j] = mid


@numba.njit(cache=True)
def evaluate(X, H, g, AgT, lg, ug, mu, l1, out):
    """Penalised fitness of every row of ``X`` into ``out``: two batched matrix products."""
    k, n = X.shape
    if k == 0:
        return
    XH = X @ H
    for i in range(k):
        s = 0.0
        for j in range(n):
            s += X[i, j] * (0.5 * XH[i, j] + g[j])
        out[i] = s
    mg = AgT.shape[1]
    if mg > 0:
        AX = X @ AgT
        for i in range(k):
            pen = 0.0
            for r in range(mg):
                v = lg[r] - AX[i, r]
                w = AX[i, r] - ug[r]
                if w > v:
                    v = w
                if v > 0.0:
                    pen += v if l1 else v * v
            out[i] += mu * pen


@numba.njit(cache=True)
def clip_row(x, lo, hi):
    """Clip ``x`` (1-D, in place) to ``[lo, hi]``."""
    for j in range(x.shape[0]):
        if x[j] < lo[j]:
            x[j] = lo[j]
        elif x[j] > hi[j]:
            x[j] = hi[j]


@numba.njit(cache=True)
def init_population(rng, lo, hi, n_pop, x0, has_x0):
    """``n_pop`` individuals uniform in ``[lo, hi]``; the first replaced by ``x0`` if given."""
    n = lo.shape[0]
    X = np.empty((n_pop, n))
    for i in range(n_pop):
        for j in range(n):
            X[i, j] = lo[j] + (hi[j] - lo[j]) * rng.random()
    if has_x0:
        for j in range(n):
            X[0, j] = x0[j]
    return X


# --------------------------------------------------------------------------- python side
def prepare(qp: QP, options: PopulationOptions, warm_start: np.ndarray | None,
            bound_rows: BoundRows | None = None) -> SearchProblem:
    """Turn ``qp`` into a :class:`SearchProblem` (box, search box, penalised rows); its
    one-nonzero rows are ``bound_rows`` when given (a backend keeps them while ``qp.A`` is the
    same object), else found here (:class:`~mpcbench.core.conversions.BoundRows`)."""
    n = qp.n
    H = np.ascontiguousarray(qp.H_dense, dtype=np.float64)
    g = np.ascontiguousarray(qp.g, dtype=np.float64)
    A = np.ascontiguousarray(qp.A_dense, dtype=np.float64)
    has_x0 = bool(options.use_warm_start and warm_start is not None)
    center = np.ascontiguousarray(warm_start, dtype=np.float64) if has_x0 else np.zeros(n)
    br = bound_rows if bound_rows is not None else BoundRows(A)
    lo, hi = br.bounds(qp.lb, qp.ub, n)
    _search_box(lo, hi, center, float(options.search_radius))
    general = np.ones(qp.m, dtype=bool)
    general[br.rows] = False  # every other row is penalised, a row without entries too
    rows = np.flatnonzero(general)
    AgT = np.ascontiguousarray(A[rows].T)
    lg, ug = qp.lb[rows].copy(), qp.ub[rows].copy()
    n_box = br.rows.size
    scale = float(np.max(np.abs(H))) if H.size else 0.0
    mu = options.penalty_weight * (scale if scale > 0.0 else 1.0)
    x0 = np.minimum(np.maximum(center, lo), hi) if has_x0 else center
    return SearchProblem(H, g, AgT, lg, ug, mu, options.penalty == "l1", lo, hi, x0, has_x0,
                         int(n_box), int(qp.m - n_box))


def penalised_fitness(prob: SearchProblem, X: np.ndarray) -> np.ndarray:
    """Penalised fitness of the rows of ``X`` (the same function the kernels use)."""
    X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
    out = np.empty(X.shape[0])
    evaluate(X, prob.H, prob.g, prob.AgT, prob.lg, prob.ug, prob.mu, prob.l1, out)
    return out


class PopulationBackend(Backend):
    """Base of the population-based backends: options, generator, box and timing.

    Subclasses implement :meth:`_run` (the search on a prepared problem) and
    :meth:`budget_evaluations` (the number of fitness evaluations a budget implies).
    """

    kind: ClassVar[Kind] = Kind.METAHEURISTIC
    stochastic: ClassVar[bool] = True
    warm_starts: ClassVar[bool] = True
    Options: ClassVar[type] = PopulationOptions

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self.reset()


    def reset(self) -> None:
        """Re-create the random generator from the ``seed`` option."""
        self.rng = np.random.default_rng(self.options.seed)
        self._bound_rows: tuple[object, BoundRows] | None = None

    @classmethod
    def budget_evaluations(cls, options) -> int:
        """Fitness evaluations of one solve with ``options``: ``options.evaluations_for`` of
        its (resolved) iterations, at most ``options.evaluations``."""
        return options.evaluations_for(options.iterations)

    #: the deadline of the current solve (``perf_counter`` seconds; 0 = none), set before
    #: :meth:`_run` from the option ``time_limit``
    deadline: float = 0.0

    @abc.abstractmethod
    def _run(self, prob: SearchProblem) -> tuple:
        """Search ``prob``; return the best point, its penalised fitness and the evaluations, and
        optionally the iterations made (when :attr:`deadline` stopped the search early)."""

    def _solve(self, qp: QP, warm_start: np.ndarray | None) -> RawSolution:
        t0 = time.perf_counter()
        limit = self.options.time_limit
        self.deadline = t0 + limit if limit > 0 else 0.0
        kept = self._bound_rows
        if kept is None or kept[0] is not qp.A:  # the one-nonzero rows, kept while A is
            kept = self._bound_rows = (qp.A, BoundRows(qp.A_dense))
        prob = prepare(qp, self.options, warm_start, kept[1])
        t1 = time.perf_counter()
        out = self._run(prob)
        t2 = time.perf_counter()
        x, fit, nfe = out[0], out[1], out[2]
        iterations = int(out[3]) if len(out) > 3 else self.options.iterations
        status = Status.TIME_LIMIT if iterations < self.options.iterations \
            else Status.ITERATION_LIMIT
        extras = {"fitness": float(fit) + qp.offset, "box_rows": prob.n_box_rows,
                  "penalised_rows": prob.n_general_rows, "warm_started": prob.has_x0}
        return RawSolution(x, status, iterations=iterations, setup_time=t1 - t0,
                           solve_time=t2 - t1, evaluations=int(nfe), extras=extras)
