"""The inner loop on an external plant (RotorPy's ``Multirotor``): the Python twin of the
simulator's compiled inner loop.

Step by step it does what :func:`mpcbench.simulation.simulate._nb_run` does on mpcbench's own
plant, in the same order (SMC or held thrust command, rotor limits of the true plant, the
estimator's acceleration input, the plant step, divergence test, the estimate of the next step),
except that the plant is stepped by ``plant.step`` (its own motor model and aerodynamics; the
motor lag of ``QuadrotorParams`` is RotorPy's business there) and that external disturbances do
not apply (wind is the plant's).
"""

from __future__ import annotations

import math

import numpy as np

from mpcbench.model.params import P_FMAX, P_FMIN
from mpcbench.model.sensors import KS_COV, nb_accel_input, nb_observe
from mpcbench.model.smc import C_MODE, C_THRUST, MODE_THRUST, S_ATT, nb_smc

__all__ = ["run_external"]


def run_external(plant, x, cs, cmd, k0, n_sub, dt, pp, pb, gains, max_tilt, xlog, Fclog, Falog,
                 attlog, sp, noise, ks, est, ulog, elog, plog) -> int:
    """Run ``n_sub`` inner steps on ``plant`` from inner index ``k0`` (see the module doc); the
    number of steps completed (< n_sub if the state diverged)."""
    sensing = sp.shape[0] > 0
    Fc = np.empty(4)
    thrust_mode = cmd[C_MODE] == MODE_THRUST
    for j in range(n_sub):
        k = k0 + j
        if thrust_mode:
            Fc[:] = cmd[C_THRUST:C_THRUST + 4]
            attlog[k] = np.nan
        else:
            nb_smc(est if sensing else x, j * dt, cmd, pb, gains, dt, cs, Fc)
            attlog[k] = cs[S_ATT:S_ATT + 3]
        np.clip(Fc, pp[P_FMIN], pp[P_FMAX], out=Fc)
        Fclog[k] = Fc
        if sensing:
            nb_accel_input(k, Fc, est, pb, dt, ks, ulog, sp[3])
        xn, Fm = plant.step(Fc, dt, k * dt)
        Falog[k] = Fm
        x[:] = xn
        xlog[k + 1] = xn
        ok = bool(np.all(np.isfinite(xn)))
        if sensing and ok:
            nb_observe(k + 1, xlog, noise, ulog, sp, pb, dt, ks, est)
            elog[k + 1] = est
            plog[k + 1] = ks[KS_COV:KS_COV + 9]
        if not ok or abs(x[3]) > max_tilt or abs(x[4]) > max_tilt or not math.isfinite(x[0]):
            return j + 1
    return n_sub
