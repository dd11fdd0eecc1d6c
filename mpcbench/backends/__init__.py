"""Backends: the base class and result types, the registry, and helpers for plugin authors.

``base`` defines :class:`Backend`, :class:`BackendFamily`, :class:`Status`, :class:`Kind`,
:class:`RawSolution` and :class:`SolveResult`; ``registry`` finds every backend through the
``mpcbench.solvers`` entry-point group; ``population`` is the base of metaheuristic backends;
``silence`` mutes solver libraries that print from C. The contract is ``docs/backends.md``.
"""

from mpcbench.backends.base import (
    Backend,
    BackendFamily,
    Kind,
    NoOptions,
    RawSolution,
    SolveResult,
    Status,
)
from mpcbench.backends.registry import available_solvers, get_solver, solver_class, solver_info

__all__ = ["Backend", "BackendFamily", "Kind", "NoOptions", "RawSolution", "SolveResult", "Status",
           "available_solvers", "get_solver", "solver_class", "solver_info"]
