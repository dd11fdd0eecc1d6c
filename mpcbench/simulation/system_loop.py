"""The closed loop of any system (:mod:`mpcbench.systems`) with a controller that maps a time and
a measured state to an input (:class:`~mpcbench.control.linear_mpc.LinearMPC`, the NMPC).

Every controller period: the controller computes the input from the state (timed: the step's
``step_time``, which includes the system's linearisation and the QP's build), and one step of
the compiled loop (:mod:`mpcbench.simulation.loop`) saturates it to the actuators' limits and
steps the plant with the disturbance of that step (drawn from a generator seeded by ``seed``: a
flight is reproducible bit for bit from its seed); the flight ends early, as ``diverged``, when
the system says its state has left the model's region.

:func:`system_metrics` turns a :class:`SystemLog` into the common metrics (tracking, constraint
violation, effort, solve times, certificates) and the system's own.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpcbench.simulation.flight_log import record_numbers
from mpcbench.simulation.loop import (
    PLANT_PYTHON,
    Log,
    Plant,
    bind,
    no_inner,
    no_sensing,
    python_step,
)
from mpcbench.systems.base import System, SystemContractError

__all__ = ["SystemLog", "fly", "system_metrics"]


@dataclass
class SystemLog:
    """One flight: times ``t`` (``(K,)``, one per controller step), states ``x`` (``(K + 1, nx)``),
    applied inputs ``u`` (``(K, nu)``), references ``x_ref`` (``(K + 1, nx)``) and ``u_ref``, the
    controller's per-step numbers ``info`` (name -> ``(K,)``) and its wall time per step."""

    system: str
    controller: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    step_time: np.ndarray
    info: dict[str, np.ndarray] = field(default_factory=dict)
    status: str = "completed"
    reason: str = ""
    t_end: float = 0.0
    wall_time: float = 0.0


def fly(system: System, controller, *, duration: float | None = None, seed: int = 0,
        time_limit: float | None = None) -> SystemLog:
    """Fly ``controller`` on ``system`` for ``duration`` seconds (default the system's)."""
    T = float(system.duration if duration is None else duration)
    dt = float(system.dt)
    K = max(round(T / dt), 0)
    x = np.array(system.initial_state(), dtype=np.float64)
    log = Log.empty(K, x, system.nu, 0)
    W = _disturbances(system, K, seed)
    with python_step(_system_step(system, W)) as handle:
        lo, hi = (np.array(b, dtype=np.float64) for b in system.input_bounds())
        plant = Plant(PLANT_PYTHON, handle, np.zeros(0), np.zeros(0), W, lo, hi,
                      np.full(system.nx, np.inf))
        f = _Flight(system, controller, x, dt, plant, log)
        status, reason, k_done, step_time, infos, wall = _fly(f, K, time_limit)
    # the references at the times the steps had (t_k = k dt, the state after it at t_k + dt)
    xr = np.array([system.reference(0.0)[0]] + [system.reference(k * dt + dt)[0]
                                                for k in range(k_done)]).reshape(-1, system.nx)
    ur = np.array([system.reference(k * dt)[1] for k in range(k_done)]).reshape(-1, system.nu)
    cut = slice(0, k_done)
    return SystemLog(system.name, getattr(controller, "name", type(controller).__name__),
                     np.arange(k_done) * dt, log.x[:k_done + 1], log.u[cut], xr, ur,
                     step_time[cut], {k: v[cut] for k, v in infos.items()}, status, reason,
                     k_done * dt, wall)


def _disturbances(system: System, K: int, seed: int) -> np.ndarray:
    """The flight's disturbances, one row per step, drawn up front from the generator seeded by
    ``seed`` (as the steps would draw them: nothing else draws from it)."""
    rng = np.random.default_rng(seed)
    rows = [np.asarray(system.disturbance(rng, k), dtype=np.float64).ravel() for k in range(K)]
    width = rows[0].size if rows else 0
    for k, r in enumerate(rows):
        if r.size != width:
            raise SystemContractError(f"{type(system).__name__}.disturbance(rng, k): step {k} "
                                      f"gave {r.size} values, step 0 {width}")
    return np.array(rows, dtype=np.float64).reshape(K, width)


def _system_step(system: System, W: np.ndarray):
    """The system's ``plant_step`` as the loop's Python step (the inputs already saturated)."""
    def step(k, x, u, x_next, u_acting):
        x_next[:] = system.plant_step(x.copy(), u.copy(), W[k])
        u_acting[:] = u
    return step


@dataclass
class _Flight:
    system: System
    controller: Any
    x: np.ndarray
    dt: float
    plant: Plant
    log: Log


