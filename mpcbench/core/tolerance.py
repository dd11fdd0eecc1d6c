"""What a certificate must meet: an absolute and a relative tolerance on every residual.

A residual ``r`` whose terms have the size ``s`` (:mod:`mpcbench.core.certificate`) passes a
:class:`Tolerance` ``(eps_abs, eps_rel)`` when ``r <= eps_abs + eps_rel * s``: OSQP's and PIQP's
form; qpbenchmark's settings have ``eps_rel = 0``. Kept apart from the certificate (no numba
import) so that the command line can name the accuracy profiles without loading any kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Tolerance"]


@dataclass(frozen=True)
class Tolerance:
    """What a certificate must meet: every residual ``r`` with scale ``s`` satisfies
    ``r <= eps_abs + eps_rel * s``."""

    eps_abs: float
    """Absolute part (the residual's own units)."""
    eps_rel: float = 0.0
    """Relative part (a fraction of the size of the terms the residual sums)."""

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"Tolerance.{name} must be a finite number >= 0, got {v!r}")

    def admits(self, residual: float, scale: float) -> bool:
        """Whether ``residual`` (with the size ``scale`` of its terms) is within tolerance."""
        return residual <= self.eps_abs + self.eps_rel * scale

    def __str__(self) -> str:
        if self.eps_rel == 0.0:
            return f"{self.eps_abs:g}"
        return f"{self.eps_abs:g} + {self.eps_rel:g} x scale"
