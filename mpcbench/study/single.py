"""Single closed-loop runs behind ``mpcbench simulate``: any controller type, preset and backend
of the registry, on a shipped reference, with or without the seed's disturbance.

The run is posed as a one-run study (parsed and checked by the study parser, so the same
controller types, presets, backends and one-line errors as a study) and flown in this process
by the runner's own ``_simulate``: the same closed loop as in a study.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from mpcbench.errors import MpcbenchError, StudyError
from mpcbench.simulation.metrics import compute_metrics, tracking_metrics
from mpcbench.study.figures import plot_position_error, plot_trajectory_3d, trace_of

__all__ = ["single_run"]

_COLUMNS = ["run", "status", "t_end", *tracking_metrics()]
#: the keys of the one-run study and the options that set them (for its error messages)
_FLAGS = (("controllers[0].backends[0]", "--backend"), ("controllers[0].backends", "--backend"),
          ("controllers[0].presets[0]", "--preset"), ("controllers[0].presets", "--preset"),
          ("controllers[0].type", "--controller"), ("scenarios[0].plant.kappa", "--kappa"),
          ("study.duration", "--duration"), ("study.dt", "--dt"))


def _table(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    return df[[c for c in _COLUMNS if c in df.columns]
              + [c for c in df.columns if c not in _COLUMNS]]


def _write(df: pd.DataFrame, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "metrics.csv", index=False)
    cols = [c for c in _COLUMNS if c in df.columns]
    (out / "metrics.md").write_text(df[cols].to_markdown(index=False, floatfmt=".4g") + "\n")


def _study_text(controller: str, preset: str | None, backend: str | None, reference: str,
                disturbance: str, kappa: float | None, duration: float, dt: float) -> str:
    """The one-run study of a ``simulate`` call (the metrics window of the seed's disturbance,
    10 to 60 s, as the disturbance study's; else the whole flight)."""
    lines = ["[study]", 'name = "simulate"', f"duration = {duration!r}", f"dt = {dt!r}", "",
             "[[controllers]]", f"type = {json.dumps(controller)}"]
    if preset is not None:
        lines.append(f"presets = [{json.dumps(preset)}]")
    if backend is not None:
        lines.append(f"backends = [{json.dumps(backend)}]")
    lines += ["", "[[scenarios]]", 'name = "cli"', f"reference = {json.dumps(reference)}",
              f"disturbance = {json.dumps(disturbance)}"]
    if kappa is not None:
        lines.append(f"plant = {{ kappa = {kappa!r} }}")
    if disturbance == "seed" and duration > 10.0:
        lines.append(f"window = [10.0, {min(60.0, duration)!r}]")
    lines += ["", "[[tables]]", 'name = "t"', 'metrics = ["rmse_x"]', ""]
    return "\n".join(lines)


def single_run(*, controller: str, preset: str | None, backend: str | None, reference: str,
               disturbance: str, kappa: float | None, duration: float, dt: float,
               out: Path | None, echo: Callable[[str], None]) -> dict:
    """One closed-loop run: metrics printed with ``echo`` (and, with ``out``, written as
    metrics.csv/.md with a trajectory and an error figure)."""
    from mpcbench.study.parse import parse_study
    from mpcbench.study.runner import _simulate, warm_up

    text = _study_text(controller, preset, backend, reference, disturbance, kappa, duration, dt)
    try:
        study = parse_study(text, "simulate")
        (spec,) = study.runs()
    except StudyError as exc:  # the one-run study's keys named as the options that set them
        msg = str(exc).removeprefix("simulate: ")
        for key, flag in _FLAGS:
            msg = msg.replace(key, flag)
        raise MpcbenchError(msg) from None
    warm_up(spec)  # compiled kernels loaded before the flight (its times are reported)
    log, plant = _simulate(spec)
    name = " ".join(p for p in (controller, spec.preset, backend, reference, disturbance) if p)
    m = {"run": name, **compute_metrics(log, window=spec.window, settle_tol=spec.settle_tol,
                                        gravity=plant.gravity)}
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
