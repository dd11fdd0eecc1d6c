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
from mpcbench.backends.population import DEFAULT_EVALUATIONS
from mpcbench.backends.registry import get_solver, solver_class
from mpcbench.bench.targets import marked
from mpcbench.core.problems import reference_solution
from mpcbench.core.qp import QP
from mpcbench.core.scoring import score
from mpcbench.errors import MpcbenchError

__all__ = ["bench_metaheuristics", "reference_solutions"]

DEFAULT_NAMES = ("ssa", "ga", "pso", "hold", "mealpy:originalssa", "mealpy:originalpso",
                 "mealpy:basega")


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
def _stats(values: list[float]) -> tuple[float, float, float, float]:
    a = np.asarray(values, dtype=float)
    return (float(np.median(a)), float(np.percentile(a, 95)), float(np.mean(a)), float(np.max(a)))


def bench_metaheuristics(qps: Sequence[QP],
                         names: Sequence[str | tuple[str, str, Mapping[str, Any]]] = DEFAULT_NAMES,
                         population: int = 20, evaluations: int = DEFAULT_EVALUATIONS,
                         seed: int = 0, reference: str | Backend | None = None, *,
                         coordinates: Sequence[str] = ("as-posed",), coordinate_seed: int = 0,
                         n_first: int = 6, max_qps: Mapping[str, int] | None = None,
                         options: Mapping[str, Mapping[str, Any]] | None = None) -> pd.DataFrame:
    """Solve every QP with each backend, in each coordinate system, and summarise time and
    quality per backend and coordinate system.

    Parameters
    ----------
    qps : list of QP
        The problems (e.g. a recorded MPC sequence, or :func:`synthetic_mpc_qps`).
    names : sequence of str or (label, name, options)
        Backend names (or a row label, a backend name and its options, e.g.
        ``("ssa-reference", "ssa", {"variant": "reference"})``); each metaheuristic gets
        ``seed``, ``population`` and ``evaluations`` (the same budget in objective evaluations
        for all); a ``baseline`` backend (``hold``) gets no options.
    population, evaluations, seed : int
        The common budget and seed.
    reference : str or Backend, optional
        Exact solver for ``x*`` (default: see :func:`reference_solutions`).
    coordinates : sequence of str
        Coordinate systems to pose the QPs in (:data:`mpcbench.core.transform.COORDINATES`):
        ``"as-posed"``, and the invariance sets ``"shifted"`` and ``"rotated"``. A search
        backend solves the transformed QP; its answer is mapped back and scored on the QP as
        posed, against the same ``x*``. A baseline (a policy, not a search) always gets the
        QP as posed, so its rows repeat across coordinate systems.
    coordinate_seed : int
        Seed of the transforms (the same transform for every backend).
    n_first : int, optional
        Length of the first move for ``first_move_error`` (the number of inputs).
    max_qps : mapping, optional
        Per backend, solve only the first ``k`` QPs (for slow ones such as mealpy's).
    options : mapping, optional
        Extra options per backend name.

    Returns
    -------
    pandas.DataFrame
        One row per backend and coordinate system (index ``backend``, ``coordinates``):
        ``n_qps``, ``median_ms``, ``p95_ms`` (wall time per solve), ``time_vs_ssa`` (median
        time over ssa's median time on the same QPs in the same coordinates, when ssa is among
        ``names``), ``median_gap``, ``p95_gap``, ``mean_gap``, ``max_gap`` (relative cost gap,
        :func:`mpcbench.core.scoring.score`), ``median_hold_gap``, ``p95_hold_gap`` (the gap on
        the scale of what optimising buys over holding the previous command: 1 = no better than
        ``hold``), ``max_violation``, ``median_first_move_err``, ``evaluations`` (median per
        solve), and ``reference`` (the exact solver used).
    """
    from mpcbench.backends.base import Kind
    from mpcbench.core.transform import Coordinates

    qps = list(qps)
    if not qps:
        raise ValueError("bench_metaheuristics needs at least one QP")
    x_stars, ref_name = reference_solutions(qps, reference)
    max_qps = dict(max_qps or {})
    options = dict(options or {})
    rows = []
    times: dict[tuple[str, str], np.ndarray] = {}
    for kind in coordinates:
        coords = [Coordinates.make(kind, qp, seed=coordinate_seed) for qp in qps]
        posed = [c.pose(qp) for c, qp in zip(coords, qps, strict=True)]
        for entry in names:
            label, name, extra = ((entry, entry, {}) if isinstance(entry, str)
                                  else (entry[0], entry[1], dict(entry[2])))
            cls = solver_class(name)
            search = cls.kind is not Kind.BASELINE
            extra.update(options.get(label, {}))
            if cls.kind is Kind.METAHEURISTIC:
                extra = {"seed": seed, "population": population, "evaluations": evaluations,
                         **extra}
            backend = get_solver(name, **extra)
            k = min(len(qps), max_qps.get(label, len(qps)))
            problems = posed if search else qps
            backend.solve(problems[0])  # warm-up: compilation / cache load, imports
            backend.reset()
            wall, gaps, holds, viols, fmes, evals = [], [], [], [], [], []
            for i in range(k):
                res = backend.solve(problems[i])
                x = None if res.x is None else (coords[i].to_x(res.x) if search else res.x)
                s = score(qps[i], x, x_stars[i], n_first)
                wall.append(res.wall_time)
                gaps.append(s.cost_gap)
                holds.append(s.hold_gap)
                viols.append(s.violation)
                fmes.append(s.first_move_error)
                evals.append(res.evaluations)
            times[(label, kind)] = np.asarray(wall)
            med, p95, mean, mx = _stats(gaps)
            hmed, hp95, _, _ = _stats(holds)
            rows.append({"backend": label, "coordinates": kind, "n_qps": k,
                         "median_ms": 1e3 * float(np.median(wall)),
                         "p95_ms": 1e3 * float(np.percentile(wall, 95)),
                         "median_gap": med, "p95_gap": p95, "mean_gap": mean, "max_gap": mx,
                         "median_hold_gap": hmed, "p95_hold_gap": hp95,
                         "max_violation": float(np.max(viols)),
                         "median_first_move_err": float(np.median(fmes)),
                         "evaluations": int(np.median(evals)), "reference": ref_name})
    df = pd.DataFrame(rows).set_index(["backend", "coordinates"])
    if ("ssa", coordinates[0]) in times:
        df.insert(3, "time_vs_ssa", [
            float(np.median(times[(nm, kd)]) / np.median(times[("ssa", kd)][:len(times[(nm, kd)])]))
            for nm, kd in df.index])
    return df


