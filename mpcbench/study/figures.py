"""Figures (matplotlib, PNG). Nothing here runs a simulation.

Each plot takes a mapping ``label -> Trace`` (time, position, reference), so it
serves a live :class:`~mpcbench.simulation.simulate.SimLog` (:func:`trace_of`) and the
traces a study stored on disk alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpcbench.simulation.simulate import SimLog

__all__ = ["AGREE_TOL", "MAX_SERIES", "Trace", "legend", "merge_agreeing", "plot_by_scenario",
           "plot_position_error", "plot_trajectory_3d", "position_error_figure", "pyplot", "save",
           "trace_of", "trajectory_figure"]


@dataclass(frozen=True)
class Trace:
    """One run's position against its reference: ``t`` (n,), ``pos`` and ``ref`` (n, 3)."""

    t: np.ndarray
    pos: np.ndarray
    ref: np.ndarray


def trace_of(log: SimLog, max_points: int = 3000) -> Trace:
    """The (decimated) position trace of a simulation log."""
    s = slice(None, None, max(1, log.t.size // max_points))
    return Trace(log.t[s], log.state[s, :3], log.reference.pos[s])


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG (creating the folder) and close it.

    The PNG is a 256-colour palette image (Pillow's median cut, not dithered): a figure's flat
    colours and its anti-aliasing come through unchanged to the eye, at about a third of the
    bytes of matplotlib's RGBA file (291 kB -> 85 kB for bench-horizon's four panels). The
    figures under ``results/`` are committed, so every regeneration adds them to the history."""
    import io

    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")  # a legend beside the axes
    pyplot().close(fig)                                           # is never cut
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                   dither=Image.Dither.NONE).save(path, optimize=True)
    return path


def legend(ax, n: int) -> None:
    """Inside the axes (at most :data:`MAX_SERIES` entries per axes, so it always fits)."""
    ax.legend(fontsize=7 if n <= 6 else 6, loc="best", framealpha=0.8)


#: the most series one axes carries; more go to further panels (small multiples)
MAX_SERIES = 10
#: runs whose positions agree within this (m, at every stored sample) are drawn as one line
AGREE_TOL = 1e-4


def merge_agreeing(traces: Mapping[str, Trace], tol: float = AGREE_TOL) -> dict[str, Trace]:
    """``traces`` with the runs whose positions agree within ``tol`` at every sample (the
    exact backends of one cascade fly the same flight) merged into one entry, labelled
    ``"<first> and k more (within tol m)"``; the others as they are, in their order."""
    groups: list[tuple[str, Trace, list[str]]] = []
    for label, tr in traces.items():
        for _, rep, members in groups:
            if rep.pos.shape == tr.pos.shape and np.array_equal(rep.t, tr.t) and \
                    float(np.max(np.abs(rep.pos - tr.pos), initial=0.0)) <= tol:
                members.append(label)
                break
        else:
            groups.append((label, tr, [label]))
    out: dict[str, Trace] = {}
    for label, tr, members in groups:
        if len(members) > 1:
            label = f"{label} and {len(members) - 1} more (within {tol:g} m)"
        out[label] = tr
    return out


def _panels(n: int) -> list[slice]:
    """Consecutive slices of at most :data:`MAX_SERIES` of ``n`` series (at least one)."""
    k = max(1, -(-n // MAX_SERIES))
    per = -(-n // k)
    return [slice(i, min(n, i + per)) for i in range(0, max(n, 1), per)]


def trajectory_figure(traces: Mapping[str, Trace], title: str = ""):
    """The figure of :func:`plot_trajectory_3d` (one 3-D panel per ten merged series)."""
    plt = pyplot()
    merged = merge_agreeing(traces)
    items = list(merged.items())
    ref = max(traces.values(), key=lambda tr: tr.t.size).ref
    panels = _panels(len(items))
    cols = min(2, len(panels))
    rows = -(-len(panels) // cols)
    fig = plt.figure(figsize=(6.5 * cols, 5.5 * rows))
    for k, part in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.2, label="reference")
        for label, tr in items[part]:
            ax.plot(tr.pos[:, 0], tr.pos[:, 1], tr.pos[:, 2], lw=0.9, label=label)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        legend(ax, len(items[part]) + 1)
    if title:
        fig.suptitle(title)
    return fig


def plot_trajectory_3d(traces: Mapping[str, Trace], path: str | Path, title: str = "") -> Path:
    """3-D trajectories of several runs against the longest run's reference: runs that agree
    within :data:`AGREE_TOL` as one line, at most :data:`MAX_SERIES` per panel."""
    return save(trajectory_figure(traces, title), path)


def position_error_figure(traces: Mapping[str, Trace], title: str = ""):
    """The figure of :func:`plot_position_error` (one panel per ten merged series, shared
    axes)."""
    plt = pyplot()
    items = list(merge_agreeing(traces).items())
    panels = _panels(len(items))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 3.6 * len(panels)), sharex=True,
                             sharey=True, squeeze=False)
    for ax, part in zip(axes[:, 0], panels, strict=True):
        for label, tr in items[part]:
            e = np.linalg.norm(tr.pos - tr.ref, axis=1)
            ax.semilogy(tr.t, np.maximum(e, 1e-6), lw=0.9, label=label)
        ax.set_ylabel("|position error| (m)")
        ax.grid(True, which="both", alpha=0.3)
        legend(ax, len(items[part]))
    axes[-1, 0].set_xlabel("t (s)")
    if title:
        axes[0, 0].set_title(title)
    return fig


def plot_position_error(traces: Mapping[str, Trace], path: str | Path, title: str = "") -> Path:
    """Position error norm over time (log scale) for several runs, merged and paneled as
    :func:`plot_trajectory_3d`."""
    return save(position_error_figure(traces, title), path)


def plot_by_scenario(df, metric: str, scenarios: list[str], path: str | Path,
                     title: str = "") -> Path:
    """``metric`` of every controller (one line each, log scale) across ``scenarios`` in their
    order (a study's steps toward reality); ``df`` has the columns controller, preset, backend,
    scenario and ``metric``."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    x = np.arange(len(scenarios))
    for key, g in df.groupby(["controller", "preset", "backend"], sort=True):
        v = g.set_index("scenario")[metric].reindex(scenarios).to_numpy(dtype=float)
        label = " ".join(p for p in key if p != "-")
        ax.plot(x, np.where(v > 0, v, np.nan), marker="o", label=label)
    ax.set_xticks(x, scenarios)
    ax.set_yscale("log")
    ax.set_ylabel(metric)
    ax.grid(True, which="both", alpha=0.3)
    legend(ax, df.groupby(["controller", "preset", "backend"]).ngroups)
    ax.set_title(title)
    return save(fig, path)
