"""Per-run metrics, computed from a :class:`~mpcbench.simulate.SimLog`.

Every metric is defined here and in ``docs/metrics.md``. Windows are closed
intervals of simulation time; metrics over a window the run never reached are NaN.

- ``rmse_x``, ``rmse_y``, ``rmse_z`` (m): root mean square of the position error
  per axis over the window, on the inner-rate samples.
- ``max_position_error`` (m): largest Euclidean position error over the window.
- ``settling_time`` (s): the last time in the whole run at which the position
  error norm exceeds ``settle_tol`` (default 0.1 m); 0 if it never does, inf if
  it still does at the end of a completed run, NaN for a run that did not complete.
- ``max_attitude_error`` (rad): largest |roll|, |pitch| or |yaw| error over the
  window against the attitude the *reference* implies (the tilt that produces
  the reference acceleration against gravity at the reference yaw, as a
  quadrotor's differential flatness gives it). Controller-independent, so NMPC
  and cascades are scored alike.
- ``control_effort`` (N): RMS over the window of the rotor thrusts' deviation
  from hover, sqrt(mean_t sum_i (F_i - m g / 4)^2).
- ``chattering`` (N/s): total variation of the commanded rotor thrusts per
  second over the window, sum_i sum_k |F_i[k+1] - F_i[k]| / duration.
- ``solve_time_mean/median/p95/max`` (s): per controller step, wall time of the
  optimiser call (NaN for controllers without one); ``deadline_misses``: the
  number of steps whose solve time exceeds the controller period, and
  ``deadline_miss_rate`` their fraction. Over the whole run, not the window.
- For per-step numbers a controller logs (``info``): ``<name>_mean``,
  ``<name>_p95`` and ``<name>_max`` (e.g. ``cost_gap_mean`` for metaheuristics),
  over the whole run.
"""

from __future__ import annotations

import math

import numpy as np

from .simulate import SimLog

__all__ = ["compute_metrics", "reference_attitude", "METRIC_NAMES"]

METRIC_NAMES = ("rmse_x", "rmse_y", "rmse_z", "max_position_error", "settling_time", "max_attitude_error",
                "control_effort", "chattering", "solve_time_mean", "solve_time_median", "solve_time_p95",
                "solve_time_max", "deadline_misses", "deadline_miss_rate")


def reference_attitude(acc: np.ndarray, yaw: np.ndarray, gravity: float = 9.81) -> np.ndarray:
    """(n, 3) roll, pitch, yaw that produce the accelerations ``acc`` (n, 3) at ``yaw`` (n,) (ZYX angles)."""
    f = acc + np.array([0.0, 0.0, gravity])
    fn = np.linalg.norm(f, axis=1)
    s, c = np.sin(yaw), np.cos(yaw)
    phi = np.arcsin(np.clip((f[:, 0] * s - f[:, 1] * c) / fn, -1.0, 1.0))
    theta = np.arctan2(f[:, 0] * c + f[:, 1] * s, f[:, 2])
    return np.stack([phi, theta, yaw], axis=1)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def compute_metrics(log: SimLog, window: tuple[float, float] = (0.0, math.inf), settle_tol: float = 0.1,
                    gravity: float = 9.81) -> dict[str, float]:
    """All metrics of one run over ``window`` (s). See the module docstring for definitions."""
    t0, t1 = window
    out: dict[str, float] = {"status": log.status.value, "t_end": log.t_end}
    sel = (log.t >= t0) & (log.t <= t1)
    err = log.position_error
    nerr = np.linalg.norm(err, axis=1)
    if sel.any():
        e = err[sel]
        rmse = np.sqrt(np.mean(e**2, axis=0))
        out.update(rmse_x=float(rmse[0]), rmse_y=float(rmse[1]), rmse_z=float(rmse[2]),
                   max_position_error=float(nerr[sel].max()))
        att_ref = reference_attitude(log.reference.acc[sel], log.reference.yaw[sel], gravity)
        att_err = np.abs(log.state[sel, 3:6] - att_ref)
        att_err[:, 2] = np.abs(_wrap(log.state[sel, 5] - att_ref[:, 2]))
        out["max_attitude_error"] = float(att_err.max())
    else:
        out.update(rmse_x=math.nan, rmse_y=math.nan, rmse_z=math.nan, max_position_error=math.nan,
                   max_attitude_error=math.nan)
    # settling time over the whole run
    if log.status.value != "completed":
        out["settling_time"] = math.nan
    else:
        above = np.flatnonzero(nerr > settle_tol)
        if above.size == 0:
            out["settling_time"] = 0.0
        elif above[-1] == nerr.size - 1:
            out["settling_time"] = math.inf
        else:
            out["settling_time"] = float(log.t[above[-1] + 1])
    # actuator metrics on the step-wise thrust logs (row k acts over [t[k], t[k+1]))
    ts = log.t[:-1]
    sel_u = (ts >= t0) & (ts <= t1)
    if sel_u.sum() >= 2:
        F = log.thrust[sel_u]
        out["control_effort"] = float(np.sqrt(np.mean(np.sum((F - log.hover_thrust) ** 2, axis=1))))
        Fc = log.thrust_cmd[sel_u]
        dur = (sel_u.sum()) * log.dt
        out["chattering"] = float(np.abs(np.diff(Fc, axis=0)).sum() / dur)
    else:
        out["control_effort"] = math.nan
        out["chattering"] = math.nan
    # optimiser timing and per-step numbers over the whole run: the start transient, where the
    # constraints are active, belongs to an optimiser's workload, and a run that diverged before
    # the window still tells how its optimiser did
    sel_o = np.ones(log.outer_t.size, dtype=bool)
    st = log.solve_time[sel_o]
    st = st[np.isfinite(st)]
    if st.size:
        misses = int(np.sum(st > log.period))
        out.update(solve_time_mean=float(st.mean()), solve_time_median=float(np.median(st)),
                   solve_time_p95=float(np.percentile(st, 95)), solve_time_max=float(st.max()),
                   deadline_misses=float(misses), deadline_miss_rate=misses / st.size)
    else:
        out.update(solve_time_mean=math.nan, solve_time_median=math.nan, solve_time_p95=math.nan,
                   solve_time_max=math.nan, deadline_misses=math.nan, deadline_miss_rate=math.nan)
    statuses = [s for s, keep in zip(log.solve_status, sel_o) if keep and s]
    if statuses:
        out["solver_failures"] = float(sum(s not in ("optimal", "inaccurate", "iteration_limit", "time_limit")
                                           for s in statuses))
    for name, arr in sorted(log.info.items()):
        a = arr[sel_o]
        a = a[np.isfinite(a)]
        if a.size:
            out[f"{name}_mean"] = float(a.mean())
            out[f"{name}_p95"] = float(np.percentile(a, 95))
            out[f"{name}_max"] = float(a.max())
    return out
