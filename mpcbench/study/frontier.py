"""The accuracy-time frontier of a budget sweep: how much optimiser effort buys how much tracking.

:func:`write_frontier` reads the runs a study stored (a study whose ``[[controllers]]`` sweep an
effort knob, such as the shipped ``budgets``) and writes, beside its ``summary.md``:

``frontier.csv``
    One row per (structure, scenario, backend configuration): runs, completed, the mean over
    completed runs of ``rmse_norm`` (the norm of the three RMSEs) and of the median
    ``cost_gap`` and ``hold_gap``, the median over runs of the per-run median and p95 step time
    (the optimiser call), and the configuration (backend, evaluations, population, warm start,
    time limit, the exact solvers' tolerance or iteration cap).
``frontier.md``
    That table, and per structure and scenario the smallest budget (objective evaluations) at
    which each metaheuristic flies every seed, cold and warm-started, with its p95 step time
    against the sampling period Ts, or the statement that none of the budgets tried does.
``figures/frontier_<preset>.png``
    Per structure, closed-loop RMSE and median cost gap against the median step time (p95 as
    the bar's end), one colour per backend, Ts marked.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.study.storage import load_store

__all__ = ["frontier_table", "smallest_budgets", "write_frontier"]

#: the options that name an effort knob, in the order a configuration is described by
KNOBS = ("evaluations", "population", "use_warm_start", "time_limit", "eps_abs", "eps_rel",
         "max_iter", "tol_gap_abs", "tol_gap_rel", "tol_feas", "iter_limit")
METAHEURISTICS = ("ssa", "ga", "pso")
#: one marker per scenario in the figures (repeating after 12 scenarios)
_MARKERS = "osD^vP*Xhp<>"


def _period(r: dict[str, Any], spec: dict[str, Any]) -> float:
    """The run's controller period, as its controller type gives it (NaN if it cannot)."""
    from mpcbench.control.registry import controller_type
    from mpcbench.errors import MpcbenchError

    try:
        ctype = controller_type(r["controller"])
        if ctype.period is None:
            return math.nan
        return float(ctype.period(r["preset"], spec.get("backend", r["backend"]),
                                  dict(spec.get("options") or {})))
    except (KeyError, MpcbenchError):
        return math.nan


def _runs(rows: dict[str, dict]) -> pd.DataFrame:
    """One row per stored run record (``rows``, from :func:`load_store`)."""
    from mpcbench.backends.registry import solver_class
    from mpcbench.errors import MpcbenchError

    recs: list[dict[str, Any]] = []
    for r in rows.values():
        spec = r.get("spec") or {}
        opts = dict(spec.get("options") or {})
        try:  # the options as the backend resolved them (defaults, the budget's iterations)
            resolved = solver_class(spec["backend"]).parse_options(dict(opts))
            for k in ("evaluations", "population", "use_warm_start"):  # the budget as run
                if hasattr(resolved, k):
                    opts[k] = getattr(resolved, k)
        except (KeyError, MpcbenchError):
            pass
        rm = [r.get(f"rmse_{a}") for a in "xyz"]
        nums = [float(v) for v in rm if isinstance(v, (int, float))]
        rec = {"preset": r["preset"], "scenario": r["scenario"], "label": r["backend"],
               "backend": spec.get("backend", r["backend"]), "seed": r["seed"],
               "completed": r["status"] == "completed",
               "rmse_norm": math.sqrt(sum(v * v for v in nums)) if len(nums) == 3 else math.nan,
               "cost_gap_median": r.get("cost_gap_median"),
               "hold_gap_median": r.get("hold_gap_median"),
               "solve_time_median": r.get("solve_time_median"),
               "solve_time_p95": r.get("solve_time_p95"),
               "evaluations_mean": r.get("evaluations_mean"), "Ts": _period(r, spec)}
        for k in KNOBS:
            rec[k] = opts.get(k)
        recs.append(rec)
    return pd.DataFrame(recs)


def frontier_table(out: Path) -> pd.DataFrame:
    """The ``frontier.csv`` table of the runs stored under ``out`` (see the module doc)."""
    return _table(_runs(load_store(Path(out))[0]))