# ----------------------------------------------------------------------------- the report
#: the rows of ``mpcbench bench meta``: (label, backend, options)
META_ROWS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("ssa", "ssa", {}), ("ssa-reference", "ssa", {"variant": "reference"}), ("ga", "ga", {}),
    ("pso", "pso", {}), ("hold", "hold", {}))
MEALPY_ROWS = ("mealpy:originalssa", "mealpy:originalpso", "mealpy:basega")


def meta_report(n_qps: int = 20, presets: Sequence[str] = ("seed", "tuned"),
                coordinates: Sequence[str] = ("as-posed", "shifted", "rotated"),
                progress=None) -> tuple[str, dict[str, pd.DataFrame]]:
    """``mpcbench bench meta``: every metaheuristic and ``hold`` on ``n_qps`` MPC QPs recorded
    along the helix (sampled evenly from 2000 consecutive steps) of each preset's QP, as posed
    and in the invariance sets, at the common budget; mealpy's reference implementations as
    posed. Returns the markdown text and the tables by preset."""
    from mpcbench.backends.registry import available_solvers
    from mpcbench.bench.qp import record_qps

    installed = set(available_solvers())
    mealpy = [n for n in MEALPY_ROWS if n in installed]
    parts = [f"# Metaheuristics on MPC QPs: {DEFAULT_EVALUATIONS} objective evaluations each "
             f"(population 20), seed 0\n\nCoordinates: as-posed = the QP the cascade builds; "
             f"shifted / rotated = the same QPs with the optimum moved away from the origin "
             f"(mpcbench.core.transform; same optimal cost, answers mapped back and scored on "
             f"the QP as posed). hold = keep the previous command (x = 0), the floor. "
             f"hold_gap = (J - J*) / (J(hold) - J*): 1 = no better than holding.\n"]
    frames: dict[str, pd.DataFrame] = {}
    lines: list[str] = []
    for k, preset in enumerate(presets, start=1):
        if progress is not None:
            progress(f"bench meta: preset {preset} ({k}/{len(presets)}): recording 2000 QPs, "
                     f"then {len(META_ROWS)} optimisers x {len(coordinates)} coordinates"
                     + (f" and {len(mealpy)} mealpy references" if mealpy else ""))
        seq = record_qps(2000, preset)
        idx = np.linspace(0, len(seq.qps) - 1, n_qps).astype(int)
        qps = [seq.qps[i] for i in idx]
        df = bench_metaheuristics(qps, META_ROWS, coordinates=coordinates)
        if mealpy:
            df = pd.concat([df, bench_metaheuristics(qps, ["ssa", *mealpy])
                            .drop(index="ssa", level=0)])
        frames[preset] = df
        qp0 = qps[0]
        parts.append(f"## {preset} preset: {len(qps)} QPs of {qp0.n} variables, {qp0.m} rows\n\n"
                     + df.to_markdown(floatfmt=".3g") + "\n")
        if preset == presets[0]:
            ssa = df.loc[("ssa", "as-posed")]
            lines.append(marked(f"ssa median {ssa['median_ms']:.3f} ms per solve (target <= 1 "
                                f"ms)", ssa["median_ms"], 1.0))
            for n in ("ga", "pso"):
                ratio = df.loc[(n, "as-posed"), "time_vs_ssa"]
                lines.append(marked(f"{n}: {ratio:.2f}x ssa's time (target <= 2x)", ratio, 2.0))
            if ("mealpy:originalssa", "as-posed") in df.index:
                m = df.loc[("mealpy:originalssa", "as-posed")]
                lines.append(marked(f"mealpy OriginalSSA: {m['time_vs_ssa']:.0f}x ssa's time "
                                    f"(target >= 100x); median cost gap ssa "
                                    f"{ssa['median_gap']:.3g} vs mealpy {m['median_gap']:.3g}",
                                    m["time_vs_ssa"], 100.0, at_most=False))
        hold = df.loc[("hold", "as-posed"), "median_gap"]
        for label, _, _ in META_ROWS[:-1]:
            gaps = ", ".join(f"{kd} {df.loc[(label, kd), 'median_gap']:.3g}"
                             for kd in coordinates)
            beats = [kd for kd in coordinates if df.loc[(label, kd), "median_gap"] < hold]
            lines.append(f"{preset}: {label} median cost gap {gaps}; below hold's "
                         f"{hold:.3g} in {len(beats)} of {len(coordinates)} "
                         f"({', '.join(beats) or 'none'})")
    return "\n".join(parts) + "\n" + "\n".join(lines) + "\n", frames
