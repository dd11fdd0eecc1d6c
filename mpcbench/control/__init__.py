"""Controllers: the interface, the controller-type registry, and the four kinds.

``base`` (:class:`Controller`, :class:`Command`) <- ``standalone`` (the SMC baseline),
``cascade`` (the seed's MPC-SMC, its MPC in ``mpc``), ``nmpc`` (the nonlinear MPC
baseline) and ``geometric`` (the SE(3) tracking controller baseline); ``registry`` says how a
study builds each kind.
"""

from mpcbench.control.base import Command, Controller
from mpcbench.control.cascade import MPCSMC, PRESETS, make_mpc_smc, mpc_qp
from mpcbench.control.registry import ControllerType, controller_type, controller_types
from mpcbench.control.standalone import StandaloneSMC

__all__ = ["MPCSMC", "PRESETS", "Command", "Controller", "ControllerType", "StandaloneSMC",
           "controller_type", "controller_types", "make_mpc_smc", "mpc_qp"]
