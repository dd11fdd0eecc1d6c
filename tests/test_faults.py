"""The runner under faults: misbehaving backends (the test plugin ``tests/plugins/mpcbench_faulty``,
installed as a package so that spawned workers and Dask workers find it), a runner killed
(``kill -9``, SIGTERM, SIGINT) at random moments. (An empty numba cache is a fault case of
tests/test_packaging.py, whose fresh install starts with one.)

What must hold: a fault costs only its own run, recorded with its status and reason; the study
goes on and its report is written; nothing finished is lost; ``--resume`` runs exactly what is
missing; no worker outlives the runner; no compilation lands in a timed step. No wall-clock
thresholds: times are compared with other times of the same run.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest
from conftest import install_into_site, without_figures

from mpcbench.simulation.metrics import timing_metrics

ROOT = Path(__file__).resolve().parent.parent
PLUGIN = ROOT / "tests" / "plugins" / "mpcbench_faulty"
FAULTS = ["sleep", "raise", "nan", "liar", "segfault", "abort", "exit", "systemexit", "keyboard"]

pytestmark = pytest.mark.fault


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The faulty backends installed (without dependencies: they are mpcbench's) into a folder
    that every subprocess puts on its path, as site-packages would be."""
    return install_into_site(tmp_path_factory, PLUGIN, "mpcbench-faulty")


def _env(site: Path | None, **extra: str) -> dict[str, str]:
    env = {**os.environ, **extra}
    if site is not None:
        env["PYTHONPATH"] = str(site)
    return env


def _mpcbench(site: Path | None, *args: str, cwd: Path, timeout: float = 600,
              **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mpcbench.cli", *without_figures(args)],
                          capture_output=True, text=True, cwd=cwd, env=_env(site, **env),
                          timeout=timeout)


def _popen(site: Path | None, *args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mpcbench.cli", *without_figures(args)], cwd=cwd,
                            env=_env(site), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _study(tmp_path: Path, backends: list[str], *, name: str = "faults", duration: float = 1.0,
           time_limit: float | None = 1.0, extra: str = "") -> Path:
    limit = f"time_limit = {time_limit}" if time_limit is not None else ""
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(f"""
        [study]
        name = "{name}"
        duration = {duration}
        {limit}

        [[controllers]]
        type = "mpc-smc"
        presets = ["tuned-attitude"]
        backends = {json.dumps(backends)}
        {extra}

        [[scenarios]]
        name = "hover"
        reference = {{ name = "hover", position = [0.0, 0.0, 0.2] }}

        [[tables]]
        name = "t"
        metrics = ["rmse_z", "solver_failures", "solve_time_max"]
    """))
    return path


def _runs(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "runs.csv").set_index("backend")


def _record_times(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}


def _wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


# -------------------------------------------------------------- misbehaving backends
def _check_fault_statuses(out: Path, backends: list[str]) -> None:
    """What every executor must record for the misbehaving backends of ``_fault_study``."""
    runs = _runs(out)
    assert sorted(runs.index) == sorted(backends)
    status, reason = runs["status"].to_dict(), runs["reason"].fillna("").to_dict()
    # the healthy backend beside them flies its run as always
    assert status["daqp"] == "completed" and runs.loc["daqp", "solver_failures"] == 0
    # a step that never returns: the run's process killed at the hard limit (3 s + 5 s grace)
    assert status["faulty-sleep"] == "time_limit" and "hard limit of 8 s" in reason["faulty-sleep"]
    # a raising solver, NaN, SystemExit and a point far outside the bounds claimed optimal: each
    # solve from the 8th on is a recorded solver failure (the controller holds its last command)
    steps = 100  # 1 s at the MPC's 0.01 s
    for fault in ("raise", "nan", "systemexit", "liar"):
        name = f"faulty-{fault}"
        assert status[name] == "completed", (name, reason[name])
        assert runs.loc[name, "solver_failures"] == steps - 7, name
    # the process itself dies: only that run is lost, recorded with the signal or exit code
    assert status["faulty-segfault"] == "crashed" and "SIGSEGV" in reason["faulty-segfault"]
    assert status["faulty-abort"] == "crashed" and "SIGABRT" in reason["faulty-abort"]
    assert status["faulty-exit"] == "crashed" and "exited with code 3" in reason["faulty-exit"]
    # a KeyboardInterrupt from a backend is its failure, not the user's Ctrl-C
    assert status["faulty-keyboard"] == "error"
    assert "KeyboardInterrupt raised inside the run" in reason["faulty-keyboard"]
    # allocating without bound: ended at the memory limit (Linux raises no MemoryError)
    assert status["faulty-hog"] == "memory" and "memory limit of 1 GB" in reason["faulty-hog"]
    # the report names every run that did not complete, with its reason
    md = (out / "summary.md").read_text()
    for fault in ("sleep", "segfault", "abort", "exit", "keyboard", "hog"):
        assert f"faulty-{fault}.hover" in md.split("## Runs that did not complete")[1]
    # and the failures' messages reach the report
    assert "the solver exploded" in md


