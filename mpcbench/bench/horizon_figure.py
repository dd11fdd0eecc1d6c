"""The figure of the horizon scaling (``mpcbench bench-horizon``): ``horizon.png``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["plot_horizon"]

def plot_horizon(df: pd.DataFrame, path: str | Path, title: str = "",
                 period: float = 0.01) -> Path:
    """Log-log median step time (build + solve) against N_p: one panel per (N_c mode,
    formulation) the sweep has, so that no axes carries more than one line per backend (at most
    ten), and in each the fastest backend at every horizon among the configurations with no
    failed step marked by a thick grey line beneath; a configuration with failed steps is drawn
    as an open marker (a backend that fails fast is not fast), one stopped at the budget as x.
    ``period``: the controller's (s), drawn as the deadline."""
    import pandas as pd

    from mpcbench.bench.horizon import FORMULATIONS, NC_MODES
    from mpcbench.study.figures import pyplot, save

    plt = pyplot()
    modes = [nc for nc in NC_MODES if (df["nc"].astype(str) == nc).any()] or list(NC_MODES)
    fig, axes = plt.subplots(len(modes), 2, figsize=(12, 4.5 * len(modes)), sharex=True,
                             sharey=True, squeeze=False)
    backends = sorted(df["backend"].unique())
    colours = {b: plt.get_cmap("tab10")(i % 10) for i, b in enumerate(backends)}
    failures = df["failures"] if "failures" in df else pd.Series(0.0, index=df.index)
    for row, nc in enumerate(modes):
        for col, form in enumerate(FORMULATIONS):
            ax = axes[row, col]
            sel = (df.nc.astype(str) == nc) & (df.formulation == form)
            panel, failed = df[sel], failures[sel].fillna(0) > 0
            times = panel["step_median_us"].astype(float) if "step_median_us" in panel \
                else pd.Series(dtype=float)
            done = panel[np.isfinite(times)]
            ok = panel[np.isfinite(times) & (panel.status == "ok") & ~failed]
            if len(ok):  # the fastest finished backend per horizon, every step usable
                best = ok.loc[ok.groupby("Np")["step_median_us"].idxmin()].sort_values("Np")
                ax.plot(best["Np"], best["step_median_us"], "-", color="grey", lw=6,
                        alpha=0.3, label="fastest per horizon", zorder=0)
            for b, g in panel.groupby("backend", sort=True):
                g = g.sort_values("Np")
                part = g[(g.status != "ok") & g["step_median_us"].notna()] \
                    if "step_median_us" in g else g.iloc[:0]
                bad = g[failed[g.index]] if "step_median_us" in g else g.iloc[:0]
                ax.plot(g["Np"], g.get("step_median_us"), "-", color=colours[b], marker="o",
                        ms=3, label=b)
                ax.plot(part["Np"], part["step_median_us"], "x", color=colours[b], ms=8)
                ax.plot(bad["Np"], bad["step_median_us"], "o", color=colours[b], ms=7,
                        mfc="white")
            # the deadline is named in the legend: a label beside the line was covered by the
            # legend where the deadline is high (the masses' 500 ms), and covers lines elsewhere
            ax.axhline(period * 1e6, color="grey", lw=0.8, ls=":",
                       label=f"Ts = {period * 1e3:g} ms")
            if not len(done):  # nothing finished here: axes a log scale can take, and say so
                ax.set_xlim(0.8 * df["Np"].min(), 1.25 * df["Np"].max())
                ax.set_ylim(1e1, 1e6)
                ax.text(0.5, 0.5, "no configuration finished", transform=ax.transAxes,
                        ha="center", color="grey")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{'N_c = 5' if nc == '5' else 'N_c = N_p'}, {form}", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            if row == len(modes) - 1:
                ax.set_xlabel("prediction horizon N_p")
            if col == 0:
                ax.set_ylabel("median MPC step (build + solve), us")
            if len(panel):
                ax.legend(fontsize=6.5, ncol=2, loc="best")
    fig.suptitle(title or "Horizon scaling (x: stopped at the time budget; open: some steps "
                          "failed)")
    return save(fig, path)