def _table(runs: pd.DataFrame) -> pd.DataFrame:
    if runs.empty:
        return runs
    keys = ["preset", "scenario", "label"]
    rows = []
    for key, g in runs.groupby(keys, sort=True):
        ok = g[g["completed"]]
        row: dict[str, Any] = dict(zip(keys, key, strict=True))
        row["backend"] = g["backend"].iloc[0]
        row["runs"] = len(g)
        row["completed"] = len(ok)
        for m in ("rmse_norm", "cost_gap_median", "hold_gap_median"):
            v = pd.to_numeric(ok[m], errors="coerce").dropna()
            row[m] = float(v.mean()) if len(v) else math.nan
        for m in ("solve_time_median", "solve_time_p95", "evaluations_mean"):
            v = pd.to_numeric(g[m], errors="coerce").dropna()
            row[m] = float(v.median()) if len(v) else math.nan
        for k in KNOBS:
            vals = g[k].dropna()
            row[k] = vals.iloc[0] if len(vals) else None
        row["Ts"] = float(g["Ts"].iloc[0])
        rows.append(row)
    return pd.DataFrame(rows)


def smallest_budgets(table: pd.DataFrame) -> pd.DataFrame:
    """Per structure, scenario, metaheuristic and warm start: the smallest evaluation budget of
    the sweep (no time limit) at which every seed completes, and its p95 step time against Ts."""
    rows = []
    meta = table[table["backend"].isin(METAHEURISTICS) & table["time_limit"].isna()
                 & table["evaluations"].notna()]
    for (preset, scenario, backend, warm), g in meta.groupby(
            ["preset", "scenario", "backend", meta["use_warm_start"].fillna(False)], sort=True):
        g = g.sort_values(["evaluations", "population"])
        full = g[g["completed"] == g["runs"]]
        tried = f"{int(g['evaluations'].min())}-{int(g['evaluations'].max())}"
        row = {"preset": preset, "scenario": scenario, "backend": backend,
               "warm_start": bool(warm), "budgets_tried": tried}
        if len(full):
            best = full.iloc[0]
            p95 = float(best["solve_time_p95"])
            row.update(smallest=int(best["evaluations"]), population=best["population"],
                       rmse_norm=float(best["rmse_norm"]), step_p95_ms=1e3 * p95,
                       under_Ts=bool(p95 <= best["Ts"]))
        else:
            row.update(smallest=None, population=None, rmse_norm=math.nan,
                       step_p95_ms=math.nan, under_Ts=False)
        rows.append(row)
    return pd.DataFrame(rows)


def _num(v, fmt: str = ".3g", scale: float = 1.0) -> str:
    """A table cell: ``-`` for a missing number."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return "-"
    return format(scale * f, fmt) if math.isfinite(f) else "-"


def _describe(r) -> str:
    parts = [f"{k}={r[k]:g}" if isinstance(r[k], float) else f"{k}={r[k]}"
             for k in KNOBS if r.get(k) is not None and not (isinstance(r[k], float)
                                                             and math.isnan(r[k]))]
    return ", ".join(parts)


def _budget(r, knobs) -> str:
    """A point's budget as its label in the figure: its values of ``knobs`` (those that vary
    along its sweep)."""
    parts = [f"{k}={r[k]:g}" if isinstance(r[k], (int, float)) and not isinstance(r[k], bool)
             else f"{k}={r[k]}" for k in knobs if r.get(k) is not None
             and not (isinstance(r[k], float) and math.isnan(r[k]))]
    return ", ".join(parts) or "defaults"


def _sweeps(points: pd.DataFrame) -> list[pd.DataFrame]:
    """The budget sweeps among ``points``, each in order of step time: per backend, scenario and
    warm start, the knob with the most values is the budget, and the points that agree on every
    other knob form one sweep (a population sweep and an evaluations sweep are two lines)."""
    out = []
    warm = points["use_warm_start"].fillna(False).astype(bool) if "use_warm_start" in points \
        else pd.Series(False, index=points.index)
    for _, g in points.groupby([points["backend"], points["scenario"], warm], sort=False):
        knobs = [k for k in KNOBS if k in g and k != "use_warm_start"]
        if not knobs:
            continue
        budget = max(knobs, key=lambda k: g[k].map(str).nunique())
        rest = [k for k in knobs if k != budget]
        key = g[rest].map(str).agg("|".join, axis=1) if rest else pd.Series("", g.index)
        for _, sweep in g.groupby(key, sort=False):
            if len(sweep) > 1:
                out.append(sweep.sort_values("solve_time_median"))
    return out


def _pareto(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The points (x, y) not dominated by another (faster and at least as accurate), by x."""
    order = np.lexsort((y, x))
    front, best = [], math.inf
    for i in order:
        if y[i] < best:
            front.append((x[i], y[i]))
            best = y[i]
    return np.array(front).reshape(-1, 2)


