"""Horizon scaling (``mpcbench bench-horizon``): which backend, in which formulation, for which MPC.

**Open loop.** The inputs of ``steps`` consecutive MPC steps (pose error, previous command,
operating point) are recorded once along the tuned cascade's closed loop on the helix
(:func:`mpcbench.bench.qp.record_qps`). For every prediction horizon ``N_p`` in
:data:`HORIZONS`, control horizon ``N_c = 5`` and ``N_c = N_p``, formulation (condensed,
sparse) and exact backend, the QP of each recorded step is built at that horizon and solved
warm, as the cascade does (one persistent backend, the previous solution shifted as the warm
start); an MPC step's time is build + solve (the wall time the loop pays). Three untimed steps
first (imports, compilation, first-call costs). Each configuration runs in a supervised worker
process (2 by default) with a budget of ``cap`` seconds: a configuration that exhausts it stops
(``time_limit``, with the steps it finished), one whose single step outlives the budget by
:data:`KILL_GRACE` is ended (``killed``), one whose worker passes the memory limit (its
resident size, watched in the worker: Linux raises no MemoryError; by default half the machine's
memory over the workers) is ended and recorded (``memory``).
The horizons of one (backend, N_c, formulation) run in increasing order; after one that did not
finish (time limit, killed, memory, error), the larger ones are recorded as ``skipped``, with
the horizon that stopped them, not run (a QP that grows is not solved faster): nothing is
dropped, and the budget is not spent on configurations known to exceed it. A step counts as a
failure when the backend gave no usable point or its point violates the QP by more than
:data:`~mpcbench.core.qp.VIOLATION_TOL`.

**Outputs.** ``horizon.csv`` (one row per configuration: sizes, bytes of one QP's arrays, steps
done, status, failures, median/p95 build, solve and step time), ``horizon_fit.csv`` (the growth
exponent of the median step time, a least-squares slope of log time on log N_p over the
horizons a configuration finished, at least three), ``horizon.md`` (both, and the condensed/
sparse crossover horizon per backend), ``horizon.png`` (log-log, one panel per N_c). The
closed-loop half is the shipped study ``horizon`` (``studies/horizon.toml``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from mpcbench.bench.horizon_figure import plot_horizon
from mpcbench.bench.recorded import SystemSteps, record_system_steps
from mpcbench.bench.targets import marked

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["HORIZONS", "bench_horizon", "crossovers", "fit_exponents", "format_horizon",
           "plot_horizon", "qp_bytes"]

#: the prediction horizons of the scaling study (steps of 10 ms)
HORIZONS = (5, 10, 20, 50, 100, 200, 400)
#: the two control horizons: five moves, or as many as the prediction horizon
NC_MODES = ("5", "Np")
FORMULATIONS = ("condensed", "sparse")


def qp_bytes(qp) -> int:
    """Bytes of a QP's arrays (H, g, A, lb, ub; a CSC matrix's data, indices and pointers)."""
    import scipy.sparse as sp

    def size(M) -> int:
        if sp.issparse(M):
            return int(M.data.nbytes + M.indices.nbytes + M.indptr.nbytes)
        return int(np.asarray(M).nbytes)

    return sum(size(a) for a in (qp.H, qp.g, qp.A, qp.lb, qp.ub))


#: how long a configuration's worker may outlive its budget before it is ended (a single step
#: does not return)
KILL_GRACE = 10.0


def _row(backend: str, Np: int, nc_mode: str, formulation: str, steps: int) -> dict:
    """The columns every configuration's row has, whatever became of it."""
    return {"backend": backend, "formulation": formulation, "nc": nc_mode, "Np": Np,
            "Nc": min(5, Np) if nc_mode == "5" else Np, "steps": steps}


