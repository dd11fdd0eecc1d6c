"""Where a study's runs execute: supervised worker processes (local), a Dask cluster, or the
calling process (inline).

**Local** (the default): a pool of worker processes started with ``spawn`` and supervised by
`pebble <https://pypi.org/project/Pebble/>`__, which, unlike ``concurrent.futures`` (whose pool
breaks as a whole when one worker dies), isolates every run: a run whose process dies (a
segfault, ``os.abort()``, ``os._exit()``) is recorded as ``crashed`` with the signal or exit
code and its worker replaced; a run over its hard time limit (``time_limit`` plus a grace, for
a step that never returns) has its process killed and is recorded as ``time_limit``; every
other run goes on; a run whose process passes the per-run memory limit (resident size, watched
in the worker: Linux raises no MemoryError) is ended and recorded as ``memory``. Workers ignore
SIGINT (a Ctrl-C belongs to the runner, which stops the pool
and keeps every finished run) and end themselves when the runner dies (a watchdog thread: pool
workers outlive a ``kill -9`` of their parent otherwise). Before the timed runs, one untimed
warm-up per (controller, preset, backend) fills the numba cache (see ``runner.warm_up``).

**Dask**: ``client.map`` on a ``distributed`` cluster, each run in a supervised child process
of its Dask worker (:mod:`mpcbench.study.isolated`; Dask's workers are daemonic and cannot
start multiprocessing children): the same statuses as the local executor, a crash, a hang past
the hard limit and the memory limit are the run's recorded result, not a dead worker, so Dask
never retries a run on other workers. Results are fetched as each run finishes. A worker that
dies on its own (an OOM killer, a lost machine) is ``crashed`` after Dask's
``allowed-failures``; a run lost to the cluster itself (a lost connection, a scheduler gone) is
not stored, so that ``--resume`` runs it again. The memory limit is the coordinator's (computed
from its machine's memory unless set).

**Inline**: the runs one after the other in the calling process, without isolation: for
backends registered in-process with ``register()`` (worker processes do not see them), tests
and debugging. A KeyboardInterrupt there stops the study.

A run that never reached storage (the runner itself killed, the cluster lost) has no record
and is run again by ``--resume``.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from mpcbench.errors import MpcbenchError
from mpcbench.study.schema import RunSpec

__all__ = ["EXECUTORS", "HARD_LIMIT_GRACE", "MEMORY_EXIT", "THREAD_VARIABLES", "WARM_UP_LIMIT",
           "dask_run", "default_memory_limit", "failed_result", "hard_limit", "killed_result",
           "memory_watchdog", "run_dask", "run_inline", "run_local", "watched", "worker_threads"]

EXECUTORS = ("local", "dask", "inline")
#: seconds (or this fraction of the limit, whichever is larger) a run may overrun its time_limit
#: before its process is killed: the simulator's own check ends a run between steps
HARD_LIMIT_GRACE = (5.0, 0.1)
#: seconds the untimed warm-up of one (controller, preset, backend) may take (compilation into
#: an empty numba cache included) before its process is killed and the runs go ahead regardless
WARM_UP_LIMIT = 900.0

#: the exit code of a worker ended by its memory watchdog, and the watchdog's period (s)
MEMORY_EXIT = 86
MEMORY_POLL = 0.2

Handle = Callable[[dict[str, Any]], None]


def hard_limit(spec: RunSpec) -> float | None:
    """The wall-clock time after which a run's process is killed (None: no limit)."""
    if spec.time_limit is None:
        return None
    return spec.time_limit + max(HARD_LIMIT_GRACE[0], HARD_LIMIT_GRACE[1] * spec.time_limit)


def failed_result(spec: RunSpec, status: str, reason: str) -> dict[str, Any]:
    """The stored result of a run that ended without a simulation log."""
    from mpcbench.study.runner import spec_hash

    return {"row": {**spec.key(), "status": status, "reason": reason, "spec_hash": spec_hash(spec)},
            "trace": {}}


def killed_result(spec: RunSpec) -> dict[str, Any]:
    """The stored result of a run whose process was killed at its hard limit (every
    executor)."""
    return failed_result(spec, "time_limit", f"killed at the hard limit of {hard_limit(spec):g} "
                                             f"s (a controller step did not return)")


def _exit_reason(code: int | None, who: str = "the run's process") -> str:
    if code is not None and code < 0:
        try:
            return f"{who} died on signal {signal.Signals(-code).name}"
        except ValueError:
            return f"{who} died on signal {-code}"
    return f"{who} exited with code {code}"


