"""mpcbench: a reference framework for comparing optimisation backends in MPC.

The data flow, one subpackage per layer (each depends only on the layers before it)::

    core        QP, the Problem protocol, conversions to solver forms, scoring
    backends    Backend base class and results, the registry (entry points), metaheuristic base
    model       quadrotor parameters, kinematics, plant, SMC inner loop, references, disturbances
    control     controller interface and type registry; standalone SMC, MPC-SMC cascade, NMPC
    simulation  the closed loop (plant + reference + disturbance + controller) and per-run metrics
    study       study file -> runner -> stored runs -> report (tables and figures)
    bench       benchmarks, each a ratio against its reference in one run

The built-in backends are the separate package ``mpcbench_solvers`` (the repository's
``solvers/``), reached only through the registry. Everything a simulation needs is
importable from here::

    import mpcbench
    log = mpcbench.simulate(mpcbench.make_mpc_smc("tuned", "daqp"), mpcbench.Helix(), duration=20.0)
    print(log.status, mpcbench.compute_metrics(log, window=(5.0, 20.0)))

Names other than the core types are imported on first use, so ``import mpcbench`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.2.0"

from mpcbench.backends.base import Backend, BackendFamily, Kind, RawSolution, SolveResult, Status
from mpcbench.backends.registry import available_solvers, get_solver, solver_info
from mpcbench.core.qp import QP, Problem
from mpcbench.errors import (
    MpcbenchError,
    OptionError,
    ParameterError,
    ProblemError,
    SolverNotFound,
    SolverNotInstalled,
    StudyError,
)

# name -> module of the names imported on first use (PEP 562)
_LAZY = {
    "score": "mpcbench.core.scoring",
    "QuadrotorParams": "mpcbench.model.params",
    "SMCGains": "mpcbench.model.smc",
    "Helix": "mpcbench.model.references", "Hover": "mpcbench.model.references",
    "Step": "mpcbench.model.references", "Lemniscate": "mpcbench.model.references",
    "make_reference": "mpcbench.model.references",
    "SeedDisturbance": "mpcbench.model.disturbances",
    "ConstantDisturbance": "mpcbench.model.disturbances",
    "NoDisturbance": "mpcbench.model.disturbances",
    "make_disturbance": "mpcbench.model.disturbances",
    "StandaloneSMC": "mpcbench.control.standalone",
    "MPCSMC": "mpcbench.control.cascade", "make_mpc_smc": "mpcbench.control.cascade",
    "mpc_qp": "mpcbench.control.cascade",
    "MPCSettings": "mpcbench.control.mpc.settings", "QPBuilder": "mpcbench.control.mpc.builder",
    "make_nmpc": "mpcbench.control.nmpc.controller",
    "simulate": "mpcbench.simulation.simulate", "compute_metrics": "mpcbench.simulation.metrics",
    "load_study": "mpcbench.study.parse", "run_study": "mpcbench.study.runner",
    "write_report": "mpcbench.study.report",
}

__all__ = [
    "__version__", "QP", "Problem", "Backend", "BackendFamily", "Kind", "RawSolution",
    "SolveResult", "Status", "available_solvers", "get_solver", "solver_info", "MpcbenchError",
    "OptionError", "ParameterError", "ProblemError", "SolverNotFound", "SolverNotInstalled",
    "StudyError", *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mpcbench' has no attribute '{name}'")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # pragma: no cover
    from mpcbench.control.cascade import MPCSMC as MPCSMC
    from mpcbench.control.cascade import make_mpc_smc as make_mpc_smc
    from mpcbench.control.cascade import mpc_qp as mpc_qp
    from mpcbench.control.mpc.builder import QPBuilder as QPBuilder
    from mpcbench.control.mpc.settings import MPCSettings as MPCSettings
    from mpcbench.control.nmpc.controller import make_nmpc as make_nmpc
    from mpcbench.control.standalone import StandaloneSMC as StandaloneSMC
    from mpcbench.core.scoring import score as score
    from mpcbench.model.disturbances import ConstantDisturbance as ConstantDisturbance
    from mpcbench.model.disturbances import NoDisturbance as NoDisturbance
    from mpcbench.model.disturbances import SeedDisturbance as SeedDisturbance
    from mpcbench.model.disturbances import make_disturbance as make_disturbance
    from mpcbench.model.params import QuadrotorParams as QuadrotorParams
    from mpcbench.model.references import Helix as Helix
    from mpcbench.model.references import Hover as Hover
    from mpcbench.model.references import Lemniscate as Lemniscate
    from mpcbench.model.references import Step as Step
    from mpcbench.model.references import make_reference as make_reference
    from mpcbench.model.smc import SMCGains as SMCGains
    from mpcbench.simulation.metrics import compute_metrics as compute_metrics
    from mpcbench.simulation.simulate import simulate as simulate
    from mpcbench.study.parse import load_study as load_study
    from mpcbench.study.report import write_report as write_report
    from mpcbench.study.runner import run_study as run_study
