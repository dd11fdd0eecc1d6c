"""The stage-structured NMPC: the augmented form's optimum, the Riccati/HPIPM QP, horizon_time."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbench.backends.riccati import solve_lq
from mpcbench.control.nmpc.controller import make_nmpc
from mpcbench.control.nmpc.formulation import NMPCFormulation
from mpcbench.control.nmpc.options import NMPCOptions
from mpcbench.control.nmpc.structured import StagedOCP
from mpcbench.errors import OptionError
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Helix
from mpcbench.simulation.simulate import simulate


def _parameters(f: NMPCFormulation, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ref = 0.3 * rng.normal(size=(f.N + 1, 13))
    ref[:, 12] = f.params.hover_thrust
    return f.parameters(0.2 * rng.normal(size=12), ref,
                        f.params.hover_thrust + 0.2 * rng.normal(size=4), 0.05 * rng.normal(size=6))


def test_layout_round_trip():
    f = NMPCFormulation(NMPCOptions(horizon=4))
    ocp = StagedOCP(f)
    rng = np.random.default_rng(0)
    w, p = rng.normal(size=f.n), _parameters(f, 0)
    y = ocp.to_stages(w, p)
    assert np.array_equal(ocp.from_stages(y), w)
    assert np.array_equal(y[12:16], p[12:16])                    # v_0 is the last input
    assert np.array_equal(y[20 + 12:20 + 16], w[f.u_index[0]])   # v_1 is u_0


@pytest.mark.parametrize("seed", [0, 1])
def test_augmented_form_has_the_same_optimum(seed):
    import casadi as ca

    f = NMPCFormulation(NMPCOptions(horizon=6))
    ocp = StagedOCP(f)
    p = _parameters(f, seed)
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}}
    orig = ca.nlpsol("orig", "ipopt", f.nlp, opts)
    so = orig(x0=f.initial_guess(p[:12]), p=p, lbx=f.lbw, ubx=f.ubw, lbg=0, ubg=0)
    aug = ca.nlpsol("aug", "ipopt", ocp.nlp, opts)
    sa = aug(x0=ocp.to_stages(f.initial_guess(p[:12]), p), p=p, lbx=ocp.lby, ubx=ocp.uby,
             lbg=0, ubg=0)
    assert orig.stats()["success"] and aug.stats()["success"]
    w_orig = np.asarray(so["x"]).ravel()
    w_aug = ocp.from_stages(np.asarray(sa["x"]).ravel())
    assert np.abs(w_orig - w_aug).max() < 1e-6
    assert float(so["f"]) == pytest.approx(float(sa["f"]), rel=1e-8, abs=1e-12)


def test_riccati_solves_the_equality_constrained_qp():
    rng = np.random.default_rng(3)
    N, nz, nu = 5, 3, 2
    ny = nz + nu
    H = np.empty((N, ny, ny))
    for k in range(N):
        M = rng.normal(size=(ny, ny))
        H[k] = M @ M.T + 0.1 * np.eye(ny)
    M = rng.normal(size=(nz, nz))
    HN = M @ M.T + 0.1 * np.eye(nz)
    g, gN = rng.normal(size=(N, ny)), rng.normal(size=nz)
    J, b, e0 = rng.normal(size=(N, nz, ny)), rng.normal(size=(N, nz)), rng.normal(size=nz)
    inf = np.full((N, nu), np.inf)
    status, dz, du, lam, lam0 = solve_lq(H, g, J, b, HN, gN, e0, -inf, inf, 0.0)
    assert status == 0
    # the same QP by one dense KKT solve, variables [z_0 u_0 ... z_N]
    n = N * ny + nz
    Hd, gd = np.zeros((n, n)), np.zeros(n)
    for k in range(N):
        Hd[k * ny:(k + 1) * ny, k * ny:(k + 1) * ny] = H[k]
        gd[k * ny:(k + 1) * ny] = g[k]
    Hd[N * ny:, N * ny:], gd[N * ny:] = HN, gN
    A, c = np.zeros((nz + N * nz, n)), np.zeros(nz + N * nz)
    A[:nz, :nz], c[:nz] = np.eye(nz), e0
    for k in range(N):
        rows = slice(nz + k * nz, nz + (k + 1) * nz)
        A[rows, k * ny:(k + 1) * ny] = J[k]
        A[rows, (k + 1) * ny:(k + 1) * ny + nz] = -np.eye(nz)
        c[rows] = -b[k]
    kkt = np.block([[Hd, A.T], [A, np.zeros((len(c), len(c)))]])
    sol = np.linalg.solve(kkt, np.concatenate([-gd, c]))
    x = sol[:n]
    assert np.abs(x[:nz] - dz[0]).max() < 1e-9
    for k in range(N):
        assert np.abs(x[k * ny + nz:(k + 1) * ny] - du[k]).max() < 1e-9
        assert np.abs(x[(k + 1) * ny:(k + 1) * ny + nz] - dz[k + 1]).max() < 1e-9
    # multipliers with CasADi's signs: the gaps' (rows J dy - dz') and the initial state's
    mult = sol[n:]
    assert np.abs(mult[nz:] - lam.ravel()).max() < 1e-8
    assert np.abs(mult[:nz] - lam0).max() < 1e-8
    # a bound that the unconstrained minimiser violates is reported
    lb = np.full((N, nu), -np.inf)
    lb[2, 1] = du[2, 1] + 1e-3
    assert solve_lq(H, g, J, b, HN, gN, e0, lb, inf, 0.0)[0] == 1


#: rotors of at most 1.3 times hover thrust: the helix from rest (which pitches up hard) drives
#: the plan into the thrust bounds in its first steps
_WEAK = QuadrotorParams(thrust_max=1.3 * QuadrotorParams().hover_thrust)


def _recorded_problems(params, n_steps=6):
    """(problem, warm start) of the first steps of an RTI closed loop on the helix from rest."""
    ctrl = make_nmpc("rti", believed=params, horizon=8, qpsol="qrqp")
    recorded = []
    solve = ctrl.backend.solve

    def record(problem, warm_start=None):
        recorded.append((problem, None if warm_start is None else warm_start.copy()))
        return solve(problem, warm_start=warm_start)

    ctrl.backend.solve = record  # type: ignore[method-assign]
    simulate(ctrl, Helix(), plant=params, duration=n_steps * ctrl.period)
    return recorded


def test_hpipm_and_riccati_give_the_qrqp_step():
    riccati = hpipm_qps = 0
    for params in (QuadrotorParams(), _WEAK):
        qrqp = make_nmpc("rti", believed=params, horizon=8, qpsol="qrqp").backend
        hpipm = make_nmpc("rti", believed=params, horizon=8, riccati=False).backend
        default = make_nmpc("rti", believed=params, horizon=8).backend
        for problem, warm in _recorded_problems(params):
            ref = qrqp.solve(problem, warm_start=warm)
            for backend in (hpipm, default):
                res = backend.solve(problem, warm_start=warm)
                assert res.ok and ref.ok
                assert np.abs(res.x - ref.x).max() < 1e-6
                if backend is default:
                    riccati += res.extras["riccati_qps"]
                    hpipm_qps += res.extras["qps"] - res.extras["riccati_qps"]
    assert riccati > 0 and hpipm_qps > 0  # both the Riccati path and HPIPM were exercised


def test_horizon_time_sets_the_horizon():
    ctrl = make_nmpc("rti", step=0.01, horizon_time=1.0)
    assert ctrl.formulation.N == 100 and ctrl.period == 0.01
    assert make_nmpc("ipopt", step=0.05, horizon_time=1.0, horizon=20).formulation.N == 20
    for bad, word in [({"step": 0.013, "horizon_time": 1.0}, "whole"),
                      ({"step": 0.01, "horizon_time": 1.0, "horizon": 30}, "disagrees"),
                      ({"horizon_time": -1.0}, "non-negative")]:
        with pytest.raises(OptionError, match=word) as info:
            make_nmpc("rti", **bad)
        assert "\n" not in str(info.value) and "horizon" in str(info.value)


def test_rti_options_are_validated():
    for bad in ({"qpsol": "gurobi"}, {"hpipm_mode": "fast"}, {"hpipm_iter_max": 0},
                {"hpipm_inf": float("inf")}):
        with pytest.raises(OptionError, match=next(iter(bad))):
            make_nmpc("rti", **bad)
