"""The study runner: every grid point is an independent closed-loop run.

Runs go to supervised local worker processes (default), a Dask cluster or the calling process
(:mod:`mpcbench.study.executors`). As soon as a run ends, its record is written atomically
(``runs/<id>.json`` by write-then-rename) and ``runs.csv`` is rewritten from all records, so an
interrupted study (Ctrl-C, SIGTERM, kill -9) loses nothing finished (a signal while a run is
being stored is raised once its record and runs.csv are written: :mod:`.interrupts`). A run that
diverges, whose backend fails, raises or crashes its process, or that exceeds its time limit is
recorded with its status and reason, and the study goes on.

What a directory holds is never lost or reused without being asked: a directory with stored
runs is refused unless ``resume`` (run only the missing ones) or ``overwrite`` (delete them and
start again) is given; ``resume`` refuses a directory of another study, and every stored run
whose full definition (its :class:`~mpcbench.study.schema.RunSpec`: duration, dt, window,
gains, options, scenario, seed) differs from the study's, naming the difference; a record that
cannot be read is named and run again. A lock keeps a second runner out of the directory.

Each worker runs every (controller, preset, backend) once for a few controller steps before its
first timed run of it (:func:`warm_up`), so that numba's compilation or cache load and the
first-call costs of solver libraries never fall inside a timed step.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
import tomllib
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.errors import MpcbenchError, StudyError
from mpcbench.study.interrupts import Interrupts
from mpcbench.study.provenance import provenance
from mpcbench.study.schema import QUADROTOR, RunSpec, Study
from mpcbench.study.storage import (
    RunsIndex,
    atomic_write,
    clean_temporary,
    load_store,
    runs_table,
    store_result,
    study_lock,
    trace_of_log,
)
from mpcbench.study.system_runs import fly_system, system_run

__all__ = ["WARM_UP_STEPS", "build_controller", "execute_run", "run_study", "spec_dict",
           "spec_hash", "warm_up"]

#: controller steps of the untimed warm-up run of each (controller, preset, backend) per process
WARM_UP_STEPS = 3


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
    plant = QuadrotorParams(**sc.airframe)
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
    return ctype.build(BuildRequest(spec.preset, spec.backend, options, gains, believed,
                                    spec.scenario.coordinates))


def spec_dict(spec: RunSpec) -> dict[str, Any]:
    """Everything that defines a run, as plain JSON data (what its record stores). The label of a
    run outside a sweep (empty: its backend's name) is left out, as runs were defined before
    sweeps existed, so that their fingerprints stay what they were."""
    d = dataclasses.asdict(spec)
    if not d.get("label"):
        d.pop("label", None)
    sc = d["scenario"]
    for key in ("sensors", "system_params", "duration"):  # scenario keys added later: absent
        if not sc.get(key):  # when unused, as before
            sc.pop(key, None)
    if sc.get("system") == QUADROTOR:
        sc.pop("system")
    return json.loads(json.dumps(d, sort_keys=True, default=list))


def spec_hash(spec: RunSpec) -> str:
    """A fingerprint of :func:`spec_dict`: equal exactly when the runs are defined alike."""
    return hashlib.sha256(json.dumps(spec_dict(spec), sort_keys=True).encode()).hexdigest()


def _sensor_model(spec: RunSpec):
    from mpcbench.model.sensors import SensorModel

    return SensorModel.from_dict(spec.scenario.sensors) if spec.scenario.sensors else None


def _plant_model(spec: RunSpec, plant):
    """The scenario's external plant (``plant.model``, a registered plant of the quadrotor),
    built for the airframe ``plant``; None for mpcbench's own plant."""
    p = spec.scenario.plant
    if "model" not in p:
        return None
    from mpcbench.systems.quadrotor import Quadrotor

    return Quadrotor.plants[p["model"]].build(plant, p)


def _simulate(spec: RunSpec, duration: float | None = None):
    """Build the run's scenario and controller and fly it; ``(log, plant)``."""
    from mpcbench.simulation.simulate import simulate

    ref, dist, plant, believed = _scenario_objects(spec)
    controller = build_controller(spec, believed)
    sensors = _sensor_model(spec)
    log = simulate(controller, ref, plant=plant, disturbance=dist,
                   dt=spec.scenario.plant_dt(spec.dt),
                   duration=spec.duration if duration is None else duration,
                   time_limit=None if duration is not None else spec.time_limit,
                   sensors=sensors, seed=spec.seed, plant_model=_plant_model(spec, plant))
    return log, plant


_WARMED: set[tuple] = set()


def warm_key(spec: RunSpec) -> tuple:
    """What a warm-up covers: the controller type, preset, backend and the values of the
    controller's settings that select other code (``ControllerType.code_settings``: warmed with
    the condensed form only, the first sparse run of ``riccati`` loaded its compiled recursion
    inside the timed run)."""
    from mpcbench.control.registry import controller_type

    try:
        names = controller_type(spec.controller).code_settings
    except Exception:  # noqa: BLE001 - an unknown type fails in the run itself
        names = ()
    return (spec.controller, spec.preset, spec.backend, spec.scenario.system,
            tuple((k, str(spec.options[k])) for k in names if k in spec.options))


def _warm_spec(spec: RunSpec) -> RunSpec:
    """``spec`` with the controller's settings that only change sizes set to its type's
    ``warm_settings`` (the smallest sizes; a warm-up compiles code: at N_p = 400 with
    N_c = N_p, or on the sparse form at N_p = 100, its three steps took minutes with a dense
    solver)."""
    from mpcbench.control.registry import controller_type

    try:
        ct = controller_type(spec.controller)
    except Exception:  # noqa: BLE001 - an unknown type fails in the run itself
        return spec
    keep = {k: v for k, v in spec.options.items()
            if k not in ct.settings or k in ct.code_settings}
    return dataclasses.replace(spec, options={**keep, **ct.warm_settings})


def warm_up(spec: RunSpec) -> None:
    """Fly ``spec``'s controller for :data:`WARM_UP_STEPS` steps, untimed, once per process and
    :func:`warm_key`: compiles (or loads from numba's cache) every kernel it uses and pays the
    solver libraries' first-call costs outside the timed run. Sizes (horizons) are the smallest
    (:func:`_warm_spec`): the kernels do not depend on them. Failures are left to the timed run
    to record."""
    key = warm_key(spec)
    if key in _WARMED:
        return
    _WARMED.add(key)
    spec = _warm_spec(spec)
    try:
        if not spec.scenario.quadrotor:
            period = system_run(spec)[1].period
            fly_system(spec, duration=WARM_UP_STEPS * period)
            return
        believed = _scenario_objects(spec)[3]
        period = build_controller(spec, believed).period
        _simulate(spec, duration=WARM_UP_STEPS * period)
    except Exception:  # noqa: BLE001 - the timed run records what fails
        pass


def execute_run(spec: RunSpec, inline: bool = False) -> dict[str, Any]:
    """Run one grid point; returns ``{"row": {...}, "trace": {...}}`` and never raises, except a
    KeyboardInterrupt with ``inline`` (in the calling process it is the user's Ctrl-C; in a worker,
    which ignores SIGINT, it can only come from the code under test and is recorded)."""
    from mpcbench.simulation.metrics import compute_metrics

    row: dict[str, Any] = dict(spec.key())
    trace: dict[str, np.ndarray] = {}
    warm_up(spec)
    t0 = time.perf_counter()
    try:
        if spec.scenario.quadrotor:
            log, plant = _simulate(spec)
            row.update(compute_metrics(log, window=spec.window, settle_tol=spec.settle_tol,
                                       gravity=plant.gravity))
        else:
            log, metrics = fly_system(spec)
            row.update(metrics)
        row["reason"] = log.reason
        messages = getattr(log, "failure_messages", None)
        if messages:
            row["failure_messages"] = [str(m) for m in messages]
        trace = trace_of_log(log)
    except Exception as exc:  # noqa: BLE001 - a failing run is a result
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=5))
    except (SystemExit, KeyboardInterrupt) as exc:
        if inline and isinstance(exc, KeyboardInterrupt):
            raise
        row.update(status="error", reason=f"{type(exc).__name__} raised inside the run: {exc}",
                   traceback=traceback.format_exc(limit=5))
    row["wall_time"] = time.perf_counter() - t0
    if isinstance(row.get("t_end"), float) and row["wall_time"] > 0:
        row["real_time_factor"] = row["t_end"] / row["wall_time"]
    row["spec_hash"] = spec_hash(spec)
    row["spec"] = spec_dict(spec)
    return {"row": row, "trace": trace}


