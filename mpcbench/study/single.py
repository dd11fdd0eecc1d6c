"""Single closed-loop runs behind ``mpcbench simulate``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pandas as pd

from mpcbench.control.standalone import StandaloneSMC
from mpcbench.model.disturbances import NoDisturbance, SeedDisturbance
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import make_reference
from mpcbench.model.smc import SMCGains
from mpcbench.simulation.metrics import compute_metrics, tracking_metrics
from mpcbench.simulation.simulate import simulate
from mpcbench.study.figures import plot_position_error, plot_trajectory_3d, trace_of

__all__ = ["single_run"]

_COLUMNS = ["run", "status", "t_end", *tracking_metrics()]


def _table(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    return df[[c for c in _COLUMNS if c in df.columns]
              + [c for c in df.columns if c not in _COLUMNS]]


def _write(df: pd.DataFrame, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "metrics.csv", index=False)
    cols = [c for c in _COLUMNS if c in df.columns]
    (out / "metrics.md").write_text(df[cols].to_markdown(index=False, floatfmt=".4g") + "\n")


def single_run(*, controller: str, gains: str, reference: str, disturbance: str,
               kappa: float | None, duration: float, dt: float, out: Path | None,
               echo: Callable[[str], None]) -> dict:
    """One closed-loop run of the standalone SMC: metrics printed with ``echo`` (and, with
    ``out``, written as metrics.csv/.md with a trajectory and an error figure)."""
    plant = QuadrotorParams() if kappa is None else QuadrotorParams(kappa=kappa)
    g = SMCGains.tuned() if gains == "tuned" else SMCGains.seed()
    dist = SeedDisturbance() if disturbance == "seed" else NoDisturbance()
    ref = make_reference(reference)
    log = simulate(StandaloneSMC(believed=plant, gains=g), ref, plant=plant, disturbance=dist,
                   duration=duration, dt=dt)
    window = (10.0, min(60.0, duration)) if disturbance == "seed" else (0.0, duration)
    m = {"run": f"{controller}-{gains} {reference} {disturbance}",
         **compute_metrics(log, window=window)}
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
