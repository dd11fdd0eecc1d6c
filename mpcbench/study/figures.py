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

__all__ = ["Trace", "plot_by_scenario", "plot_position_error", "plot_trajectory_3d", "pyplot",
           "save", "trace_of"]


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
    """Write ``fig`` as PNG (creating the folder) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def _legend(ax, n: int) -> None:
    """Inside the axes for a few runs, beside them for many."""
    if n > 8:
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    else:
        ax.legend(fontsize=7, loc="upper left")


def plot_trajectory_3d(traces: Mapping[str, Trace], path: str | Path, title: str = "") -> Path:
    """3-D trajectories of several runs against the longest run's reference."""
    plt = pyplot()
    fig = plt.figure(figsize=(7 + (3.5 if len(traces) > 8 else 0), 6))
    ax = fig.add_subplot(projection="3d")
    ref = max(traces.values(), key=lambda tr: tr.t.size).ref
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.2, label="reference")
    for label, tr in traces.items():
        ax.plot(tr.pos[:, 0], tr.pos[:, 1], tr.pos[:, 2], lw=0.9, label=label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    _legend(ax, len(traces))
    if title:
        ax.set_title(title)
    return save(fig, path)


def plot_position_error(traces: Mapping[str, Trace], path: str | Path, title: str = "") -> Path:
    """Position error norm over time (log scale) for several runs."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8 + (3.5 if len(traces) > 8 else 0),
                                    4 + 0.08 * max(0, len(traces) - 12)))
    for label, tr in traces.items():
        e = np.linalg.norm(tr.pos - tr.ref, axis=1)
        ax.semilogy(tr.t, np.maximum(e, 1e-6), lw=0.9, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|position error| (m)")
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax, len(traces))
    if title:
        ax.set_title(title)
    return save(fig, path)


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
    _legend(ax, df.groupby(["controller", "preset", "backend"]).ngroups)
    ax.set_title(title)
    return save(fig, path)
