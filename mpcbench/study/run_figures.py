"""The figures of a study's report, per scenario, drawn from the stored traces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mpcbench.study.schema import NO_BACKEND, NO_PRESET, Study
from mpcbench.study.storage import TRACE_RATE, load_trace

__all__ = ["run_name", "scenario_figures", "series_name"]


def _label(r) -> str:
    return r["controller"] if r["backend"] in (NO_BACKEND, None) \
        else f"{r['controller']}:{r['backend']}"


def run_name(run) -> str:
    """A run's group as the figures and report.html name it: controller or backend, and its
    preset where the controller has presets."""
    preset = "" if run["preset"] == NO_PRESET else f" [{run['preset']}]"
    return f"{_label(run)}{preset}"


def series_name(run) -> str:
    """A run's name in every figure: :func:`run_name`, and its status unless it completed (a
    diverged flight's times and gaps are drawn, and must say so)."""
    return run_name(run) + ("" if run["status"] == "completed" else f" ({run['status']})")


def scenario_figures(out: Path, runs: pd.DataFrame, study: Study) -> None:
    """Per scenario, from the stored traces of each group's first seed: the trajectories and
    position errors (the quadrotor) or the tracked states (another system), the solve-time
    distribution and the metaheuristics' cost gap per step."""
    if runs.empty:
        return
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    scenarios = {sc.name: sc for sc in study.scenarios}
    for scenario, g in runs.groupby("scenario"):
        first = g.sort_values("seed").drop_duplicates(subset=["controller", "preset", "backend"])
        loaded = [(r, load_trace(out, r["run_id"])) for _, r in first.iterrows()]
        traces = [(r, tr) for r, tr in loaded if tr is not None and tr["t"].size > 1]
        traces.sort(key=lambda rt: (_label(rt[0]), str(rt[0]["preset"])))
        if not traces:
            if not study.traces:  # the study stores none: no figure, and none left from before
                for kind in ("trajectory", "position_error", "states", "solve_time", "cost_gap"):
                    (fig_dir / f"{kind}_{scenario}.png").unlink(missing_ok=True)
            # else the traces are not here (a clone: results/.gitignore keeps them out of git):
            # the figures drawn from them when the study ran stay as they are
            continue
        sc = scenarios.get(str(scenario))
        if sc is not None and not sc.quadrotor:
            from mpcbench.systems.registry import get_system

            system = get_system(sc.system, **sc.system_params)
            _states_figure(traces, system, fig_dir / f"states_{scenario}.png",
                           f"tracked states, {scenario}")
            period = float(system.dt)
        else:
            _quadrotor_figures(traces, fig_dir, str(scenario))
            period = 0.01
        _solve_time_figure(traces, period, fig_dir / f"solve_time_{scenario}.png", str(scenario))
        _cost_gap_figure(traces, fig_dir / f"cost_gap_{scenario}.png", str(scenario))


def _quadrotor_figures(traces, fig_dir: Path, scenario: str) -> None:
    from mpcbench.study.figures import Trace, plot_position_error, plot_trajectory_3d

    named = {series_name(r): Trace(tr["t"], tr["pos"], tr["ref"]) for r, tr in traces}
    plot_trajectory_3d(named, fig_dir / f"trajectory_{scenario}.png",
                       f"trajectories, {scenario}")
    plot_position_error(named, fig_dir / f"position_error_{scenario}.png",
                        f"position error, {scenario}")


def _states_figure(traces, system, path: Path, title: str) -> None:
    """One panel per tracked state of a system: each run's state and the reference (dashed),
    runs that agree within the figures' tolerance drawn as one line."""
    from mpcbench.study.figures import MAX_SERIES, legend, pyplot, save

    plt = pyplot()
    names = list(system.tracked) or list(system.state_names)
    shown = names[:6]
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 2.4 * len(shown) + 0.6), sharex=True,
                             squeeze=False)
    groups: list[tuple[list[str], dict]] = []
    for r, tr in traces:  # merge runs whose tracked states agree (a tenth of a percent)
        x = tr["x"][:, [system.state_names.index(n) for n in shown]]
        for members, other in groups:
            y = other["x"]
            if y.shape == x.shape and np.allclose(x, y, rtol=1e-3, atol=1e-3 * np.abs(y).max()):
                members.append(series_name(r))
                break
        else:
            groups.append(([series_name(r)], {"t": tr["t"], "x": x, "ref": tr["x_ref"]}))
    ref = max(groups, key=lambda mg: mg[1]["t"].size)[1]
    for j, (ax, n) in enumerate(zip(axes[:, 0], shown, strict=True)):
        col = system.state_names.index(n)
        ax.plot(ref["t"], ref["ref"][:, col], "k--", lw=1.0, label="reference")
        for members, gtr in groups[:MAX_SERIES]:
            label = ", ".join(members[:3]) + (f" and {len(members) - 3} more"
                                              if len(members) > 3 else "")
            ax.plot(gtr["t"], gtr["x"][:, j], lw=0.9, label=label)
        ax.set_ylabel(n)
        ax.grid(True, alpha=0.3)
    legend(axes[0, 0], min(len(groups), MAX_SERIES) + 1)
    axes[-1, 0].set_xlabel("t (s)")
    note = f" (first {MAX_SERIES} of {len(groups)} distinct flights)" \
        if len(groups) > MAX_SERIES else ""
    if len(names) > len(shown):
        note += f" (the first {len(shown)} of {len(names)} tracked states)"
    axes[0, 0].set_title(title + note)
    save(fig, path)


def _solve_time_figure(traces, period: float, path: Path, scenario: str) -> None:
    """The solve-time distribution per backend, the controller period in red."""
    from mpcbench.study.figures import pyplot, save

    st = [(series_name(r), tr["solve_time"][np.isfinite(tr["solve_time"])])
          for r, tr in traces if "solve_time" in tr and np.isfinite(tr["solve_time"]).any()]
    if not st:
        return
    plt = pyplot()
    st.sort(key=lambda nv: float(np.median(nv[1])), reverse=True)  # fastest at the top
    fig, ax = plt.subplots(figsize=(8, 0.5 + 0.4 * len(st)))
    ax.boxplot([v * 1e3 for _, v in st], orientation="horizontal", whis=(5, 95),
               showfliers=False)
    ax.set_yticks(range(1, len(st) + 1), [n for n, _ in st], fontsize=7)
    ax.set_xscale("log")
    sampled = "every step" if period >= 1.0 / TRACE_RATE else \
        f"steps sampled at {TRACE_RATE:g} Hz"
    ax.set_xlabel(f"solve time per MPC step (ms; {sampled}), box 25-75 %, whiskers 5-95 %")
    ax.axvline(period * 1e3, color="r", lw=0.8, ls=":")
    ax.set_title(f"solve time, {scenario} (red: Ts = {period * 1e3:g} ms)")
    save(fig, path)


def _cost_gap_figure(traces, path: Path, scenario: str) -> None:
    """The cost gap per step of the backends scored against an exact one (metaheuristics)."""
    from mpcbench.study.figures import legend, pyplot, save

    cg = [(series_name(r), tr["outer_t"], tr["info_cost_gap"])
          for r, tr in traces if "info_cost_gap" in tr]
    if not cg:
        return
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, t, v in cg:
        ax.semilogy(t[: v.size], np.maximum(v, 1e-12), lw=0.6, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("relative cost gap to the exact optimum")
    ax.grid(True, which="both", alpha=0.3)
    legend(ax, len(cg))
    ax.set_title(f"cost gap per MPC step, {scenario}")
    save(fig, path)
