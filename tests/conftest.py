"""Test-suite settings: the NMPC's real-time iteration evaluates its linearisation in CasADi's SX
virtual machine here (no C compiler is waited for; `tests/test_nmpc_codegen.py` compiles on
purpose and checks that both give the same step)."""

import os

os.environ.setdefault("MPCBENCH_NMPC_CODEGEN", "0")


def cli(*args: str, cwd=None):
    """``mpcbench *args`` through the command line's own entry point, ``mpcbench.cli.main``, in
    this process (the bad-input matrices call it hundreds of times: a fresh interpreter each time
    would cost half a second of imports per case). Returns what ``subprocess.run`` would:
    ``returncode``, ``stdout``, ``stderr``. An exception that escapes ``main`` (a traceback on
    the command line) is written to ``stderr`` as the interpreter would, with exit code 1.
    tests/test_cli.py runs the installed console script in real processes."""
    import contextlib
    import io
    import subprocess
    import traceback

    from mpcbench.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:  # argparse's errors and --help
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except Exception:  # noqa: BLE001 - what the interpreter would print
                traceback.print_exc()
                code = 1
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


#: the commands that draw figures unless told not to
_DRAWING = ("run", "report", "frontier")


def without_figures(args) -> list[str]:
    """``args`` with ``--no-figures`` where the command draws figures: tests that judge what is
    stored skip them (half of a small study's time; tests/test_study.py and test_figures.py
    draw them)."""
    args = [str(a) for a in args]
    return [*args, "--no-figures"] if args[:1] and args[0] in _DRAWING else args


def install_into_site(tmp_path_factory, package, name: str):
    """``package`` (a folder with a ``pyproject.toml``) installed with pip, without its
    dependencies (they are mpcbench's), into a fresh folder that a subprocess puts on its path,
    as site-packages would be; built from a copy named ``name`` (a build leaves files behind).
    The plugin tests' (backends, systems) and the fault suite's way to install a package."""
    import shutil
    import sys

    site = tmp_path_factory.mktemp("site")
    source = tmp_path_factory.mktemp("source") / name
    shutil.copytree(package, source,
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    done = subprocess_run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                           "--target", str(site), str(source)], timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return site


def cli_in_site(site, *args: str, cwd):
    """``mpcbench *args`` in a fresh interpreter with ``site`` on its path (an installed
    plugin's entry points visible to it and to the workers it spawns)."""
    import sys

    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess_run([sys.executable, "-m", "mpcbench.cli", *args], cwd=cwd, env=env,
                          timeout=900)


def subprocess_run(argv, **kwargs):
    import subprocess

    return subprocess.run(argv, capture_output=True, text=True, **kwargs)
