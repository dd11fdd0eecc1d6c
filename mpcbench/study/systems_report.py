"""A study across systems: does a backend's ranking on one system hold on the others?

Written by the report of a study with scenarios of several systems (the shipped ``systems``):

* ``rankings.md`` / ``rankings.csv``: per scenario, the exact backends in both formulations
  ordered by their median solve time, among the groups whose every run completed with no solver
  failure and no uncertified step (a fast answer that is not an optimum is not ranked); Spearman's
  rank correlation of each scenario's order with the first scenario's, on the backends (of one
  formulation) both rank; and the metaheuristics (SSA, GA, PSO) ordered by their median cost gap
  to the exact optimum, the seed's claim being that SSA comes first.
* ``figures/systems_accuracy_vs_time.png``: one panel per scenario, the accuracy of every group
  against its median solve time; accuracy is the closed-loop cost over the best trusted exact
  backend's (a system's ``stage_cost``; the quadrotor's RMS position error): 1 is as good, below 1
  better (an NMPC, which solves the nonlinear problem).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from mpcbench.study.schema import Study

__all__ = ["accuracy_column", "rankings", "write_systems_report"]

_METAHEURISTICS = ("ssa", "ga", "pso")
#: the summary columns the rankings and the figure read
_NEEDED = ("solve_time_median", "cost_gap_median", "stage_cost", "rmse_x", "rmse_y", "rmse_z",
           "solver_failures", "uncertified_steps")
_NMPC = ("nmpc-ipopt", "nmpc-fatrop", "nmpc-rti")


def _formulation(backend: str) -> str:
    return "sparse" if "formulation=sparse" in backend else "condensed"


def _base(backend: str) -> str:
    return backend.split("[", 1)[0]


def accuracy_column(df: pd.DataFrame, quadrotor: bool) -> pd.Series:
    """The closed-loop accuracy of each group: the quadrotor's RMS position error norm, a
    system's mean stage cost."""
    if quadrotor:
        return np.sqrt(df["rmse_x"] ** 2 + df["rmse_y"] ** 2 + df["rmse_z"] ** 2)
    return df["stage_cost"]


def _trusted(df: pd.DataFrame) -> pd.Series:
    """Groups whose every run completed, with no solver failure and no uncertified step."""
    ok = (df["completed"] == df["runs"]) & (df["runs"] > 0)
    for col in ("solver_failures", "uncertified_steps"):
        if col in df:
            ok &= df[col].fillna(0) == 0
    return ok


def rankings(summary: pd.DataFrame, study: Study) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """``(exact ranks, metaheuristic ranks, markdown)`` of a study across systems."""
    from mpcbench.backends.registry import solver_class

    rows, meta_rows = [], []
    for sc in study.scenarios:
        g = summary[summary["scenario"] == sc.name].copy()
        if g.empty:
            continue
        g["base"] = g["backend"].map(_base)
        exact = g[[_kind(solver_class, b) == "exact QP" for b in g["base"]]]
        exact = exact[_trusted(exact)]
        for form in ("condensed", "sparse"):
            e = exact[exact["backend"].map(_formulation) == form].sort_values("solve_time_median")
            for rank, (_, r) in enumerate(e.iterrows(), 1):
                rows.append({"scenario": sc.name, "formulation": form, "backend": r["base"],
                             "rank": rank, "solve_time_median": r["solve_time_median"]})
        m = g[g["base"].isin(_METAHEURISTICS)].sort_values("cost_gap_median")
        for rank, (_, r) in enumerate(m.iterrows(), 1):
            meta_rows.append({"scenario": sc.name, "backend": r["base"], "rank": rank,
                              "cost_gap_median": r["cost_gap_median"],
                              "completed": f"{int(r['completed'])}/{int(r['runs'])}"})
    ranks, meta = pd.DataFrame(rows), pd.DataFrame(meta_rows)
    return ranks, meta, _markdown(ranks, meta, [s.name for s in study.scenarios])


def _kind(solver_class, name: str) -> str:
    try:
        return solver_class(name).kind.value
    except Exception:  # noqa: BLE001 - a backend no longer installed is not ranked
        return ""


def spearman(a: pd.Series, b: pd.Series) -> tuple[float, int]:
    """Spearman's rank correlation of two rankings (backend -> rank) on their common backends,
    re-ranked there; ``(rho, n)``, NaN below 3 backends."""
    common = sorted(set(a.index) & set(b.index))
    if len(common) < 3:
        return math.nan, len(common)
    ra, rb = a[common].rank(), b[common].rank()
    return float(np.corrcoef(ra, rb)[0, 1]), len(common)


