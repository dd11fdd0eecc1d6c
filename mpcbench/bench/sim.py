"""Performance benchmarks, each reported as a ratio against its reference in one run."""

from __future__ import annotations

import time

import numpy as np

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


def _controller(kind: str, backend: str):
    if kind == "smc":
        return StandaloneSMC(), "standalone SMC", 20.0
    from mpcbench.control.cascade import make_mpc_smc

    return make_mpc_smc("tuned", backend), f"tuned MPC-SMC with {backend}", 15.0


def bench_sim(duration: float = 60.0, dt: float = 1e-3, repeat: int = 3, controller: str = "smc",
              backend: str = "daqp") -> str:
    """A closed loop on the seed's helix for ``duration`` simulated seconds at inner step ``dt``:
    the standalone SMC (target >= 20x real time) or the tuned MPC-SMC cascade with ``backend``
    (target >= 15x with the fastest exact backend).

    Reports the one-off compile time (numba, cached on disk after the first
    run), the best and median wall time of ``repeat`` runs and the real-time
    factor (simulated time / wall time).
    """
    t0 = time.perf_counter()
    ctrl, label, target = _controller(controller, backend)
    simulate(ctrl, Helix(), duration=0.05, dt=dt)
    warm = time.perf_counter() - t0
    walls = []
    status = ""
    for _ in range(repeat):
        ctrl, label, target = _controller(controller, backend)
        t0 = time.perf_counter()
        log = simulate(ctrl, Helix(), duration=duration, dt=dt)
        walls.append(time.perf_counter() - t0)
        status = log.status.value
    best, med = min(walls), float(np.median(walls))
    lines = [
        f"{label}, seed helix, {duration:g} s simulated, inner step {dt * 1e3:g} ms "
        f"({round(duration / dt)} RK4 steps), status {status}",
        f"first call (compile or load from cache): {warm:.2f} s",
        f"wall time: best {best:.3f} s, median {med:.3f} s over {repeat} runs",
        f"real-time factor: {duration / med:.1f}x (median), {duration / best:.1f}x (best); target "
        f">= {target:g}x",
    ]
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
        f"throughput ratio 2 workers / 1 worker: {ratio:.2f}x; target >= 1.8x",
    ])
