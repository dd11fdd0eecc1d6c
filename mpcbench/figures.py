"""Figures (matplotlib, PNG) from simulation logs. Nothing here runs a simulation."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from .simulate import SimLog

__all__ = ["plot_trajectory_3d", "plot_position_error"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _decimate(log: SimLog, max_points: int = 3000) -> slice:
    return slice(None, None, max(1, log.t.size // max_points))


def plot_trajectory_3d(logs: Mapping[str, SimLog], path: str | Path, title: str = "") -> Path:
    """3-D trajectories of several runs against the reference of the first."""
    plt = _plt()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    first = next(iter(logs.values()))
    s = _decimate(first)
    r = first.reference.pos[s]
    ax.plot(r[:, 0], r[:, 1], r[:, 2], "k--", lw=1.2, label="reference")
    for name, log in logs.items():
        s = _decimate(log)
        p = log.state[s, :3]
        label = name if log.status.value == "completed" else f"{name} ({log.status.value} at {log.t_end:.1f} s)"
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.0, label=label)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left", fontsize=8)
    if title:
        ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_position_error(logs: Mapping[str, SimLog], path: str | Path, title: str = "") -> Path:
    """Position error norm over time (log scale) for several runs."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, log in logs.items():
        s = _decimate(log)
        e = np.linalg.norm(log.position_error[s], axis=1)
        ax.semilogy(log.t[s], np.maximum(e, 1e-6), lw=1.0, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|position error| (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
