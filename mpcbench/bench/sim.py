"""Performance benchmarks, each reported as a ratio against its reference in one run."""

from __future__ import annotations

import time

import numpy as np

from mpcbench.bench.targets import marked
from mpcbench.control.standalone import StandaloneSMC
from mpcbench.model.references import Helix
from mpcbench.simulation.simulate import simulate

__all__ = ["bench_runner", "bench_sim"]

_RUNNER_STUDY = """
[study]
name = "runner-throughput"
duration = {duration}

[[controllers]]
type = "mpc-smc"
presets = ["tuned", "tuned-attitude"]
backends = ["{backend}"]

[[scenarios]]
name = "helix"
reference = "helix"

[[scenarios]]
name = "helix-disturbed"
reference = "helix"
disturbance = "seed"
plant = {{ kappa = 0.05 }}

[[scenarios]]
name = "lemniscate"
reference = "lemniscate"

[[scenarios]]
name = "heavy"
reference = "helix"
belief = {{ mass = 1.2, inertia = 1.2 }}

[[tables]]
name = "t"
metrics = ["rmse_x"]
"""


def _controller(kind: str, backend: str, mpc: dict | None = None, preset: str = "tuned"):
    if kind == "smc":
        return StandaloneSMC(), "standalone SMC", 20.0
    if kind == "se3":
        from mpcbench.control.geometric import GeometricController

        return GeometricController(), "SE(3) controller", 20.0
    from mpcbench.control.cascade import make_mpc_smc

    if not mpc:
        return make_mpc_smc(preset, backend), f"{preset} MPC-SMC with {backend}", 15.0
    from mpcbench.control.registry import cascade_settings

    formulation, settings = cascade_settings(preset, mpc)
    label = (f"{preset} MPC-SMC with {backend}, N_p = {settings.prediction_horizon}, "
             f"N_c = {settings.control_horizon}, {formulation}")
    return make_mpc_smc(preset, backend, formulation=formulation, settings=settings), label, 5.0


def _timed(controller: str, backend: str, duration: float, dt: float, repeat: int,
           plant_model=None, mpc: dict | None = None, preset: str = "tuned"
           ) -> tuple[float, float, float, str, str, float]:
    """(first call, best, median wall time, status, label, target) of ``repeat`` runs."""
    def fresh():
        if plant_model is None:
            return None
        from mpcbench.model.params import QuadrotorParams
        from mpcbench.systems.quadrotor import Quadrotor

        return Quadrotor.plants[plant_model].build(QuadrotorParams(), {})

    t0 = time.perf_counter()
    ctrl, label, target = _controller(controller, backend, mpc, preset)
    simulate(ctrl, Helix(), duration=0.05, dt=dt, plant_model=fresh())
    warm = time.perf_counter() - t0
    walls = []
    status = ""
    for _ in range(repeat):
        ctrl, label, target = _controller(controller, backend, mpc, preset)
        pm = fresh()  # built outside the timed region
        t0 = time.perf_counter()
        log = simulate(ctrl, Helix(), duration=duration, dt=dt, plant_model=pm)
        walls.append(time.perf_counter() - t0)
        status = log.status.value
        flown = float(log.t_end)
        if status != "completed":  # the real-time factor counts the simulated time flown
            status = f"{status} at t = {flown:.3g} s ({log.reason})"
    scale = flown / duration
    return warm, min(walls) / scale, float(np.median(walls)) / scale, status, label, target


def bench_sim(duration: float = 60.0, dt: float = 1e-3, repeat: int = 3, controller: str = "smc",
              backend: str = "daqp", plant: str = "mpcbench", mpc: dict | None = None,
              preset: str = "tuned") -> str:
    """A closed loop on the seed's helix for ``duration`` simulated seconds at inner step ``dt``:
    the standalone SMC (target >= 20x real time), the tuned MPC-SMC cascade with ``backend``
    (target >= 15x with the fastest exact backend) or the SE(3) controller. ``mpc``: the
    cascade's own settings (``formulation``, ``prediction_horizon``, ``control_horizon``, as in a
    study's ``[[controllers]] settings``; target >= 5x real time at N_c = N_p = 100).

    Reports the one-off compile time (numba, cached on disk after the first
    run), the best and median wall time of ``repeat`` runs and the real-time
    factor (simulated time / wall time; for a run that ended early, the time it flew, and the
    wall times are scaled to the full duration). With ``plant`` a registered plant of the
    quadrotor (``rotorpy``: RotorPy's Multirotor, aerodynamics and motor dynamics on, no wind)
    the same closed loop also flies on it, in the same run, and the ratio of the two real-time
    factors is shown. ``preset``: the cascade's preset.
    """
    from mpcbench.systems.quadrotor import Quadrotor

    plants = ["mpcbench"] + ([plant] if plant != "mpcbench" else [])
    lines = []
    rtf = {}
    for name in plants:
        warm, best, med, status, label, target = _timed(controller, backend, duration, dt, repeat,
                                                        plant_model=None if name == "mpcbench"
                                                        else name,
                                                        mpc=mpc, preset=preset)
        rtf[name] = duration / med
        where = "mpcbench's plant (compiled RK4)" if name == "mpcbench" else \
            Quadrotor.plants[name].description
        factor = (f"real-time factor: {duration / med:.1f}x (median), {duration / best:.1f}x "
                  f"(best)")
        lines += [
            f"{label} on {where}, seed helix, {duration:g} s simulated, inner step "
            f"{dt * 1e3:g} ms ({round(duration / dt)} plant steps), status {status}",
            f"first call (compile or load from cache): {warm:.2f} s",
            f"wall time: best {best:.3f} s, median {med:.3f} s over {repeat} runs",
            marked(f"{factor}; target >= {target:g}x", duration / med, target, at_most=False)
            if name == "mpcbench" else factor,
        ]
    for name in plants[1:]:
        ratio = rtf[name] / rtf["mpcbench"]
        lines.append(f"{name} plant / mpcbench plant real-time factor: {ratio:.3f} "
                     f"({1 / ratio:.0f} times slower)")
    return "\n".join(lines)


def bench_runner(duration: float = 60.0, backend: str = "qpsolvers:clarabel") -> str:
    """Throughput of the study runner with 1 and 2 local workers on the same 8-run study
    (MPC-SMC, both tuned structures, 4 scenarios, ``duration`` s each; the default backend is
    one whose runs take several seconds, as a real study's do, so that starting the worker
    processes, about a second, does not dominate).

    Target: 2 workers give at least 1.8x the throughput of 1 worker.
    """
    import tempfile
    from pathlib import Path

    from mpcbench.study.parse import parse_study
    from mpcbench.study.runner import run_study

    study = parse_study(_RUNNER_STUDY.format(duration=duration, backend=backend), "<bench runner>")
    n = len(study.runs())
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            runs = run_study(study, Path(tmp) / f"w{workers}", workers=workers, progress=False)
            walls[workers] = time.perf_counter() - t0
            assert len(runs) == n
    ratio = walls[1] / walls[2]
    return "\n".join([
        f"study of {n} runs ({duration:g} s each: MPC-SMC[{backend}], 2 presets x 4 scenarios)",
        f"1 worker:  {walls[1]:.1f} s ({n / walls[1]:.2f} runs/s)",
        f"2 workers: {walls[2]:.1f} s ({n / walls[2]:.2f} runs/s)",
        marked(f"throughput ratio 2 workers / 1 worker: {ratio:.2f}x; target >= 1.8x", ratio, 1.8,
               at_most=False),
    ])
