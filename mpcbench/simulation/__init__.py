"""Closed-loop simulation and per-run metrics.

``simulate`` runs a controller (outer loop at its period, the SMC inner loop and the
plant's RK4 at 1 kHz in one compiled kernel per outer period) and returns a
:class:`SimLog`; ``external`` is its inner loop on an external plant (RotorPy's Multirotor),
in Python; ``metrics`` turns a log into the numbers of one run and holds the table
that defines every metric.
"""

from mpcbench.simulation.metrics import compute_metrics, metric_table
from mpcbench.simulation.simulate import DivergenceLimits, ExitStatus, SimLog, simulate

__all__ = ["DivergenceLimits", "ExitStatus", "SimLog", "compute_metrics", "metric_table",
           "simulate"]
