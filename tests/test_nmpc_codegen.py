"""The NMPC's generated-code path: compiled once, cached, the same numbers as the SX VM."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbench.control.nmpc import codegen
from mpcbench.control.nmpc.formulation import NMPCFormulation
from mpcbench.control.nmpc.options import NMPCOptions

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler on PATH")


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MPCBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MPCBENCH_NMPC_CODEGEN", "1")
    return tmp_path / "casadi"


def _point(f: NMPCFormulation, seed: int):
    rng = np.random.default_rng(seed)
    w = f.initial_guess(0.1 * rng.normal(size=12)) + 0.05 * rng.normal(size=f.n)
    p = rng.normal(size=f.p_sym.numel())
    return w, p


def test_generated_code_gives_the_vm_step_and_is_cached(cache):
    f = NMPCFormulation(NMPCOptions(horizon=3))
    lin = f.gauss_newton_qp()
    fast, engine = codegen.compiled(lin)
    assert engine == "c" and len(list(cache.glob("*.so"))) == 1
    for seed in range(3):
        w, p = _point(f, seed)
        for a, b in zip(lin(w, p), fast(w, p), strict=True):
            a, b = np.asarray(a.full() if hasattr(a, "full") else a), \
                np.asarray(b.full() if hasattr(b, "full") else b)
            assert np.allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(a).max()))
    # a second build loads the library: no new file, the same engine
    _, engine2 = codegen.compiled(f.gauss_newton_qp())
    assert engine2 == "c" and len(list(cache.glob("*.so"))) == 1


def test_the_rti_step_is_the_same_with_generated_code(cache):
    from mpcbench.control.nmpc.controller import make_nmpc
    from mpcbench.model.references import Helix
    from mpcbench.simulation.simulate import simulate

    logs = {cg: simulate(make_nmpc("rti", horizon=3, codegen=cg), Helix(), duration=0.5)
            for cg in (True, False)}
    assert logs[True].status.value == logs[False].status.value == "completed"
    assert np.abs(logs[True].state - logs[False].state).max() < 1e-9


def test_without_a_compiler_the_vm_is_used(monkeypatch, tmp_path):
    monkeypatch.setenv("MPCBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MPCBENCH_NMPC_CODEGEN", "1")
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    monkeypatch.delenv("CC", raising=False)
    f = NMPCFormulation(NMPCOptions(horizon=2))
    lin = f.gauss_newton_qp()
    fn, engine = codegen.compiled(lin)
    assert fn is lin and engine.startswith("sx-vm") and "no C compiler" in engine
    assert codegen.status()["engine"] == "CasADi SX virtual machine"
    monkeypatch.setenv("MPCBENCH_NMPC_CODEGEN", "0")
    assert codegen.compiled(lin)[1] == "sx-vm: MPCBENCH_NMPC_CODEGEN=0"
