"""Per-run metrics, computed from a :class:`~mpcbench.simulation.simulate.SimLog`, and the
one table that defines them.

:func:`metric_table` lists every metric a study table can ask for: its name, unit, scope
(over the metrics ``window`` or the whole run), over which runs a study summary averages it
(``completed`` runs only: a diverged run's error up to its divergence is not a tracking
result; ``all`` runs: optimiser work and how long a run lasted), whether it is a timing
(machine-dependent: excluded when results are compared for reproducibility), and a one-line
description. The per-step numbers a controller logs (``Command.info``) enter the table as
``<name>_mean``, ``<name>_median``, ``<name>_p95`` and ``<name>_max`` over the whole run,
declared by its controller type (:class:`mpcbench.control.registry.StepInfo`).
``docs/metrics.md`` is held to this table by a test.

Windows are closed intervals of simulation time; metrics over a window the run never
reached are NaN. Definitions beyond one line are in ``docs/metrics.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpcbench.backends.base import Status
from mpcbench.core.qp import VIOLATION_TOL
from mpcbench.model.kinematics import reference_attitude, wrap_angle
from mpcbench.simulation.simulate import SimLog

__all__ = ["AGGREGATES", "INFO_STATISTICS", "SCOPES", "Metric", "compute_metrics", "metric_table",
           "timing_metrics", "tracking_metrics"]

#: where a metric is computed: over the metrics window, or over the whole run
SCOPES = ("window", "run")
#: which runs of a group a study summary averages a metric over
AGGREGATES = ("completed", "all")
#: the statistics of a per-step number that become metrics
INFO_STATISTICS = ("mean", "median", "p95", "max")


@dataclass(frozen=True)
class Metric:
    """One metric: what a study table can ask for by ``name``."""

    name: str
    """Column name in ``runs.csv`` and the study's ``[[tables]]``."""
    unit: str
    """SI unit (``""`` for a count or a ratio)."""
    scope: str
    """``"window"`` or ``"run"`` (see :data:`SCOPES`)."""
    aggregate: str
    """``"completed"`` or ``"all"`` (see :data:`AGGREGATES`)."""
    timing: bool
    """Whether it measures wall-clock time (machine-dependent)."""
    description: str
    """One line."""


def _m(name, unit, scope, aggregate, timing, description) -> Metric:
    return Metric(name, unit, scope, aggregate, timing, description)


_W, _R, _C, _A = "window", "run", "completed", "all"
#: the metrics every run has (in the order of result tables)
BASE_METRICS: tuple[Metric, ...] = (
    _m("rmse_x", "m", _W, _C, False, "root mean square of the x position error"),
    _m("rmse_y", "m", _W, _C, False, "root mean square of the y position error"),
    _m("rmse_z", "m", _W, _C, False, "root mean square of the z position error"),
    _m("max_position_error", "m", _W, _C, False, "largest Euclidean position error"),
    _m("settling_time", "s", _R, _C, False, "last time the position error norm exceeds settle_tol"),
    _m("max_attitude_error", "rad", _W, _C, False,
       "largest roll, pitch or yaw error against the flat attitude"),
    _m("control_effort", "N", _W, _C, False, "RMS of the rotor thrusts' deviation from hover"),
    _m("chattering", "N/s", _W, _C, False,
       "total variation of the commanded rotor thrusts per second"),
    _m("solve_time_mean", "s", _R, _A, True,
       "mean wall time of the optimiser call per controller step"),
    _m("solve_time_median", "s", _R, _A, True,
       "median wall time of the optimiser call per controller step"),
    _m("solve_time_p95", "s", _R, _A, True, "95th percentile of the optimiser call's wall time"),
    _m("solve_time_max", "s", _R, _A, True, "largest wall time of the optimiser call"),
    _m("deadline_misses", "", _R, _A, True,
       "controller steps whose solve time exceeds the controller period"),
    _m("deadline_miss_rate", "", _R, _A, True,
       "fraction of controller steps that miss the deadline"),
    _m("solver_failures", "", _R, _A, False,
       "controller steps whose solve returned no usable point, or one violating its QP"),
    _m("uncertified_steps", "", _R, _A, False,
       "steps whose exact backend's point fails its certificate at the backend's accuracy "
       "profile"),
    _m("t_end", "s", _R, _A, False, "simulated time at which the run ended"),
    _m("wall_time", "s", _R, _A, True,
       "wall-clock time of the whole run (set up, simulate, score)"),
    _m("real_time_factor", "", _R, _A, True,
       "simulated seconds per wall-clock second of the run: t_end / wall_time (> 1: faster "
       "than real time)"),
)