def _config(backend: str, Np: int, nc_mode: str, formulation: str, inputs: list,
            cap: float, system: str | None = None) -> dict:
    """One configuration, in a worker: warm-up, then the timed sequence (see module doc)."""
    from mpcbench.backends.registry import get_solver
    from mpcbench.control.cascade import PRESETS
    from mpcbench.control.mpc.builder import QPBuilder
    from mpcbench.core.qp import VIOLATION_TOL

    row = _row(backend, Np, nc_mode, formulation, len(inputs))
    try:
        builder: QPBuilder | SystemSteps
        if system is not None:
            builder = SystemSteps(system, Np, formulation)
        else:
            settings = PRESETS["tuned"].mpc.replace(prediction_horizon=Np,
                                                    control_horizon=row["Nc"])
            builder = QPBuilder(settings, validate=False, formulation=formulation)
        b = get_solver(backend)
        qp0 = builder.build(*inputs[0])
        row.update(n=qp0.n, m=qp0.m, qp_bytes=qp_bytes(qp0))
        t_start = time.perf_counter()
        for args in inputs[:3]:  # untimed: imports, compilation, first calls
            b.solve(builder.build(*args))
            if time.perf_counter() - t_start > cap:
                break
        b.reset()
        builder.reset()
        builds, solves, viol = [], [], []
        failures = 0
        x_prev = None
        t_start = time.perf_counter()
        for args in inputs:
            t0 = time.perf_counter()
            qp = builder.build(*args)
            t1 = time.perf_counter()
            r = b.solve(qp, warm_start=None if x_prev is None else builder.shift(x_prev))
            t2 = time.perf_counter()
            builds.append(t1 - t0)
            solves.append(t2 - t1)
            ok = r.ok and r.violation <= VIOLATION_TOL
            failures += not ok
            viol.append(r.violation if r.ok else math.inf)
            x_prev = r.x if ok else None
            if t2 - t_start > cap:
                break
    except MemoryError:
        row["status"] = "memory"
        return row
    except Exception as exc:  # noqa: BLE001 - a backend or build error is this configuration's result
        row["status"] = f"error: {type(exc).__name__}: {str(exc).splitlines()[0][:120]}"
        return row
    done = len(builds)
    step = np.add(builds, solves)
    row.update(steps_done=done, failures=failures,
               status="ok" if done == len(inputs) else "time_limit",
               build_median_us=1e6 * float(np.median(builds)),
               solve_median_us=1e6 * float(np.median(solves)),
               step_median_us=1e6 * float(np.median(step)),
               step_p95_us=1e6 * float(np.percentile(step, 95)),
               violation_max=float(np.max(viol)))
    return row


#: the numbers a configuration that finished reports
MEASURED = ("n", "m", "qp_bytes", "steps_done", "failures", "build_median_us", "solve_median_us",
            "step_median_us", "step_p95_us", "violation_max")


def _jobs(backends: list[str], horizons: Sequence[int], steps: int,
          system: str | None) -> tuple[list, list[tuple[str, int, str, str]]]:
    """The recorded steps and the configurations ``(backend, N_p, N_c mode, formulation)``."""
    from mpcbench.bench.qp import record_qps

    if system is None:
        inputs = record_qps(steps, "tuned").inputs
        return inputs, [(b, Np, nc, f) for b in backends for nc in NC_MODES for Np in horizons
                        for f in FORMULATIONS if not (nc == "Np" and Np == 5)]  # Nc = Np = 5
    inputs = record_system_steps(system, steps)
    return inputs, [(b, Np, "Np", f) for b in backends for Np in horizons for f in FORMULATIONS]


