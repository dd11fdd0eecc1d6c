"""Single closed-loop runs behind ``mpcbench simulate``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pandas as pd

from .controllers import StandaloneSMC
from .disturbances import NoDisturbance, SeedDisturbance
from .figures import plot_position_error, plot_trajectory_3d, trace_of
from .metrics import compute_metrics
from .params import QuadrotorParams, SMCGains
from .references import make_reference
from .simulate import simulate

__all__ = ["single_run"]

_COLUMNS = ["run", "status", "t_end", "rmse_x", "rmse_y", "rmse_z", "max_position_error", "settling_time",
            "max_attitude_error", "control_effort", "chattering"]


def _table(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    return df[[c for c in _COLUMNS if c in df.columns] + [c for c in df.columns if c not in _COLUMNS]]


def _write(df: pd.DataFrame, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "metrics.csv", index=False)
    cols = [c for c in _COLUMNS if c in df.columns]
    (out / "metrics.md").write_text(df[cols].to_markdown(index=False, floatfmt=".4g") + "\n")


def single_run(*, controller: str, gains: str, reference: str, disturbance: str, kappa: float | None,
               duration: float, dt: float, out: Path | None, echo: Callable[[str], None]) -> dict:
    plant = QuadrotorParams() if kappa is None else QuadrotorParams(kappa=kappa)
    g = SMCGains.tuned() if gains == "tuned" else SMCGains.seed()
    dist = SeedDisturbance() if disturbance == "seed" else NoDisturbance()
    ref = make_reference(reference)
    log = simulate(StandaloneSMC(believed=plant, gains=g), ref, plant=plant, disturbance=dist, duration=duration, dt=dt)
    window = (10.0, min(60.0, duration)) if disturbance == "seed" else (0.0, duration)
    m = {"run": f"{controller}-{gains} {reference} {disturbance}", **compute_metrics(log, window=window)}
    df = _table([m])
    echo(df.T.to_string(header=False))
    if log.reason:
        echo(f"reason: {log.reason}")
    if out is not None:
        _write(df, out)
        plot_trajectory_3d({m["run"]: trace_of(log)}, out / "trajectory.png")
        plot_position_error({m["run"]: trace_of(log)}, out / "position_error.png")
        echo(f"wrote {out}/")
    return m
