"""The base of every backend that solves the NMPC's nonlinear program.

An NMPC backend derives from :class:`NMPCBackend`: its ``Options`` derive from
:class:`~mpcbench.control.nmpc.options.NMPCOptions` (the problem) and add the method's
settings; it receives an :class:`~mpcbench.control.nmpc.formulation.NMPCProblem`
(``problem_type``), builds its solver once per formulation (:meth:`NMPCBackend._build`, timed
as setup) and returns the decision vector ``w`` with, in ``extras``, the multipliers
``lam_x`` and ``lam_g`` if it has them (the controller shifts them into the next step's dual
warm start). The built-in ones are ``nmpc-ipopt``, ``nmpc-fatrop`` and
``nmpc-rti``.
"""

from __future__ import annotations

import time

from mpcbench.backends.base import Backend, Kind
from mpcbench.control.nmpc.formulation import NMPCFormulation, NMPCProblem
from mpcbench.control.nmpc.options import NMPCOptions

__all__ = ["NMPCBackend"]


class NMPCBackend(Backend):
    """Base of the NMPC backends: the formulation given by the options, built on first use."""

    kind = Kind.NLP
    problem_type = NMPCProblem
    warm_starts = True
    requires = ("casadi",)
    distribution = "casadi"
    Options = NMPCOptions

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self._formulation: NMPCFormulation | None = None
        self._built_for: NMPCFormulation | None = None

    @property
    def formulation(self) -> NMPCFormulation:
        """The formulation given by this backend's options (built on first use)."""
        if self._formulation is None:
            self._formulation = NMPCFormulation(self.options)
        return self._formulation

    def prepare(self) -> float:
        """Build the solver for this backend's own formulation now, so that no timed solve pays
        for it (the NMPC controller calls it when it is constructed); returns the seconds spent
        (0 when already built)."""
        return self._ensure(self.formulation)

    def _ensure(self, formulation: NMPCFormulation) -> float:
        """Build the solver for ``formulation`` if not yet done; return the seconds spent."""
        if formulation is self._built_for:
            return 0.0
        t0 = time.perf_counter()
        self._build(formulation)
        self._built_for = formulation
        return time.perf_counter() - t0

    def _build(self, formulation: NMPCFormulation) -> None:  # pragma: no cover - interface
        """Build the solver for ``formulation`` (called once per formulation, timed as setup)."""
        raise NotImplementedError