def bench_horizon(backends: Sequence[str] | None = None, *, horizons: Sequence[int] = HORIZONS,
                  steps: int = 50, cap: float = 5.0, workers: int = 2,
                  progress=None, memory_limit: int | None = None,
                  system: str | None = None) -> pd.DataFrame:
    """Every configuration (see module doc); one row each, in a fixed order. A worker whose
    resident size passes ``memory_limit`` bytes (None: half the machine's memory over the
    workers) is ended and its configuration recorded as ``memory``. With ``system`` (a system of
    :mod:`mpcbench.systems`) the steps are its linear MPC's flight and the horizon is the OCP's
    (its inputs free at every stage: ``N_c = N_p`` only)."""
    import concurrent.futures as cf

    import pandas as pd

    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import available_solvers, solver_class
    from mpcbench.bench.supervised import UserInterrupt, new_pool
    from mpcbench.study.executors import default_memory_limit, watched, worker_threads

    if backends is None:  # the native exact backends (the qpsolvers adapters repeat them)
        backends = [n for n in available_solvers() if solver_class(n).kind is Kind.EXACT_QP
                    and ":" not in n]
    inputs, jobs = _jobs(list(backends), horizons, steps, system)
    # a chain: one (backend, N_c mode, formulation) over increasing N_p, run one after another
    chains: dict[tuple[str, str, str], list[tuple[str, int, str, str]]] = {}
    for job in jobs:
        chains.setdefault((job[0], job[2], job[3]), []).append(job)
    for chain in chains.values():
        chain.sort(key=lambda j: j[1])
    done: dict[tuple[str, int, str, str], dict] = {}
    limit = default_memory_limit(workers) if memory_limit is None else memory_limit
    threads = worker_threads(workers)
    threads.__enter__()
    # workers that ignore Ctrl-C (it is the command's: it ends them) and watch their memory
    pool, _ = new_pool(limit, workers=workers)
    ui = UserInterrupt()
    try:
        ui.__enter__()

        def submit(job):
            return pool.schedule(watched, args=(_config, *job, inputs, cap, system),
                                 timeout=cap + KILL_GRACE)

        pending = {submit(chain[0]): (key, 0) for key, chain in chains.items()}
        while pending:
            finished, _ = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            ui.check()  # the user's Ctrl-C, also where its KeyboardInterrupt was lost
            for fut in finished:
                key, i = pending.pop(fut)
                job = chains[key][i]
                row = _result(fut, job, steps, cap, limit)
                done[job] = row
                if progress is not None:
                    progress(row)
                rest = chains[key][i + 1:]
                if not rest:
                    continue
                if row.get("status") == "ok":
                    pending[submit(rest[0])] = (key, i + 1)
                    continue
                for later in rest:  # a larger horizon is not cheaper: recorded, not run
                    done[later] = {**_row(*later, steps), "steps_done": 0,
                                   "status": f"skipped: N_p = {job[1]} did not finish "
                                             f"({str(row.get('status')).split(':')[0]})"}
                    if progress is not None:
                        progress(done[later])
    except BaseException:
        pool.stop()  # a Ctrl-C: end the workers now; the rows given to progress stand
        raise
    finally:
        ui.__exit__()
        pool.close()
        pool.join()
        threads.__exit__(None, None, None)
    df = pd.DataFrame([done[job] for job in jobs])
    for c in MEASURED:  # a configuration that failed has none of them: NaN, so that a sweep in
        if c not in df:  # which every configuration failed still fits, tabulates and plots
            df[c] = np.nan
    return df


def _result(fut, job: tuple[str, int, str, str], steps: int, cap: float,
            memory_limit: int | None = None) -> dict:
    """A finished configuration's row, or the row of a worker that was ended or died."""
    from mpcbench.bench.supervised import failure

    # the worker's exception as a value: a KeyboardInterrupt raised by a backend in the worker
    # is that configuration's error, not the user's Ctrl-C (which the worker ignores)
    exc = fut.exception()
    if exc is None:
        return fut.result()
    why, _ = failure(exc, memory_limit,
                     f"killed: one step outlived the {cap:g} s budget by {KILL_GRACE:g} s")
    return {**_row(*job, steps), "steps_done": 0, "status": why}


def fit_exponents(df: pd.DataFrame, column: str = "step_median_us") -> pd.DataFrame:
    """Growth exponent of ``column`` in N_p per (backend, formulation, nc), over the horizons
    with a measured time (at least three; else NaN)."""
    import pandas as pd  # here: the command line imports this module for its defaults

    out = []
    for (b, f, nc), g in df.groupby(["backend", "formulation", "nc"], sort=True):
        g = g[np.isfinite(g.get(column, pd.Series(dtype=float)).astype(float))]
        g = g[g["steps_done"].fillna(0) >= 1] if "steps_done" in g else g
        k = math.nan
        if len(g) >= 3:
            k = float(np.polyfit(np.log(g["Np"].astype(float)), np.log(g[column].astype(float)),
                                 1)[0])
        full = df[(df.backend == b) & (df.formulation == f) & (df.nc == nc)]
        out.append({"backend": b, "formulation": f, "nc": nc, "exponent": k,
                    "horizons_fitted": len(g), "horizons": len(full),
                    "largest_ok_Np": int(full[full.status == "ok"]["Np"].max())
                    if (full.status == "ok").any() else 0})
    return pd.DataFrame(out)


