"""The study's HTML report (``report.html`` beside ``summary.md``): one self-contained file that
opens offline.

It holds the study's tables (sortable by a click on a column head, units in the heads, the 95 %
half-widths beside the means), two interactive plots drawn with plotly (accuracy against step
time, one point per run; step-time distributions per backend, one point per run; hovering shows
the run id, the seed and the values), the committed figures (the PNGs of ``figures/``, inlined),
the runs that did not complete or are not stored with their reasons, and the provenance.
plotly's JavaScript is embedded once in the page, so nothing is fetched when it opens.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mpcbench.study.schema import Study

__all__ = ["write_html"]

#: the column-sorting script: numbers by their value (data-v), text alphabetically
_SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th').forEach(function (th, col) {
    th.addEventListener('click', function () {
      var body = table.tBodies[0];
      var rows = Array.from(body.rows);
      var up = th.dataset.dir !== 'up';
      th.dataset.dir = up ? 'up' : 'down';
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y);
        var d = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : String(x).localeCompare(String(y));
        return up ? d : -d;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; max-width: 1400px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #eee; cursor: pointer; position: sticky; top: 0; }
td.t, th.t { text-align: left; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
pre { background: #f6f6f6; padding: 1em; overflow-x: auto; font-size: 12px; }
.note { color: #555; font-size: 13px; }
"""


def _cell(v: Any, ci: float | None = None) -> str:
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        x = float(v)
        text = "-" if not math.isfinite(x) else f"{x:.4g}"
        if ci is not None and math.isfinite(ci) and math.isfinite(x):
            text += f" ± {ci:.2g}"
        key = x if math.isfinite(x) else (1e308 if x > 0 else -1e308)
        return f'<td data-v="{key!r}">{html.escape(text)}</td>'
    s = "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)
    return f'<td class="t" data-v="{html.escape(s, quote=True)}">{html.escape(s)}</td>'


def _table(df: pd.DataFrame, metrics: list[str], units: dict[str, str]) -> str:
    text_cols = [c for c in ("controller", "preset", "backend", "scenario", "completed")
                 if c in df]
    head = "".join(f'<th class="t">{html.escape(c)}</th>' for c in text_cols) + "".join(
        f"<th>{html.escape(m)}{f' ({units[m]})' if units.get(m) else ''}</th>" for m in metrics)
    rows = []
    for _, r in df.iterrows():
        cells = [_cell(f"{r['completed']}/{r['runs']}" if c == "completed" and "runs" in r
                       else r[c]) for c in text_cols]
        cells += [_cell(r.get(m, math.nan), r.get(f"{m}_ci95")) for m in metrics]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return (f'<table class="sortable"><thead><tr>{head}</tr></thead><tbody>'
            + "".join(rows) + "</tbody></table>")


def _plots(runs: pd.DataFrame) -> list[str]:
    """The two interactive plots (plotly ``div``s, no script of their own)."""
    import plotly.graph_objects as go

    if runs.empty or "solve_time_median" not in runs:
        return []
    from mpcbench.study.run_figures import run_name

    df = runs.copy()
    df["label"] = [run_name(r) for _, r in df.iterrows()]  # as the figures name the runs
    if {"rmse_x", "rmse_y", "rmse_z"} <= set(df):
        df["rmse_norm"] = np.sqrt(df["rmse_x"] ** 2 + df["rmse_y"] ** 2 + df["rmse_z"] ** 2)
    done = df[(df["status"] == "completed") & df["solve_time_median"].notna()]
    figs = []
    if "rmse_norm" in done and len(done):
        scatter = go.Figure()
        for label, g in done.groupby("label", sort=True):
            scatter.add_trace(go.Scatter(
                x=1e3 * g["solve_time_median"], y=g["rmse_norm"], mode="markers", name=label,
                customdata=np.stack([g["run_id"], g["seed"], g["scenario"]], axis=1),
                hovertemplate="%{customdata[0]}<br>seed %{customdata[1]}, %{customdata[2]}"
                              "<br>solve time median %{x:.4g} ms<br>RMSE norm %{y:.4g} m"
                              "<extra></extra>"))
        scatter.update_layout(title="Accuracy against step time (completed runs)",
                              xaxis_title="solve time per step, median (ms)",
                              yaxis_title="RMSE norm (m)", xaxis_type="log", yaxis_type="log",
                              height=600)
        figs.append(scatter)
    timed = df[df["solve_time_median"].notna()]
    if len(timed):
        order = timed.groupby("label")["solve_time_median"].median().sort_values().index
        box = go.Figure()
        for label in order:
            g = timed[timed["label"] == label]
            box.add_trace(go.Box(
                y=1e3 * g["solve_time_median"], name=label, boxpoints="all", jitter=0.4,
                customdata=np.stack([g["run_id"], g["seed"], g["status"]], axis=1),
                hovertemplate="%{customdata[0]}<br>seed %{customdata[1]} (%{customdata[2]})"
                              "<br>solve time median %{y:.4g} ms<extra></extra>"))
        box.update_layout(title="Step time per backend, one point per run (sorted by median)",
                          yaxis_title="solve time per step, median (ms)", yaxis_type="log",
                          showlegend=False, height=600)
        figs.append(box)
    return [f.to_html(full_html=False, include_plotlyjs=False) for f in figs]


