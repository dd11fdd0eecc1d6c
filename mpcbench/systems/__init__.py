"""Systems: a plant, its references, its MPC model and its metrics, behind one contract
(:class:`System`, ``docs/systems.md``), registered through the entry-point group
``mpcbench.systems``.

Shipped: ``masses`` (Wang and Boyd's oscillating masses), ``afti16`` (the AFTI-16 aircraft),
``cartpole`` (a pendulum on a cart).
"""

from mpcbench.core.ocp import LinearOCP
from mpcbench.systems.base import System, SystemContractError, check_system, rk4
from mpcbench.systems.registry import (
    available_systems,
    get_system,
    register,
    system_class,
    unregister,
)

__all__ = ["LinearOCP", "System", "SystemContractError", "available_systems", "check_system",
           "get_system", "register", "rk4", "system_class", "unregister"]
