"""An external test set (``mpcbench bench-qp --problems DIR``): every exact backend on your QPs.

The directory holds QPs in the qpsolvers ``Problem`` ``.npz`` format (e.g. someone else's MPC
test set, or ``mpcbench bench-qp --export``); every file is read with
:func:`mpcbench.core.qpfile.load_qp_file` *before anything runs*, so a file that would need
unpickling anything but ``None`` stops the benchmark with one line and nothing of the set runs.

Every installed exact QP backend (plugins included) solves every problem cold (``reset()``
before each call) at every accuracy profile (:mod:`mpcbench.backends.accuracy`: ``default``,
``low``, ``mid``, ``high``), each backend asked for the profile through its own knobs
(``Backend.accuracy_options``; a backend without a mapping runs its defaults, and the
``options`` column says ``defaults``) and, where it has one, through its own time limit
(``Backend.time_limit_options``).

**The verdict.** A solve succeeds at a setting when it returns a point whose certificate
(:func:`mpcbench.core.certificate.certify`: primal residual, dual residual and duality gap,
computed from the QP with the backend's multipliers, or multipliers estimated from the point
when it gives none) holds at the setting's tolerance, *and* its wall time is within the time
limit (default :data:`TIME_LIMIT`, 10 s, ``--time-limit``). Nothing depends on which other
backends ran. A backend without a time limit of its own is not stopped: its solve counts as a
time-out once it took longer.

**Scores per setting** (one row per backend, ``summary``): success rate; shifted geometric
means (:func:`mpcbench.bench.qp.shifted_geomean`) of the wall time (shift :data:`SHIFT`, 10 us;
a solve that fails or times out counts at the time limit) and of the primal residual, dual
residual and gap (shift: the setting's absolute tolerance; a solve without a point counts at
that tolerance, as qpbenchmark does), each absolute and normalised to the best backend
(1.0 = best; for the residuals, the ratio of the means plus the shift, so that 1 is as
accurate as the best to within the tolerance's scale and about 2 is at the tolerance).
Performance profiles and the cumulative number solved against time are
:mod:`mpcbench.bench.profiles`. ``per``: one row per (problem, backend, setting) with every
residual, absolute and relative, the status claimed and the status certified.
"""

from __future__ import annotations

import math
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.backends.accuracy import PROFILES
from mpcbench.bench.qp import SHIFT, shifted_geomean
from mpcbench.core.qpfile import load_qp_file
from mpcbench.errors import ParameterError

__all__ = ["SETTINGS", "TIME_LIMIT", "bench_problem_set", "format_problem_report",
           "load_problem_set", "report_header", "summarise"]

#: the accuracy settings, in report order
SETTINGS = tuple(PROFILES)
#: seconds per solve
TIME_LIMIT = 10.0
#: the residuals scored, as ``per`` names them
RESIDUALS = ("primal", "dual", "gap")