def _fly(f: _Flight, K: int, time_limit: float | None):
    """The controller's steps, each followed by one step of the compiled loop: ``(status,
    reason, steps, step times, per-step numbers, wall time)``."""
    system, controller, x = f.system, f.controller, f.x
    inner, sens = no_inner(), no_sensing(x)
    cmd = np.zeros(system.nu)
    run = bind(x, cmd, 0, 0, 0, f.dt, f.plant, inner, sens, f.log)
    st = np.full(K, np.nan)
    infos: dict[str, np.ndarray] = {}
    if hasattr(controller, "reset"):
        controller.reset()
    status, reason, k_done = "completed", "", K
    start = time.perf_counter()
    for k in range(K):
        t = k * f.dt
        t0 = time.perf_counter()
        u, info = controller.step(t, x.copy())
        st[k] = time.perf_counter() - t0
        record_numbers(infos, K, k, info)
        cmd[:] = np.asarray(u, dtype=np.float64).reshape(system.nu)
        run(x, cmd, 0, k, 1, f.dt, f.plant, inner, sens, f.log)
        if system.diverged(x):
            status, reason, k_done = "diverged", f"state left the model's region at t = " \
                f"{t + f.dt:.3g} s", k + 1
            break
        if time_limit is not None and time.perf_counter() - start > time_limit:
            status, reason, k_done = "timeout", f"time limit {time_limit:g} s reached at " \
                f"t = {t + f.dt:.3g} s", k + 1
            break
    return status, reason, k_done, st, infos, time.perf_counter() - start


#: the metrics every system's run has beside the quadrotor's shared ones (solve times,
#: deadline misses, solver failures, uncertified steps, t_end, wall time, real-time factor) and
#: the per-step numbers' statistics: (name, unit, aggregate, timing, description)
SYSTEM_METRICS = (
    ("tracking_rmse", "", "completed", False,
     "RMS over the steps of the norm of the tracked states' error (the system's units)"),
    ("stage_cost", "", "completed", False,
     "mean over the steps of the MPC's stage cost (x - x_ref)'Q(x - x_ref) + (u - u_ref)'R(u - "
     "u_ref)"),
    ("state_violation_max", "", "all", False,
     "largest excess of a state over its bounds (the system's units; 0: none)"),
    ("input_effort", "", "completed", False, "mean over the steps of |u|^2 (the system's units)"),
    ("saturated_fraction", "", "completed", False,
     "fraction of steps with an input at its limit"),
    ("certified_fraction", "", "all", False,
     "fraction of steps whose exact backend's answer held its certificate"),
)


def _stats(m: dict[str, Any], name: str, v: np.ndarray) -> None:
    v = v[np.isfinite(v)]
    for stat, f in (("mean", np.mean), ("median", np.median),
                    ("p95", lambda a: np.percentile(a, 95)), ("max", np.max)):
        m[f"{name}_{stat}"] = float(f(v)) if v.size else math.nan


def system_metrics(system: System, log: SystemLog) -> dict[str, Any]:
    """The metrics of a flight (:data:`SYSTEM_METRICS`, the shared ones, the per-step numbers'
    statistics) and the system's own (``docs/systems.md``)."""
    Q, R, _ = system.stage_weights()
    e = log.x[1:] - log.x_ref[1:]
    tracked = [system.state_names.index(n) for n in system.tracked] or list(range(system.nx))
    et = e[:, tracked]
    du = log.u - log.u_ref
    x_lo, x_hi = system.state_bounds()
    over = np.maximum(np.maximum(x_lo - log.x[1:], log.x[1:] - x_hi), 0.0)
    lo, hi = system.input_bounds()
    K = len(log.t)
    nan = math.nan
    m: dict[str, Any] = {
        "status": log.status, "t_end": log.t_end,
        "tracking_rmse": float(np.sqrt(np.mean(np.sum(et * et, axis=1)))) if K else nan,
        "stage_cost": float(np.mean(np.einsum("ki,ij,kj->k", e, Q, e)
                                    + np.einsum("ki,ij,kj->k", du, R, du))) if K else nan,
        "state_violation_max": float(over.max()) if over.size else 0.0,
        "input_effort": float(np.mean(np.sum(log.u * log.u, axis=1))) if K else nan,
        "saturated_fraction": float(np.mean(np.any((log.u <= lo) | (log.u >= hi), axis=1)))
        if K else nan,
    }
    solve = log.info.get("solve_time", np.zeros(0))
    _stats(m, "solve_time", solve)
    st = solve[np.isfinite(solve)]
    misses = float(np.sum(st > system.dt)) if st.size else nan
    m.update(deadline_misses=misses, deadline_miss_rate=misses / st.size if st.size else nan)
    if "fallback" in log.info:
        m["solver_failures"] = float(np.nansum(log.info["fallback"]))
    if "uncertified" in log.info:
        m["uncertified_steps"] = float(np.nansum(log.info["uncertified"]))
        m["certified_fraction"] = float(1.0 - np.nanmean(log.info["uncertified"]))
    _stats(m, "step_time", log.step_time)
    for name, arr in sorted(log.info.items()):
        if name != "solve_time":
            _stats(m, name, arr)
    if K:
        m.update(system.own_metrics(log.t, log.x, log.u))
    return m
