"""Figures one can read: agreeing runs drawn as one line, at most ten series per axes (small
multiples beyond), legends inside the figure, solve-time boxes sorted by median."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbench.study.figures import (
    MAX_SERIES,
    Trace,
    merge_agreeing,
    position_error_figure,
    pyplot,
    trajectory_figure,
)


def _traces(identical: int = 11, distinct: int = 14) -> dict[str, Trace]:
    t = np.linspace(0.0, 10.0, 201)
    ref = np.stack([np.sin(t), np.cos(t), 0.1 * t], axis=1)
    out = {}
    for k in range(identical):  # one flight, up to 1e-6 m of noise: the exact backends
        out[f"exact-{k}"] = Trace(t, ref + 0.01 + 1e-6 * k, ref)
    for k in range(distinct):
        out[f"other-{k}"] = Trace(t, ref + 0.05 * (k + 1) * np.sin(3 * t)[:, None], ref)
    return out


def test_runs_that_agree_are_one_line_and_the_rest_stay():
    merged = merge_agreeing(_traces())
    assert len(merged) == 15
    assert "exact-0 and 10 more (within 0.0001 m)" in merged


@pytest.mark.parametrize("make", [position_error_figure, trajectory_figure])
def test_no_axes_carries_more_than_ten_series_and_no_legend_is_cut(make):
    fig = make(_traces(), "a title")
    fig.canvas.draw()
    axes = [ax for ax in fig.axes if ax.get_legend() is not None]
    assert len(axes) == 2  # 15 merged series: two panels
    shown = 0
    for ax in axes:
        lines = [ln for ln in ax.get_lines() if ln.get_label() != "reference"]
        assert len(lines) <= MAX_SERIES
        shown += len(lines)
        box = ax.get_legend().get_window_extent()
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1 and fig.bbox.y0 <= box.y0 \
            and box.y1 <= fig.bbox.y1, (box, fig.bbox)
    assert shown == 15
    pyplot().close(fig)


def test_a_few_runs_stay_on_one_panel():
    fig = position_error_figure(_traces(identical=2, distinct=3))
    assert len(fig.axes) == 1 and len(fig.axes[0].get_lines()) == 4
    pyplot().close(fig)


def test_the_frontier_joins_each_budget_sweep_and_finds_the_pareto_front():
    import pandas as pd

    from mpcbench.study.frontier import _pareto, _sweeps

    rows = [{"backend": "ssa", "scenario": "helix", "use_warm_start": False,
             "evaluations": e, "population": p, "solve_time_median": t}
            for e, p, t in ((110, 20, 1e-4), (330, 20, 3e-4), (1120, 20, 1e-3),
                            (1120, 10, 9e-4), (1120, 50, 8e-4))]
    rows.append({**rows[0], "use_warm_start": True, "solve_time_median": 2e-4})
    rows.append({**rows[0], "use_warm_start": True, "evaluations": 330,
                 "solve_time_median": 4e-4})
    sweeps = _sweeps(pd.DataFrame(rows))
    lengths = sorted(len(s) for s in sweeps)
    # the evaluations sweep at population 20 (3 points), the warm-started one (2); the
    # population points (1120 evaluations at 10 and 50) are no sweep of evaluations
    assert lengths == [2, 3], lengths
    assert all(s["solve_time_median"].is_monotonic_increasing for s in sweeps)
    front = _pareto(np.array([1.0, 2.0, 3.0, 4.0]), np.array([5.0, 6.0, 2.0, 2.0]))
    assert front.tolist() == [[1.0, 5.0], [3.0, 2.0]]


def test_a_series_is_named_by_its_run_with_its_status_and_no_empty_preset():
    from mpcbench.study.run_figures import series_name as _series

    run = {"controller": "mpc-smc", "preset": "tuned", "backend": "daqp", "status": "completed"}
    assert _series(run) == "mpc-smc:daqp [tuned]"
    assert _series({**run, "status": "diverged"}) == "mpc-smc:daqp [tuned] (diverged)"
    nmpc = {"controller": "nmpc", "preset": "-", "backend": "nmpc-rti", "status": "completed"}
    assert _series(nmpc) == "nmpc:nmpc-rti"


def test_the_frontier_labels_no_two_budgets_on_top_of_each_other(monkeypatch, tmp_path):
    """On the committed budgets study, whose exact backends' tolerance sweeps lie on top of one
    another: no two budget labels' points closer than LABEL_GAP (in decades), and the note on
    what is not drawn beneath the axes, not over the points."""
    import math
    from pathlib import Path

    from mpcbench.study import figures
    from mpcbench.study.frontier import LABEL_GAP, _figure, frontier_table

    drawn = []
    monkeypatch.setattr(figures, "save", lambda fig, path: drawn.append(fig) or Path(path))
    table = frontier_table(Path(__file__).resolve().parent.parent / "results" / "budgets")
    for preset in sorted(table["preset"].unique()):
        _figure(table, preset, tmp_path / f"{preset}.png")
    assert drawn
    labelled = 0
    for fig in drawn:
        for ax in fig.axes[:2]:
            at = [(math.log10(a.xy[0]), math.log10(a.xy[1])) for a in ax.texts
                  if hasattr(a, "xy")]
            labelled += len(at)
            for i, (u, v) in enumerate(at):
                for x, y in at[i + 1:]:
                    assert abs(u - x) >= LABEL_GAP[0] or abs(v - y) >= LABEL_GAP[1]
            notes = [t for t in ax.texts if t.get_text().startswith("not drawn")]
            assert all(t.get_position()[1] < 0 for t in notes)
        figures.pyplot().close(fig)
    assert labelled > 10  # the budgets are labelled, only not on top of each other