def _markdown(ranks: pd.DataFrame, meta: pd.DataFrame, order: list[str]) -> str:
    lines = ["# Rankings across systems", "",
             "Exact backends by median solve time per step, among the groups whose every run "
             "completed with no solver failure and no uncertified step. rho: Spearman's rank "
             "correlation with the order on the first scenario that ranks the formulation "
             f"('{order[0]}' for the condensed form), on the backends both rank.", ""]
    if ranks.empty:
        return "\n".join([*lines, "(no ranked backend)", ""])
    lines += ["| scenario | formulation | ranked | fastest five (median solve time) | rho | n |",
              "|---|---|---|---|---|---|"]
    for form in ("condensed", "sparse"):
        ref = next((sc for sc in order if ((ranks["scenario"] == sc)
                                           & (ranks["formulation"] == form)).any()), None)
        for sc in order:
            r = ranks[(ranks["scenario"] == sc) & (ranks["formulation"] == form)]
            if r.empty:
                continue
            top = ", ".join(f"{b} ({t * 1e6:.0f} us)" for b, t in
                            zip(r["backend"][:5], r["solve_time_median"][:5], strict=True))
            first = ranks[(ranks["scenario"] == ref) & (ranks["formulation"] == form)]
            rho, n = spearman(first.set_index("backend")["rank"], r.set_index("backend")["rank"])
            same = sc == ref
            rho_s = "-" if same or math.isnan(rho) else f"{rho:+.2f}"
            lines.append(f"| {sc} | {form} | {len(r)} | {top} | {rho_s} | "
                         f"{'-' if same else n} |")
    if not meta.empty:
        lines += ["", "Metaheuristics by median cost gap to the exact optimum (the seed claims SSA "
                      "< PSO < GA):", "", "| scenario | order (median cost gap; runs completed) |",
                  "|---|---|"]
        for sc in order:
            m = meta[meta["scenario"] == sc]
            if not m.empty:
                lines.append(f"| {sc} | " + " < ".join(
                    f"{b} ({g:.3g}; {c})" for b, g, c in
                    zip(m["backend"], m["cost_gap_median"], m["completed"], strict=True)) + " |")
    return "\n".join([*lines, ""])


def _figure(summary: pd.DataFrame, study: Study, path: Path) -> None:
    from mpcbench.backends.registry import solver_class
    from mpcbench.study.figures import pyplot, save

    plt = pyplot()
    scs = [s for s in study.scenarios if (summary["scenario"] == s.name).any()]
    cols = 2 if len(scs) > 1 else 1
    rows = -(-len(scs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 4.6 * rows), squeeze=False)
    styles = {"exact, condensed": ("o", "tab:blue"), "exact, sparse": ("s", "tab:orange"),
              "metaheuristic": ("^", "tab:red"), "NMPC": ("D", "tab:green")}
    for ax, sc in zip(axes.flat, scs, strict=False):
        g = summary[summary["scenario"] == sc.name].copy()
        g["base"] = g["backend"].map(_base)
        acc = accuracy_column(g, sc.quadrotor)
        kinds = [_kind(solver_class, b) for b in g["base"]]
        exact = np.array([k == "exact QP" for k in kinds]) & _trusted(g).to_numpy()
        best = float(np.nanmin(acc[exact])) if exact.any() else float(np.nanmin(acc))
        excess = acc.to_numpy(dtype=float) / best
        t = g["solve_time_median"].to_numpy(dtype=float) * 1e3
        for label, (marker, color) in styles.items():
            sel = np.array([_style(k, b) == label for k, b in zip(kinds, g["backend"],
                                                                   strict=True)])
            sel &= np.isfinite(t) & np.isfinite(excess)
            if sel.any():
                ax.scatter(t[sel], excess[sel], marker=marker, color=color, s=28, label=label,
                           alpha=0.85)
        for j, i in enumerate(np.flatnonzero(np.array([k != "exact QP" for k in kinds]))):
            if np.isfinite(t[i]) and np.isfinite(excess[i]):  # alternate sides: no overlap
                right = j % 2 == 0
                ax.annotate(g["base"].iloc[i], (t[i], excess[i]), fontsize=7,
                            xytext=(4, 2) if right else (-4, -10), textcoords="offset points",
                            ha="left" if right else "right")
        if exact.any():
            j = int(np.nanargmin(np.where(exact, t, np.inf)))
            ax.annotate(f"fastest exact: {g['base'].iloc[j]}", (t[j], excess[j]), fontsize=7,
                        xytext=(3, -10), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_xlabel("median solve time per step (ms)")
        what = "RMS position error" if sc.quadrotor else "mean stage cost"
        ax.set_ylabel(f"{what} / the best exact backend's")
        ax.axhline(1.0, color="k", lw=0.6, ls=":")
        ax.set_title(sc.name if sc.name == sc.system else f"{sc.name} ({sc.system})", fontsize=10)
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(scs):]:
        ax.set_visible(False)
    fig.suptitle("accuracy against solve time, every backend on every system (1: as good as the "
                 "best exact backend whose runs all completed certified)", fontsize=10)
    save(fig, path)


def _style(kind: str, backend: str) -> str:
    if kind == "exact QP":
        return f"exact, {_formulation(backend)}"
    if kind == "metaheuristic":
        return "metaheuristic"
    return "NMPC" if _base(backend) in _NMPC else ""


def write_systems_report(out: Path, summary: pd.DataFrame, study: Study,
                         figures: bool = True) -> None:
    """``rankings.md``, ``rankings.csv`` and (with ``figures``) the cross-system figure, for a
    study with scenarios of more than one system; nothing otherwise."""
    if len({sc.system for sc in study.scenarios}) < 2 or summary.empty:
        return
    # a study whose runs all failed, or that has no metaheuristic, lacks some columns: NaN
    summary = summary.reindex(columns=list(dict.fromkeys(
        [*summary.columns, *_NEEDED])))
    ranks, meta, text = rankings(summary, study)
    (out / "rankings.md").write_text(text)
    pd.concat([ranks.assign(kind="exact"), meta.assign(kind="metaheuristic")],
              ignore_index=True).to_csv(out / "rankings.csv", index=False)
    if figures:
        (out / "figures").mkdir(exist_ok=True)
        _figure(summary, study, out / "figures" / "systems_accuracy_vs_time.png")