def _table() -> dict[str, Metric]:
    from mpcbench.control.registry import controller_types

    table = {m.name: m for m in BASE_METRICS}
    seen: dict[str, object] = {}
    for ctype in controller_types().values():
        for info in ctype.step_info:
            if seen.setdefault(info.name, info) != info:
                raise ValueError(f"controller types declare the per-step number '{info.name}' "
                                 f"differently")
            for stat in INFO_STATISTICS:
                name = f"{info.name}_{stat}"
                table[name] = Metric(name, info.unit, _R, info.aggregate, info.timing,
                                     f"{stat} over the run of: {info.description}")
    _system_metrics(table)
    return table


def _system_metrics(table: dict[str, Metric]) -> None:
    """The metrics of runs on the systems of :mod:`mpcbench.systems`: their common ones, the
    controller step's time, and every registered system's own (a broken system plugin adds
    none; it is refused when a study names it)."""
    from mpcbench.simulation.system_loop import SYSTEM_METRICS
    from mpcbench.systems.registry import available_systems, system_class

    for name, unit, aggregate, timing, description in SYSTEM_METRICS:
        table[name] = Metric(name, unit, _R, aggregate, timing, description)
    for stat in INFO_STATISTICS:
        name = f"step_time_{stat}"
        table[name] = Metric(name, "s", _R, _A, True, f"{stat} over the run of the controller "
                             f"step's wall time (a system's run: linearisation, QP build, solve)")
    for sname in available_systems():
        try:
            cls = system_class(sname)
        except Exception:  # noqa: BLE001 - refused where a study names it
            continue
        for name, description in cls.metrics.items():
            if name not in table:
                table[name] = Metric(name, "", _R, _C, False, f"{sname}: {description}")

def metric_table() -> dict[str, Metric]:
    """Every metric by name: :data:`BASE_METRICS`, then the per-step numbers of every
    registered controller type as ``<name>_mean``, ``<name>_median``, ``<name>_p95`` and
    ``<name>_max``."""
    return _table()


def timing_metrics() -> tuple[str, ...]:
    """Names of the metrics that measure wall-clock time."""
    return tuple(m.name for m in _table().values() if m.timing)


def tracking_metrics() -> tuple[str, ...]:
    """Names of the base metrics averaged over completed runs (the tracking result of a run)."""
    return tuple(m.name for m in BASE_METRICS if m.aggregate == _C)


def compute_metrics(log: SimLog, window: tuple[float, float] = (0.0, math.inf),
                    settle_tol: float = 0.1, gravity: float = 9.81) -> dict[str, Any]:
    """All metrics of one run over ``window`` (s), as :func:`metric_table` defines them.

    ``gravity`` is the plant's (for the reference attitude). Returns ``status``, ``t_end``
    and every metric the run has (optimiser metrics only for controllers with an optimiser,
    ``<info>_mean/_p95/_max`` for every per-step number the controller logged).
    """
    t0, t1 = window
    out: dict[str, Any] = {"status": log.status.value, "t_end": log.t_end}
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
        att_err[:, 2] = np.abs(wrap_angle(log.state[sel, 5] - att_ref[:, 2]))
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
    st = log.solve_time[np.isfinite(log.solve_time)]
    if st.size:
        misses = int(np.sum(st > log.period))
        out.update(solve_time_mean=float(st.mean()), solve_time_median=float(np.median(st)),
                   solve_time_p95=float(np.percentile(st, 95)), solve_time_max=float(st.max()),
                   deadline_misses=float(misses), deadline_miss_rate=misses / st.size)
    else:
        out.update(solve_time_mean=math.nan, solve_time_median=math.nan, solve_time_p95=math.nan,
                   solve_time_max=math.nan, deadline_misses=math.nan, deadline_miss_rate=math.nan)
    if any(log.solve_status):
        solved = np.array([bool(s) for s in log.solve_status])
        usable = np.array([bool(s) and Status(s).has_solution for s in log.solve_status])
        failures = int(np.sum(solved & ~usable))
        v = log.info.get("violation")  # the QP's own, at every step of the cascade
        if v is not None:  # a usable point that violates its QP is no solution of it
            failures += int(np.sum(usable & (v > VIOLATION_TOL)))
        out["solver_failures"] = float(failures)
    unc = log.info.get("uncertified")  # logged by controllers that certify their steps
    if unc is not None:
        out["uncertified_steps"] = float(np.nansum(unc))
    for name, arr in sorted(log.info.items()):
        a = arr[np.isfinite(arr)]
        if a.size:
            out[f"{name}_mean"] = float(a.mean())
            out[f"{name}_median"] = float(np.median(a))
            out[f"{name}_p95"] = float(np.percentile(a, 95))
            out[f"{name}_max"] = float(a.max())
    return out