#: the least distance (decades of step time, of the metric) between two budget labels' points
LABEL_GAP = (0.35, 0.06)


def _figure(table: pd.DataFrame, preset: str, path: Path) -> Path:
    from mpcbench.study.figures import pyplot, save

    plt = pyplot()
    df = table[table["preset"] == preset]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    backends = sorted(df["backend"].unique())
    colours = {b: plt.get_cmap("tab10")(i % 10) for i, b in enumerate(backends)}
    markers = {sc: _MARKERS[i % len(_MARKERS)]
               for i, sc in enumerate(sorted(df["scenario"].unique()))}
    for ax, metric, name in ((axes[0], "rmse_norm", "closed-loop RMSE norm (m), completed runs"),
                             (axes[1], "cost_gap_median", "median cost gap")):
        shown = df[np.isfinite(df[metric].astype(float)) & (df[metric].astype(float) > 0)
                   & np.isfinite(df["solve_time_median"].astype(float))]
        for _, r in shown.iterrows():
            y = r[metric]
            x, x95 = 1e3 * r["solve_time_median"], 1e3 * r["solve_time_p95"]
            ax.plot([x, x95], [y, y], "-", color=colours[r["backend"]], lw=0.8, alpha=0.6)
            ax.plot(x, y, markers[r["scenario"]], color=colours[r["backend"]], ms=5,
                    mfc="none" if r.get("use_warm_start") else colours[r["backend"]])
        # each optimiser's sweep (per scenario and warm start) joined in order of step time,
        # its two ends labelled with the budget that varies along it, unless a label already
        # sits there (the exact backends' tolerance sweeps lie on top of one another)
        placed: list[tuple[float, float]] = []
        for g in _sweeps(shown):
            colour = colours[g["backend"].iloc[0]]
            ax.plot(1e3 * g["solve_time_median"], g[metric], "-", color=colour, lw=0.7, alpha=0.8)
            varying = [k for k in KNOBS if k in g and g[k].map(str).nunique() > 1]
            for r in (g.iloc[0], g.iloc[-1]):
                x, y = 1e3 * r["solve_time_median"], r[metric]
                at = (math.log10(x), math.log10(y))
                if any(abs(at[0] - u) < LABEL_GAP[0] and abs(at[1] - v) < LABEL_GAP[1]
                       for u, v in placed):
                    continue
                placed.append(at)
                ax.annotate(_budget(r, varying), (x, y), fontsize=5.5, xytext=(3, 3),
                            textcoords="offset points", color=colour)
        missing = sorted(set(df["backend"]) - set(shown["backend"]))
        if missing:
            # beneath the axes, where no point can lie under it
            ax.text(0.0, -0.14, "not drawn (no completed run with a positive value): "
                    + ", ".join(missing), transform=ax.transAxes, fontsize=7, va="top")
        front = _pareto(1e3 * shown["solve_time_median"].to_numpy(float),
                        shown[metric].to_numpy(float))
        if len(front) > 1:
            ax.step(front[:, 0], front[:, 1], where="post", color="k", lw=2.0, alpha=0.25,
                    zorder=0)
        ts = df["Ts"].iloc[0] if len(df) else math.nan
        if np.isfinite(ts):
            ax.axvline(1e3 * ts, color="k", ls="--", lw=1)
            ax.text(1e3 * ts, ax.get_ylim()[1] if ax.get_ylim()[1] > 0 else 1, " Ts",
                    va="top", fontsize=8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("step time (ms): median, line to p95")
        ax.set_ylabel(name)
        ax.grid(True, which="both", alpha=0.3)
    handles = [plt.Line2D([], [], color=colours[b], marker="o", ls="", label=b) for b in backends]
    handles += [plt.Line2D([], [], color="black", marker=m, ls="", label=s)
                for s, m in markers.items()]
    handles.append(plt.Line2D([], [], color="black", marker="o", mfc="none", ls="",
                              label="warm-started"))
    handles.append(plt.Line2D([], [], color="black", lw=2.0, alpha=0.25,
                              label="Pareto front (every scenario)"))
    axes[1].legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(f"accuracy against step time, {preset}")
    return save(fig, path)


def write_frontier(out: Path, figures: bool = True) -> str:
    """Write ``frontier.csv``, ``frontier.md`` and the figures for the study stored in ``out``;
    return the markdown."""
    from mpcbench.errors import MpcbenchError, StudyError
    from mpcbench.study.parse import load_study
    from mpcbench.study.report import _store_section, missing_runs
    from mpcbench.study.storage import runs_table

    out = Path(out)
    rows, corrupt = load_store(out)
    table = _table(_runs(rows))
    if table.empty:  # nothing to draw: say why in one line (damaged records are named)
        why = (f"; {len(corrupt)} unreadable, first {corrupt[0]}" if corrupt else "")
        raise StudyError(f"{out}: nothing to draw, no readable run stored{why}")
    try:  # the runs the study defines, to name the missing ones (as the report does)
        study = load_study(out / "study.toml")
        store = _store_section(out, corrupt,
                               missing_runs(study.runs(), runs_table(rows), corrupt))
    except MpcbenchError:  # e.g. a backend it names is not installed here: the damaged only
        store = ["## Runs not in the tables", ""] + [f"- unreadable, left out: `{line}`"
                                                     for line in corrupt] + [""] if corrupt else []
    table.to_csv(out / "frontier.csv", index=False)
    small = smallest_budgets(table)
    lines = ["# Accuracy-time frontier", "",
             "Per structure and scenario, every backend configuration of the sweep: rmse_norm and "
             "the median cost gap are means over completed runs; step times (the optimiser call) "
             "are medians over runs of each run's median and p95. Ts is the MPC's sampling "
             "period. Written by `mpcbench frontier` from the stored runs.", ""]
    if len(small):
        lines += ["## Smallest budget that flies every seed", "",
                  "| structure | scenario | backend | warm start | budgets tried | smallest | "
                  "population | rmse_norm | p95 step (ms) | under Ts |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for _, r in small.iterrows():
            if r["smallest"] is None or (isinstance(r["smallest"], float)
                                         and math.isnan(r["smallest"])):
                cells = [r["preset"], r["scenario"], r["backend"], "yes" if r["warm_start"] else
                         "no", r["budgets_tried"], "none of them", "-", "-", "-", "-"]
            else:
                cells = [r["preset"], r["scenario"], r["backend"],
                         "yes" if r["warm_start"] else "no", r["budgets_tried"],
                         str(int(r["smallest"])), str(int(r["population"])),
                         _num(r["rmse_norm"], ".4g"), _num(r["step_p95_ms"]),
                         "yes" if r["under_Ts"] else "no"]
            lines.append("| " + " | ".join(map(str, cells)) + " |")
        lines.append("")
    lines += ["## Every configuration", "",
              "| structure | scenario | backend | configuration | completed | rmse_norm | "
              "cost_gap (median) | hold_gap (median) | step median (ms) | step p95 (ms) | "
              "evaluations |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in table.iterrows():
        lines.append("| " + " | ".join([
            r["preset"], r["scenario"], r["backend"], _describe(r) or "defaults",
            f"{r['completed']}/{r['runs']}", _num(r["rmse_norm"], ".4g"),
            _num(r["cost_gap_median"]), _num(r["hold_gap_median"]),
            _num(r["solve_time_median"], scale=1e3), _num(r["solve_time_p95"], scale=1e3),
            _num(r["evaluations_mean"], ".0f")]) + " |")
    lines += ["", *store] if store else []
    text = "\n".join(lines) + "\n"
    (out / "frontier.md").write_text(text)
    if figures:
        for preset in sorted(table["preset"].unique()):
            _figure(table, preset, out / "figures" / f"frontier_{preset}.png")
    return text
