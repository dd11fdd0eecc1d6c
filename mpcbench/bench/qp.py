"""The open-loop QP benchmark (``mpcbench bench-qp``): qpbenchmark's view, for MPC.

1. **Record** the QP sequence of a closed-loop run: the tuned MPC-SMC cascade
   (DAQP) flies the seed's helix from rest, and at every MPC step the QP of the
   requested preset is built from the controller's state. For ``tuned`` these
   are the QPs the loop solved; for ``seed`` they are the seed's QPs (Np = Nc =
   5) at the same states, because the seed preset's own loop diverges within a
   second. The start transient makes many bounds active.
2. **Solve** the sequence with each backend, *cold* (``reset()`` before every
   call: a fresh setup, no warm start) and *warm* (one persistent backend, native
   update, warm start from the previous solution shifted by one move).
3. **Score** every answer against a high-accuracy reference
   (:func:`mpcbench.core.problems.reference_solution`, independent of the backends)
   with :func:`mpcbench.core.scoring.score`:
   relative cost gap, constraint violation, first-move error; and time it.

Reported per backend and mode: success rate (for exact backends an answer whose certificate,
the KKT residuals computed from the QP with the backend's multipliers, holds at the default
accuracy profile, :mod:`mpcbench.core.certificate`; for search backends a point with violation
<= 1e-6, whose cost gap to the certified reference is the score),
median / p95 / max wall time per call, median setup time, the median of the solver's own
time where a backend reports it (``extras["library_time"]``: qpOASES through CasADi, whose
Python call costs more than the solve; QPALM), deadline misses
against Ts, median and max cost gap, max violation, and the **shifted geometric
mean** of the wall times, ``exp(mean(log(t + s))) - s`` with ``s = 10 us``:
general QP benchmarks shift by 10 s, which flattens everything below a
millisecond; 10 us is about a tenth of the fastest MPC solves here, so it damps
timer noise without hiding differences.

Also measured, side by side in the same run: the raw native call of each native
backend on the same QPs, through the library's update API and, for DAQP, the plainest
call ``daqp.solve(H, f, A, bupper, blower, sense)``: mpcbench's wrapper cost in us and as a
ratio against both (:func:`mpcbench.bench.raw_calls.measure_overhead`); the full MPC
step (QP build + solve) of the fastest exact backend; and what one certificate costs
(:func:`mpcbench.bench.raw_calls.certificate_cost`, target 5 us).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.backends.base import Kind
from mpcbench.bench.recorded import (
    RecordedSequence,
    export_qpsolvers,
    record_qps,
    record_system_qps,
)
from mpcbench.bench.targets import marked
from mpcbench.core.scoring import score

__all__ = ["KILL_GRACE", "SHIFT", "RecordedSequence", "bench_qp", "export_qpsolvers", "record_qps",
           "record_system_qps", "shifted_geomean"]

SHIFT = 1e-5  # s, shift of the geometric mean


def shifted_geomean(t, shift: float = SHIFT) -> float:
    """Shifted geometric mean ``exp(mean(log(t + shift))) - shift`` of non-negative values (times
    in s, or residuals), computed as ``shift * expm1(mean(log1p(t / shift)))``: the same number
    without the cancellation that makes the plain formula round values far below the shift to
    zero or below it."""
    t = np.asarray(t, dtype=float)
    t = t[np.isfinite(t)]
    if t.size == 0:
        return math.nan
    return float(shift * np.expm1(np.mean(np.log1p(t / shift))))


def _solve_sequence(backend, seq: RecordedSequence, warm: bool, limit: float | None = None):
    """Every QP of ``seq`` solved (cold: ``reset()`` before each), one row per solve; in a
    supervised worker each solve moves the deadline ``limit`` s on."""
    from mpcbench.bench.supervised import allow

    rows = []
    x_prev: np.ndarray | None = None
    backend.reset()
    for qp, x_ref in zip(seq.qps, seq.reference, strict=True):
        if not warm:
            backend.reset()
        ws = seq.shift(x_prev) if (warm and x_prev is not None) else None
        r = backend.solve(qp, warm_start=ws)
        if limit is not None:
            allow(limit)
        x_prev = r.x if r.ok else None
        s = score(qp, r.x, x_ref, seq.n_first)
        gap, fme = (s.cost_gap, s.first_move_error) if r.ok else (math.nan, math.nan)
        rows.append((r.wall_time, r.setup_time, r.solve_time,
                     float(r.extras.get("library_time", math.nan)), r.status.value, r.ok, gap,
                     r.violation, fme, bool(r.ok and r.certified)))
    return pd.DataFrame(rows, columns=["wall", "setup", "solve", "library", "status", "ok", "gap",
                                       "violation", "fme", "certified"])


def _summarise(name, kind, mode, df, ts):
    exact = kind is Kind.EXACT_QP
    # an exact backend's answer succeeds when its certificate holds (at the default profile);
    # a search backend's when it keeps within 1e-6 of the constraints (its gap is a score)
    good = df["ok"] & (df["certified"] if exact else (df["violation"] <= 1e-6))
    w = df["wall"]
    return {
        "backend": name, "kind": kind.value, "mode": mode, "qps": len(df),
        "success_rate": float(good.mean()), "median_us": 1e6 * float(w.median()),
        "p95_us": 1e6 * float(w.quantile(0.95)), "max_us": 1e6 * float(w.max()),
        "shifted_geomean_us": 1e6 * shifted_geomean(w),
        "setup_median_us": 1e6 * float(df["setup"].median()),
        "library_median_us": 1e6 * float(df["library"].median()),
        "deadline_misses": int((w > ts).sum()), "gap_median": float(df["gap"].median()),
        "gap_max": float(df["gap"].max()), "violation_max": float(df["violation"].max()),
        "first_move_error_max": float(df["fme"].max()),
    }


#: seconds a seed-sequence solve may outlive ``time_limit`` before its worker is ended
KILL_GRACE = 5.0


def _bench_backend(name: str, seq: RecordedSequence | None, warmup: int, include_raw: bool,
                   time_limit: float) -> tuple[list[dict], dict | None, dict | None]:
    """One backend's rows: its table rows (cold and warm), its raw-call overhead row and its
    full-step row (None where not measured). In a supervised worker ``seq`` is the worker's
    payload; every solve moves the worker's deadline (:func:`supervised.allow`)."""
    from mpcbench.backends.registry import get_solver, solver_class
    from mpcbench.bench import supervised
    from mpcbench.bench.raw_calls import measure_overhead
    from mpcbench.study.executors import WARM_UP_LIMIT

    seq = seq if seq is not None else supervised.payload()
    assert seq is not None
    limit = time_limit + KILL_GRACE
    cls = solver_class(name)
    b = get_solver(name)
    warm_seq = RecordedSequence(seq.preset, seq.qps[:warmup], seq.inputs[:warmup],
                                seq.reference[:warmup], seq.sample_time)
    supervised.allow(WARM_UP_LIMIT)  # the first solve: compilation into an empty numba cache
    _solve_sequence(b, warm_seq, True, limit)  # compile / first-call costs out of the timing
    modes = ("cold", "warm") if cls.kind is Kind.EXACT_QP else ("warm",)
    rows = [{**_summarise(name, cls.kind, mode, _solve_sequence(b, seq, mode == "warm", limit),
                          seq.sample_time), "lost": ""} for mode in modes]
    over = step = None
    if cls.kind is Kind.EXACT_QP:
        step = _full_step(name, seq, limit)
        if include_raw:
            supervised.allow(WARM_UP_LIMIT)  # the raw calls: several passes, no solve hook
            over = measure_overhead(name, b, seq.qps)
    return rows, over, step


