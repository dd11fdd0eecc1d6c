"""Benchmark of the standalone NMPC: IPOPT and fatrop to convergence, the real-time iteration.

Every method runs, one after the other in one process, the same closed loop
(default: the seed's helix from rest at the origin, no disturbance, the plant's
true parameters equal to the believed ones) and are compared on:

- ``median_ms``, ``p95_ms``, ``max_ms``: wall time per controller step of the
  optimiser call (:attr:`SimLog.solve_time`, i.e. ``Backend.solve`` including its
  scoring), over every step but the first; ``first_ms`` is the first step, which
  includes building the solver (and, for the RTI, the SQP iterated to
  convergence from the cold start); ``deadline_miss_rate``: fraction of steps
  slower than the controller period.
- ``step_median_ms``, ``step_p95_ms``: the same for the whole ``controller.step``
  (disturbance estimate, reference preview, solve, warm-start shift), every step but the
  first.
- ``dist_force_mean`` (N): mean norm of the disturbance-force estimate over the RMSE
  window (NaN without disturbance estimation).
- ``rmse_x``, ``rmse_y``, ``rmse_z`` (m): per-axis position RMSE over
  ``[transient, duration]`` on the 1 kHz samples
  (:func:`mpcbench.simulation.metrics.compute_metrics`), ``rmse`` the norm of the three;
  ``rmse_ratio*``: the same divided by IPOPT's
  (the target is an RTI ratio within 1.10); ``time_ratio_qrqp``: ``median_ms`` divided by
  that of ``rti-qrqp`` (the RTI with CasADi's qrqp on the original form, the default before
  the stage-structured QP); ``time_ratio_ipopt``: ``median_ms`` divided by IPOPT's.
- ``max_distance_to_ipopt`` (m): largest distance between the method's position
  trajectory and IPOPT's over the whole run.

Rows are the methods (``ipopt``, ``fatrop``, ``rti``) with their default options, i.e. with
disturbance estimation (offset-free NMPC), and ``rti-qrqp`` (the RTI's QP by CasADi's qrqp on
the original form, one whole-horizon linearisation); ``compare=True`` (``--compare``) adds
``rti-hpipm`` (HPIPM for every QP, no Riccati first), ``rti-vm`` (the linearisation in CasADi's
SX virtual machine), and ``ipopt-no-est`` and ``rti-no-est``, the same methods with
``disturbance_estimation=False`` (the plain NMPC, no integral action).

Run ``mpcbench bench-nmpc [--duration 20] [--disturbance seed] [--kappa 0.05] [--compare]``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.control.nmpc.controller import make_nmpc
from mpcbench.errors import ParameterError
from mpcbench.model.disturbances import Disturbance, SeedDisturbance
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Helix, Reference
from mpcbench.simulation.metrics import compute_metrics
from mpcbench.simulation.simulate import simulate

__all__ = ["bench_nmpc"]


def _disturbance(d: Disturbance | str | None) -> Disturbance | None:
    if d is None or isinstance(d, Disturbance):
        return d
    if d == "none":
        return None
    if d == "seed":
        return SeedDisturbance()
    raise ParameterError(f"disturbance must be None, 'none', 'seed' or a Disturbance, got {d!r}")


#: rows that are a method with other options: label -> (method, options)
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "rti-qrqp": ("rti", {"qpsol": "qrqp"}),
    "rti-hpipm": ("rti", {"riccati": False}),
    "rti-vm": ("rti", {"codegen": False}),
}


def bench_nmpc(duration: float = 20.0, *,
               methods: tuple[str, ...] = ("ipopt", "fatrop", "rti", "rti-qrqp"),
               reference: Reference | None = None, disturbance: Disturbance | str | None = None,
               plant: QuadrotorParams | None = None, believed: QuadrotorParams | None = None,
               transient: float = 5.0, dt: float = 1e-3, compare: bool = False,
               progress: Callable[[str], None] | None = None, **options: Any) -> pd.DataFrame:
    """Run the NMPC with each method on one closed loop and tabulate time and tracking.

    Parameters
    ----------
    duration : float
        Simulated time per run (s).
    methods : tuple of str
        NMPC methods (``"ipopt"``, ``"rti"``, any NMPC backend's short name) or variants
        (:data:`VARIANTS`: ``"rti-qrqp"``, the RTI's QP by CasADi's qrqp on the original form;
        ``"rti-hpipm"``, HPIPM for every QP, no Riccati first; ``"rti-vm"``, the linearisation
        in CasADi's SX virtual machine); the RMSE ratios are against ``"ipopt"`` and the time
        ratios against ``"rti-qrqp"`` (NaN without them).
    reference : Reference, optional
        Default: the seed's :class:`~mpcbench.model.references.Helix`.
    disturbance : Disturbance, "seed", "none" or None
        ``"seed"`` is :class:`~mpcbench.model.disturbances.SeedDisturbance` (from 10 s on).
    plant, believed : QuadrotorParams, optional
        True parameters of the plant and the controller's believed ones (default: the seed's).
    transient : float
        Start of the RMSE window (s).
    dt : float
        Simulator step (s).
    progress : callable, optional
        Called with one line before each method's flight (the command prints it on stderr).
    compare : bool
        Also run ``ipopt`` and ``rti`` with ``disturbance_estimation=False`` (rows
        ``<method>-no-est``), and the variants ``rti-hpipm`` and ``rti-vm``.
    **options
        NMPC options shared by both methods (``horizon``, ``step``, weights...).

    Returns
    -------
    pandas.DataFrame
        One row per method (index ``method``), columns as in the module docstring.
    """
    if not (0 <= transient < duration):
        raise ParameterError(f"transient ({transient} s) must be in [0, duration = {duration} s)")
    reference = reference or Helix()
    dist = _disturbance(disturbance)
    rows, logs = [], {}
    def run(label: str) -> tuple[str, str, dict[str, Any]]:
        method, extra = VARIANTS.get(label, (label, {}))
        return label, method, extra

    labels = list(methods)
    if compare:
        labels += [v for v in ("rti-hpipm", "rti-vm") if v not in labels]
    runs = [run(m) for m in labels]
    if compare:
        runs += [(f"{m}-no-est", m, {"disturbance_estimation": False})
                 for m in ("ipopt", "rti") if m in methods]
    for k, (label, method, extra) in enumerate(runs, start=1):
        if progress is not None:
            progress(f"bench-nmpc: {label} ({k}/{len(runs)}), {duration:g} s of flight")
        ctrl = make_nmpc(method, believed=believed, **{**options, **extra})
        step_times: list[float] = []
        step = ctrl.step

        def timed_step(*args, _step=step, _times=step_times, **kwargs):
            t0 = time.perf_counter()
            out = _step(*args, **kwargs)
            _times.append(time.perf_counter() - t0)
            return out

        ctrl.step = timed_step  # type: ignore[method-assign]  # the whole step, not just the solve
        log = simulate(ctrl, reference, plant=plant, disturbance=dist, duration=duration, dt=dt)
        logs[label] = log
        m = compute_metrics(log, window=(transient, math.inf))
        st = log.solve_time[1:]
        st = st[np.isfinite(st)]
        sw = np.asarray(step_times[1:])
        fallback = log.info.get("fallback", np.zeros(0))
        fnorm = log.info.get("dist_force_norm")
        win = log.outer_t >= transient
        rows.append({
            "method": label,
            "status": log.status.value,
            "t_end": log.t_end,
            "median_ms": float(np.median(st)) * 1e3 if st.size else math.nan,
            "p95_ms": float(np.percentile(st, 95)) * 1e3 if st.size else math.nan,
            "max_ms": float(st.max()) * 1e3 if st.size else math.nan,
            "first_ms": float(log.solve_time[0]) * 1e3 if log.solve_time.size else math.nan,
            "deadline_miss_rate": float(np.mean(st > log.period)) if st.size else math.nan,
            "step_median_ms": float(np.median(sw)) * 1e3 if sw.size else math.nan,
            "step_p95_ms": float(np.percentile(sw, 95)) * 1e3 if sw.size else math.nan,
            "iterations_mean": float(np.mean(log.iterations[1:])) if log.iterations.size > 1
                               else math.nan,
            "fallbacks": int(np.nansum(fallback)),
            "rmse_x": m["rmse_x"], "rmse_y": m["rmse_y"], "rmse_z": m["rmse_z"],
            "rmse": float(math.sqrt(m["rmse_x"] ** 2 + m["rmse_y"] ** 2 + m["rmse_z"] ** 2)),
            "max_attitude_error": m["max_attitude_error"],
            "dist_force_mean": float(np.mean(fnorm[win])) if fnorm is not None and win.any()
                               else math.nan,
        })
    df = pd.DataFrame(rows).set_index("method")
    for col in ("rmse_x", "rmse_y", "rmse_z", "rmse"):
        base = df.loc["ipopt", col] if "ipopt" in df.index else math.nan
        df[f"{col.replace('rmse', 'rmse_ratio')}"] = df[col] / base
    base = df.loc["rti-qrqp", "median_ms"] if "rti-qrqp" in df.index else math.nan
    df["time_ratio_qrqp"] = df["median_ms"] / base
    base = df.loc["ipopt", "median_ms"] if "ipopt" in df.index else math.nan
    df["time_ratio_ipopt"] = df["median_ms"] / base
    if "ipopt" in logs:
        ref_pos = logs["ipopt"].state[:, :3]
        dists = []
        for method in df.index:
            pos = logs[method].state[:, :3]
            n = min(len(pos), len(ref_pos))
            dists.append(float(np.max(np.linalg.norm(pos[:n] - ref_pos[:n], axis=1))))
        df["max_distance_to_ipopt"] = dists
    else:
        df["max_distance_to_ipopt"] = math.nan
    df.attrs.update(duration=duration, transient=transient, reference=reference.describe(),
                    disturbance=dist.describe() if dist is not None else {"name": "none"},
                    options=options)
    return df


TABLE_COLUMNS = ["status", "median_ms", "time_ratio_qrqp", "time_ratio_ipopt", "p95_ms",
                 "max_ms", "first_ms", "step_median_ms", "step_p95_ms", "iterations_mean",
                 "fallbacks", "rmse_x", "rmse_y", "rmse_z", "rmse_ratio", "max_distance_to_ipopt"]


#: the RTI's targets: its median solve (ms), and its RMSE against IPOPT's
RTI_MEDIAN_MS, RTI_RMSE_RATIO = 0.6, 1.10


def format_table(df: pd.DataFrame) -> str:
    """The benchmark's table as markdown (the columns ``mpcbench bench-nmpc`` prints), then
    the RTI's targets, each marked PASS or MISS."""
    from mpcbench.bench.targets import marked

    text = df[TABLE_COLUMNS].to_markdown(floatfmt=".4g")
    if "rti" in df.index:
        rti = df.loc["rti"]
        text += "\n\n" + marked(f"rti median {rti['median_ms']:.3g} ms per solve (target <= "
                                f"{RTI_MEDIAN_MS:g} ms)", float(rti["median_ms"]), RTI_MEDIAN_MS)
        if "ipopt" in df.index:
            text += "\n" + marked(f"rti RMSE {rti['rmse_ratio']:.3g}x IPOPT's (target <= "
                                 f"{RTI_RMSE_RATIO:.2f}x)", float(rti["rmse_ratio"]),
                                 RTI_RMSE_RATIO)
    return text
