"""mpcbench: a reference framework for comparing optimisation backends in MPC.

The data flow: study definition -> runner -> closed-loop simulation (plant,
reference, disturbance, controller = MPC (QP builder + backend) + SMC) ->
per-run metrics -> tables and figures.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .backend import Backend, BackendFamily, Kind, RawSolution, SolveResult, Status
from .errors import (
    MpcbenchError,
    OptionError,
    ParameterError,
    ProblemError,
    SolverNotFound,
    SolverNotInstalled,
    StudyError,
)
from .qp import QP
from .registry import available_solvers, get_solver, solver_info

__all__ = [
    "__version__",
    "QP",
    "Backend",
    "BackendFamily",
    "Kind",
    "RawSolution",
    "SolveResult",
    "Status",
    "available_solvers",
    "get_solver",
    "solver_info",
    "MpcbenchError",
    "OptionError",
    "ParameterError",
    "ProblemError",
    "SolverNotFound",
    "SolverNotInstalled",
    "StudyError",
]