# -------------------------------------------------------------------- running
def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", disable=not enabled, dynamic_ncols=True,
                desc="runs", file=sys.stderr)


def _difference(stored: dict[str, Any], current: dict[str, Any], prefix: str = "") -> str:
    """The first field in which two spec dicts differ, as ``key: old -> new``."""
    for key in sorted(set(stored) | set(current)):
        a, b = stored.get(key, "<absent>"), current.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            inner = _difference(a, b, f"{prefix}{key}.")
            if inner:
                return inner
        elif a != b:
            return f"{prefix}{key}: {a!r} -> {b!r}"
    return ""


def _stored_study_name(out: Path) -> str | None:
    try:
        return str(tomllib.loads((out / "study.toml").read_text())["study"]["name"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _check_store(out: Path, study: Study, specs: list[RunSpec], stored: dict[str, dict],
                 corrupt: list[str], resume: bool, overwrite: bool) -> None:
    """Refuse what would lose or silently reuse stored runs (see the module docstring)."""
    if not (stored or corrupt) or overwrite:
        return
    if not resume:
        raise StudyError(f"{out}: holds {len(stored) + len(corrupt)} stored runs; give --resume "
                         f"to run only the missing ones, or --overwrite to delete them and start "
                         f"again")
    name = _stored_study_name(out)
    if name is not None and name != study.name:
        raise StudyError(f"{out}: holds the runs of study '{name}', not of '{study.name}'; "
                         f"resume that study there, or choose another --out")
    current = {s.run_id: s for s in specs}
    for run_id, row in sorted(stored.items()):
        spec = current.get(run_id)
        if spec is None:
            raise StudyError(f"{out}: stored run {run_id} is not in the study any more; "
                             f"--overwrite to start again, or another --out")
        if row.get("spec_hash") != spec_hash(spec):
            diff = (_difference(row["spec"], spec_dict(spec)) if isinstance(row.get("spec"), dict)
                    else "stored without its definition (by an older mpcbench)")
            raise StudyError(f"{out}: stored run {run_id} was defined otherwise ({diff}); "
                             f"--overwrite to run the study again, or another --out")


def _run(todo: list[RunSpec], executor: str, workers: int, scheduler: str | None, handle,
         memory_limit: int | None) -> None:
    from mpcbench.study import executors

    if executor == "dask":
        executors.run_dask(todo, workers, scheduler, handle, memory_limit=memory_limit)
    elif executor == "inline":
        executors.run_inline(todo, handle)
    else:
        executors.run_local(todo, workers, handle, memory_limit=memory_limit)


def memory_limit_bytes(study: Study, workers: int, override: float | None = None) -> int | None:
    """The per-run memory limit in bytes: ``override`` (GB, ``run --memory-limit``), else the
    study's ``memory_limit``, else half the machine's memory over the workers."""
    from mpcbench.study.executors import default_memory_limit

    gb = override if override is not None else study.memory_limit
    return int(gb * 1e9) if gb is not None else default_memory_limit(workers)


def run_study(study: Study, out: Path, *, workers: int = 1, executor: str = "local",
              scheduler: str | None = None, resume: bool = False, overwrite: bool = False,
              progress: bool = True, on_result: Callable[[dict], None] | None = None,
              memory_limit: float | None = None) -> pd.DataFrame:
    """Run every grid point of ``study`` into ``out`` (with ``resume``, only those not stored yet)
    and return the run table. ``memory_limit`` (GB) overrides the study's per-run memory limit
    (local executor: a run over it is ended and recorded as ``memory``).

    Raises
    ------
    StudyError
        ``out`` holds runs and neither ``resume`` nor ``overwrite`` is given, or ``resume`` finds
        runs of another study or defined otherwise, or another runner holds ``out``.
    """
    from mpcbench.study.executors import EXECUTORS

    if executor not in EXECUTORS:
        raise MpcbenchError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if resume and overwrite:
        raise MpcbenchError("resume and overwrite: give one of them")
    out = Path(out)
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"{out}: cannot create the results directory: {exc}") from None
    specs = study.runs()
    with study_lock(out):
        clean_temporary(out)
        stored, corrupt = load_store(out)
        _check_store(out, study, specs, stored, corrupt, resume, overwrite)
        for line in corrupt:
            print(f"mpcbench run: stored run unreadable, run again: {out / 'runs'}/{line}",
                  file=sys.stderr)
        if overwrite:
            for p in (out / "runs").glob("*"):
                p.unlink()
            stored = {}
        rows = stored if resume else {}
        todo = [s for s in specs if s.run_id not in rows]
        atomic_write(out / "study.toml", study.text.encode())
        prov = provenance(study, workers, executor)
        limit = memory_limit_bytes(study, workers, memory_limit)
        prov.update(resumed=bool(resume), warm_up_steps=WARM_UP_STEPS,
                    memory_limit_gb=None if limit is None else round(limit / 1e9, 3))
        atomic_write(out / "provenance.json", json.dumps(prov, indent=1).encode())
        bar = _progress(len(specs), len(specs) - len(todo), progress)
        outcomes = {"diverged": 0, "failed": 0}  # a diverged flight is not a failed run
        interrupts = Interrupts()
        index = RunsIndex(out, rows)

        def handle(result):
            if not study.traces:  # records only (the study's choice)
                result = {**result, "trace": {}}
            with interrupts.held():  # a signal now is raised once the run is stored
                store_result(out, result, rows, index)
            status = result["row"].get("status")
            if status == "diverged":
                outcomes["diverged"] += 1
            elif status != "completed":  # an error, a crash, a time or memory limit
                outcomes["failed"] += 1
            bar.update(1)
            bar.set_postfix(outcomes, refresh=False)
            if on_result:
                on_result(result)

        if progress and todo and executor != "inline":
            n_warm = len({warm_key(s) for s in todo})
            bar.write(f"warming up {n_warm} controller/backend combinations before the timed "
                      f"runs (compiling kernels: on the first run on this machine about a "
                      f"minute, then loaded from the cache)", file=sys.stderr)
        try:
            with interrupts.installed():
                try:
                    _run(todo, executor, workers, scheduler, handle, limit)
                finally:  # runs.csv holds every stored run, interrupted or not
                    with interrupts.held():
                        index.update(force=True)
        finally:
            bar.close()
    return runs_table(rows)

