"""Performance benchmarks, each reported as a ratio against its reference in one run."""

from __future__ import annotations

import time

import numpy as np

from .controllers import StandaloneSMC
from .references import Helix
from .simulate import simulate

__all__ = ["bench_sim"]


def bench_sim(duration: float = 60.0, dt: float = 1e-3, repeat: int = 3) -> str:
    """Standalone SMC on the seed's helix for ``duration`` simulated seconds at inner step ``dt``.

    Reports the one-off compile time (numba, cached on disk after the first
    run), the best and median wall time of ``repeat`` runs and the real-time
    factor (simulated time / wall time). Target: >= 20x at 60 s and 1 kHz.
    """
    t0 = time.perf_counter()
    simulate(StandaloneSMC(), Helix(), duration=0.05, dt=dt)
    warm = time.perf_counter() - t0
    walls = []
    status = ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        log = simulate(StandaloneSMC(), Helix(), duration=duration, dt=dt)
        walls.append(time.perf_counter() - t0)
        status = log.status.value
    best, med = min(walls), float(np.median(walls))
    lines = [
        f"standalone SMC, seed helix, {duration:g} s simulated, inner step {dt * 1e3:g} ms "
        f"({int(round(duration / dt))} RK4 steps), status {status}",
        f"first call (compile or load from cache): {warm:.2f} s",
        f"wall time: best {best:.3f} s, median {med:.3f} s over {repeat} runs",
        f"real-time factor: {duration / med:.1f}x (median), {duration / best:.1f}x (best); target >= 20x",
    ]
    return "\n".join(lines)