def _lost_rows(name: str, seq: RecordedSequence, reason: str) -> list[dict]:
    """The table row of a backend whose worker was lost: its reason, no measurement."""
    from mpcbench.backends.registry import solver_class

    try:
        kind = solver_class(name).kind
    except Exception:  # noqa: BLE001 - named in the row
        kind = Kind.EXACT_QP
    return [{"backend": name, "kind": kind.value, "mode": "-", "qps": len(seq.qps),
             "success_rate": 0.0, "lost": reason}]


def bench_qp(seq: RecordedSequence, names: list[str] | None = None, *, warmup: int = 20,
             include_raw: bool = True, isolate: bool = False, time_limit: float = 10.0,
             on_backend=None, memory_limit: int | None = None
             ) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Solve ``seq`` with every backend in ``names`` (default: every installed QP backend).

    Returns ``(table, overhead, step)``: the per-backend/mode table, the raw-call overhead
    table for native backends, and the full-MPC-step timing of each exact backend. With
    ``isolate`` (the command line) each backend runs in a supervised worker process
    (:mod:`mpcbench.bench.supervised`): a crash, a solve that does not return within
    ``time_limit`` + :data:`KILL_GRACE` s, the memory limit (``memory_limit`` bytes resident,
    None: half the machine's memory) or an exception (a KeyboardInterrupt
    included) costs that backend only, recorded in the table's ``lost`` column.
    ``on_backend(table, overhead, step)`` is called with the tables so far after each backend.
    """
    from mpcbench.backends.registry import available_solvers, solver_class

    if names is None:
        names = [n for n in available_solvers()
                 if solver_class(n).kind in (Kind.EXACT_QP, Kind.METAHEURISTIC)
                 and not n.startswith("mealpy:")]
    rows: list[dict] = []
    over: list[dict] = []
    steps: list[dict] = []

    def keep(got: tuple[list[dict], dict | None, dict | None]) -> None:
        rows.extend(got[0])
        if got[1] is not None:
            over.append(got[1])
        if got[2] is not None:
            steps.append(got[2])
        if on_backend is not None:
            on_backend(*_tables(rows, over, steps))

    if not isolate:
        for name in names:
            keep(_bench_backend(name, seq, warmup, include_raw, time_limit))
    else:
        _supervised(seq, names, warmup, include_raw, time_limit, keep, memory_limit)
    from mpcbench.bench.raw_calls import certificate_cost

    cert = certificate_cost(seq)
    if cert is not None:
        steps.append(cert)
    return _tables(rows, over, steps)


def _tables(rows, over, steps) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    table, overhead = pd.DataFrame(rows), pd.DataFrame(over)
    if len(overhead):  # the plainest call's columns (DAQP's only) before the target
        last = ["target", "verdict"]
        overhead = overhead[[c for c in overhead.columns if c not in last] + last]
    return table, overhead, pd.DataFrame(steps)


def _supervised(seq, names, warmup, include_raw, time_limit, keep, memory) -> None:
    from mpcbench.bench import supervised
    from mpcbench.study.executors import WARM_UP_LIMIT, default_memory_limit, watched

    memory = default_memory_limit(1) if memory is None else memory
    pool, deadline = supervised.new_pool(memory, payload=seq)
    try:
        with supervised.UserInterrupt() as ui:
            for name in names:
                fut = pool.schedule(watched, args=(_bench_backend, name, None, warmup,
                                                   include_raw, time_limit))
                try:
                    keep(supervised.wait(fut, deadline, memory, first=WARM_UP_LIMIT,
                                         interrupt=ui))
                except supervised.Lost as lost:
                    ui.check()  # a KeyboardInterrupt taken for the backend's: the user's
                    keep((_lost_rows(name, seq, lost.reason), None, None))
    except BaseException:
        pool.stop()  # a Ctrl-C: end the worker now; what finished stands
        raise
    finally:
        pool.close()
        pool.join()


def _full_step(name: str, seq: RecordedSequence, limit: float | None = None) -> dict:
    """QP build + warm solve per MPC step, as the cascade does it (trusted build path)."""
    from mpcbench.backends.registry import get_solver
    from mpcbench.bench.supervised import allow
    from mpcbench.control.cascade import PRESETS
    from mpcbench.control.mpc.builder import QPBuilder

    if seq.system is not None:
        from mpcbench.core.ocp import Poser

        builder: Any = Poser(seq.formulation)
        build = builder.build
    else:
        builder = QPBuilder(PRESETS[seq.preset].mpc, validate=False)

        def build(args):
            return builder.build(*args)
    b = get_solver(name)
    for args in seq.inputs[:20]:
        b.solve(build(args))
        if limit is not None:
            allow(limit)
    b.reset()
    builder.reset()
    times, builds, solved = [], [], 0
    x_prev: np.ndarray | None = None
    for args in seq.inputs:
        t0 = time.perf_counter()
        qp = build(args)
        t1 = time.perf_counter()
        ws = seq.shift(x_prev) if x_prev is not None else None
        r = b.solve(qp, warm_start=ws)
        t2 = time.perf_counter()
        if limit is not None:
            allow(limit)
        x_prev = r.x if r.ok else None
        solved += bool(r.ok and r.certified)
        times.append(t2 - t0)
        builds.append(t1 - t0)
    return {"backend": name, "step_median_us": 1e6 * float(np.median(times)),
            "step_p95_us": 1e6 * float(np.percentile(times, 95)),
            "build_median_us": 1e6 * float(np.median(builds)),
            "certified": solved / max(1, len(times)), "target": "fastest <= 100"}


def format_report(seq: RecordedSequence, table, overhead, steps) -> str:
    what = f"preset '{seq.preset}'" if seq.system is None else \
        f"system '{seq.system}', {seq.formulation} (the linear MPC's flight with DAQP)"
    lines = [f"# bench-qp: {len(seq.qps)} consecutive MPC QPs, {what} "
             f"({seq.qps[0].n} variables, {seq.qps[0].m} rows; constraints active at the optimum "
             f"in {100 * seq.active_fraction:.0f} % of them), Ts = {1e3 * seq.sample_time:g} ms",
             "", f"Shifted geometric mean: shift {SHIFT * 1e6:g} us. Times in microseconds; "
             "library_median_us: the solver's own time as the library reports it (NaN: not "
             "reported), so wall minus library is the cost of the call around it.", ""]
    lost = (table["lost"].fillna("").astype(bool) if "lost" in table
            else pd.Series(False, index=table.index))
    measured = table[~lost].drop(columns=["lost"], errors="ignore")
    lines += [measured.to_markdown(index=False, floatfmt=".3g") if len(measured)
              else "No backend finished.", ""]
    if lost.any():
        lines += ["Backends that did not finish (each in its own supervised worker):", "",
                  *(f"- {r.backend}: {r.lost}" for r in table[lost].itertuples()), ""]
    if len(overhead):
        lines += ["## mpcbench call against the raw native calls", "",
                  "`backend.solve(qp)` (warm: the backend's state, no warm-start point) against "
                  "the library's update API (set up once, update, solve) and, for DAQP, the "
                  "plainest call `daqp.solve(H, f, A, bupper, blower, sense)`, each timed from "
                  "call to return, interleaved QP by QP in every order, the sequence solved "
                  "`repeats` times: medians over the QPs, median over the passes; wrapper = "
                  "mpcbench's median minus the reference's (worst pass beside it).", "",
                  overhead.to_markdown(index=False, floatfmt=".3g"), ""]
    is_cert = (steps["backend"].str.startswith("certificate") if len(steps)
               else pd.Series(dtype=bool))
    cert, steps = (steps[is_cert], steps[~is_cert]) if len(steps) else (steps, steps)
    if len(steps):
        # the fastest among the backends whose every step's answer holds its certificate (a
        # backend that fails fast is not fast)
        good = steps[steps["certified"] >= 1.0] if "certified" in steps else steps
        fastest = float(good["step_median_us"].min()) if len(good) else math.nan
        best = (f"fastest: {good.sort_values('step_median_us').iloc[0]['backend']} at "
                f"{fastest:.0f} us median" if len(good)
                else "fastest: none (no backend's answers all held their certificates)")
        lines += ["## Full MPC step (QP build + warm solve)", "",
                  "certified: the fraction of the steps whose answer holds its certificate.", "",
                  steps.to_markdown(index=False, floatfmt=".3g"), "",
                  marked(f"{best} (target <= 100 us)", fastest, 100.0), ""]
    if len(cert):
        us = float(cert["step_median_us"].iloc[0])
        lines += ["## Certificate (KKT residuals from the QP, outside every timed solve)", "",
                  marked(f"certificate: {us:.2f} us median per answer (target <= 5 us)", us,
                         5.0), ""]
    return "\n".join(lines)
