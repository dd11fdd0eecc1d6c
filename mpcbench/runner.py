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
import math
import os
import platform
import subprocess
import sys
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

from .study import RunSpec, Study

__all__ = ["run_study", "execute_run", "read_runs", "provenance", "build_controller", "ID_COLUMNS"]

ID_COLUMNS = ["run_id", "controller", "preset", "backend", "scenario", "seed"]
TIMING_COLUMNS = ("wall_time", "solve_time_mean", "solve_time_median", "solve_time_p95", "solve_time_max",
                  "deadline_misses", "deadline_miss_rate")
TRACE_RATE = 100.0  # Hz of the stored trajectories (for figures)


# ------------------------------------------------------------ building a run
def _scenario_objects(spec: RunSpec):
    from .disturbances import make_disturbance
    from .params import QuadrotorParams
    from .references import make_reference

    sc = spec.scenario
    r = dict(sc.reference)
    ref = make_reference(r.pop("name"), **r)
    d = dict(sc.disturbance)
    dist = make_disturbance(d.pop("name"), **d)
    plant = QuadrotorParams(**sc.plant)
    believed = plant.scaled(mass=sc.belief.get("mass", 1.0), inertia=sc.belief.get("inertia", 1.0))
    return ref, dist, plant, believed


def build_controller(spec: RunSpec, believed):
    """The controller of one grid point."""
    from .params import SMCGains

    import dataclasses

    sw = spec.scenario.switching
    overrides = dict(spec.scenario.gains)
    gains = (SMCGains.seed if spec.preset == "seed" else SMCGains.tuned)(switching=sw, **overrides)
    options = dict(spec.options)
    if spec.stochastic and "seed" not in options:
        options["seed"] = spec.seed
    if spec.controller == "smc":
        from .controllers import StandaloneSMC

        return StandaloneSMC(believed=believed, gains=gains)
    if spec.controller == "mpc-smc":
        from .backend import Kind
        from .cascade import PRESETS, make_mpc_smc
        from .registry import solver_class

        gains = dataclasses.replace(PRESETS[spec.preset].gains, switching=sw, **overrides)
        score = None
        if solver_class(spec.backend).kind is not Kind.EXACT_QP:
            score = _exact_reference()
        return make_mpc_smc(preset=spec.preset, backend=spec.backend, believed=believed, gains=gains,
                            score_against=score, **options)
    if spec.controller == "nmpc":
        from solvers.nmpc import make_nmpc

        method = {"nmpc-rti": "rti", "nmpc-ipopt": "ipopt"}[spec.backend]
        return make_nmpc(method=method, believed=believed, **options)
    raise ValueError(f"unknown controller type {spec.controller!r}")


def _exact_reference() -> str:
    """The exact backend that scores non-exact ones (the first installed of a fixed list)."""
    from .registry import available_solvers

    names = available_solvers()
    for n in ("daqp", "proxqp", "clarabel", "osqp"):
        if n in names:
            return n
    raise RuntimeError("no exact QP backend installed to score against")


