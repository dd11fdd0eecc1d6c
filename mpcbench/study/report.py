"""Tables and figures from stored runs (``mpcbench report DIR`` rebuilds them without rerunning).

The report stands on the run records alone: ``runs.csv`` is rebuilt from them (it is a derived
view), a record or trace that cannot be read is named and left out, and every group is counted
against the runs the study defines, so that a run missing from the store shows (``2/3 (1
missing)``) instead of shrinking the group.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from mpcbench.simulation.metrics import metric_table
from mpcbench.study.parse import load_study
from mpcbench.study.schema import Study
from mpcbench.study.storage import (
    ID_COLUMNS,
    load_store,
    runs_table,
    write_runs_csv,
)

__all__ = ["GROUP_COLUMNS", "MISSING_LISTED", "missing_runs", "summarise",
           "with_expected", "write_report"]

GROUP_COLUMNS = ["controller", "preset", "backend", "scenario"]
_NON_METRIC = {*ID_COLUMNS, "status", "reason", "traceback", "failure_messages"}


def _t95(n: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, n - 1)) if n > 1 else math.nan


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (controller, preset, backend, scenario): n runs, n completed, and for every
    numeric metric its mean over seeds and the half-width of a 95 % t-interval (NaN for one seed).

    Each metric is averaged over the runs its ``aggregate`` names (:func:`metric_table`):
    tracking metrics (errors, settling, effort, chattering) over the *completed* runs only,
    since a diverged run's error up to its divergence is not a tracking result; optimiser
    metrics (solve times, deadline misses, cost gaps, violations, evaluations) and ``t_end``
    over every run. A column the table does not know is averaged over completed runs. An
    infinite value (never settled) makes the mean infinite."""
    if runs.empty:
        return pd.DataFrame(columns=GROUP_COLUMNS)
    table = metric_table()
    metrics = [c for c in runs.columns
               if c not in _NON_METRIC and pd.api.types.is_numeric_dtype(runs[c])]
    over_all = {m for m in metrics if m in table and table[m].aggregate == "all"}
    rows = []
    for key, g in runs.groupby(GROUP_COLUMNS, sort=False, dropna=False):
        row = dict(zip(GROUP_COLUMNS, key, strict=True))
        row["runs"] = len(g)
        row["completed"] = int((g["status"] == "completed").sum())
        statuses = g["status"].value_counts()
        row["statuses"] = ", ".join(f"{k} {v}" for k, v in statuses.items())
        ok = g["status"] == "completed"
        for m in metrics:
            src = g if m in over_all else g[ok]
            v = src[m].to_numpy(dtype=float)
            v = v[~np.isnan(v)]
            if v.size and np.isinf(v).any():
                row[m], row[f"{m}_ci95"] = float(v[np.isinf(v)][0]), math.nan
                continue
            row[m] = float(v.mean()) if v.size else math.nan
            row[f"{m}_ci95"] = float(_t95(v.size) * v.std(ddof=1) / math.sqrt(v.size)) \
                if v.size > 1 else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _fmt(v: float, ci: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "not settled" if v > 0 else "-inf"
    s = f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"
    if ci is not None and not math.isnan(ci):
        s += f" ± {ci:.2g}"
    return s


def _with_degradation(summary: pd.DataFrame, baseline: str) -> pd.DataFrame:
    """Add ``rmse_norm`` = sqrt(rmse_x^2 + rmse_y^2 + rmse_z^2) and ``vs_baseline``, its relative
    change against the same controller, preset and backend in the ``baseline`` scenario."""
    df = summary.copy()
    df["rmse_norm"] = np.sqrt(df["rmse_x"] ** 2 + df["rmse_y"] ** 2 + df["rmse_z"] ** 2)
    base = df[df["scenario"] == baseline].set_index(["controller", "preset",
                                                     "backend"])["rmse_norm"]
    keys = list(zip(df["controller"], df["preset"], df["backend"], strict=True))
    ref = np.array([base.get(k, math.nan) for k in keys], dtype=float)
    df["vs_baseline"] = df["rmse_norm"] / ref - 1.0
    return df


def _pct(v: float) -> str:
    """A relative change ``v`` as a percentage, or as a ratio (``31x``, ``0.05x``) where the
    ratio passes 10 or falls under 0.1: against a base near zero (an ideal hover's RMSE of
    1e-14 m) a percentage such as +3131860690533 % says nothing a reader can use."""
    if v is None or not math.isfinite(v):
        return "-"
    ratio = 1.0 + v
    if ratio >= 10.0 or 0.0 <= ratio <= 0.1:
        return f"{ratio:.3g}x" if 1e-3 <= ratio < 1e3 else f"{ratio:.2g}x"
    return f"{100 * v:+.0f} %"


def with_expected(summary: pd.DataFrame, runs: pd.DataFrame, study: Study,
                  specs: list | None = None) -> pd.DataFrame:
    """``summary`` with the columns ``expected`` (runs the study defines per group) and
    ``missing`` (of those, not stored), and a row for every group with no stored run at all;
    groups in the order of their first run id (stored or defined), as the run table is."""
    specs = study.runs() if specs is None else specs  # the grid, expanded once by the caller
    ids = pd.DataFrame([s.key() for s in specs], columns=ID_COLUMNS)
    expected = ids.groupby(GROUP_COLUMNS, sort=False).size().rename("expected")
    present = runs[runs["run_id"].isin(set(ids["run_id"]))] if len(runs) else ids.iloc[:0]
    stored = present.groupby(GROUP_COLUMNS, sort=False).size().rename("stored")
    first = (pd.concat([ids, runs[ID_COLUMNS]]) if len(runs) else ids
             ).groupby(GROUP_COLUMNS, sort=False)["run_id"].min().rename("first")
    df = (summary.set_index(GROUP_COLUMNS) if len(summary)
          else pd.DataFrame(index=expected.index[:0], columns=["runs", "completed", "statuses"]))
    df = df.join(expected, how="outer").join(stored).join(first)
    for col in ("runs", "completed", "expected", "stored"):
        df[col] = df[col].fillna(0).astype(int)
    df["statuses"] = df["statuses"].fillna("")
    df["missing"] = df["expected"] - df["stored"]
    return df.sort_values("first", kind="stable").drop(columns=["first", "stored"]).reset_index()


def _completed_cell(r) -> str:
    """``completed/expected``, then what the rest are: other statuses and runs not stored."""
    total = max(int(r["expected"]), int(r["runs"])) if "expected" in r else int(r["runs"])
    rest = [f"{k} {v}" for k, v in _status_counts(r["statuses"]) if k != "completed"]
    if r.get("missing", 0):
        rest.append(f"{int(r['missing'])} missing")
    return f"{r['completed']}/{total}" + (f" ({', '.join(rest)})" if rest else "")


def _status_counts(statuses: str) -> list[tuple[str, int]]:
    out = []
    for part in filter(None, (p.strip() for p in str(statuses).split(","))):
        name, _, count = part.rpartition(" ")
        out.append((name, int(count)))
    return out


def _markdown_table(summary: pd.DataFrame, metrics, scenarios, baseline: str | None = None) -> str:
    df = summary if scenarios is None else summary[summary["scenario"].isin(scenarios)]
    if baseline is not None and len(df):
        df = _with_degradation(df, baseline)
        metrics = [*metrics, "rmse_norm", f"vs_{baseline}"]
        df = df.rename(columns={"vs_baseline": f"vs_{baseline}"})
    header = ["controller", "preset", "backend", "scenario", "completed", *metrics]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, r in df.iterrows():
        cells = [str(r["controller"]), str(r["preset"]), str(r["backend"]), str(r["scenario"]),
                 _completed_cell(r)]
        for m in metrics:
            if m.startswith("vs_"):
                cells.append(_pct(r.get(m, math.nan)))
            else:
                cells.append(_fmt(r.get(m, math.nan), r.get(f"{m}_ci95", math.nan))
                             if m in r else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _aggregate_note(metrics) -> str:
    """Which of a table's metrics are means over completed runs only, which over every run."""
    table = metric_table()
    done = [m for m in metrics if m not in table or table[m].aggregate == "completed"]
    every = [m for m in metrics if m in table and table[m].aggregate == "all"]
    parts = []
    if done:
        parts.append(f"over completed runs only (a run that diverged is not compared on the "
                     f"steps it flew): {', '.join(done)}")
    if every:
        parts.append(f"over every run: {', '.join(every)}")
    return "Means " + "; ".join(parts) + "."


def write_report(out: Path, study: Study | None = None, figures: bool = True) -> pd.DataFrame:
    """Write summary.csv, summary.md and figures for the runs stored in ``out``."""
    out = Path(out)
    if study is None:
        study = load_study(out / "study.toml")
    rows, corrupt = load_store(out)
    write_runs_csv(out, rows)  # a derived view: always rebuilt from the records
    runs = runs_table(rows)
    specs = study.runs()  # expanded once (100,000 runs: a second each time)
    summary = with_expected(summarise(runs), runs, study, specs)
    summary.to_csv(out / "summary.csv", index=False)
    n_expected = len(specs)
    n_completed = int((runs["status"] == "completed").sum()) if len(runs) else 0
    missing = int(summary["missing"].sum())
    parts = [f"# {study.name}", ""]
    if study.description:
        parts += [study.description.strip(), ""]
    stored = (f"{len(runs)} runs, {n_completed} completed" if not missing else
              f"{len(runs)} of {n_expected} runs stored ({missing} missing), {n_completed} "
              f"completed")
    parts += [f"{stored}. Mean over seeds, ± the half-width of a 95 % t-interval where there are "
              f"several seeds. Metrics are defined in docs/metrics.md; times in seconds.", ""]
    for t in study.tables:
        parts += [f"## {t.title}", "",
                  _markdown_table(summary, t.metrics, t.scenarios, t.baseline), "",
                  _aggregate_note(t.metrics), ""]
        if t.baseline is not None:
            parts += [f"rmse_norm = sqrt(rmse_x^2 + rmse_y^2 + rmse_z^2); vs_{t.baseline}: its "
                      f"change against the same controller in scenario '{t.baseline}' (a ratio "
                      f"where it passes 10x or falls under 0.1x).", ""]
    failed = runs[runs["status"] != "completed"] if len(runs) else runs
    if len(failed):
        parts += ["## Runs that did not complete", "", "| run | status | t_end | reason |",
                  "|---|---|---|---|"]
        for _, r in failed.iterrows():
            parts.append(f"| {r['run_id']} | {r['status']} | "
                         f"{_fmt(r.get('t_end', math.nan), None)} | "
                         f"{str(r.get('reason', '')).replace('|', '/')} |")
        parts.append("")
    parts += _failure_section(runs)
    not_stored = missing_runs(specs, runs, corrupt)
    parts += _store_section(out, corrupt, not_stored)
    (out / "summary.md").write_text("\n".join(parts))
    if figures:
        from mpcbench.study.run_figures import scenario_figures

        scenario_figures(out, runs, study)
        for t in study.tables:  # the steps toward a baseline: each controller across scenarios
            if t.baseline is not None and len(summary):
                from mpcbench.study.figures import plot_by_scenario

                order = list(t.scenarios or [s.name for s in study.scenarios])
                plot_by_scenario(_with_degradation(summary, t.baseline), "rmse_norm", order,
                                 out / "figures" / f"{t.name}_by_scenario.png", t.title)
    from mpcbench.study.html import write_html
    from mpcbench.study.systems_report import write_systems_report

    write_systems_report(out, summary, study, figures)

    write_html(out, study, runs, summary, corrupt, not_stored[:MISSING_LISTED])
    return summary


def _messages(value) -> list[str]:
    """A run record's ``failure_messages`` (a list of strings; absent, None, NaN or empty in
    records written before it existed or by runs without failures: none)."""
    if isinstance(value, str):  # a list that went through a CSV file, as JSON or as repr
        for parse in (json.loads, ast.literal_eval):
            try:
                value = parse(value)
                break
            except (ValueError, SyntaxError):
                continue
        if isinstance(value, str):
            value = [value]
    if not isinstance(value, (list, tuple, np.ndarray)):
        return []  # None, NaN, a number: no messages
    return [str(m) for m in value if isinstance(m, str) and m.strip()]


def _failure_section(runs: pd.DataFrame) -> list[str]:
    """summary.md's list of the runs that stored failure messages (none: no section)."""
    if "failure_messages" not in runs.columns:
        return []
    lines = []
    for _, r in runs.iterrows():
        msgs = _messages(r["failure_messages"])
        if msgs:
            text = "; ".join(m.replace("|", "/") for m in msgs)
            lines.append(f"| {r['run_id']} | {_fmt(r.get('solver_failures', math.nan), None)} "
                         f"| {text} |")
    if not lines:
        return []
    return ["## Solver failure messages", "",
            "Why solves failed, per run that stored messages: the first distinct messages, each "
            "as `count x message` (solver_failures counts every failing step, docs/metrics.md).",
            "", "| run | solver_failures | messages |", "|---|---|---|", *lines, ""]


#: run ids listed by name in summary.md's section on missing runs
MISSING_LISTED = 20


def missing_runs(specs: list, runs: pd.DataFrame, corrupt: list[str]) -> list[str]:
    """The run ids of ``specs`` with neither a record in ``runs`` nor an unreadable file named
    in ``corrupt`` (one set of what is known: a study may hold 100,000 runs)."""
    known = (set(runs["run_id"]) if len(runs) else set()) | {
        line.split(": ", 1)[0].rsplit(".", 1)[0] for line in corrupt}
    return [s.run_id for s in specs if s.run_id not in known]


def _store_section(out: Path, corrupt: list[str], missing: list[str]) -> list[str]:
    """summary.md's section on what the store lacks: files that could not be read, runs the
    study defines that have no record (``missing``, :func:`missing_runs`; none of either: no
    section)."""
    if not (corrupt or missing):
        return []
    lines = ["## Runs not in the tables", "",
             f"`mpcbench run <study> --resume --out {out}` runs them (again).", ""]
    lines += [f"- unreadable, left out: `{line}`" for line in corrupt]
    lines += [f"- not stored: `{rid}`" for rid in missing[:MISSING_LISTED]]
    if len(missing) > MISSING_LISTED:
        lines.append(f"- and {len(missing) - MISSING_LISTED} more not stored")
    return [*lines, ""]

