"""The closed loop of any system (:mod:`mpcbench.systems`) with a controller that maps a time and
a measured state to an input (:class:`~mpcbench.control.linear_mpc.LinearMPC`, the NMPC).

Every controller period: the controller computes the input from the state (timed: the step's
``step_time``, which includes the system's linearisation and the QP's build), the plant
saturates it to the actuators' limits and steps with the disturbance of that step (drawn from a
generator seeded by ``seed``: a flight is reproducible bit for bit from its seed), and the
flight ends early, as ``diverged``, when the system says its state has left the model's region.

:func:`system_metrics` turns a :class:`SystemLog` into the common metrics (tracking, constraint
violation, effort, solve times, certificates) and the system's own.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpcbench.systems.base import System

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
    nx, nu = system.nx, system.nu
    rng = np.random.default_rng(seed)
    lo, hi = system.input_bounds()
    xs = np.full((K + 1, nx), np.nan)
    us = np.full((K, nu), np.nan)
    xr = np.full((K + 1, nx), np.nan)
    ur = np.full((K, nu), np.nan)
    st = np.full(K, np.nan)
    infos: dict[str, np.ndarray] = {}
    x = np.asarray(system.initial_state(), dtype=np.float64).copy()
    xs[0] = x
    xr[0] = system.reference(0.0)[0]
    if hasattr(controller, "reset"):
        controller.reset()
    status, reason, k_done = "completed", "", K
    start = time.perf_counter()
    for k in range(K):
        t = k * dt
        t0 = time.perf_counter()
        u, info = controller.step(t, x)
        st[k] = time.perf_counter() - t0
        for name, v in info.items():
            arr = infos.get(name)
            if arr is None:
                arr = infos[name] = np.full(K, np.nan)
            arr[k] = v
        u = np.clip(np.asarray(u, dtype=np.float64).reshape(nu), lo, hi)
        us[k] = u
        ur[k] = system.reference(t)[1]
        w = np.asarray(system.disturbance(rng, k), dtype=np.float64)
        x = system.plant_step(x, u, w)
        xs[k + 1] = x
        xr[k + 1] = system.reference(t + dt)[0]
        if system.diverged(x):
            status, reason, k_done = "diverged", f"state left the model's region at t = " \
                f"{t + dt:.3g} s", k + 1
            break
        if time_limit is not None and time.perf_counter() - start > time_limit:
            status, reason, k_done = "timeout", f"time limit {time_limit:g} s reached at " \
                f"t = {t + dt:.3g} s", k + 1
            break
    wall = time.perf_counter() - start
    cut = slice(0, k_done)
    return SystemLog(system.name, getattr(controller, "name", type(controller).__name__),
                     np.arange(k_done) * dt, xs[:k_done + 1], us[cut], xr[:k_done + 1], ur[cut],
                     st[cut], {k: v[cut] for k, v in infos.items()}, status, reason,
                     k_done * dt, wall)


def _stats(name: str, v: np.ndarray) -> dict[str, float]:
    v = v[np.isfinite(v)]
    if not v.size:
        return {f"{name}_mean": math.nan, f"{name}_p95": math.nan, f"{name}_max": math.nan}
    return {f"{name}_mean": float(v.mean()), f"{name}_median": float(np.median(v)),
            f"{name}_p95": float(np.percentile(v, 95)), f"{name}_max": float(v.max())}


def system_metrics(system: System, log: SystemLog) -> dict[str, Any]:
    """The common metrics of a flight and the system's own (``docs/systems.md``)."""
    Q, R, _ = system.stage_weights()
    e = log.x[1:] - log.x_ref[1:]
    tracked = [system.state_names.index(n) for n in system.tracked] or list(range(system.nx))
    et = e[:, tracked]
    du = log.u - log.u_ref
    x_lo, x_hi = system.state_bounds()
    over = np.maximum(np.maximum(x_lo - log.x[1:], log.x[1:] - x_hi), 0.0)
    lo, hi = system.input_bounds()
    K = len(log.t)
    m: dict[str, Any] = {
        "status": log.status, "t_end": log.t_end, "steps": float(K),
        "tracking_rmse": float(np.sqrt(np.mean(np.sum(et * et, axis=1)))) if K else math.nan,
        "stage_cost": float(np.mean(np.einsum("ki,ij,kj->k", e, Q, e)
                                    + np.einsum("ki,ij,kj->k", du, R, du))) if K else math.nan,
        "state_violation_max": float(over.max()) if over.size else 0.0,
        "effort": float(np.mean(np.sum(log.u * log.u, axis=1))) if K else math.nan,
        "saturated_fraction": float(np.mean(np.any((log.u <= lo) | (log.u >= hi), axis=1)))
        if K else math.nan,
        "wall_time": log.wall_time,
        "real_time_factor": log.t_end / log.wall_time if log.wall_time > 0 else math.nan,
    }
    m.update(_stats("step_time", log.step_time))
    for name in ("solve_time", "build_time"):
        if name in log.info:
            m.update(_stats(name, log.info[name]))
    for name in ("fallback", "uncertified"):
        if name in log.info:
            m[f"{name}s"] = float(np.nansum(log.info[name]))
    if "uncertified" in log.info:
        m["certified_fraction"] = float(1.0 - np.nanmean(log.info["uncertified"]))
    for name in ("cost_gap", "first_move_error"):
        if name in log.info:
            m.update(_stats(name, log.info[name]))
    if K:
        m.update(system.own_metrics(log.t, log.x, log.u))
    return m