def load_problem_set(directory: str | Path, max_variables: int | None = None
                     ) -> list[tuple[str, Any]]:
    """``(name, QP)`` of every ``*.npz`` file of ``directory``, sorted by name; a refused file
    (see :func:`load_qp_file`; more than ``max_variables`` variables among the reasons) is a
    ProblemError (one line naming it) before any other is used."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ParameterError(f"--problems {directory}: expected a directory of .npz files")
    files = sorted(directory.glob("*.npz"))
    if not files:
        raise ParameterError(f"--problems {directory}: expected .npz files (qpsolvers Problem "
                             f"format), found none")
    return [(p.stem, load_qp_file(p, max_variables)) for p in files]


def _options_text(backend) -> str:
    """What the setting asked of the backend (the accuracy table's words)."""
    from mpcbench.backends.accuracy import describe_knobs

    if not backend.accuracy_mapped:
        return "defaults"
    return describe_knobs(type(backend), backend.accuracy)


def _make(name: str, setting: str, time_limit: float):
    from mpcbench.backends.registry import get_solver, solver_class

    cls = solver_class(name)
    limit = cls.time_limit_options(time_limit) or {}
    return get_solver(name, accuracy=setting, **limit), bool(limit)


#: the backends a supervised worker has made, warmed up, by (name, setting, time limit)
_MADE: dict[tuple[str, str, float], tuple[Any, bool, str]] = {}
#: seconds a solve may outlive the time limit before its worker is ended
KILL_GRACE = 5.0
#: workers lost in a row (killed or crashed) after which a (backend, setting) is not run further
LOSSES_TO_SKIP = 3


def _backend(name: str, setting: str, time_limit: float, first_qp) -> tuple[Any, bool, str]:
    key = (name, setting, time_limit)
    if key not in _MADE:
        backend, limited = _make(name, setting, time_limit)
        backend.solve(first_qp)  # warm-up: imports, first-call costs
        _MADE[key] = (backend, limited, _options_text(backend))
    return _MADE[key]


def _solve_one(name: str, setting: str, time_limit: float, pname: str, qp, first_qp) -> dict:
    """One problem's row (in a supervised worker, or inline)."""
    backend, limited, options = _backend(name, setting, time_limit, first_qp)
    backend.reset()
    r = backend.solve(qp)
    cert = r.certificate
    timed_out = r.wall_time > time_limit
    return {"problem": pname, "backend": name, "setting": setting,
            "options": options, "own_time_limit": limited,
            "claimed_status": r.claimed_status.value, "status": r.status.value,
            "found": r.ok, "time_s": r.wall_time, "timed_out": timed_out,
            "duals": cert.duals if r.ok else "",
            "primal": cert.primal, "dual": cert.dual, "gap": cert.gap,
            "primal_rel": cert.primal_rel, "dual_rel": cert.dual_rel,
            "gap_rel": cert.gap_rel,
            "success": bool(r.ok and not timed_out and cert.holds(PROFILES[setting])),
            "cost": r.cost if r.ok else math.nan}


def _lost_row(pname: str, name: str, setting: str, time_limit: float, status: str) -> dict:
    """The row of a solve whose worker was ended or died (it counts at the time limit)."""
    inf = math.inf
    return {"problem": pname, "backend": name, "setting": setting, "options": "",
            "own_time_limit": False, "claimed_status": status, "status": status,
            "found": False, "time_s": time_limit, "timed_out": status.startswith("killed"),
            "duals": "", "primal": inf, "dual": inf, "gap": inf, "primal_rel": inf,
            "dual_rel": inf, "gap_rel": inf, "success": False, "cost": math.nan}


def bench_problem_set(problems: Sequence[tuple[str, Any]], names: Sequence[str] | None = None,
                      *, settings: Sequence[str] = SETTINGS, time_limit: float = TIME_LIMIT,
                      on_row=None, isolate: bool = False, memory_limit: int | None = None
                      ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Solve every problem with every backend at every setting; ``(summary, per)`` (see the
    module doc). ``on_row(row)`` is called with every row of ``per`` as it is made.

    With ``isolate`` (``bench-qp --problems``) the solves run in one supervised worker process
    (pebble), one after the other as inline: a solve that crashes its process (a segfault) or
    outlives the time limit by :data:`KILL_GRACE` costs that problem, recorded as ``crashed:
    ...`` or ``killed: ...`` at the time limit, and the worker is replaced; an exception a
    backend raises (a KeyboardInterrupt included) is that problem's ``error: ...``. After
    :data:`LOSSES_TO_SKIP` lost workers in a row, the rest of that (backend, setting) is
    recorded as skipped. Inline, backends registered in this process with ``register()`` are
    seen too (a worker does not see them)."""
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import available_solvers, solver_class

    if names is None:
        names = [n for n in available_solvers() if solver_class(n).kind is Kind.EXACT_QP]
    rows = []

    def keep(row: dict) -> None:
        rows.append(row)
        if on_row is not None:
            on_row(row)

    first = problems[0][1]
    if not isolate:
        for name in names:
            for setting in settings:
                for pname, qp in problems:
                    keep(_solve_one(name, setting, time_limit, pname, qp, first))
    else:
        _supervised(problems, names, settings, time_limit, keep, memory_limit)
    per = pd.DataFrame(rows)
    return summarise(per, time_limit), per


def _supervised(problems, names, settings, time_limit: float, keep,
                memory: int | None = None) -> None:
    import concurrent.futures as cf

    from mpcbench.bench.supervised import UserInterrupt, failure, new_pool
    from mpcbench.study.executors import default_memory_limit, watched

    first = problems[0][1]
    limit = 2 * time_limit + KILL_GRACE  # a fresh worker's warm-up solve, then the timed one
    memory = default_memory_limit(1) if memory is None else memory
    pool, _ = new_pool(memory)  # each solve under its own timeout, not the shared deadline
    ui = UserInterrupt()
    try:
        ui.__enter__()
        for name in names:
            for setting in settings:
                lost = 0
                for k, (pname, qp) in enumerate(problems):
                    if lost >= LOSSES_TO_SKIP:
                        for rest, _ in problems[k:]:
                            keep(_lost_row(rest, name, setting, time_limit,
                                           f"skipped: {lost} workers lost in a row"))
                        break
                    # the first solve of a worker also warms it up (untimed, outside the limit)
                    fut = pool.schedule(watched, args=(_solve_one, name, setting, time_limit,
                                                       pname, qp, first), timeout=limit)
                    while not cf.wait([fut], timeout=0.2)[0]:  # a Ctrl-C here is the
                        ui.check()  # user's: it ends the benchmark
                    ui.check()
                    exc = fut.exception()
                    if exc is None:
                        row, lost = fut.result(), 0
                    else:  # a lost worker, or raised by the backend (KeyboardInterrupt too)
                        why, worker_lost = failure(
                            exc, memory, f"killed: no answer within {limit:g} s (time limit "
                                         f"{time_limit:g} s, a worker's warm-up included)")
                        row = _lost_row(pname, name, setting, time_limit, why)
                        lost += worker_lost
                    keep(row)
    except BaseException:
        pool.stop()  # a Ctrl-C: end the worker now; the rows kept so far stand
        raise
    finally:
        ui.__exit__()
        pool.close()
        pool.join()


def summarise(per: pd.DataFrame, time_limit: float = TIME_LIMIT) -> pd.DataFrame:
    """One row per (backend, setting) of ``per`` (see the module doc)."""
    out = []
    for (name, setting), g in per.groupby(["backend", "setting"], sort=False):
        ok = g["success"].to_numpy(bool)
        t = np.where(ok, g["time_s"].to_numpy(float), time_limit)
        row = {"backend": name, "setting": setting, "options": g["options"].iloc[0],
               "problems": len(g), "success_rate": float(ok.mean()),
               "time_shgeom_us": 1e6 * shifted_geomean(t, SHIFT),
               "time_median_us": 1e6 * float(np.median(g["time_s"])),
               "time_max_us": 1e6 * float(g["time_s"].max()),
               "timeouts": int(g["timed_out"].sum()),
               "duals_estimated": int((g["duals"] == "estimated").sum())}
        eps = PROFILES[setting].eps_abs
        for res in RESIDUALS:
            v = g[res].to_numpy(float)
            v = np.where(g["found"].to_numpy(bool) & np.isfinite(v), v, eps)
            row[f"{res}_shgeom"] = shifted_geomean(v, eps)
        out.append(row)
    summary = pd.DataFrame(out)
    if len(summary):
        best = summary.groupby("setting")["time_shgeom_us"].transform("min")
        summary["time_ratio"] = summary["time_shgeom_us"] / best
        # residuals: the ratio of the shifted means, shift included (1 = as accurate as the best
        # to within the tolerance's scale; about 2 = at the tolerance; ratios of residuals far
        # below the tolerance would compare round-off)
        eps = summary["setting"].map(lambda s: PROFILES[s].eps_abs)
        for res in RESIDUALS:
            col = summary[f"{res}_shgeom"] + eps
            summary[f"{res}_ratio"] = col / col.groupby(summary["setting"]).transform("min")
    return summary


def report_header(names: Sequence[str], settings: Sequence[str], time_limit: float) -> list[str]:
    """The report's header: libraries, CPU, tolerances and the time limit."""
    from mpcbench.backends.registry import solver_class
    from mpcbench.study.provenance import cpu_description

    versions = ", ".join(f"{n} {solver_class(n).version()}" for n in names)
    tols = "; ".join(f"{s}: {PROFILES[s]}" for s in settings)
    return [f"- CPU: {cpu_description()}; Python {platform.python_version()}",
            f"- backends and library versions: {versions}",
            f"- tolerances (residual <= eps_abs + eps_rel x the size of its terms): {tols}",
            f"- time limit: {time_limit:g} s per solve (a backend's own limit where it has one; "
            f"a solve over it fails)",
            f"- shifted geometric means: time shift {SHIFT * 1e6:g} us, a failure counted at the "
            f"time limit; residual shift the setting's absolute tolerance, a solve without a "
            f"point counted at it"]


def format_problem_report(directory: str | Path, summary: pd.DataFrame, n: int,
                          header: Sequence[str] = (), figures: Sequence[str] = ()) -> str:
    """The markdown of ``bench-qp --problems``."""
    k = summary["setting"].nunique()
    lines = [f"# {n} QPs from {directory}: every exact backend, cold, {k} accuracy settings", "",
             *header, "",
             "Success: a point whose certificate (primal residual, dual residual, duality gap, "
             "computed from the QP) holds at the setting's tolerance, found within the time "
             "limit. `*_ratio`: the shifted geometric mean over the best backend's (1 = best).",
             ""]
    cols = ["backend", "options", "success_rate", "time_ratio", "time_shgeom_us",
            "primal_ratio", "dual_ratio", "gap_ratio", "primal_shgeom", "dual_shgeom",
            "gap_shgeom", "timeouts", "duals_estimated"]
    for setting in summary["setting"].unique():
        df = summary[summary["setting"] == setting]
        df = df.sort_values(["success_rate", "time_shgeom_us"], ascending=[False, True])
        lines += [f"## {setting} ({PROFILES[setting]})", "",
                  df[cols].to_markdown(index=False, floatfmt=".3g"), ""]
    for f in figures:
        lines += [f"![{Path(f).stem}]({Path(f).name})", ""]
    return "\n".join(lines)