def _trace(log, rate: float = TRACE_RATE) -> dict[str, np.ndarray]:
    step = max(1, int(round(1.0 / (rate * log.dt))))
    s = slice(None, None, step)
    out = {"t": log.t[s], "pos": log.state[s, :3], "att": log.state[s, 3:6], "ref": log.reference.pos[s],
           "outer_t": log.outer_t, "solve_time": log.solve_time}
    for k, v in log.info.items():
        out[f"info_{k}"] = v
    return out


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run one grid point; never raises. Returns ``{"row": {...}, "trace": {...}}``."""
    from .metrics import compute_metrics
    from .simulate import simulate

    row: dict[str, Any] = dict(spec.key())
    t0 = time.perf_counter()
    trace: dict[str, np.ndarray] = {}
    try:
        ref, dist, plant, believed = _scenario_objects(spec)
        controller = build_controller(spec, believed)
        log = simulate(controller, ref, plant=plant, disturbance=dist, duration=spec.duration, dt=spec.dt,
                       time_limit=spec.time_limit)
        row.update(compute_metrics(log, window=spec.window, settle_tol=spec.settle_tol, gravity=plant.gravity))
        row["reason"] = log.reason
        trace = _trace(log)
    except Exception as exc:  # noqa: BLE001 - a failing run is a result
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=5))
    row["wall_time"] = time.perf_counter() - t0
    return {"row": row, "trace": trace}


# ------------------------------------------------------------------- storage
def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _parse_row(text: str | bytes) -> dict:
    return {k: (float(v) if v in ("inf", "-inf") else v) for k, v in json.loads(text).items()}


def _load_rows(out: Path) -> dict[str, dict]:
    """The stored rows under ``out/runs`` by run id."""
    rows = {}
    for p in sorted((out / "runs").glob("*.json")):
        try:
            row = _parse_row(p.read_text())
        except (json.JSONDecodeError, OSError):
            continue  # a torn file cannot exist (rename is atomic), but never trust the disk blindly
        rows[row["run_id"]] = row
    return rows


def _runs_table(rows: dict[str, dict]) -> pd.DataFrame:
    if not rows:
        return pd.DataFrame(columns=ID_COLUMNS)
    df = pd.DataFrame(list(rows.values()))
    first = [c for c in ID_COLUMNS + ["status", "reason"] if c in df.columns]
    df = df[first + sorted(c for c in df.columns if c not in first and c != "traceback")
            + (["traceback"] if "traceback" in df.columns else [])]
    return df.sort_values("run_id").reset_index(drop=True)


def read_runs(out: Path) -> pd.DataFrame:
    """All finished runs stored under ``out/runs`` as a table (one row per run)."""
    return _runs_table(_load_rows(Path(out)))


def _store(out: Path, result: dict, rows: dict[str, dict]) -> None:
    """Write one finished run (trace, then row, each by rename), add it to ``rows`` (the rows
    stored so far, kept in memory so that the disk is not re-read per run) and rewrite runs.csv."""
    row = result["row"]
    runs = out / "runs"
    if result["trace"]:
        import io

        buf = io.BytesIO()
        np.savez_compressed(buf, **result["trace"])
        _atomic_write(runs / f"{row['run_id']}.npz", buf.getvalue())
    data = json.dumps({k: _clean(v) for k, v in row.items()}, default=_json_default, indent=1).encode()
    _atomic_write(runs / f"{row['run_id']}.json", data)
    rows[row["run_id"]] = _parse_row(data)  # exactly what reading the file back gives
    df = _runs_table(rows)
    _atomic_write(out / "runs.csv", df.drop(columns=["traceback"], errors="ignore").to_csv(index=False).encode())


# ---------------------------------------------------------------- provenance
def _git_commit() -> str:
    here = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (sha + ("+dirty" if dirty else "")) if sha else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f" ({os.cpu_count()} logical CPUs)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} logical CPUs)"


def provenance(study: Study, workers: int, executor: str) -> dict[str, Any]:
    from importlib import metadata

    from . import __version__
    from .registry import solver_info

    libs = {}
    for dist in ("numpy", "scipy", "numba", "pandas", "casadi", "osqp", "clarabel", "proxsuite", "qpsolvers",
                 "daqp", "piqp", "quadprog", "mealpy", "dask", "distributed"):
        try:
            libs[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            libs[dist] = None
    return {
        "mpcbench_version": __version__, "git_commit": _git_commit(), "python": sys.version.split()[0],
        "platform": platform.platform(), "cpu": _cpu(), "libraries": libs,
        "backends": {i.name: i.version for i in solver_info(installed_only=True)},
        "study_file": str(study.path), "study_sha256": study.sha256, "seeds": list(study.seeds),
        "executor": executor, "workers": workers, "started": datetime.now(timezone.utc).isoformat(),
    }


# -------------------------------------------------------------------- running
def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", disable=not enabled, dynamic_ncols=True,
                desc="runs", file=sys.stderr)


def run_study(study: Study, out: Path, *, workers: int = 1, executor: str = "local", scheduler: str | None = None,
              resume: bool = False, progress: bool = True, on_result: Callable[[dict], None] | None = None
              ) -> pd.DataFrame:
    """Run every missing grid point of ``study`` into ``out`` and return the run table."""
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    specs = study.runs()
    rows = _load_rows(out) if resume else {}
    done = set(rows)
    if not resume:
        for p in (out / "runs").glob("*"):
            p.unlink()
    todo = [s for s in specs if s.run_id not in done]
    (out / "study.toml").write_text(study.text)
    prov = provenance(study, workers, executor)
    prov["resumed"] = bool(resume)
    _atomic_write(out / "provenance.json", json.dumps(prov, indent=1).encode())
    bar = _progress(len(specs), len(specs) - len(todo), progress)
    failures = 0

    def handle(result):
        nonlocal failures
        _store(out, result, rows)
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
    return _runs_table(rows)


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
                    handle({"row": {**spec.key(), "status": "error", "reason": f"worker died: {exc}"},
                            "trace": {}})
        except KeyboardInterrupt:
            for f in futures:
                f.cancel()
            raise


def _run_dask(todo: list[RunSpec], workers: int, scheduler: str | None, handle) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        from .errors import MpcbenchError

        raise MpcbenchError("--executor dask needs dask.distributed: pip install 'mpcbench[dask]'") from None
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
