"""``mpcbench bench sim --system NAME``: a system's closed loop against real time, with every
exact backend in both formulations (or one backend), in one run.

Each configuration flies once untimed (the backend's first-call costs, numba's and CasADi's
first calls), then ``repeat`` timed flights of the system's default length with the same seed.
The real-time factor is the simulated time over the median wall time of the flight (the whole
loop: linearisation, QP build, solve, plant). Target: the fastest backend at least 10x real
time.
"""

from __future__ import annotations

import time

import numpy as np

from mpcbench.bench.targets import marked

__all__ = ["TARGET", "bench_system_sim"]

#: the real-time factor the fastest backend of every system must reach
TARGET = 10.0


def _configurations(backend: str | None) -> list[tuple[str, str]]:
    from mpcbench.backends.base import Kind
    from mpcbench.backends.registry import solver_info

    if backend is not None:
        from mpcbench.backends.registry import solver_class

        kind = solver_class(backend).kind
        forms = ("condensed", "sparse") if kind is Kind.EXACT_QP else ("condensed",)
        return [(backend, f) for f in forms]
    exact = [i.name for i in solver_info() if i.kind == Kind.EXACT_QP.value and i.installed]
    return [(b, f) for b in exact for f in ("condensed", "sparse")]


def _flight(system, backend: str, formulation: str, duration: float, seed: int):
    from mpcbench.control.linear_mpc import LinearMPC
    from mpcbench.simulation.system_loop import fly

    ctrl = LinearMPC(system, backend, formulation=formulation)
    t0 = time.perf_counter()
    log = fly(system, ctrl, duration=duration, seed=seed)
    return time.perf_counter() - t0, log


def bench_system_sim(name: str, backend: str | None = None, duration: float | None = None,
                     repeat: int = 3, seed: int = 0) -> str:
    """The benchmark's report (see the module docstring)."""
    from mpcbench.systems.registry import get_system

    system = get_system(name)
    T = float(system.duration if duration is None else duration)
    rows = []
    for b, form in _configurations(backend):
        try:
            _flight(system, b, form, min(T, 5 * system.dt), seed)  # untimed: first calls
            walls, status = [], ""
            for _ in range(repeat):
                wall, log = _flight(system, b, form, T, seed)
                walls.append(wall)
                status = log.status
            flown = float(log.t_end)
            rows.append((flown / float(np.median(walls)), b, form, status, float(np.median(walls)),
                         int(np.nansum(log.info.get("fallback", np.zeros(0))))))
        except Exception as exc:  # noqa: BLE001 - a failing backend is a line of the report
            rows.append((float("nan"), b, form, f"error: {type(exc).__name__}: {exc}", 0.0, 0))
    rows.sort(key=lambda r: -r[0] if np.isfinite(r[0]) else np.inf)
    lines = [f"{system.name}: {system.description}; {T:g} s simulated ({round(T / system.dt)} "
             f"controller steps of {system.dt:g} s), horizon {system.horizon}, seed {seed}, "
             f"median of {repeat} flights",
             f"{'backend':<24} {'formulation':<10} {'RTF':>9} {'wall (s)':>9} fallbacks  status"]
    for rtf, b, form, status, wall, fb in rows:
        lines.append(f"{b:<24} {form:<10} {rtf:>8.1f}x {wall:>9.4f} {fb:>9d}  {status}")
    best = next((r for r in rows if np.isfinite(r[0]) and r[3] == "completed"), None)
    if best is None:
        lines.append(f"MISS: no backend completed the flight; target >= {TARGET:g}x")
    else:
        lines.append(marked(f"fastest: {best[1]} ({best[2]}), real-time factor {best[0]:.1f}x; "
                            f"target >= {TARGET:g}x", best[0], TARGET, at_most=False))
    return "\n".join(lines)
