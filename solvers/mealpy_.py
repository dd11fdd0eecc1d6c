"""mealpy's metaheuristics as mpcbench backends: ``mealpy:<algorithm>`` (reference implementations).

mealpy (N. Van Thieu and S. Mirjalili 2023, "MEALPY: An open-source library for latest
meta-heuristic algorithms in Python", J. Syst. Archit. 139, 102871) serves as an
independent cross-check of the built-in ``ssa``, ``ga`` and ``pso`` backends.
Members and the mealpy 3 classes they map to:

=============== ================================================ ==========================
member          class                                            algorithm defaults
=============== ================================================ ==========================
``originalssa`` ``mealpy.swarm_based.SSA.OriginalSSA``           ST=0.8, PD=0.2, SD=0.1
``devssa``      ``mealpy.swarm_based.SSA.DevSSA``                ST=0.8, PD=0.2, SD=0.1
``originalpso`` ``mealpy.swarm_based.PSO.OriginalPSO``           mealpy's (w=0.4, c1=c2=2.05)
``basega``      ``mealpy.evolutionary_based.GA.BaseGA``          mealpy's (pc=0.95, pm=0.025)
=============== ================================================ ==========================

The search problem is exactly the one our own backends get (:mod:`mpcbench.backends.population`):
the same box (a mealpy ``FloatVar``; a degenerate interval ``lo = hi`` is widened by
1e-12 for mealpy and the answer clipped back), the same penalised fitness as objective,
the same warm-start injection (``starting_solutions`` with the clipped warm start first,
the rest uniform in the box). Options: ``seed``, ``population`` (mealpy's ``pop_size``,
>= 5 as mealpy requires, >= 10 for ``basega``, whose tournament needs two of 20 %),
``iterations`` (mealpy's ``epoch``, >= 1) and the shared ones.

Randomness: the backend's generator (created from ``seed``, re-created by ``reset()``)
draws one integer seed per solve that is passed to ``model.solve(..., seed=...)``, so a
sequence of solves is reproducible from ``seed``. mealpy's logging is silenced
(``log_to=None``: only errors).

``evaluations`` counts the calls of the objective that mealpy makes; mealpy's own
counter, which starts at 1, is in ``extras["mealpy_nfe"]``. At the same nominal budget
(population x iterations) mealpy's SSA evaluates more than ours: its scout step moves
every sparrow except the ``SD n`` best (``pop[n2:]``), where Xue & Shen move ``SD n``
randomly chosen ones, so 20 x 50 costs 20 + 50 (20 + 18) = 1920 evaluations (ours: 1120).
The budget (``evaluations``, default 1120 as for every metaheuristic) is converted into
epochs with these counts, so the members get the same number of evaluations as the
built-in backends (mealpy's SSA: 28 epochs, 1084 evaluations; the others 55 epochs).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from mpcbench.backends.base import BackendFamily, Kind
from mpcbench.backends.population import (
    PopulationBackend,
    PopulationOptions,
    SearchProblem,
    penalised_fitness,
)

__all__ = ["MEMBERS", "MealpyBackend", "MealpyFamily"]

#: member name -> (module, class, smallest population mealpy accepts)
MEMBERS: dict[str, tuple[str, str, int]] = {
    "originalssa": ("mealpy.swarm_based.SSA", "OriginalSSA", 5),
    "devssa": ("mealpy.swarm_based.SSA", "DevSSA", 5),
    "originalpso": ("mealpy.swarm_based.PSO", "OriginalPSO", 5),
    # BaseGA's tournament draws int(0.2 * pop_size) >= 2 individuals
    "basega": ("mealpy.evolutionary_based.GA", "BaseGA", 10),
}


@dataclass(frozen=True)
class MealpyOptions(PopulationOptions):
    """Options of a ``mealpy:<algorithm>`` backend (see
    :class:`~mpcbench.backends.population.PopulationOptions`)."""

    #: smallest population the mealpy optimiser works with
    min_population: ClassVar[int] = 5
    #: whether the optimiser is mealpy's SSA, whose scout step re-evaluates every sparrow but the
    #: ``int(0.1 n)`` best (see the module doc)
    ssa_scouts: ClassVar[bool] = False

    def evaluations_for(self, iterations: int) -> int:
        """The objective calls mealpy makes (counted here): the initial population, then
        ``population`` per epoch, plus ``population - int(0.1 population)`` for mealpy's SSA."""
        n = self.population
        per = n + (n - int(0.1 * n) if self.ssa_scouts else 0)
        return n + iterations * per

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.population < self.min_population:
            raise ValueError(f"option 'population' must be >= {self.min_population} for this "
                             f"mealpy optimiser, got {self.population}")
        if self.time_limit > 0:
            raise ValueError("option 'time_limit' is not supported by the mealpy adapter (mealpy "
                             "runs its epochs to the end)")
        if self.iterations is None or self.iterations < 1:  # resolved by super().__post_init__
            raise ValueError(f"option 'iterations' must be >= 1 for mealpy, got {self.iterations}"
                             f" (a budget of {self.evaluations} evaluations)")


