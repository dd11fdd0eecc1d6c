"""What the portable mode buys and costs (``mpcbench bench portable``).

The same closed loops (the tuned-attitude cascade on the seed's helix, SSA at three seeds and
DAQP) flown in three fresh processes, one run each after an untimed warm-up flight that compiles
or loads every kernel:

``native``
    the host CPU's code paths (what every study runs by default);
``native, other kernels``
    numba compiled for a Haswell CPU and OpenBLAS's Haswell kernels on this same machine: the
    code another x86-64 CPU would run, emulated (AVX2 and FMA instead of AVX-512);
``portable``
    :func:`mpcbench.portable.portable_environment` (``--portable``): what every x86-64 CPU runs.

Reported: each run's RMSE (the position error's, as a hexadecimal float: equal means equal bits;
a repeat in the same environment must give the same bits), whether the first two agree (if not,
the host's code paths decide the last bits), and the wall time of each flight against native, as
a ratio in the same run: the modes interleaved three times, the least time of each flight kept.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from mpcbench.portable import portable_environment

__all__ = ["MODES", "bench_portable"]

#: the environments compared (variables set on top of the caller's)
MODES: dict[str, dict[str, str]] = {
    "native": {},
    "native, other kernels": {"NUMBA_CPU_NAME": "haswell", "OPENBLAS_CORETYPE": "Haswell"},
    "portable": {},  # filled from portable_environment() when run
}

_FLY = r"""
import json, sys, time
import numpy as np
from mpcbench.control.cascade import make_mpc_smc
from mpcbench.model.references import Helix
from mpcbench.simulation.simulate import simulate
duration, seeds = float(sys.argv[1]), [int(s) for s in sys.argv[2].split(",")]
out = {}
for name, seed in [("daqp", None)] + [("ssa", s) for s in seeds]:
    opts = {} if seed is None else {"seed": seed}
    ctrl = make_mpc_smc("tuned-attitude", name, **opts)
    simulate(ctrl, Helix(), duration=0.5)  # compile or load every kernel, untimed
    ctrl = make_mpc_smc("tuned-attitude", name, **opts)
    t0 = time.perf_counter()
    log = simulate(ctrl, Helix(), duration=duration)
    wall = time.perf_counter() - t0
    e = log.position_error
    out[name if seed is None else f"ssa.s{seed}"] = {
        "rmse": float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))).hex(),
        "status": log.status.value, "wall": wall}
print("RESULT " + json.dumps(out))
"""


def _fly(env: dict[str, str], duration: float, seeds: tuple[int, ...]) -> dict:
    full = {**os.environ, **env}
    done = subprocess.run([sys.executable, "-c", _FLY, str(duration),
                           ",".join(str(s) for s in seeds)], env=full, capture_output=True,
                          text=True, timeout=3600)
    line = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    if done.returncode != 0 or not line:
        raise RuntimeError(f"the flight failed: {done.stderr.strip()[-400:]}")
    return json.loads(line[-1].removeprefix("RESULT "))


def bench_portable(duration: float = 10.0, seeds: tuple[int, ...] = (0, 1, 2),
                   repeat: int = 3) -> str:
    """Fly the loops in every mode of :data:`MODES`, the modes interleaved ``repeat`` times (the
    machine's load moves in between), the least wall time of each flight kept; a markdown report
    (see the module doc)."""
    modes = {**MODES, "portable": portable_environment()}
    results: dict[str, dict] = {}
    for _ in range(repeat):
        for mode, env in modes.items():
            got = _fly(env, duration, seeds)
            if mode not in results:
                results[mode] = got
                continue
            for run, r in got.items():  # the same bits every time; the least time kept
                if r["rmse"] != results[mode][run]["rmse"]:
                    raise RuntimeError(f"{mode}, {run}: another RMSE on a repeat in the same "
                                       f"environment ({r['rmse']} against "
                                       f"{results[mode][run]['rmse']})")
                results[mode][run]["wall"] = min(results[mode][run]["wall"], r["wall"])
    runs = list(results["native"])
    lines = [f"# bench portable: tuned-attitude cascade, helix, {duration:g} s, one process per "
             f"mode and repeat ({repeat}, interleaved; least wall time)", "",
             "| run | " + " | ".join(f"{m}: RMSE (hex)" for m in modes) + " | "
             + " | ".join(f"{m}: wall / native" for m in list(modes)[1:]) + " |",
             "|---|" + "---|" * (2 * len(modes) - 1)]
    for run in runs:
        cells = [results[m][run]["rmse"] for m in modes]
        ratios = [f"{results[m][run]['wall'] / results['native'][run]['wall']:.2f}"
                  for m in list(modes)[1:]]
        lines.append(f"| {run} | " + " | ".join(cells + ratios) + " |")
    same = [r for r in runs if results["native"][r]["rmse"]
            == results["native, other kernels"][r]["rmse"]]
    total = {m: sum(results[m][r]["wall"] for r in runs) for m in modes}
    lines += ["", f"native against other kernels: {len(same)} of {len(runs)} runs bit-identical "
                  f"({', '.join(same) or 'none'}): the host CPU's code paths "
                  f"{'do not ' if len(same) == len(runs) else ''}decide the last bits here",
              f"portable mode's cost: {total['portable'] / total['native']:.2f} x the native "
              f"wall time over every flight", ""]
    return "\n".join(lines)
