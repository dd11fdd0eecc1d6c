"""The velocity-loop MPC: settings, the compiled QP build, and analysis of the closed loop.

``settings`` (:class:`MPCSettings`, presets) -> ``kernels`` (linearisation, ZOH, prediction,
cost and bounds, compiled) -> ``builder`` (:class:`QPBuilder`: one :class:`~mpcbench.QP` per
step); ``analysis`` forms the prediction matrices and closed-loop poles explicitly.
"""

from mpcbench.control.mpc.builder import QPBuilder, discretise, kinematics_jacobians
from mpcbench.control.mpc.settings import MPCSettings

__all__ = ["MPCSettings", "QPBuilder", "discretise", "kinematics_jacobians"]
