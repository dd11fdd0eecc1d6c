"""Benchmark of the metaheuristic backends on MPC QPs, side by side in one run.

:func:`bench_metaheuristics` solves a list of QPs (recorded MPC QPs, or
:func:`mpcbench.core.problems.synthetic_mpc_qps`) with each backend and reports time per
solve and solution quality against an exact reference.
Times are ``SolveResult.wall_time`` (the whole ``solve`` call, wrapper included), after
one warm-up call per backend (numba compilation or cache load, imports) that is not
counted. Ratios between backends measured in the same run are what carries over between
machines.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.backends.base import Backend
from mpcbench.backends.registry import get_solver
from mpcbench.core.problems import reference_solution
from mpcbench.core.qp import QP
from mpcbench.core.scoring import score
from mpcbench.errors import MpcbenchError

__all__ = ["bench_metaheuristics", "reference_solutions"]

DEFAULT_NAMES = ("ssa", "ga", "pso", "mealpy:originalssa", "mealpy:originalpso", "mealpy:basega")


# ----------------------------------------------------------------------------- reference
def reference_solutions(qps: Sequence[QP], reference: str | Backend | None = None
                        ) -> tuple[list[np.ndarray], str]:
    """Exact solutions of ``qps`` and the name of the solver used.

    ``reference`` is a backend name or instance; ``None`` tries mpcbench's ``daqp``, then
    ``clarabel``, then the independent reference solver
    (:func:`mpcbench.core.problems.reference_solution`).
    """
    candidates: list[Any] = [reference] if reference is not None else ["daqp", "clarabel"]
    for cand in candidates:
        try:
            solver = get_solver(cand) if isinstance(cand, str) else cand
        except MpcbenchError:  # not registered or not installed: try the next one
            continue
        xs = []
        for qp in qps:
            res = solver.solve(qp)
            if not res.ok or res.status.value != "optimal":
                break
            xs.append(res.x)
        else:
            return xs, getattr(solver, "name", str(cand))
        if reference is not None:
            raise RuntimeError(f"reference solver {cand!r} failed on a QP: {res.status.value} "
                               f"{res.extras}")
    return [reference_solution(qp) for qp in qps], "qpsolvers"


# ----------------------------------------------------------------------------- benchmark
def bench_metaheuristics(qps: Sequence[QP], names: Sequence[str] = DEFAULT_NAMES,
                         population: int = 20, iterations: int = 50, seed: int = 0,
                         reference: str | Backend | None = None, *,
                         n_first: int = 6, max_qps: Mapping[str, int] | None = None,
                         options: Mapping[str, Mapping[str, Any]] | None = None) -> pd.DataFrame:
    """Solve every QP with each backend and summarise time and quality per backend.

    Parameters
    ----------
    qps : list of QP
        The problems (e.g. a recorded MPC sequence, or :func:`synthetic_mpc_qps`).
    names : sequence of str
        Backend names; each gets ``seed``, ``population`` and ``iterations``.
    population, iterations, seed : int
        The common budget and seed.
    reference : str or Backend, optional
        Exact solver for ``x*`` (default: see :func:`reference_solutions`).
    n_first : int, optional
        Length of the first move for ``first_move_error`` (the number of inputs).
    max_qps : mapping, optional
        Per backend, solve only the first ``k`` QPs (for slow ones such as mealpy's).
    options : mapping, optional
        Extra options per backend name.

    Returns
    -------
    pandas.DataFrame
        One row per backend (index ``backend``): ``n_qps``, ``median_ms``, ``p95_ms``
        (wall time per solve), ``time_vs_ssa`` (median time over ssa's median time on the
        same QPs, when ssa is among ``names``), ``median_gap``, ``mean_gap``, ``max_gap``
        (relative cost gap to the reference, :func:`mpcbench.scoring.score`),
        ``max_violation``, ``median_first_move_err``, ``evaluations`` (median per solve),
        and ``reference`` (the exact solver used).
    """
    qps = list(qps)
    if not qps:
        raise ValueError("bench_metaheuristics needs at least one QP")
    x_stars, ref_name = reference_solutions(qps, reference)
    max_qps = dict(max_qps or {})
    options = dict(options or {})
    times: dict[str, np.ndarray] = {}
    rows = []
    for name in names:
        backend = get_solver(name, seed=seed, population=population, iterations=iterations,
                             **dict(options.get(name, {})))
        k = min(len(qps), max_qps.get(name, len(qps)))
        backend.solve(qps[0])  # warm-up: compilation / cache load, imports
        backend.reset()
        wall, gaps, viols, fmes, evals = [], [], [], [], []
        for qp, x_star in zip(qps[:k], x_stars[:k], strict=True):
            res = backend.solve(qp)
            s = score(qp, res.x, x_star, n_first)
            wall.append(res.wall_time)
            gaps.append(s.cost_gap)
            viols.append(s.violation)
            fmes.append(s.first_move_error)
            evals.append(res.evaluations)
        times[name] = np.asarray(wall)
        rows.append({"backend": name, "n_qps": k,
                     "median_ms": 1e3 * float(np.median(wall)),
                     "p95_ms": 1e3 * float(np.percentile(wall, 95)),
                     "median_gap": float(np.median(gaps)), "mean_gap": float(np.mean(gaps)),
                     "max_gap": float(np.max(gaps)), "max_violation": float(np.max(viols)),
                     "median_first_move_err": float(np.median(fmes)),
                     "evaluations": int(np.median(evals)), "reference": ref_name})
    df = pd.DataFrame(rows).set_index("backend")
    if "ssa" in times:
        ssa = times["ssa"]
        df.insert(3, "time_vs_ssa", [float(np.median(times[nm]) / np.median(ssa[:len(times[nm])]))
                                     for nm in df.index])
    return df
