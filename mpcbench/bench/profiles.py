"""Performance profiles of a test-set run (``bench-qp --problems``): who solves how much, how fast.

From the per-solve rows of :func:`mpcbench.bench.problems.bench_problem_set` (a ``success``
verdict and a wall time per problem, backend and setting):

Dolan-More performance profile
    For problem ``p`` and backend ``s``, the ratio ``r_ps = t_ps / min_s t_ps`` of its time to
    the fastest successful backend's (``inf`` when ``s`` did not succeed; problems no backend
    solved are left out of the minimum but count in the denominator); the profile of ``s`` is
    ``rho_s(tau) = |{p : r_ps <= tau}| / |P|``, the fraction of the problems it solves within a
    factor ``tau`` of the best (Dolan & More, "Benchmarking optimization software with
    performance profiles", Math. Programming 91, 2002). ``rho_s(1)`` is how often ``s`` is the
    fastest; ``rho_s(inf)`` its success rate.
Cumulative number solved against time
    ``|{p : s succeeded on p within t seconds}|`` against ``t``.

Both are step functions, evaluated exactly at their jumps; :func:`plot_profiles` draws them per
setting, one panel pair for the native backends and one for the ``qpsolvers:*`` family (at
most ten lines per axes).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["cumulative_solved", "performance_ratios", "plot_profiles", "profile_at"]


def performance_ratios(per: pd.DataFrame, setting: str) -> pd.DataFrame:
    """``r_ps`` of one setting: problems as rows, backends as columns (``inf``: not solved)."""
    g = per[per["setting"] == setting]
    t = g.pivot(index="problem", columns="backend", values="time_s")
    ok = g.pivot(index="problem", columns="backend", values="success").astype(bool)
    t = t.where(ok, np.inf)
    best = t.min(axis=1)
    ratios = t.div(best.where(np.isfinite(best), np.nan), axis=0)
    return ratios.fillna(np.inf)


def profile_at(ratios: pd.DataFrame, taus: Sequence[float]) -> pd.DataFrame:
    """``rho_s(tau)`` for every backend (columns) at every ``tau`` (rows)."""
    r = ratios.to_numpy(float)
    n = max(1, r.shape[0])
    rho = [(r <= tau).sum(axis=0) / n for tau in taus]
    return pd.DataFrame(rho, index=pd.Index(list(taus), name="tau"), columns=ratios.columns)


def cumulative_solved(per: pd.DataFrame, setting: str) -> dict[str, np.ndarray]:
    """Per backend, the sorted wall times of its successful solves at ``setting`` (the count
    solved within ``t`` is the number of entries ``<= t``)."""
    g = per[(per["setting"] == setting) & per["success"]]
    return {b: np.sort(v["time_s"].to_numpy(float)) for b, v in g.groupby("backend")}


def _groups(names: Sequence[str]) -> list[tuple[str, list[str]]]:
    family = sorted(n for n in names if ":" in n)
    native = sorted(n for n in names if ":" not in n)
    return [(title, group) for title, group in (("native backends", native),
                                                ("through qpsolvers (cold)", family)) if group]


def plot_profiles(per: pd.DataFrame, out: str | Path, *, title: str = "") -> list[Path]:
    """One PNG per setting (``profiles_<setting>.png`` in ``out``): the performance profile and
    the cumulative number solved against time, per group of backends."""
    from mpcbench.study.figures import pyplot, save

    plt = pyplot()
    out = Path(out)
    paths = []
    n_problems = per["problem"].nunique()
    styles = ["-", "--", "-.", ":"]
    for setting in per["setting"].unique():
        ratios = performance_ratios(per, setting)
        solved = cumulative_solved(per, setting)
        groups = _groups(list(ratios.columns))
        fig, axes = plt.subplots(len(groups), 2, figsize=(14.5, 4.2 * len(groups)),
                                 squeeze=False)
        finite = ratios.to_numpy(float)
        finite = finite[np.isfinite(finite)]
        top = max(2.0, float(finite.max()) * 1.2) if finite.size else 2.0
        taus = np.unique(np.r_[1.0, np.sort(finite), top])
        rho = profile_at(ratios, taus.tolist())
        times = per.loc[per["setting"] == setting, "time_s"].to_numpy(float)
        t_lo, t_hi = max(1e-7, times.min() * 0.8), times.max() * 1.2
        for row, (group_title, names) in enumerate(groups):
            ax_p, ax_c = axes[row]
            cmap = plt.get_cmap("tab10")
            for k, name in enumerate(names):
                style = {"color": cmap(k % 10), "linestyle": styles[(k // 10) % 4], "lw": 1.6}
                ax_p.step(taus, rho[name], where="post", label=name, **style)
                ts = solved.get(name, np.zeros(0))
                xs = np.r_[t_lo, ts, t_hi]
                ys = np.r_[0, np.arange(1, ts.size + 1), ts.size]
                ax_c.step(xs, ys, where="post", label=name, **style)
            ax_p.set_xscale("log")
            ax_p.set_xlim(1.0, top)
            ax_p.set_ylim(-0.02, 1.02)
            ax_p.set_xlabel("tau: time within a factor tau of the fastest backend")
            ax_p.set_ylabel("fraction of problems solved")
            ax_p.set_title(f"{setting}: performance profile, {group_title}")
            ax_p.grid(alpha=0.3)
            ax_c.set_xscale("log")
            ax_c.set_xlim(t_lo, t_hi)
            ax_c.set_ylim(-0.5, n_problems + 0.5)
            ax_c.set_xlabel("wall time per solve (s)")
            ax_c.set_ylabel(f"problems solved (of {n_problems})")
            ax_c.set_title(f"{setting}: solved within a time, {group_title}")
            ax_c.grid(alpha=0.3)
            ax_c.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8, frameon=False,
                        title="both panels")
        if title:
            fig.suptitle(title)
        paths.append(save(fig, out / f"profiles_{setting}.png"))
    return paths