def write_html(out: Path, study: Study, runs: pd.DataFrame, summary: pd.DataFrame,
               corrupt: list[str], missing: list[str]) -> Path:
    """Write ``out/report.html`` (see the module doc)."""
    from plotly.offline import get_plotlyjs

    from mpcbench.simulation.metrics import metric_table

    units = {m.name: m.unit for m in metric_table().values()}
    parts = [f"<h1>{html.escape(study.name)}</h1>"]
    if study.description:
        parts.append(f"<p>{html.escape(study.description.strip())}</p>")
    n_ok = int((runs["status"] == "completed").sum()) if len(runs) else 0
    parts.append(f'<p class="note">{len(runs)} runs stored, {n_ok} completed. Means over seeds '
                 f"± the half-width of a 95 % t-interval; click a column head to sort.</p>")
    for t in study.tables:
        df = summary if t.scenarios is None else summary[summary["scenario"].isin(t.scenarios)]
        parts += [f"<h2>{html.escape(t.title)}</h2>", _table(df, list(t.metrics), units)]
    plots = _plots(runs)
    if plots:
        parts += ["<h2>Interactive plots</h2>", *plots]
    figures = sorted((out / "figures").glob("*.png")) if (out / "figures").is_dir() else []
    if figures:
        parts.append("<h2>Figures</h2>")
        for p in figures:
            data = base64.b64encode(p.read_bytes()).decode()
            parts.append(f'<h3>{html.escape(p.stem)}</h3><img alt="{html.escape(p.stem)}" '
                         f'src="data:image/png;base64,{data}">')
    failed = runs[runs["status"] != "completed"] if len(runs) else runs
    parts.append("<h2>Runs that did not complete or are not stored</h2>")
    if len(failed) or corrupt or missing:
        rows = [{"run_id": r["run_id"], "status": r["status"], "reason": r.get("reason", "")}
                for _, r in failed.iterrows()]
        rows += [{"run_id": line.split(": ", 1)[0], "status": "unreadable",
                  "reason": line.split(": ", 1)[-1]} for line in corrupt]
        rows += [{"run_id": rid, "status": "not stored", "reason": "--resume runs it"}
                 for rid in missing]
        parts.append(_plain(rows))
    else:
        parts.append("<p>None: every run completed.</p>")
    prov = out / "provenance.json"
    if prov.exists():
        parts += ["<h2>Provenance</h2>",
                  f"<pre>{html.escape(json.dumps(json.loads(prov.read_text()), indent=1))}</pre>"]
    page = (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{html.escape(study.name)}"
            f" - mpcbench report</title><style>{_CSS}</style>"
            f"<script>{get_plotlyjs()}</script></head><body>" + "\n".join(parts)
            + f"<script>{_SORT_JS}</script></body></html>")
    path = out / "report.html"
    from mpcbench.study.storage import atomic_write

    atomic_write(path, page.encode(), sync=False)
    return path


def _plain(rows: list[dict]) -> str:
    """A sortable table of text rows (run, status, reason)."""
    head = "".join(f'<th class="t">{c}</th>' for c in ("run", "status", "reason"))
    body = "".join("<tr>" + _cell(r["run_id"]) + _cell(r["status"]) + _cell(r["reason"])
                   + "</tr>" for r in rows)
    return f'<table class="sortable"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'
