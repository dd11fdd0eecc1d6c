"""Provenance of a study's results: code version, machine, libraries and every backend's package."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mpcbench.portable import is_portable
from mpcbench.study.schema import Study

__all__ = ["cpu_description", "provenance"]


def _git_commit() -> str:
    here = Path(__file__).resolve().parent.parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        # "+dirty": the code differs from the commit (the results a study is writing do not count)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":(exclude)results", ":(exclude)out"], cwd=here,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (sha + ("+dirty" if dirty else "")) if sha else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def cpu_description() -> str:
    """The CPU model and the number of logical CPUs."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f" ({os.cpu_count()} logical CPUs)"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} ({os.cpu_count()} logical CPUs)"


def provenance(study: Study, workers: int, executor: str) -> dict[str, Any]:
    """What produced a study's results (written to ``provenance.json``)."""
    from importlib import metadata

    from mpcbench import __version__
    from mpcbench.study.schema import NO_BACKEND

    libs: dict[str, str | None] = {}
    from mpcbench.systems.quadrotor import Quadrotor

    for dist in ("numpy", "scipy", "numba", "pandas", "casadi", "osqp", "clarabel", "proxsuite",
                 "qpsolvers", "daqp", "piqp", "quadprog", "mealpy", "dask", "distributed",
                 *(p.distribution for p in Quadrotor.plants.values())):
        try:
            libs[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            libs[dist] = None
    return {
        "mpcbench_version": __version__, "git_commit": _git_commit(),
        "python": sys.version.split()[0], "platform": platform.platform(), "cpu": cpu_description(),
        "libraries": libs,
        # the backends this study runs (listing every installed one would import every library,
        # mealpy's alone 1.7 s, for versions of backends that produced nothing here)
        "backends": _backends(sorted({b for g in study.controllers for b in g.backends}
                                     - {NO_BACKEND})),
        "study_file": str(study.path), "study_sha256": study.sha256, "seeds": list(study.seeds),
        "executor": executor, "workers": workers, "started": datetime.now(UTC).isoformat(),
        "nmpc_codegen": _codegen_status(),
        # whether the compiled code is the host CPU's or the portable one (mpcbench.portable)
        "portable": is_portable(),
    }


def _backends(names: list[str]) -> dict[str, dict[str, str]]:
    """Version and package of each named backend; one that cannot be loaded says why (its runs
    record the failure; provenance must not stop the study)."""
    from mpcbench.backends.registry import backend_info

    out = {}
    for name in names:
        try:
            info = backend_info(name)
            out[info.name] = {"version": info.version, "package": info.package}
        except Exception as exc:  # noqa: BLE001 - a broken plugin is recorded, not raised
            out[name] = {"version": "-", "package": f"not loadable: {exc}"}
    return out


def _codegen_status() -> dict[str, Any]:
    """How ``nmpc-rti`` evaluates its linearisation here (generated C or the SX VM)."""
    from mpcbench.control.nmpc.codegen import status

    return status()
