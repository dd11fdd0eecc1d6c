"""The ``nmpc-fatrop`` backend: fatrop's optimum equals IPOPT's, its multipliers map both ways,
its closed loop, its options."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbench.control.nmpc.controller import make_nmpc
from mpcbench.control.nmpc.structured import StagedOCP
from mpcbench.errors import OptionError
from mpcbench.model.params import QuadrotorParams
from mpcbench.model.references import Helix
from mpcbench.simulation.simulate import simulate

pytest.importorskip("casadi")

#: rotors of at most 1.3 times hover thrust: the helix from rest drives the plan into the bounds
_WEAK = QuadrotorParams(thrust_max=1.3 * QuadrotorParams().hover_thrust)


def _recorded_problems(params, n_steps=5):
    """(problem, warm start) of the first steps of an IPOPT closed loop on the helix from rest
    (with the shifted duals the controller passes)."""
    ctrl = make_nmpc("ipopt", believed=params, horizon=8)
    recorded = []
    solve = ctrl.backend.solve

    def record(problem, warm_start=None):
        recorded.append((problem, None if warm_start is None else warm_start.copy()))
        return solve(problem, warm_start=warm_start)

    ctrl.backend.solve = record  # type: ignore[method-assign]
    simulate(ctrl, Helix(), plant=params, duration=n_steps * ctrl.period)
    return recorded


@pytest.mark.parametrize("params", [QuadrotorParams(), _WEAK], ids=["default", "weak"])
def test_fatrop_converges_to_ipopt(params):
    ipopt = make_nmpc("ipopt", believed=params, horizon=8, tol=1e-8, max_iter=1000).backend
    fatrop = make_nmpc("fatrop", believed=params, horizon=8, tol=1e-8).backend
    manual = make_nmpc("fatrop", believed=params, horizon=8, tol=1e-8,
                       structure="manual").backend
    active = 0
    for problem, warm in _recorded_problems(params):
        f = problem.formulation
        ref = ipopt.solve(problem, warm_start=warm)   # the same start (the NLP is not convex)
        assert ref.status.value == "optimal"
        for backend in (fatrop, manual):
            res = backend.solve(problem, warm_start=warm)
            assert res.status.value == "optimal", res.extras
            assert res.extras["warm"] is (warm is not None and problem.lam_g0 is not None)
            assert np.abs(res.x - ref.x).max() < 1e-5
            assert np.abs(res.x[f.u_index[0]] - ref.x[f.u_index[0]]).max() < 1e-6
            assert res.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-10)
            scale = 1.0 + np.abs(ref.extras["lam_g"]).max()
            assert np.abs(res.extras["lam_g"] - ref.extras["lam_g"]).max() < 1e-4 * scale
            assert np.abs(res.extras["lam_x"] - ref.extras["lam_x"]).max() < 1e-4 * scale
        active += int(np.any(ref.x[f.u_index] > params.thrust_max - 1e-6))
    if params is _WEAK:
        assert active > 0  # the thrust bounds were active in some of these problems


def test_duals_map_into_the_stage_form():
    """IPOPT's multipliers of the original NLP, mapped by ``nlp_duals_to_stages``, are fatrop's
    multipliers of the stage form (including the copy rows, from stationarity in ``v``)."""
    import casadi as ca

    fatrop = make_nmpc("fatrop", believed=_WEAK, horizon=8, tol=1e-8).backend
    ipopt = make_nmpc("ipopt", believed=_WEAK, horizon=8, tol=1e-8, max_iter=1000).backend
    problem, warm = _recorded_problems(_WEAK, 3)[-1]
    ref = ipopt.solve(problem, warm_start=warm)
    ocp: StagedOCP = fatrop._ocp
    y = ocp.to_stages(ref.x, problem.p)
    lam_y, lam_s = ocp.nlp_duals_to_stages(y, ref.extras["lam_x"], ref.extras["lam_g"])
    sol = fatrop._cold(x0=y, p=problem.p, lbx=ocp.lby, ubx=ocp.uby, lbg=0, ubg=0)
    assert fatrop._cold.stats()["success"]
    scale = 1.0 + np.abs(lam_s).max()
    assert np.abs(np.asarray(sol["lam_g"]).ravel() - lam_s).max() < 1e-4 * scale
    assert np.abs(np.asarray(sol["lam_x"]).ravel() - lam_y).max() < 1e-4 * scale
    assert np.abs(lam_s.reshape(-1, 16)[:-1, 12:]).max() > 0  # the copy rows are not all zero
    back = ocp.nlp_duals_from_stages(lam_y, lam_s)
    assert np.allclose(back[0], ref.extras["lam_x"]) and np.allclose(back[1], ref.extras["lam_g"])
    assert isinstance(sol["x"], ca.DM)


def test_fatrop_closed_loop_follows_ipopt():
    logs = {m: simulate(make_nmpc(m), Helix(), duration=1.0) for m in ("ipopt", "fatrop")}
    for log in logs.values():
        assert log.status.value == "completed"
        assert np.nansum(log.info["fallback"]) == 0
    gap = np.abs(logs["fatrop"].state[:, :3] - logs["ipopt"].state[:, :3]).max()
    assert gap < 1e-4


def test_fatrop_options_are_validated():
    for bad in ({"structure": "guess"}, {"tol": 0.0}, {"max_iter": 0}, {"mu_init_warm": -1.0},
                {"print_level": -1}):
        with pytest.raises(OptionError, match=next(iter(bad))) as info:
            make_nmpc("fatrop", **bad)
        assert "\n" not in str(info.value)
