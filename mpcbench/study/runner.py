"""The study runner: every grid point is an independent closed-loop run.

Runs go to a local process pool (default) or to a Dask distributed cluster.
As soon as a run ends, its row is written atomically (``runs/<id>.json`` by
write-then-rename) and ``runs.csv`` is rewritten atomically from all finished
rows, so an interrupted study (Ctrl-C, kill -9) loses nothing finished;
``resume=True`` runs only what is missing. A run that diverges, whose backend
fails or raises, or that exceeds the per-run time limit is recorded with its
status and reason, and the study goes on.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.study.provenance import provenance
from mpcbench.study.schema import RunSpec, Study
from mpcbench.study.storage import atomic_write, load_rows, runs_table, store_result, trace_of_log

__all__ = ["build_controller", "execute_run", "run_study"]


# ------------------------------------------------------------ building a run
def _scenario_objects(spec: RunSpec):
    from mpcbench.model.disturbances import make_disturbance
    from mpcbench.model.params import QuadrotorParams
    from mpcbench.model.references import make_reference

    sc = spec.scenario
    r = dict(sc.reference)
    ref = make_reference(r.pop("name"), **r)
    d = dict(sc.disturbance)
    dist = make_disturbance(d.pop("name"), **d)
    plant = QuadrotorParams(**sc.plant)
    believed = plant.scaled(mass=sc.belief.get("mass", 1.0), inertia=sc.belief.get("inertia", 1.0))
    return ref, dist, plant, believed


def build_controller(spec: RunSpec, believed):
    """The controller of one grid point, built by its controller type."""
    from mpcbench.control.registry import BuildRequest, controller_type

    ctype = controller_type(spec.controller)
    options = dict(spec.options)
    if spec.stochastic and "seed" not in options:
        options["seed"] = spec.seed
    gains = ctype.gains(spec.preset, spec.scenario.switching, spec.scenario.gains)
    return ctype.build(BuildRequest(spec.preset, spec.backend, options, gains, believed))


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run one grid point; never raises. Returns ``{"row": {...}, "trace": {...}}``."""
    from mpcbench.simulation.metrics import compute_metrics
    from mpcbench.simulation.simulate import simulate

    row: dict[str, Any] = dict(spec.key())
    t0 = time.perf_counter()
    trace: dict[str, np.ndarray] = {}
    try:
        ref, dist, plant, believed = _scenario_objects(spec)
        controller = build_controller(spec, believed)
        log = simulate(controller, ref, plant=plant, disturbance=dist, duration=spec.duration,
                       dt=spec.dt, time_limit=spec.time_limit)
        row.update(compute_metrics(log, window=spec.window, settle_tol=spec.settle_tol,
                                   gravity=plant.gravity))
        row["reason"] = log.reason
        trace = trace_of_log(log)
    except Exception as exc:  # noqa: BLE001 - a failing run is a result
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=5))
    row["wall_time"] = time.perf_counter() - t0
    return {"row": row, "trace": trace}


# -------------------------------------------------------------------- running
def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", disable=not enabled, dynamic_ncols=True,
                desc="runs", file=sys.stderr)


def run_study(study: Study, out: Path, *, workers: int = 1, executor: str = "local",
              scheduler: str | None = None, resume: bool = False, overwrite: bool = False,
              progress: bool = True, on_result: Callable[[dict], None] | None = None
              ) -> pd.DataFrame:
    """Run every missing grid point of ``study`` into ``out`` and return the run table."""
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    specs = study.runs()
    rows = load_rows(out) if resume else {}
    done = set(rows)
    if not resume:
        for p in (out / "runs").glob("*"):
            p.unlink()
    todo = [s for s in specs if s.run_id not in done]
    (out / "study.toml").write_text(study.text)
    prov = provenance(study, workers, executor)
    prov["resumed"] = bool(resume)
    atomic_write(out / "provenance.json", json.dumps(prov, indent=1).encode())
    bar = _progress(len(specs), len(specs) - len(todo), progress)
    failures = 0

    def handle(result):
        nonlocal failures
        store_result(out, result, rows)
        if result["row"].get("status") != "completed":
            failures += 1
        bar.update(1)
        bar.set_postfix(failures=failures, refresh=False)
        if on_result:
            on_result(result)

    try:
        if executor == "dask":
            _run_dask(todo, workers, scheduler, handle)
        elif workers <= 1:
            for spec in todo:
                handle(execute_run(spec))
        else:
            _run_pool(todo, workers, handle)
    finally:
        bar.close()
    return runs_table(rows)


def _run_pool(todo: Iterable[RunSpec], workers: int, handle) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no inherited solver or thread state between runs
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(execute_run, s): s for s in todo}
        try:
            for fut in cf.as_completed(futures):
                spec = futures[fut]
                try:
                    handle(fut.result())
                except cf.process.BrokenProcessPool as exc:
                    handle({"row": {**spec.key(), "status": "error",
                                    "reason": f"worker died: {exc}"}, "trace": {}})
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            raise


def _run_dask(todo: list[RunSpec], workers: int, scheduler: str | None, handle) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        from mpcbench.errors import MpcbenchError

        raise MpcbenchError("--executor dask needs dask.distributed: "
                            "pip install 'mpcbench[dask]'") from None
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        futures = client.map(execute_run, todo, pure=False)
        for fut in as_completed(futures):
            handle(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