def crossovers(df: pd.DataFrame) -> pd.DataFrame:
    """Per backend and nc: the smallest N_p from which the sparse step is faster than the
    condensed one at every larger horizon measured (NaN: never, within the horizons run)."""
    import pandas as pd

    out = []
    for (b, nc), g in df.groupby(["backend", "nc"], sort=True):
        t = g.pivot_table(index="Np", columns="formulation", values="step_median_us")
        if not {"condensed", "sparse"} <= set(t.columns):
            continue
        faster = (t["sparse"] < t["condensed"]) | (t["condensed"].isna() & t["sparse"].notna())
        cross = math.nan
        for Np in sorted(t.index, reverse=True):
            if not faster.loc[Np]:
                break
            cross = Np
        out.append({"backend": b, "nc": nc, "sparse_faster_from_Np": cross})
    return pd.DataFrame(out)


def format_horizon(df: pd.DataFrame, fits: pd.DataFrame, cross: pd.DataFrame, *, steps: int,
                   cap: float) -> str:
    """The markdown report: per-configuration table, exponents, crossovers."""
    import pandas as pd
    from tabulate import tabulate

    cols = ["backend", "formulation", "nc", "Np", "Nc", "n", "m", "qp_bytes", "steps_done",
            "status", "failures", "build_median_us", "solve_median_us", "step_median_us",
            "step_p95_us"]
    t = df.reindex(columns=cols)
    sparse = df[(df.formulation == "sparse") & df.get("build_median_us", pd.Series(
        dtype=float)).notna()] if "build_median_us" in df else df.iloc[:0]
    per_stage = ""
    if len(sparse):
        big = sparse[sparse.Np == sparse.Np.max()]
        per = (big["build_median_us"] / big["Np"]).median()
        per_stage = marked(f"Sparse build per stage: {per:.2f} us at N_p = {int(big.Np.max())} "
                           f"(median over backends and N_c; target <= 5 us).", per, 5.0)
    best = []
    # a configuration ranks only if it finished and every step's answer was usable (a backend
    # that fails fast is not fast: on the AFTI-16's condensed QP at N_p = 200 every answer fails)
    ok = df[(df["status"] == "ok") & (df["failures"].fillna(1) == 0)] \
        if {"status", "failures"} <= set(df.columns) else df.iloc[:0]
    for (nc, Np), g in ok.groupby(["nc", "Np"], sort=True):
        r = g.loc[g["step_median_us"].idxmin()]
        best.append({"nc": nc, "Np": Np, "fastest": f"{r.backend} ({r.formulation})",
                     "step_median_us": r.step_median_us})
    lines = [f"# Horizon scaling (open loop, {steps} recorded steps per configuration, "
             f"budget {cap:g} s each)", "",
             "Median MPC step = QP build + warm solve, in us; `qp_bytes`: one QP's arrays. "
             "`time_limit`: the budget ran out after `steps_done` steps (medians over those).", "",
             "## Growth exponents (median step time ~ N_p^k)", "",
             tabulate(fits, headers="keys", tablefmt="github", showindex=False,
                      floatfmt=".2f"), "",
             per_stage, "",
             "## The fastest backend and formulation per horizon", "",
             "Among the configurations that finished with no failed step.", "",
             tabulate(pd.DataFrame(best), headers="keys", tablefmt="github", showindex=False,
                      floatfmt=".4g"), "",
             "## Condensed/sparse crossover", "",
             "The smallest N_p from which the sparse formulation's step is faster than the "
             "condensed one at every larger horizon run (empty: never).", "",
             tabulate(cross, headers="keys", tablefmt="github", showindex=False), "",
             "## Every configuration", "",
             tabulate(t, headers="keys", tablefmt="github", showindex=False, floatfmt=".4g"), ""]
    return "\n".join(lines)