FAULT_BACKENDS = ["daqp", *(f"faulty-{f}" for f in FAULTS), "faulty-hog"]
#: the fault studies' time limit: the allocator must reach the 1 GB memory limit (128 MB a
#: chunk) before its run's hard limit (this + 5 s) even on a slow, loaded machine (at 1 s, one
#: CI run under load recorded it as time_limit)
FAULT_TIME_LIMIT = 3.0


def test_every_fault_costs_only_its_own_run(site, tmp_path):
    study = _study(tmp_path, FAULT_BACKENDS, time_limit=FAULT_TIME_LIMIT)
    out = tmp_path / "out"
    r = _mpcbench(site, "run", str(study), "--workers", "2", "--quiet", "--out", str(out),
                  "--memory-limit", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    _check_fault_statuses(out, FAULT_BACKENDS)
    assert json.loads((out / "provenance.json").read_text())["memory_limit_gb"] == 1

    # --resume runs nothing: every run has its record, crashed ones included
    before = _record_times(out)
    r = _mpcbench(site, "run", str(study), "--workers", "2", "--quiet", "--out", str(out),
                  "--resume", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert _record_times(out) == before


def test_a_crash_in_the_only_worker_costs_only_its_run(site, tmp_path):
    study = _study(tmp_path, ["faulty-segfault", "daqp", "faulty-exit"], time_limit=None)
    out = tmp_path / "out"
    r = _mpcbench(site, "run", str(study), "--workers", "1", "--quiet", "--out", str(out),
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    status = _runs(out)["status"].to_dict()
    assert status == {"faulty-segfault": "crashed", "daqp": "completed", "faulty-exit": "crashed"}


@pytest.fixture
def scheduler(site, tmp_path):
    """A Dask scheduler and two single-threaded workers started on their own (as on a cluster),
    the workers finding the faulty backends on their path; its address."""
    info = tmp_path / "scheduler.json"
    common: dict = {"cwd": tmp_path, "env": _env(site), "stdout": subprocess.DEVNULL,
                    "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--scheduler-file", str(info), "--host", "127.0.0.1", "--port",
                               "0", "--no-dashboard"], **common)]
    try:
        _wait_for(info.exists, 120, "the scheduler's file")
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                       "--scheduler-file", str(info), "--nworkers", "2",
                                       "--nthreads", "1", "--no-dashboard"], **common))
        address = json.loads(info.read_text())["address"]
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address, procs[1].pid
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.parametrize("where", ["LocalCluster", "scheduler"])
def test_every_fault_under_dask_is_recorded_as_the_local_executor_records_it(site, tmp_path,
                                                                             where, request):
    """Under Dask each run executes in a supervised child of its worker: a hang is killed at
    the hard limit, a crash or the memory limit is recorded once (never retried on the other
    workers: Dask's allowed-failures left at its default), the study finishes, every run has
    the local executor's status, and no child outlives the study's workers."""
    study = _study(tmp_path, FAULT_BACKENDS, time_limit=FAULT_TIME_LIMIT)
    out = tmp_path / "out"
    args = ["run", str(study), "--executor", "dask", "--workers", "2", "--quiet", "--out",
            str(out), "--memory-limit", "1"]
    if where == "scheduler":
        address, workers = request.getfixturevalue("scheduler")
        args += ["--scheduler", address]
    r = _mpcbench(site, *args, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    _check_fault_statuses(out, FAULT_BACKENDS)
    records = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    assert len(records) == len(FAULT_BACKENDS)  # each run once
    if where == "scheduler":  # the cluster lives on, without the study's idle children

        def children() -> list:
            found = []
            for p in _descendants(workers):
                try:
                    if "mpcbench.study.isolated" in " ".join(p.cmdline()):
                        found.append(p)
                except psutil.Error:
                    pass
            return found

        _wait_for(lambda: not children(), 30, "the workers' children to end")


# ------------------------------------------------------------------ the runner killed
def test_a_killed_runner_leaves_no_workers_and_its_directory_is_resumed(site, tmp_path):
    # daqp finishes at once; faulty-sleep keeps a worker busy until its hard limit (2 + 5 s)
    study = _study(tmp_path, ["daqp", "faulty-sleep"], time_limit=2.0)
    out = tmp_path / "out"
    runner = _popen(site, "run", str(study), "--workers", "2", "--quiet", "--out", str(out),
                    cwd=tmp_path)
    try:
        _wait_for(lambda: (out / "runs" / "mpc-smc.tuned-attitude.daqp.hover.json").exists(),
                  120, "the first record")
        workers = _descendants(runner.pid)
        assert workers, "the runner has no worker processes"
        # a second runner on the same directory is refused, naming the holder
        second = _mpcbench(site, "run", str(study), "--resume", "--quiet", "--out", str(out),
                           cwd=tmp_path)
        assert second.returncode == 2
        assert f"in use by another mpcbench run (pid {runner.pid}" in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        runner.kill()
        runner.wait(10)
        # every worker (and the resource tracker) ends with its runner, within seconds
        _, alive = psutil.wait_procs(workers, timeout=15)
        assert not alive, [p.cmdline() for p in alive]
    finally:
        runner.kill()
        runner.communicate()
    # the stale lock is taken over; resume runs only the run that was in flight
    daqp = _record_times(out)
    r = _mpcbench(site, "run", str(study), "--resume", "--quiet", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert _runs(out)["status"].to_dict() == {"daqp": "completed", "faulty-sleep": "time_limit"}
    assert {k: v for k, v in _record_times(out).items() if k in daqp} == daqp
    assert not (out / ".mpcbench.lock").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_runner_stops_cleanly_and_keeps_its_runs(site, tmp_path, sig):
    study = _study(tmp_path, ["daqp", "faulty-sleep"], time_limit=20.0)
    out = tmp_path / "out"
    runner = _popen(site, "run", str(study), "--workers", "2", "--quiet", "--out", str(out),
                    cwd=tmp_path)
    try:
        _wait_for(lambda: (out / "runs" / "mpc-smc.tuned-attitude.daqp.hover.json").exists(),
                  120, "the first record")
        workers = _descendants(runner.pid)
        runner.send_signal(sig)
        _, err = runner.communicate(timeout=30)
    finally:
        runner.kill()
    assert runner.returncode == 130, err
    assert err.strip().splitlines()[-1] == "mpcbench run: interrupted"
    _, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive
    assert _runs(out)["status"].to_dict() == {"daqp": "completed"}
    assert not (out / ".mpcbench.lock").exists()


SMC_STUDY = """
[study]
name = "kills"
duration = 1.0

[[controllers]]
type = "smc"
presets = ["tuned", "seed"]

[[scenarios]]
name = "hover"
reference = { name = "hover", position = [0.0, 0.0, 0.5] }

[[scenarios]]
name = "helix"
reference = "helix"
disturbance = "seed"

[[scenarios]]
name = "step"
reference = "step"

[[scenarios]]
name = "lemniscate"
reference = "lemniscate"

[[tables]]
name = "t"
metrics = ["rmse_x", "rmse_z", "max_position_error"]
"""


def _stable(out: Path) -> pd.DataFrame:
    df = pd.read_csv(out / "runs.csv")
    return df.drop(columns=[c for c in timing_metrics() if c in df.columns]
                   ).sort_values("run_id").reset_index(drop=True)


@pytest.mark.bad_input
def test_a_memory_limit_is_a_positive_number(tmp_path):
    study = _study(tmp_path, ["daqp"], extra="")
    r = _mpcbench(None, "run", str(study), "--memory-limit", "-1", "--out", str(tmp_path / "o"),
                  cwd=tmp_path)
    assert r.returncode == 2 and "--memory-limit" in r.stderr.strip().splitlines()[-1]
    text = study.read_text().replace('name = "faults"', 'name = "faults"\nmemory_limit = "a lot"')
    study.write_text(text)
    r = _mpcbench(None, "run", str(study), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert r.returncode == 2 and "study.memory_limit" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "o").exists()


def _stored_count(out: Path) -> int:
    return len(list((out / "runs").glob("*.json"))) if (out / "runs").is_dir() else 0


def test_random_kills_and_resumes_lose_and_duplicate_nothing(tmp_path):
    """Kill -9 the runner at seeded moments of the store's progress (before its first record,
    then after a random number of new records), resume after each kill, and check the store
    every time: whatever is stored is exactly the reference's runs, and nothing else. The kills
    are timed by the store, not by sleeping, so they land alike on a fast or a slow machine; the
    first comes before anything is stored, where --resume must start the study (not refuse)."""
    study = tmp_path / "kills.toml"
    study.write_text(SMC_STUDY)
    ref = tmp_path / "ref"
    r = _mpcbench(None, "run", str(study), "--quiet", "--out", str(ref), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    reference = _stable(ref).set_index("run_id")
    out = tmp_path / "out"
    rng = random.Random(20261216)
    kills = 0
    for new_records in [0, rng.randint(1, 3), rng.randint(1, 3)]:
        args = ["run", str(study), "--quiet", "--out", str(out), "--workers", "2", "--resume"]
        before = _stored_count(out)
        runner = _popen(None, *args, cwd=tmp_path)
        if new_records == 0:  # before the first record: while the runner starts
            time.sleep(rng.uniform(0.0, 0.3))
        else:
            end = time.monotonic() + 300
            while (runner.poll() is None and time.monotonic() < end
                   and _stored_count(out) < before + new_records):
                time.sleep(0.01)
        if runner.poll() is None:
            workers = _descendants(runner.pid)
            runner.kill()
            kills += 1
            assert not psutil.wait_procs(workers, timeout=15)[1]
        runner.communicate()
        if new_records == 0:
            assert _stored_count(out) == before == 0
        if not (out / "runs.csv").exists():
            continue
        stored = _stable(out).set_index("run_id")
        assert stored.index.is_unique and set(stored.index) <= set(reference.index)
        pd.testing.assert_frame_equal(stored, reference.loc[stored.index])
    r = _mpcbench(None, "run", str(study), "--quiet", "--out", str(out), "--resume",
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(_stable(out), _stable(ref))
    assert kills >= 2  # the first kill always lands (nothing can be stored in 0.3 s of start-up)


def test_resume_with_nothing_stored_starts_the_study(tmp_path):
    """A runner killed before it stored anything leaves no run (perhaps no folder): --resume
    then starts the study and says so in one line."""
    study = tmp_path / "kills.toml"
    study.write_text(SMC_STUDY.replace('presets = ["tuned", "seed"]', 'presets = ["tuned"]')
                     .replace("duration = 1.0", "duration = 0.2"))
    out = tmp_path / "never-written"
    r = _mpcbench(None, "run", str(study), "--quiet", "--out", str(out), "--resume",
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "--resume: no run of this study is stored in" in r.stderr
    assert len(pd.read_csv(out / "runs.csv")) == 4


# ------------------------------------------------------------------ bench-qp --problems
def test_bench_qp_problems_survives_misbehaving_backends(site, tmp_path):
    """bench-qp --problems solves in a supervised worker: a segfault, a hang and a
    KeyboardInterrupt inside a backend each cost that backend's problem (recorded with the
    reason, at the time limit), DAQP beside them is untouched, and the tables are written."""
    from mpcbench.core.conversions import to_qpsolvers_problem
    from mpcbench.core.problems import synthetic_mpc_qps

    qps = tmp_path / "qps"
    qps.mkdir()
    for k, qp in enumerate(synthetic_mpc_qps(10, seed=3)):
        to_qpsolvers_problem(qp).save(str(qps / f"p{k:02d}.npz"))
    out = tmp_path / "out"
    backends = ["daqp", "faulty-segfault", "faulty-sleep", "faulty-keyboard"]
    r = _mpcbench(site, "bench-qp", "--problems", str(qps), "--backends", ",".join(backends),
                  "--settings", "default", "--time-limit", "1", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    per = pd.read_csv(out / "problems.csv")
    assert (per.groupby("backend").size() == 10).all() and set(per.backend) == set(backends)
    by = {b: per[per.backend == b] for b in backends}
    assert by["daqp"]["success"].all()
    assert by["faulty-segfault"]["status"].str.contains("crashed: .*SIGSEGV").any()
    assert by["faulty-sleep"]["status"].str.startswith("killed: no answer within 7 s").any()
    assert by["faulty-keyboard"]["status"].str.startswith("error: KeyboardInterrupt").any()
    lost = per[per.status.str.match(r"crashed|killed|error")]
    assert (lost["time_s"] == 1.0).all() and not lost["success"].any()  # at the time limit
    assert (out / "problems_summary.csv").exists() and (out / "problems.md").exists()


def test_an_interrupted_bench_qp_keeps_the_solves_it_finished(site, tmp_path):
    from mpcbench.core.conversions import to_qpsolvers_problem
    from mpcbench.core.problems import synthetic_mpc_qps

    qps = tmp_path / "qps"
    qps.mkdir()
    for k, qp in enumerate(synthetic_mpc_qps(12, seed=4)):
        to_qpsolvers_problem(qp).save(str(qps / f"p{k:02d}.npz"))
    out = tmp_path / "out"
    runner = _popen(site, "bench-qp", "--problems", str(qps), "--backends", "daqp,faulty-sleep",
                    "--settings", "default", "--time-limit", "5", "--out", str(out),
                    cwd=tmp_path)
    csv = out / "problems.csv"
    # DAQP's 12 rows, then faulty-sleep's first ones; it hangs from its 8th solve: interrupt it
    _wait_for(lambda: csv.exists() and len(csv.read_text().splitlines()) > 14, 300,
              "rows of the hanging backend")
    runner.send_signal(signal.SIGINT)
    _, err = runner.communicate(timeout=60)
    assert runner.returncode == 130, err
    assert "interrupted after" in err and "Traceback" not in err
    kept = pd.read_csv(csv)
    assert (kept[kept.backend == "daqp"]["success"]).sum() == 12 and len(kept) >= 14


# --------------------------------------------------------- bench-qp on a recorded sequence
def test_bench_qp_sequence_survives_misbehaving_backends_each_in_its_worker(site, tmp_path):
    """bench-qp on the seed sequence: each backend in a supervised worker. A segfault, a hang, a
    KeyboardInterrupt and an allocation without bound cost that backend only (its row says why),
    a backend whose every solve fails is never 'fastest', DAQP beside them is measured."""
    out = tmp_path / "out"
    backends = ["faulty-segfault", "daqp", "faulty-sleep", "faulty-keyboard", "faulty-hog",
                "faulty-raise"]
    r = _mpcbench(site, "bench-qp", "--steps", "30", "--backends", ",".join(backends),
                  "--time-limit", "3", "--memory-limit", "1", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    table = pd.read_csv(out / "bench_qp_seed.csv")
    lost = table.set_index("backend")["lost"].fillna("").groupby(level=0).first().to_dict()
    assert lost["daqp"] == "" and lost["faulty-raise"] == ""
    assert lost["faulty-segfault"].startswith("crashed:") and "SIGSEGV" in lost["faulty-segfault"]
    assert lost["faulty-sleep"].startswith("killed: no progress")
    assert lost["faulty-keyboard"].startswith("error: KeyboardInterrupt")
    assert lost["faulty-hog"].startswith("memory:") and "1 GB" in lost["faulty-hog"]
    assert (table[table.backend == "daqp"]["success_rate"] == 1.0).all()
    md = (out / "bench_qp_seed.md").read_text()
    assert "fastest: daqp" in md and "- faulty-sleep: killed" in md


def test_bench_qp_sequence_with_every_backend_failing_still_reports(site, tmp_path):
    out = tmp_path / "out"
    r = _mpcbench(site, "bench-qp", "--steps", "20", "--backends", "faulty-segfault,faulty-exit",
                  "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "No backend finished." in r.stdout and "- faulty-exit: crashed" in r.stdout
    assert len(pd.read_csv(out / "bench_qp_seed.csv")) == 2


def test_an_interrupted_bench_qp_sequence_keeps_the_backends_it_finished(site, tmp_path):
    out = tmp_path / "out"
    runner = _popen(site, "bench-qp", "--steps", "30", "--backends", "daqp,faulty-sleep",
                    "--time-limit", "60", "--out", str(out), cwd=tmp_path)
    csv = out / "bench_qp_seed.csv"
    # DAQP's rows are written when it finishes; faulty-sleep then hangs: interrupt it
    _wait_for(csv.exists, 300, "DAQP's rows")
    runner.send_signal(signal.SIGINT)
    _, err = runner.communicate(timeout=60)
    assert runner.returncode == 130, err
    assert "interrupted after 1 backends" in err and "Traceback" not in err
    assert set(pd.read_csv(csv)["backend"]) == {"daqp"}


# ------------------------------------------------------------------------ bench-horizon
def test_bench_horizon_survives_misbehaving_backends(site, tmp_path):
    """bench-horizon: a segfault, a KeyboardInterrupt and a hang inside a backend cost that
    configuration (recorded with the reason; the larger horizons' skipping is
    test_horizon.py's); DAQP is measured; the fits, tables and figure are written."""
    out = tmp_path / "out"
    r = _mpcbench(site, "bench-horizon", "--backends",
                  "daqp,faulty-segfault,faulty-keyboard,faulty-sleep", "--horizons", "5",
                  "--steps", "10", "--cap", "1", "--workers", "2", "--quiet", "--out", str(out),
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    df = pd.read_csv(out / "horizon.csv")
    first = df[df.Np == 5].groupby("backend")["status"].first().to_dict()
    assert first["daqp"] == "ok"
    assert first["faulty-segfault"].startswith("crashed: its worker died on signal SIGSEGV")
    assert first["faulty-keyboard"].startswith("error: KeyboardInterrupt")
    assert first["faulty-sleep"].startswith("killed: one step outlived")
    assert (df[df.backend == "daqp"]["status"] == "ok").all()
    assert (out / "horizon.md").exists() and (out / "horizon.png").exists()


def test_an_interrupted_bench_horizon_keeps_the_configurations_it_finished(site, tmp_path):
    out = tmp_path / "out"
    runner = _popen(site, "bench-horizon", "--backends", "daqp,faulty-sleep", "--horizons",
                    "5,10", "--steps", "10", "--cap", "60", "--workers", "1", "--quiet",
                    "--out", str(out), cwd=tmp_path)
    csv = out / "horizon.csv"
    # one worker, first the head of each of DAQP's 4 chains, then faulty-sleep's first one,
    # which hangs from its 8th solve (within the 60 s budget): interrupt it there
    _wait_for(lambda: csv.exists() and (pd.read_csv(csv).backend == "daqp").sum() >= 4, 300,
              "DAQP's configurations")
    runner.send_signal(signal.SIGINT)
    _, err = runner.communicate(timeout=60)
    assert runner.returncode == 130, err
    kept = pd.read_csv(csv)
    assert f"interrupted after {len(kept)} configurations" in err and "Traceback" not in err
    assert (kept[kept.backend == "daqp"]["status"] == "ok").sum() >= 4


# ------------------------------------------------------------------------ systems
def test_a_system_whose_plant_crashes_hangs_or_raises_costs_only_its_own_run(site, tmp_path):
    """A system plugin's plant that kills its process, hangs or raises mid-flight: each run is
    recorded with its status and reason, and the shipped system's runs beside them complete."""
    study = tmp_path / "systems.toml"
    study.write_text(textwrap.dedent("""
        [study]
        name = "faulty-systems"
        duration = 2.0
        time_limit = 2.0

        [[controllers]]
        type = "linear-mpc"
        backends = ["daqp"]

        [[scenarios]]
        name = "masses"
        system = "masses"
        duration = 5.0

        [[scenarios]]
        name = "segfault"
        system = { name = "faulty-system", mode = "segfault" }

        [[scenarios]]
        name = "sleep"
        system = { name = "faulty-system", mode = "sleep" }

        [[scenarios]]
        name = "raise"
        system = { name = "faulty-system", mode = "raise" }

        [[tables]]
        name = "t"
        metrics = ["tracking_rmse", "solver_failures"]
    """))
    out = tmp_path / "out"
    r = _mpcbench(site, "run", str(study), "--workers", "2", "--quiet", "--out", str(out),
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = pd.read_csv(out / "runs.csv").set_index("scenario")
    status, reason = runs["status"].to_dict(), runs["reason"].fillna("").to_dict()
    assert status["masses"] == "completed"
    assert status["segfault"] == "crashed" and "SIGSEGV" in reason["segfault"]
    assert status["sleep"] == "time_limit"
    assert status["raise"] == "error" and "the faulty system's plant broke" in reason["raise"]


def test_bench_horizon_and_bench_qp_on_a_system_survive_misbehaving_backends(site, tmp_path):
    out = tmp_path / "h"
    # (a hang is test_bench_horizon_survives_misbehaving_backends': the same supervision)
    r = _mpcbench(site, "bench-horizon", "--system", "masses", "--backends",
                  "daqp,faulty-segfault,faulty-keyboard", "--horizons", "5", "--steps", "10",
                  "--cap", "1", "--workers", "2", "--quiet", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    first = pd.read_csv(out / "horizon.csv").groupby("backend")["status"].first().to_dict()
    assert first["daqp"] == "ok" and first["faulty-segfault"].startswith("crashed")
    assert first["faulty-keyboard"].startswith("error: KeyboardInterrupt")
    out = tmp_path / "q"
    r = _mpcbench(site, "bench-qp", "--system", "cartpole", "--steps", "20", "--backends",
                  "daqp,faulty-segfault", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    table = pd.read_csv(out / "bench_qp_cartpole.csv")
    assert set(table.backend) == {"daqp", "faulty-segfault"}
    assert "- faulty-segfault: crashed" in (out / "bench_qp_cartpole.md").read_text()


def test_a_ctrl_c_whose_keyboardinterrupt_is_swallowed_still_ends_a_benchmark():
    """The benchmarks' loops check :class:`UserInterrupt` after every task: a Ctrl-C whose
    KeyboardInterrupt some library code swallowed (or that was taken for a backend's own) is
    raised again; without one, nothing is; a process that ignores SIGINT keeps ignoring it."""
    from mpcbench.bench.supervised import UserInterrupt

    with UserInterrupt() as ui:
        ui.check()  # no Ctrl-C: nothing
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler runs here
        except KeyboardInterrupt:
            pass  # swallowed, as by a library
        with pytest.raises(KeyboardInterrupt, match="interrupted by the user"):
            ui.check()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with UserInterrupt() as ui:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
