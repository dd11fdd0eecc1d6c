"""What a results directory holds is never lost, reused stale or trusted blindly.

A directory with runs is refused without ``--resume`` or ``--overwrite``; ``--resume`` refuses
another study's directory and runs defined otherwise, naming the difference; a lock keeps a
second runner out; every stored file is validated when read, a damaged one named and its run
rerun by ``--resume``; ``runs.csv`` is rebuilt from the records; leftover temporary files go.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
import zlib
from pathlib import Path

import pandas as pd
import pytest
from conftest import without_figures

from mpcbench import StudyError
from mpcbench.simulation.metrics import timing_metrics
from mpcbench.study.parse import load_study
from mpcbench.study.runner import run_study
from mpcbench.study.storage import LOCK_FILE, load_store, study_lock

STUDY = """
[study]
name = "store"
duration = 0.5
seeds = [0, 1, 2]

[[controllers]]
type = "smc"
presets = ["tuned"]

[[controllers]]
type = "mpc-smc"
presets = ["tuned"]
backends = ["pso"]
options.pso = { iterations = 5, population = 10 }

[[scenarios]]
name = "hover"
reference = { name = "hover", position = [0.0, 0.0, 0.5] }

[[scenarios]]
name = "helix"
reference = "helix"

[[tables]]
name = "t"
metrics = ["rmse_x", "rmse_z", "solve_time_max"]
"""
N_RUNS = 2 + 2 * 3  # smc once per scenario, pso once per scenario and seed

pytestmark = pytest.mark.fault


def _write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """The command, drawing no figures (these tests judge the store)."""
    return subprocess.run([sys.executable, "-m", "mpcbench.cli", *without_figures(args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def _stable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in timing_metrics() if c in df.columns]
                   ).sort_values("run_id").reset_index(drop=True)


def _times(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}


@pytest.fixture
def stored(tmp_path) -> tuple[Path, Path, pd.DataFrame]:
    """A study file, its complete results directory and its runs.csv."""
    path = _write(tmp_path / "store.toml", STUDY)
    out = tmp_path / "out"
    run_study(load_study(path), out, executor="inline", progress=False)
    table = pd.read_csv(out / "runs.csv")
    assert len(table) == N_RUNS
    return path, out, table


def _one_line_error(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


# ------------------------------------------------------------ refusing to lose runs
def test_a_directory_with_runs_is_refused_without_resume_or_overwrite(stored, tmp_path):
    path, out, table = stored
    before = _times(out)
    line = _one_line_error(_cli("run", str(path), "--out", str(out), "--quiet", cwd=tmp_path))
    assert f"{out}: holds {N_RUNS} stored runs" in line
    assert "--resume" in line and "--overwrite" in line
    assert _times(out) == before
    # asked to, it starts again: every record rewritten, the same flights
    r = _cli("run", str(path), "--out", str(out), "--quiet", "--overwrite", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    after = _times(out)
    assert set(after) == set(before) and all(after[k] != before[k] for k in after)
    pd.testing.assert_frame_equal(_stable(pd.read_csv(out / "runs.csv")), _stable(table))


def test_resume_and_overwrite_together_are_refused(stored, tmp_path):
    path, out, _ = stored
    line = _one_line_error(_cli("run", str(path), "--out", str(out), "--resume", "--overwrite",
                                cwd=tmp_path))
    assert "--resume" in line and "--overwrite" in line


@pytest.mark.parametrize(("old", "new", "named"), [
    ("duration = 0.5", "duration = 0.4", "duration: 0.5 -> 0.4"),
    ("iterations = 5,", "iterations = 6,", "iterations: 5 -> 6"),
    ('reference = "helix"', 'reference = { name = "helix", radius = 5.0 }', "radius"),
    ('[[scenarios]]\nname = "hover"', '[[scenarios]]\nname = "hover"\nswitching = "sign"',
     "switching: 'sat' -> 'sign'"),
], ids=["duration", "option", "reference", "switching"])
def test_resume_refuses_runs_defined_otherwise_naming_the_difference(stored, tmp_path, old, new,
                                                                      named):
    path, out, _ = stored
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    before, study_copy = _times(out), (out / "study.toml").read_text()
    line = _one_line_error(_cli("run", str(path), "--out", str(out), "--resume", cwd=tmp_path))
    assert "was defined otherwise" in line and named in line, line
    assert _times(out) == before and (out / "study.toml").read_text() == study_copy


def test_resume_refuses_another_studys_directory(stored, tmp_path):
    _, out, _ = stored
    other = _write(tmp_path / "other.toml", STUDY.replace('name = "store"', 'name = "other"'))
    line = _one_line_error(_cli("run", str(other), "--out", str(out), "--resume", cwd=tmp_path))
    assert "holds the runs of study 'store', not of 'other'" in line


def test_resume_refuses_a_stored_run_the_study_no_longer_has(stored, tmp_path):
    path, out, _ = stored
    path.write_text(path.read_text().replace("seeds = [0, 1, 2]", "seeds = [0, 1]"))
    line = _one_line_error(_cli("run", str(path), "--out", str(out), "--resume", cwd=tmp_path))
    assert "mpc-smc.tuned.pso.h" in line and "is not in the study any more" in line


def test_resume_runs_only_what_the_study_added(stored, tmp_path):
    path, out, _ = stored
    path.write_text(path.read_text().replace("seeds = [0, 1, 2]", "seeds = [0, 1, 2, 3]"))
    before = _times(out)
    table = run_study(load_study(path), out, executor="inline", resume=True, progress=False)
    assert len(table) == N_RUNS + 2
    after = _times(out)
    assert {k: after[k] for k in before} == before
    assert sorted(set(after) - set(before)) == sorted(
        f"mpc-smc.tuned.pso.{s}.s3.{ext}" for s in ("helix", "hover") for ext in ("json", "npz"))


# --------------------------------------------------------------------- the lock
def test_a_live_runner_holds_its_directory(stored, tmp_path):
    path, out, _ = stored
    with study_lock(out):
        line = _one_line_error(_cli("run", str(path), "--out", str(out), "--resume",
                                    cwd=tmp_path))
        assert f"in use by another mpcbench run (pid {os.getpid()}" in line
        with pytest.raises(StudyError, match="in use by another mpcbench run"):
            run_study(load_study(path), out, executor="inline", resume=True, progress=False)
    assert not (out / LOCK_FILE).exists()


@pytest.mark.parametrize("content", ["dead", "garbage"])
def test_a_stale_or_damaged_lock_is_taken_over(stored, tmp_path, content):
    path, out, _ = stored
    if content == "dead":
        gone = subprocess.Popen([sys.executable, "-c", "pass"])
        gone.wait()
        import socket

        text = json.dumps({"pid": gone.pid, "host": socket.gethostname(), "since": "then"})
    else:
        text = '{"pid": 12'  # half written by a runner killed while taking it
    (out / LOCK_FILE).write_text(text)
    r = _cli("run", str(path), "--out", str(out), "--resume", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert not (out / LOCK_FILE).exists()


# ------------------------------------------------------------- damaged files
def _damage(out: Path) -> dict[str, str]:
    """Damage five records and one trace in five ways; returns run id -> how."""
    runs = sorted(p.stem for p in (out / "runs").glob("*.json"))
    pso = [r for r in runs if ".pso." in r]
    how = {pso[0]: "{}", pso[1]: "[1, 2]", pso[2]: "bytes", pso[3]: "truncated",
           pso[4]: "string metric", pso[5]: "truncated trace"}
    for run_id, kind in how.items():
        rec = out / "runs" / f"{run_id}.json"
        if kind == "bytes":
            rec.write_bytes(bytes(range(256)) * 4)
        elif kind == "truncated":
            rec.write_bytes(rec.read_bytes()[:200])
        elif kind == "string metric":
            row = json.loads(rec.read_text())
            row["rmse_x"] = "0.1"
            rec.write_text(json.dumps(row))
        elif kind == "truncated trace":
            npz = rec.with_suffix(".npz")
            npz.write_bytes(npz.read_bytes()[:500])
        else:
            rec.write_text(kind)
    return how


def test_damaged_files_are_named_left_out_and_rerun(stored, tmp_path):
    path, out, table = stored
    how = _damage(out)
    (out / "runs.csv").write_text("run_id,status\ngarbage")
    (out / "runs" / ".leftover.json.tmp").write_text("half")
    (out / ".runs.csv.tmp").write_text("half")
    rows, corrupt = load_store(out)
    assert len(rows) == N_RUNS - len(how) and len(corrupt) == len(how)
    for run_id in how:
        assert sum(line.startswith(run_id + ".") for line in corrupt) == 1, (run_id, corrupt)

    # the report stands on the valid records: runs.csv rebuilt from them, every damaged file
    # named, and each group counted against what the study defines
    r = _cli("report", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    csv = pd.read_csv(out / "runs.csv")
    assert sorted(csv["run_id"]) == sorted(rows)
    md = (out / "summary.md").read_text()
    for run_id in how:
        assert run_id in md
    # the six damaged runs are all pso runs, 3 per scenario: each group shows what it lacks
    assert md.count("| 0/3 (3 missing) |") == 2, md

    # resume reruns exactly the damaged runs, removes the leftovers, and the table is whole again
    before = _times(out)
    r = _cli("run", str(path), "--out", str(out), "--resume", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for run_id in how:
        assert f"{run_id}." in r.stderr  # named on the way in
    after = _times(out)
    rerun = {k.rsplit(".", 1)[0] for k in after if after[k] != before.get(k)}
    assert rerun == set(how)
    assert not list(out.glob(".*.tmp")) and not list((out / "runs").glob(".*.tmp"))
    assert load_store(out)[1] == []
    pd.testing.assert_frame_equal(_stable(pd.read_csv(out / "runs.csv")), _stable(table))


def _damage_inside(out: Path) -> dict[str, str]:
    """Damage that parses: 200 random bytes inside a compressed trace member (zlib's error), a
    NaN where a completed run has its RMSE (the store writes null, never NaN), and a completed
    run whose max_position_error is null."""
    import random

    runs = sorted(p.stem for p in (out / "runs").glob("*.json"))
    smc = [r for r in runs if r.startswith("smc.")]
    pso = [r for r in runs if ".pso." in r]
    npz = out / "runs" / f"{pso[0]}.npz"
    original = npz.read_bytes()
    for seed in range(1000):  # bytes that break the deflate stream itself (zlib.error)
        data = bytearray(original)
        at = len(data) // 3
        data[at:at + 200] = random.Random(seed).randbytes(200)
        npz.write_bytes(bytes(data))
        try:
            with zipfile.ZipFile(npz) as z:
                z.testzip()
        except zlib.error:
            break
    else:
        raise AssertionError("no seed broke the deflate stream")
    for run_id, key, value in ((smc[0], "rmse_x", "NaN"), (smc[1], "max_position_error", "null")):
        rec = out / "runs" / f"{run_id}.json"
        row = json.loads(rec.read_text())
        assert row["status"] == "completed"
        text = json.dumps({**row, key: "@"}).replace('"@"', value)
        rec.write_text(text)
    return {pso[0]: "trace", smc[0]: "NaN", smc[1]: "null"}


def test_damage_inside_a_trace_or_a_metric_is_named_and_rerun(stored, tmp_path):
    path, out, table = stored
    how = _damage_inside(out)
    _rows, corrupt = load_store(out)
    assert sorted(line.split(".json")[0].split(".npz")[0] for line in corrupt) == sorted(how)
    for cmd in (["report", str(out)], ["frontier", str(out)]):
        r = _cli(*cmd, cwd=tmp_path)
        assert r.returncode == 0 and "Traceback" not in r.stderr, (cmd, r.stderr)
    md = (out / "frontier.md").read_text()
    for run_id in how:  # the damaged runs are named, not silently dropped
        assert run_id in md, md
    before = _times(out)
    r = _cli("run", str(path), "--out", str(out), "--resume", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    after = _times(out)
    assert {k.rsplit(".", 1)[0] for k in after if after[k] != before.get(k)} == set(how)
    assert load_store(out)[1] == []
    pd.testing.assert_frame_equal(_stable(pd.read_csv(out / "runs.csv")), _stable(table))


def test_frontier_with_nothing_readable_is_one_line_and_non_zero(stored, tmp_path):
    _path, out, _table = stored
    for rec in (out / "runs").glob("*.json"):
        rec.write_text("{}")
    line = _one_line_error(_cli("frontier", str(out), cwd=tmp_path))
    assert "nothing to draw" in line and "unreadable" in line and str(out) in line


def test_frontier_draws_any_number_of_scenarios(tmp_path):
    from mpcbench.study.frontier import write_frontier

    scenarios = "".join(f"""
        [[scenarios]]
        name = "sc{i}"
        reference = {{ name = "hover", position = [0.0, 0.0, {0.1 * (i + 1):.1f}] }}
        """ for i in range(7))
    path = _write(tmp_path / "many.toml", f"""
        [study]
        name = "many"
        duration = 0.2

        [[controllers]]
        type = "mpc-smc"
        presets = ["tuned"]
        backends = ["daqp"]
        {scenarios}
        [[tables]]
        name = "t"
        metrics = ["rmse_x"]
        """)
    out = tmp_path / "out"
    run_study(load_study(path), out, executor="inline", progress=False)
    text = write_frontier(out, figures=True)
    assert text.count("| tuned | sc") == 7
    assert (out / "figures" / "frontier_tuned.png").stat().st_size > 0


# ------------------------------------------------------------ a signal mid-store
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_while_a_run_is_stored_stops_the_study_after_the_store(tmp_path, monkeypatch,
                                                                         sig):
    """The record, then runs.csv: a signal arriving between them (as in a CI run where SIGTERM
    came right after the first record appeared) is raised once runs.csv shows that run."""
    import signal

    from mpcbench.study import storage

    path = _write(tmp_path / "store.toml", STUDY)
    out = tmp_path / "out"
    real = storage.atomic_write
    sent = []

    def write(target: Path, data: bytes, sync: bool = True) -> None:
        real(target, data, sync)
        if target.suffix == ".json" and target.parent.name == "runs" and not sent:
            sent.append(target.stem)
            os.kill(os.getpid(), getattr(signal, sig))  # handled before this returns

    monkeypatch.setattr(storage, "atomic_write", write)
    with pytest.raises(KeyboardInterrupt, match=sig):
        run_study(load_study(path), out, executor="inline", progress=False)
    assert pd.read_csv(out / "runs.csv")["run_id"].tolist() == sent
    assert not (out / LOCK_FILE).exists()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers are put back


# ------------------------------------------------------------------ the index's pace
def test_the_index_follows_the_records_at_its_pace_and_at_the_end(tmp_path):
    from mpcbench.study.storage import RunsIndex

    (tmp_path / "runs").mkdir()
    rows: dict[str, dict] = {}
    index = RunsIndex(tmp_path, rows)
    for i in range(3):
        rows[f"r{i}"] = {"run_id": f"r{i}", "status": "completed", "rmse_x": 0.1 * i}
        index.update()  # within the first interval: not written
    assert not (tmp_path / "runs.csv").exists() and index.writes == 0
    index.update(force=True)
    assert pd.read_csv(tmp_path / "runs.csv")["run_id"].tolist() == ["r0", "r1", "r2"]
    rows["r3"] = {"run_id": "r3", "status": "completed", "rmse_x": 0.3}
    index.update()  # just written: the next write waits at least MIN_INTERVAL
    assert index.writes == 1 and len(pd.read_csv(tmp_path / "runs.csv")) == 3


def test_bench_store_reports_its_table_and_verdict():
    from mpcbench.bench.store import bench_store

    text = bench_store(sizes=(10, 30), runs=3)
    assert "| 10 |" in text and "| 30 |" in text
    assert text.splitlines()[-1].startswith(("PASS: ", "MISS: ")) and "at 30 records" in text


# ------------------------------------------------------------------ a disk that fills up
def test_a_full_disk_ends_the_study_in_one_line_and_resume_continues(stored, tmp_path,
                                                                    monkeypatch, capsys):
    """The third record's write fails with ENOSPC (a write wrapper: a tmpfs cannot be mounted
    here): `run` ends with one line naming the file, the two runs stored before it are kept,
    no temporary file and no trace without its record are left, and --resume, with space
    again, completes the study as if nothing had happened."""
    import builtins
    import errno

    from mpcbench.cli import main
    from mpcbench.study import storage

    path, _ref, table = stored
    out = tmp_path / "full"
    real_open, records = builtins.open, []

    def full_disk(file, mode="r", *args, **kwargs):
        name = str(file)
        if "w" in mode and ".json." in name and name.endswith(".tmp") and "runs" in name:
            records.append(name)
            if len(records) == 3:
                raise OSError(errno.ENOSPC, "No space left on device", name)
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(storage, "open", full_disk, raising=False)
    code = main(["run", str(path), "--executor", "inline", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert "No space left on device" in err[0] and "--resume" in err[0] and ".json" in err[0]
    assert not list(out.rglob("*.tmp"))
    records_left = {p.stem for p in (out / "runs").glob("*.json")}
    assert len(records_left) == 2
    assert {p.stem for p in (out / "runs").glob("*.npz")} <= records_left  # no orphan trace
    monkeypatch.undo()
    assert main(["run", str(path), "--executor", "inline", "--quiet", "--out", str(out),
                 "--resume"]) == 0
    pd.testing.assert_frame_equal(_stable(pd.read_csv(out / "runs.csv")), _stable(table))


@pytest.fixture
def small_tmpfs(tmp_path):
    """A mount point and a function mounting a tmpfs of a given size there (skipped where this
    process may not mount: the write-wrapper test above stands in for it)."""
    where = tmp_path / "tmpfs"
    where.mkdir()
    mounted = []

    def mount(size: str) -> Path:
        if mounted:
            subprocess.run(["umount", str(where)], check=True)
            mounted.pop()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()[:80]}); the write "
                        "wrapper test covers a full disk")
        mounted.append(where)
        return where

    if os.name != "posix" or shutil.which("mount") is None:
        pytest.skip("no mount command")
    yield mount
    if mounted:
        subprocess.run(["umount", "-l", str(where)])


def test_a_real_small_disk_refuses_up_front_and_one_that_fills_keeps_what_finished(
        stored, small_tmpfs, monkeypatch, capsys):
    """On a 200 kB tmpfs `run`, `simulate` and `bench-qp` refuse before any work (one line, the
    free space named). On a 12 MB tmpfs filled up (a file written until ENOSPC) right after the
    study's first record, the study ends in one line naming the file; the stored run is kept,
    no temporary or orphan file is left; with the filler gone --resume completes the study."""
    from mpcbench.cli import main
    from mpcbench.study import runner

    path, _ref, table = stored
    disk = small_tmpfs("200k")
    for args in (["run", str(path), "--quiet", "--out", str(disk / "o")],
                 ["simulate", "--duration", "0.1", "--out", str(disk / "s")],
                 ["bench-qp", "--steps", "5", "--backends", "daqp", "--out", str(disk / "q")]):
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "MB free on its file system" in err[0], err
    assert not any(disk.iterdir())

    disk = small_tmpfs("12m")
    out = disk / "o"
    real_store, calls = runner.store_result, []

    def store_then_fill(*args, **kwargs):
        real_store(*args, **kwargs)
        calls.append(1)
        if len(calls) == 1:  # the disk fills up behind the study's back
            with open(disk / "filler", "wb") as fh:
                try:
                    while True:
                        fh.write(b"\0" * 65536)
                except OSError:
                    pass

    monkeypatch.setattr(runner, "store_result", store_then_fill)
    code = main(["run", str(path), "--executor", "inline", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert "No space left on device" in err[0] and "--resume" in err[0]
    assert not list(out.rglob("*.tmp"))
    left = {p.stem for p in (out / "runs").glob("*.json")}
    assert len(left) >= 1 and {p.stem for p in (out / "runs").glob("*.npz")} <= left
    monkeypatch.undo()
    (disk / "filler").unlink()
    assert main(["run", str(path), "--executor", "inline", "--quiet", "--out", str(out),
                 "--resume"]) == 0
    pd.testing.assert_frame_equal(_stable(pd.read_csv(out / "runs.csv")), _stable(table))
