"""mpcbench as an installed package: the wheel's contents, and a fresh virtual environment in
which the shipped studies run by name from an empty directory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_package_list_matches_the_tree():
    setup = PYPROJECT["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for p in (ROOT / "mpcbench").rglob("__init__.py")}
    assert set(setup["packages"]) == found | {"mpcbench.studies", "mpcbench_solvers"}
    assert setup["package-dir"] == {"mpcbench_solvers": "solvers", "mpcbench.studies": "studies"}
    for target in PYPROJECT["project"]["entry-points"]["mpcbench.solvers"].values():
        module = target.split(":")[0]
        assert module.startswith("mpcbench_solvers."), target
        assert (ROOT / "solvers" / (module.split(".", 1)[1] + ".py")).exists(), target


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                           str(ROOT)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    (whl,) = out.glob("mpcbench-*.whl")
    return whl


def test_the_wheel_installs_project_specific_names_only(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"mpcbench", "mpcbench_solvers", wheel.name.split("-py3")[0] + ".dist-info"}
    shipped = {Path(n).stem for n in names
               if n.startswith("mpcbench/studies/") and n.endswith(".toml")}
    assert shipped == {p.stem for p in (ROOT / "studies").glob("*.toml")}
    assert "mpcbench/py.typed" in names


@pytest.fixture(scope="module")
def fresh_env(wheel, tmp_path_factory) -> Path:
    """A new virtual environment with the wheel and its dependencies (pip's cache makes this quick
    after the project's own install)."""
    env = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, timeout=300)
    # --no-compile: no byte-compiling of every installed module (55 s -> 22 s here); Python
    # compiles the ones it imports
    done = subprocess.run([str(env / "bin" / "python"), "-m", "pip", "install", "-q",
                           "--no-compile", str(wheel)],
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    return env


def _clean_environ() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


@pytest.mark.fault  # the empty numba cache of a fresh clone
def test_a_shipped_study_runs_by_name_from_an_empty_directory(fresh_env, tmp_path):
    """A fresh install runs the shipped smoke study by name. Its numba cache starts empty, as in
    a fresh clone: numba compiles every kernel on first use (tens of seconds), and the untimed
    warm-up must take it all, so no timed step of any run, first ones included, is far above
    that run's own median (compilation is seconds; a step is 0.1 ms)."""
    import pandas as pd

    mpcbench = str(fresh_env / "bin" / "mpcbench")
    cache = tmp_path / "numba-cache"
    where = subprocess.run([str(fresh_env / "bin" / "python"), "-c",
                            "import mpcbench, mpcbench_solvers; print(mpcbench.__file__, "
                            "mpcbench_solvers.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, env=_clean_environ(),
                           timeout=120)
    assert where.returncode == 0 and str(ROOT) not in where.stdout \
        and str(fresh_env) in where.stdout, where
    listed = subprocess.run([mpcbench, "studies"], capture_output=True, text=True, cwd=tmp_path,
                            env=_clean_environ(), timeout=300)
    assert listed.returncode == 0, listed.stderr
    for p in (ROOT / "studies").glob("*.toml"):
        assert p.stem in listed.stdout
    # every shipped study runs with the core deps, but for realism (the extra rotorpy) and horizon
    # (every native exact backend: the extra qp); each says which extra it needs
    bad = [line for line in listed.stdout.splitlines() if "not runnable" in line
           and not ("realism" in line and "mpcbench[rotorpy]" in line)
           and not ("horizon" in line and "mpcbench[qp]" in line)]
    assert not bad, listed.stdout
    run = subprocess.run([mpcbench, "run", "smoke", "--workers", "1", "--quiet"],
                         capture_output=True, text=True, cwd=tmp_path,
                         env={**_clean_environ(), "NUMBA_CACHE_DIR": str(cache)}, timeout=1200)
    assert run.returncode == 0, run.stderr[-3000:]
    assert any(cache.rglob("*.nbi")), "numba did not compile into the empty cache"
    out = tmp_path / "out" / "smoke"
    assert (out / "summary.md").exists() and (out / "figures").is_dir()
    assert "3 runs, 3 completed" in (out / "summary.md").read_text()
    runs = pd.read_csv(out / "runs.csv").set_index("run_id")
    assert (runs["status"] == "completed").all()
    for run_id, row in runs[runs["backend"] != "-"].iterrows():
        assert row["solve_time_max"] < 1000 * row["solve_time_median"], run_id
        assert row["build_time_max"] < 1000 * row["build_time_mean"], run_id
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["warm_up_steps"] >= 1 and set(prov["backends"]) == {"daqp", "ssa"}
    bad = subprocess.run([mpcbench, "run", "no-such-study"], capture_output=True, text=True,
                         cwd=tmp_path, env=_clean_environ(), timeout=120)
    assert bad.returncode == 2 and "shipped: " in bad.stderr and "Traceback" not in bad.stderr