# ------------------------------------------------------------------------------- workers
#: the thread-count variables of the BLAS and OpenMP runtimes under numpy, scipy and the solvers
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def worker_threads(workers: int):
    """While active, processes spawned from here start their BLAS/OpenMP runtimes with
    ``cpu_count // workers`` threads (at least 1), unless the user set the variable. Without it
    each of 2 workers on 2 cores starts 2 OpenBLAS threads, and on a loaded machine a 600 x 600
    Cholesky factorisation (the convexity check of an N_c = N_p = 100 condensed QP) took 0.5 to
    1.9 s instead of 15 ms. Set in the parent's environment (spawned children read it when they
    import numpy; pebble restarts a worker after a crash, so it stays set while the pool
    lives)."""
    n = str(max(1, (os.cpu_count() or 1) // max(1, workers)))
    added = [v for v in THREAD_VARIABLES if v not in os.environ]
    for v in added:
        os.environ[v] = n
    try:
        yield
    finally:
        for v in added:
            os.environ.pop(v, None)


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:  # the runner died: this worker is an orphan
            os._exit(1)


def machine_memory() -> int | None:
    """The machine's physical memory in bytes (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def default_memory_limit(workers: int) -> int | None:
    """Half the machine's memory shared by ``workers`` runs (None where it is not known)."""
    total = machine_memory()
    return None if total is None else total // (2 * max(1, workers))


def resident_bytes() -> int | None:
    """This process's resident size (Linux: /proc/self/statm; None elsewhere)."""
    try:
        with open("/proc/self/statm", "rb") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


#: set while a worker runs a task (see :func:`watched`): the memory watchdog ends the process
#: only then, so that a limit below a bare worker's footprint costs each task, not the pool
_TASK = threading.Event()


#: this process's memory limit (bytes), once :func:`memory_watchdog` has started
_LIMIT: list[int] = []


def _over_limit() -> None:
    """End this process now if its resident size passes the limit (the watchdog's test)."""
    rss = resident_bytes()
    if _LIMIT and rss is not None and rss > _LIMIT[0]:
        os.write(2, f"mpcbench worker: resident {rss / 1e9:.2f} GB over the memory limit of "
                    f"{_LIMIT[0] / 1e9:.2f} GB: ended\n".encode())
        os._exit(MEMORY_EXIT)


def watched(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` as a task under the memory watchdog (pass this to the pool); a process
    already over the limit when the task starts is ended at once (a task shorter than the
    watchdog's period would otherwise finish unseen)."""
    _TASK.set()
    _over_limit()
    try:
        return fn(*args)
    finally:
        _TASK.clear()


def _watch_memory() -> None:
    """End this worker (exit code MEMORY_EXIT) once its resident size passes its limit (set by
    :func:`memory_watchdog`), checked every :data:`MEMORY_POLL` s while a task runs: Linux
    raises no MemoryError for an allocation that overcommits, it lets the OOM killer end some
    process later, so the limit is watched (RLIMIT_AS would count the address space that
    OpenBLAS, LLVM and thread stacks reserve but never touch, and refuse legitimate runs)."""
    if resident_bytes() is None:  # no /proc here: nothing to watch
        return
    while True:
        if _TASK.is_set():
            _over_limit()
        time.sleep(MEMORY_POLL)


def memory_watchdog(limit: int | None) -> None:
    """Start the thread of :func:`_watch_memory` in this process (nothing for None)."""
    if limit is not None:
        _LIMIT[:] = [limit]
        threading.Thread(target=_watch_memory, daemon=True,
                         name="watch-memory").start()


def _worker_init(parent: int, memory_limit: int | None = None) -> None:
    """Run in every local worker before its first run."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-runner").start()
    memory_watchdog(memory_limit)


def memory_reason(limit: int | None) -> str:
    """The recorded reason of a run ended by the memory watchdog."""
    gb = "?" if limit is None else f"{limit / 1e9:.3g}"
    return (f"its process passed the per-run memory limit of {gb} GB resident (sampled every "
            f"{MEMORY_POLL:g} s) and was ended")


def run_local(todo: Iterable[RunSpec], workers: int, handle: Handle,
              memory_limit: int | None = None) -> None:
    """Every run of ``todo`` in ``workers`` supervised processes (see the module docstring),
    each ended and recorded as ``memory`` if its resident size passes ``memory_limit`` bytes."""
    import multiprocessing as mp

    from pebble import ProcessExpired, ProcessPool

    from mpcbench.study.runner import execute_run, warm_key, warm_up

    todo = list(todo)
    threads = worker_threads(workers)
    threads.__enter__()
    pool = ProcessPool(max_workers=workers, context=mp.get_context("spawn"),
                       initializer=_worker_init, initargs=(os.getpid(), memory_limit))
    try:
        # first one untimed warm-up per (controller, preset, backend), outside the runs' hard
        # limits: on an empty numba cache it compiles for a minute or more, which must count
        # neither in a timed step nor against a run's limit; the runs' own warm-ups then load
        # from the cache. A warm-up that fails or hangs is left to the runs to record.
        first = {warm_key(s): s for s in reversed(todo)}
        cf.wait([pool.schedule(watched, args=(warm_up, spec), timeout=WARM_UP_LIMIT)
                 for spec in first.values()])
        futures: dict[cf.Future, RunSpec] = {
            pool.schedule(watched, args=(execute_run, spec), timeout=hard_limit(spec)): spec
            for spec in todo}
        for fut in cf.as_completed(futures):
            spec = futures[fut]
            try:
                result = fut.result()
            except cf.TimeoutError:
                result = killed_result(spec)
            except ProcessExpired as exc:
                result = (failed_result(spec, "memory", memory_reason(memory_limit))
                          if exc.exitcode == MEMORY_EXIT else
                          failed_result(spec, "crashed", _exit_reason(exc.exitcode)))
            except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be pickled
                result = failed_result(spec, "error", f"{type(exc).__name__}: {exc}")
            handle(result)
    except BaseException:
        pool.stop()  # a Ctrl-C (or a failure of the runner itself): kill the workers now
        raise
    finally:
        pool.close()
        pool.join()
        threads.__exit__(None, None, None)


def run_inline(todo: Iterable[RunSpec], handle: Handle) -> None:
    """Every run of ``todo`` in the calling process, one after the other."""
    from mpcbench.study.runner import execute_run

    for spec in todo:
        handle(execute_run(spec, inline=True))


#: each Dask worker thread's supervised child (see :func:`dask_run`), and all of this worker's
#: (closed when the study ends: a long-lived cluster keeps no idle children)
_CHILDREN = threading.local()
_ALL_CHILDREN: list = []


def close_children() -> int:
    """End this process's supervised children (run on every Dask worker at a study's end)."""
    n = 0
    while _ALL_CHILDREN:
        _ALL_CHILDREN.pop().close()
        n += 1
    return n


def dask_run(spec: RunSpec, memory_limit: int | None) -> dict[str, Any]:
    """One run as a Dask task: in this worker thread's supervised child process
    (:class:`mpcbench.study.isolated.Child`), first its untimed warm-up (once per child and
    :func:`runner.warm_key`, outside the run's hard limit), then the run under the hard limit.
    Never raises: a crash, a hang or the memory limit is the run's recorded result, so that
    Dask neither retries it on other workers nor loses its worker."""
    from mpcbench.study.isolated import Child, Lost
    from mpcbench.study.runner import execute_run, warm_up

    child = getattr(_CHILDREN, "child", None)
    if child is None or child.memory_limit != memory_limit:
        if child is not None:
            child.close()
        child = _CHILDREN.child = Child(memory_limit)
    if child not in _ALL_CHILDREN:  # new, or closed at the end of an earlier study
        _ALL_CHILDREN.append(child)
    try:
        child.call(warm_up, spec, timeout=WARM_UP_LIMIT)
    except Lost:
        pass  # a warm-up that fails or hangs is left to the run to record (a new child)
    try:
        return child.call(execute_run, spec, timeout=hard_limit(spec))
    except Lost as lost:
        if lost.status == "time_limit":
            return killed_result(spec)
        return failed_result(spec, lost.status, lost.reason)


#: how long the runner tries to reach a given Dask scheduler before it gives up
SCHEDULER_TIMEOUT = "10s"


def run_dask(todo: list[RunSpec], workers: int, scheduler: str | None, handle: Handle,
             memory_limit: int | None = None) -> None:
    """Every run of ``todo`` on a Dask ``distributed`` cluster (a local one without
    ``scheduler``), each in a supervised child process of its worker (:func:`dask_run`)."""
    try:
        from distributed import Client, KilledWorker, LocalCluster, as_completed
    except ImportError:
        raise MpcbenchError("--executor dask needs dask.distributed: "
                            "pip install 'mpcbench[dask]'") from None

    cluster = None
    threads = worker_threads(workers)
    threads.__enter__()  # a local cluster's workers (and their children) inherit it
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
            except (OSError, ValueError) as exc:  # unreachable, or not an address Dask parses
                raise MpcbenchError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        else:
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
    except BaseException:
        threads.__exit__(None, None, None)
        raise
    try:
        futures = client.map(dask_run, todo, memory_limit=memory_limit, pure=False, retries=0)
        specs = dict(zip(futures, todo, strict=True))
        lost, handled = 0, set()
        # results fetched as each run finishes and released at once: a worker that dies later
        # holds no finished run that Dask would compute again
        for fut, result in as_completed(futures, with_results=True, raise_errors=False):
            spec = specs.pop(fut)
            fut.release()
            if isinstance(result, BaseException):
                if isinstance(result, KilledWorker):  # the worker itself died (say, OOM-killed)
                    result = failed_result(spec, "crashed", f"the Dask workers running it died "
                                           f"({result})")
                else:  # the cluster, not the run, failed: no record, --resume runs it
                    lost += 1
                    print(f"mpcbench run: {spec.run_id} not stored (the Dask cluster failed: "
                          f"{type(result).__name__}: {result}); --resume runs it again",
                          file=sys.stderr)
                    continue
            if spec.run_id in handled:  # never stored twice
                continue
            handled.add(spec.run_id)
            handle(result)
        if lost:
            print(f"mpcbench run: {lost} runs not stored (cluster failures); --resume runs them",
                  file=sys.stderr)
        with contextlib.suppress(Exception):  # a worker gone meanwhile has no children left
            client.run(close_children)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        threads.__exit__(None, None, None)
