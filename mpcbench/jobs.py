"""Ready-made jobs behind the command line: the main job and single runs."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pandas as pd

from .controllers import StandaloneSMC
from .disturbances import NoDisturbance, SeedDisturbance
from .figures import plot_position_error, plot_trajectory_3d
from .metrics import compute_metrics
from .params import QuadrotorParams, SMCGains
from .references import make_reference
from .simulate import simulate

__all__ = ["run_default_job", "single_run"]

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


def run_default_job(out: Path, duration: float = 60.0) -> str:
    """The standalone SMC on the seed's helix: tuned and seed gains, without disturbance and with the
    seed's disturbance (window 10-60 s) on two airframes (kappa = 0.016 m and 0.05 m)."""
    runs = []
    for gains_name, gains in (("tuned", SMCGains.tuned()), ("seed", SMCGains.seed())):
        runs.append((f"smc-{gains_name}, no disturbance", gains, NoDisturbance(), QuadrotorParams(), (10.0, duration)))
        for kappa in (0.016, 0.05):
            plant = QuadrotorParams(kappa=kappa)
            runs.append((f"smc-{gains_name}, seed disturbance, kappa={kappa}", gains, SeedDisturbance(), plant,
                         (10.0, min(60.0, duration))))
    rows, logs = [], {}
    ref = make_reference("helix")
    for name, gains, dist, plant, window in runs:
        log = simulate(StandaloneSMC(believed=plant, gains=gains), ref, plant=plant, disturbance=dist,
                       duration=duration)
        rows.append({"run": name, **compute_metrics(log, window=window)})
        logs[name] = log
    df = _table(rows)
    _write(df, out)
    plot_trajectory_3d({k: v for k, v in logs.items() if "smc-tuned" in k}, out / "trajectory.png",
                       "standalone SMC (tuned gains) on the seed's helix")
    plot_position_error(logs, out / "position_error.png", "standalone SMC on the seed's helix")
    return (out / "metrics.md").read_text()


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
        plot_trajectory_3d({m["run"]: log}, out / "trajectory.png")
        plot_position_error({m["run"]: log}, out / "position_error.png")
        echo(f"wrote {out}/")
    return m
