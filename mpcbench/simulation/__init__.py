"""Closed-loop simulation and per-run metrics.

``loop`` is the one compiled loop every flight runs between two controller steps (inner law,
saturation, the plant: mpcbench's quadrotor compiled, or any plant stepped in Python such as
RotorPy's Multirotor or a system's ``plant_step``); ``simulate`` runs a controller on the
quadrotor (outer loop at its period, the SMC inner loop and the plant's RK4 at 1 kHz) and returns
a :class:`SimLog`; ``system_loop`` flies any system (:mod:`mpcbench.systems`); ``metrics`` turns a
log into the numbers of one run and holds the table that defines every metric.
"""

from mpcbench.simulation.metrics import compute_metrics, metric_table
from mpcbench.simulation.simulate import DivergenceLimits, ExitStatus, SimLog, simulate

__all__ = ["DivergenceLimits", "ExitStatus", "SimLog", "compute_metrics", "metric_table",
           "simulate"]
