"""An external test set (``mpcbench bench-qp --problems DIR``): every exact backend on your QPs.

The directory holds QPs in the qpsolvers ``Problem`` ``.npz`` format (e.g. someone else's MPC
test set, or ``mpcbench bench-qp --export``); every file is read with
:func:`mpcbench.core.qpfile.load_qp_file` *before anything runs*, so a file that would need
unpickling anything but ``None`` stops the benchmark with one line and nothing of the set runs.

Every installed exact QP backend (plugins included) solves every problem cold (``reset()``
before each call) at three accuracy settings, as qpbenchmark reports them:

``default``
    the backend's own defaults in mpcbench; success: primal residual <= 1e-6 and cost within
    1e-6 (relative, ``max(1, |J_best|)``) of the best feasible point any backend found;
``high``
    tolerances 1e-9 where the backend has them; success at 1e-9 for both;
``low``
    tolerances 1e-3; success at 1e-3 for both.

The primal residual is the QP's own ``violation`` (row units); ``J_best`` is the lowest cost
among the points, of every backend and setting, whose residual meets the setting's tolerance.
A backend without a known tolerance option runs its defaults in every setting (said in the
``options`` column). Reported per backend and setting: success rate, the shifted geometric mean
of the wall times (shift :data:`mpcbench.bench.qp.SHIFT`, 10 us), median and max time, and the
largest residual; and one row per problem, backend and setting (``problems.csv``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.bench.qp import SHIFT, shifted_geomean
from mpcbench.core.qpfile import load_qp_file
from mpcbench.errors import ParameterError

__all__ = ["ACCURACY", "SETTINGS", "bench_problem_set", "load_problem_set"]

#: the accuracy settings: name -> (primal tolerance, cost tolerance)
SETTINGS = {"default": (1e-6, 1e-6), "high": (1e-9, 1e-9), "low": (1e-3, 1e-3)}
#: per built-in backend, the options of the "high" and "low" settings
ACCURACY: dict[str, dict[str, dict[str, Any]]] = {
    "daqp": {"high": {"primal_tol": 1e-9}, "low": {"primal_tol": 1e-3}},
    "osqp": {"high": {"eps_abs": 1e-9, "eps_rel": 0.0}, "low": {"eps_abs": 1e-3, "eps_rel": 1e-3}},
    "clarabel": {"high": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
                 "low": {"tol_gap_abs": 1e-3, "tol_gap_rel": 1e-3, "tol_feas": 1e-3}},
    "piqp": {"high": {"eps_abs": 1e-9, "eps_rel": 0.0}, "low": {"eps_abs": 1e-3, "eps_rel": 1e-3}},
    "proxqp": {"high": {"eps_abs": 1e-9}, "low": {"eps_abs": 1e-3}},
    "qpalm": {"high": {"eps_abs": 1e-9, "eps_rel": 0.0}, "low": {"eps_abs": 1e-3, "eps_rel": 1e-3}},
    "highs": {"high": {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9},
              "low": {"primal_feasibility_tolerance": 1e-3, "dual_feasibility_tolerance": 1e-3}},
    "qpoases": {"high": {"termination_tolerance": 1e-12},
                "low": {"termination_tolerance": 1e-3}},
}


def load_problem_set(directory: str | Path) -> list[tuple[str, Any]]:
    """``(name, QP)`` of every ``*.npz`` file of ``directory``, sorted by name; a refused file is
    a ProblemError (one line naming it) before any other is used."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ParameterError(f"--problems {directory}: expected a directory of .npz files")
    files = sorted(directory.glob("*.npz"))
    if not files:
        raise ParameterError(f"--problems {directory}: expected .npz files (qpsolvers Problem "
                             f"format), found none")
    return [(p.stem, load_qp_file(p)) for p in files]


def bench_problem_set(problems: Sequence[tuple[str, Any]], names: Sequence[str] | None = None
                      ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Solve every problem with every backend at every setting; ``(summary, per_problem)``."""
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import available_solvers, get_solver, solver_class

    if names is None:
        names = [n for n in available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
    rows = []
    for name in names:
        for setting in SETTINGS:
            opts = ACCURACY.get(name, {}).get(setting, {})
            backend = get_solver(name, **opts)
            backend.solve(problems[0][1])  # warm-up: imports, first-call costs
            for pname, qp in problems:
                backend.reset()
                r = backend.solve(qp)
                rows.append({"problem": pname, "backend": name, "setting": setting,
                             "options": ", ".join(f"{k}={v:g}" for k, v in opts.items())
                             or "defaults", "status": r.status.value, "ok": r.ok,
                             "time_s": r.wall_time,
                             "violation": r.violation if r.ok else math.inf,
                             "cost": r.cost if r.ok else math.nan})
    per = pd.DataFrame(rows)
    best = {}
    for pname, g in per.groupby("problem"):
        for setting, (tol_p, _) in SETTINGS.items():
            feas = g[(g["violation"] <= tol_p) & g["ok"]]
            best[(pname, setting)] = float(feas["cost"].min()) if len(feas) else math.nan
    per["best_cost"] = [best[(p, s)] for p, s in zip(per["problem"], per["setting"], strict=True)]
    scale = np.maximum(1.0, per["best_cost"].abs())
    per["cost_error"] = (per["cost"] - per["best_cost"]) / scale
    tol = per["setting"].map(lambda s: SETTINGS[s][0])
    tol_c = per["setting"].map(lambda s: SETTINGS[s][1])
    per["success"] = per["ok"] & (per["violation"] <= tol) & (per["cost_error"] <= tol_c)
    summary = []
    for (name, setting), g in per.groupby(["backend", "setting"], sort=False):
        t = g["time_s"].to_numpy()
        summary.append({"backend": name, "setting": setting, "options": g["options"].iloc[0],
                        "problems": len(g), "success_rate": float(g["success"].mean()),
                        "shifted_geomean_us": 1e6 * shifted_geomean(t),
                        "median_us": 1e6 * float(np.median(t)), "max_us": 1e6 * float(t.max()),
                        "violation_max": float(g["violation"].max())})
    return pd.DataFrame(summary), per


def format_problem_report(directory: str | Path, summary: pd.DataFrame, n: int) -> str:
    """The markdown of ``bench-qp --problems``."""
    lines = [f"# {n} QPs from {directory}: every exact backend, cold, three accuracy settings",
             "", "Success: primal residual and cost (against the best feasible point any backend "
             "found) within the setting's tolerance: "
             + ", ".join(f"{s} {p:g} / {c:g}" for s, (p, c) in SETTINGS.items())
             + f". Shifted geometric mean: shift {SHIFT * 1e6:g} us.", ""]
    for setting in SETTINGS:
        df = summary[summary["setting"] == setting].drop(columns=["setting"])
        lines += [f"## {setting}", "", df.to_markdown(index=False, floatfmt=".3g"), ""]
    return "\n".join(lines)
