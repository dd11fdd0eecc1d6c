"""``mpcbench --portable``: the command runs again in an environment that fixes every compiled
code path to what any x86-64-v2 CPU has (``docs/reproducibility.md``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mpcbench.cli import main
from mpcbench.portable import MARKER, is_portable, portable_environment


def test_the_portable_environment_fixes_every_code_path():
    env = portable_environment()
    assert env[MARKER] == "1" and env["NUMBA_CPU_NAME"] == "generic"
    assert env["OPENBLAS_CORETYPE"] == "Nehalem" and env["OPENBLAS_NUM_THREADS"] == "1"
    assert env["GLIBC_TUNABLES"].startswith("glibc.cpu.hwcaps=-AVX,")
    from numpy._core import _multiarray_umath as m

    assert set(env["NPY_DISABLE_CPU_FEATURES"].split()) == set(m.__cpu_dispatch__)


def test_portable_runs_the_command_again_in_that_environment(monkeypatch):
    seen = {}

    def execve(exe, argv, env):
        seen.update(exe=exe, argv=argv, env=env)
        raise SystemExit(0)

    monkeypatch.delenv(MARKER, raising=False)
    monkeypatch.setattr(os, "execve", execve)
    with pytest.raises(SystemExit):
        main(["--portable", "studies"])
    assert seen["argv"] == [sys.executable, "-m", "mpcbench.cli", "studies"]
    assert all(seen["env"][k] == v for k, v in portable_environment().items())


def test_a_portable_process_runs_the_command_and_says_so(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mpcbench.cli", "--portable", "studies"],
                          capture_output=True, text=True, timeout=300,
                          env={k: v for k, v in os.environ.items() if k != MARKER})
    assert done.returncode == 0 and "default" in done.stdout, done.stderr[-2000:]
    code = "from mpcbench.portable import is_portable; print(is_portable())"
    env = {**os.environ, **portable_environment()}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.stdout.strip() == "True" and not is_portable()
