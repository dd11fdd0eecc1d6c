"""Standalone nonlinear MPC (the seed's "NMPC that maps pose error to forces/torques").

The baseline of the seed's disturbance study: no inner loop, an optimal-control
problem over the full nonlinear 6-DoF model whose inputs are the four rotor
thrusts, solved with `CasADi <https://web.casadi.org>`__ every controller period.
The pieces, one module each:

- ``model``: the plant's equations in CasADi (:func:`casadi_dynamics`, :func:`casadi_rk4`);
- ``options``: the problem as options (:class:`NMPCOptions`);
- ``formulation``: the multiple-shooting NLP (:class:`NMPCFormulation`) and one step's
  problem (:class:`NMPCProblem`, what an NMPC backend receives);
- ``preview``: the reference sampled over the horizon (:func:`reference_preview`);
- ``structured``: the NLP in stage-structured form (:class:`~mpcbench.control.nmpc.structured.
  StagedOCP`, the state augmented with the previous input) for HPIPM and the Riccati recursion
  (``riccati``);
- ``backend``: :class:`NMPCBackend`, the base of the NMPC backends (the built-in
  ``nmpc-ipopt``, ``nmpc-fatrop`` and ``nmpc-rti`` live in the plugin package, as every
  backend does);
- ``estimator``: the disturbance observer of offset-free NMPC (:class:`DisturbanceEstimator`);
- ``controller``: :class:`NMPCController` and :func:`make_nmpc`.

**Offset-free NMPC** (``disturbance_estimation=True``, the default). Without a
disturbance model the NMPC has no integral action: a constant force or a wrong
believed mass leaves a steady-state offset (0.12 m for a (0.5, -0.3, 0.4) N force
in hover, 0.34 m for a mass believed 20 % too high). The standard remedy
(Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009; Morari & Maeder
2012 for nonlinear models) augments the model with a constant disturbance,
estimates it online and shifts the steady-state target with it:

- *estimate*: :class:`DisturbanceEstimator`, a discrete disturbance observer
  driven by the one-step prediction error of the inertial velocity and the body
  rates (from the previous measured state with the applied thrusts and the
  current estimate), first-order with time constants ``disturbance_tau_force``
  = 0.15 s and ``disturbance_tau_torque`` = 0.05 s (gains 0.28 and 0.63 per
  step at h = 0.05 s), clamped to 0.5 m g and to the rotors' torque authority;
- *prediction*: ``x_{k+1} = F(x_k, u_k, d_hat)`` over the whole horizon;
- *target*: the roll/pitch reference is the flat attitude for ``a_r - F_hat / m``,
  the thrust reference ``|m (a_r + g e_z) - F_hat| / 4`` per rotor plus the rotor
  offsets ``mixer^-1 [0, -M_hat]`` that cancel the torque estimate, so the
  cost's minimum is the disturbed steady state and a constant disturbance
  leaves no offset (measured for that force: under 1 cm from 1.4 s on, 1e-8 m
  after 6 s; the estimate is within 1 % of it after 0.7 s, 0.1 % after 1.05 s).

Under the seed's disturbance (0.5 N m torques at 2-3 rad/s, plant and model
with kappa = 0.05) the estimate lags the torques (about ``h / 2 + tau``): the
helix RMSE drops from 0.45 / 0.48 / 0.19 m to 0.12 / 0.11 / 0.015 m. The limit is
the constant-over-the-horizon model at 20 Hz, not the observer: fed the *true*
current disturbance instead, it reaches 0.06 / 0.06 / 0.009 m; a smaller
``disturbance_tau_torque`` trades noise sensitivity (there is no measurement noise
in this simulator) for less lag (0.025 s: 0.10 / 0.09 / 0.012 m).

**Warm start.** Both methods warm-start from the previous solution shifted by one
interval (the last state propagated through the model with the last input and the
disturbance held), primal *and* dual (``lam_x``, ``lam_g``, shifted the same way; see
:meth:`NMPCFormulation.shift_duals`).

**Failures.** A step whose solve has no usable point (``error``, ``infeasible``)
applies the next input of the previous plan (the shifted plan) and keeps going;
from the ``N``-th consecutive failure on, or when there is no plan yet, it applies
hover thrust (of the believed parameters). After three consecutive failures the
warm start is dropped, so the next step re-initialises from the measured state.
The controller never raises.

**Defaults** (:class:`NMPCOptions`): N = 20, h = 0.05 s (1 s of preview), one RK4
step per interval; weights position 10, inertial velocity 1, yaw 20, roll/pitch 1,
body rates 0.1, thrust around hover 0.1, thrust rate 0.01, terminal factor 10;
disturbance estimation on. On the seed's helix from rest they pitch up to about
1 rad in the first second (the reference starts at 4.1 m/s) and track within
3e-6 m after 5 s (2.5e-4 m without estimation); a 1 m step in x, y, z overshoots
by under 1 %. Measured on the 2-core development machine
(``python -m mpcbench.bench.nmpc``): IPOPT about 6-12 ms per solve (1.3 iterations
on average), the RTI about 0.16 ms (median, on the stage-structured form:
``structured``, ``riccati``; 0.21-0.25 ms before its factorisation went through BLAS; 1.5-1.7 ms
with qrqp on the original form) with the same tracking.
At 100 Hz with the same 1 s horizon (``step=0.01, horizon_time=1.0``, N = 100) the RTI takes
about 0.9 ms per step.
"""

from mpcbench.control.nmpc.backend import NMPCBackend
from mpcbench.control.nmpc.controller import NMPCController, make_nmpc, nmpc_backends
from mpcbench.control.nmpc.estimator import DisturbanceEstimator
from mpcbench.control.nmpc.formulation import NMPCFormulation, NMPCProblem
from mpcbench.control.nmpc.model import casadi_dynamics, casadi_rk4
from mpcbench.control.nmpc.options import NMPCOptions
from mpcbench.control.nmpc.preview import reference_preview

__all__ = ["DisturbanceEstimator", "NMPCBackend", "NMPCController", "NMPCFormulation",
           "NMPCOptions", "NMPCProblem", "casadi_dynamics", "casadi_rk4", "make_nmpc",
           "nmpc_backends", "reference_preview"]