class MealpyBackend(PopulationBackend):
    """One mealpy optimiser on the penalised, boxed QP; subclassed per member by
    :class:`MealpyFamily`."""

    requires: ClassVar[tuple[str, ...]] = ("mealpy",)
    extra: ClassVar[str | None] = "mealpy"
    Options = MealpyOptions
    #: (module, class) of the mealpy optimiser
    target: ClassVar[tuple[str, str]] = ("", "")

    def _run(self, prob: SearchProblem):
        from mealpy import FloatVar

        module, cls_name = self.target
        algo = getattr(importlib.import_module(module), cls_name)
        o = self.options
        lo, hi = prob.lo, prob.hi
        hi_m = np.where(hi > lo, hi, lo + 1e-12)
        calls = 0

        def objective(x):
            nonlocal calls
            calls += 1
            xc = np.minimum(np.maximum(np.asarray(x, dtype=np.float64), lo), hi)
            return float(penalised_fitness(prob, xc)[0])

        seed = int(self.rng.integers(0, 2**31 - 1))
        starting = None
        if prob.has_x0:
            starting = lo + (hi - lo) * self.rng.random((o.population, lo.size))
            starting[0] = prob.x0
            starting = list(starting)
        problem = {"bounds": FloatVar(lb=lo.copy(), ub=hi_m, name="x"), "minmax": "min",
                   "obj_func": objective, "log_to": None}
        model = algo(epoch=o.iterations, pop_size=o.population)
        best = model.solve(problem, seed=seed, starting_solutions=starting)
        x = np.minimum(np.maximum(np.asarray(best.solution, dtype=np.float64), lo), hi)
        self._last_nfe = int(model.nfe_counter)
        return x, float(penalised_fitness(prob, x)[0]), calls

    def _solve(self, qp, warm_start):
        raw = super()._solve(qp, warm_start)
        raw.extras["mealpy_nfe"] = getattr(self, "_last_nfe", None)
        return raw


class MealpyFamily(BackendFamily):
    """The ``mealpy:<algorithm>`` backends (members: see :data:`MEMBERS`)."""

    prefix: ClassVar[str] = "mealpy"
    kind: ClassVar[Kind] = Kind.METAHEURISTIC
    requires: ClassVar[tuple[str, ...]] = ("mealpy",)
    extra: ClassVar[str | None] = "mealpy"

    def __init__(self) -> None:
        self._classes: dict[str, type[MealpyBackend]] = {}

    def members(self) -> list[str]:
        """The members, if mealpy is importable (else an ImportError, which the registry
        handles)."""
        importlib.import_module("mealpy")
        return list(MEMBERS)

    def backend_class(self, member: str) -> type[MealpyBackend]:
        key = member.lower()
        if key not in MEMBERS:
            raise KeyError(f"unknown mealpy member '{member}'; members: {', '.join(MEMBERS)}")
        if key not in self._classes:
            module, cls_name, min_pop = MEMBERS[key]
            options = type(f"Mealpy{cls_name}Options", (MealpyOptions,), {
                "min_population": min_pop, "ssa_scouts": cls_name.endswith("SSA"),
                "__module__": __name__,
                "__doc__": f"Options of mealpy:{key} (population >= {min_pop})."})
            self._classes[key] = type(f"Mealpy{cls_name}Backend", (MealpyBackend,), {
                "name": f"mealpy:{key}", "target": (module, cls_name), "distribution": "mealpy",
                "Options": options,
                "__doc__": f"mealpy's {module}.{cls_name} on the penalised, boxed QP "
                           f"(see mpcbench_solvers.mealpy_).",
                "__module__": __name__})
        return self._classes[key]
