"""Where trials run: ``local`` (a pool on this machine) or ``dask`` (a cluster).

Both run each plain trial through :func:`~topobench.harness.referee.referee_trial`
— the referee in a thread of the executor's process, the contestant in a
sandboxed process forked from a per-slot zygote — and each trusted trial kind
through :func:`~topobench.harness.isolation.run_isolated`, so a trial's
processes, limits and result are the same wherever it runs; only the measured
times differ.  Results stream back as trials finish, and the caller appends
each to the store at once.

``local``: ``workers`` threads in this process, each refereeing one trial at a
time (default: one per core), sharing one :class:`ContestantPool`.

``dask``: ``client.map(..., pure=False)`` on a ``distributed`` cluster — the
scheduler at ``scheduler`` or, without one, a ``LocalCluster`` of ``workers``
single-threaded worker processes.  Each worker keeps its own pool and, before
its first trial, checks that every plugin the trial needs is installed there
with the client's content hash (else an
:class:`~topobench.errors.InfrastructureError` ``plugin-mismatch``, never a
result).

A trial whose run failed for a reason outside it
(:class:`~topobench.errors.InfrastructureError`: a contestant that could not
start, a lost worker, a plugin missing on a worker) is retried
:data:`RETRIES` times in a fresh run; if it still fails the error is yielded in
place of a result and the caller stores nothing for it.  A lost Dask scheduler
is not retried: every trial still out is reported unrun at once.  The Dask
executor releases each future as its result is taken, so a dying worker makes
the scheduler recompute only what was in flight.
"""

from __future__ import annotations

import logging
import os
import queue
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from ..competitions import Task
from ..errors import InfrastructureError, OptionError, one_line
from .isolation import Limits, run_isolated
from .referee import ContestantPool

EXECUTORS = ("local", "dask")
#: an infrastructure failure of a trial is retried this many times before it is reported
RETRIES = 2
#: a trial's result, or the infrastructure failure that remained after the retries
Outcome = dict[str, Any] | InfrastructureError


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


Record = tuple[str, str, int] | None


def run_one(task: Task, limits: Limits, record: Record, pool: ContestantPool, reg: Any = None) -> dict[str, Any]:
    """One task's result payload: a trial kind in the trusted forkserver, a plain
    trial refereed against a contestant from ``pool``.  An option the contestant
    refuses becomes the entry's ``error``; an infrastructure failure propagates."""
    if task.kind is not None:
        return run_isolated(task.spec, limits, record, task.kind)
    from ..errors import OptionError
    from ..protocols import TrialResult
    from .referee import referee_trial

    observer = None
    if record is not None:
        from ..recording import TrialRecorder

        observer = TrialRecorder(record[0], recording_id=record[1], top_k=record[2])
    try:
        return referee_trial(task.spec, limits, tuple(sorted(task.plugins)), pool, reg, observer).payload()
    except OptionError as exc:
        return {**TrialResult(status="error", reason=str(exc)).model_dump(mode="json"), "peak_rss": None}


_WORKER: dict[str, Any] = {}


def _worker_state(limits: Limits, plugins: dict[str, str]) -> tuple[ContestantPool, Any]:
    """This Dask worker's contestant pool and referee registry, made once; and the
    check that its plugins are the client's (same content hash), before any trial."""
    from ..errors import InfrastructureError
    from ..plugins import restrict_to_builtins
    from .catalog import discover, plugin_fingerprints, referee_registry

    theirs = plugin_fingerprints(plugins)
    for name, want in plugins.items():
        if theirs[name] != want:
            what = "is not installed" if theirs[name] == "missing" else "differs from the client's (content hash)"
            raise InfrastructureError("plugin-mismatch", f"plugin {name!r} {what} on this worker")
    key = f"{limits.sandbox}/{limits.memory_mb}"
    if key not in _WORKER:
        import atexit

        restrict_to_builtins()
        pool = ContestantPool(limits.sandbox, limits.memory_mb, concurrent=os.cpu_count() or 1)  # a cluster: busy
        atexit.register(pool.close)
        _WORKER[key] = (pool, referee_registry(discover(sandbox=limits.sandbox)))
    return _WORKER[key]


def dask_trial(task_json: str, limits: Limits, record: Record = None) -> dict[str, Any]:
    """The task a Dask worker runs (importable by name, as Dask requires).

    Dask starts its worker processes as daemons, and multiprocessing refuses
    to start children from a daemon.  The refusal only protects against
    orphans at exit; every trial process here is joined or killed before the
    task returns, so the flag is cleared for this worker process.
    """
    import multiprocessing

    proc = multiprocessing.current_process()
    if proc.daemon:
        proc._config["daemon"] = False  # type: ignore[attr-defined]
    task = Task.model_validate_json(task_json)
    if task.kind is not None:
        return run_isolated(task.spec, limits, record, task.kind)
    pool, reg = _worker_state(limits, task.plugins)
    return run_one(task, limits, record, pool, reg)


def run_local(tasks: Sequence[Task], limits: Limits, workers: int, records: dict[str, Record], reg: Any = None,
              contestants: ContestantPool | None = None) -> Iterator[tuple[Task, Outcome]]:
    """``contestants``: a pool the caller keeps (and closes); by default one for this run."""
    own = contestants is None
    boxes = contestants or ContestantPool(limits.sandbox, limits.memory_mb, concurrent=workers)
    finished: queue.SimpleQueue[tuple[Future[dict[str, Any]], Task]] = queue.SimpleQueue()
    try:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            live: set[Future[dict[str, Any]]] = set()

            def submit(t: Task) -> None:
                f = pool.submit(run_one, t, limits, records.get(t.key), boxes, reg)
                live.add(f)
                f.add_done_callback(lambda f: finished.put((f, t)))

            for t in tasks:
                submit(t)
            tries = dict.fromkeys((t.key for t in tasks), 1)
            try:
                while live:
                    done, task = finished.get()
                    live.discard(done)
                    try:
                        outcome: Outcome = done.result()
                    except InfrastructureError as exc:
                        if tries[task.key] <= RETRIES:
                            tries[task.key] += 1
                            submit(task)
                            continue
                        outcome = exc
                    yield task, outcome
            finally:
                for f in live:
                    f.cancel()
    finally:
        if own:
            boxes.close()


def run_dask(tasks: Sequence[Task], limits: Limits, workers: int, scheduler: str | None,
             records: dict[str, Record]) -> Iterator[tuple[Task, Outcome]]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise OptionError("the dask executor needs the dask extra: pip install 'topobench[dask]'") from None
    # Dask logs its own reconnect tracebacks when the scheduler goes; the loss is
    # reported once, as an infrastructure failure, instead.
    for name in [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]:
        logging.getLogger(name).setLevel(logging.CRITICAL)
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise InfrastructureError("scheduler-lost", f"cannot reach the Dask scheduler at {scheduler} "
                                      f"({type(exc).__name__})") from None
    else:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        yield from _dask_stream(client, tasks, limits, records)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _dask_stream(client: Any, tasks: Sequence[Task], limits: Limits, records: dict[str, Record]
                 ) -> Iterator[tuple[Task, Outcome]]:
    """Results as they arrive; each future is released as soon as its result is
    taken (the scheduler would otherwise keep every finished result, and recompute
    them all when a worker that held some dies)."""
    from distributed import as_completed as dask_completed

    def submit(t: Task) -> Any:
        return client.submit(dask_trial, t.model_dump_json(), limits, records.get(t.key), pure=False)

    pending = {}
    for t in tasks:
        f = submit(t)
        pending[f.key] = (f, t)
    tries = dict.fromkeys((t.key for t in tasks), 1)
    stream = dask_completed([f for f, _ in pending.values()])
    for f in stream:
        _, task = pending.pop(f.key)
        try:
            outcome: Outcome = f.result()
        except InfrastructureError as exc:
            outcome = exc
        except Exception as exc:  # noqa: BLE001 - what Dask raises when it, not the trial, failed
            outcome = _dask_failure(exc)
        finally:
            f.release()
        if isinstance(outcome, InfrastructureError) and outcome.kind == "scheduler-lost":
            # nothing more can run: every trial still out is unrun, not retried
            yield task, outcome
            for _, t in pending.values():
                yield t, outcome
            return
        if isinstance(outcome, InfrastructureError) and tries[task.key] <= RETRIES:
            tries[task.key] += 1
            again = submit(task)
            pending[again.key] = (again, task)
            stream.add(again)
            continue
        yield task, outcome


def _dask_failure(exc: BaseException) -> InfrastructureError:
    """Dask's own exceptions as infrastructure failures: a worker that died with the
    task (``KilledWorker``), a scheduler gone (cancelled futures, closed comms)."""
    name = type(exc).__name__
    if name == "ClosedClientError":
        return InfrastructureError("scheduler-lost", "lost the Dask scheduler (the client is closed)")
    if name == "KilledWorker":
        return InfrastructureError("worker-lost", f"a Dask worker died while running the trial ({one_line(exc)})")
    if name in ("CancelledError", "FutureCancelledError", "CommClosedError") or isinstance(exc, (OSError, TimeoutError)):
        return InfrastructureError("scheduler-lost", f"lost the Dask scheduler ({name})")
    return InfrastructureError("worker-lost", f"the Dask task failed outside the trial: {one_line(exc)}")


def check_executor(executor: str) -> None:
    """Fail on an unknown executor name before anything is planned or written."""
    if executor not in EXECUTORS:
        raise OptionError(f"unknown executor {executor!r}; use one of: {', '.join(EXECUTORS)}")


def run_tasks(executor: str, tasks: Sequence[Task], limits: Limits, workers: int | None = None,
              scheduler: str | None = None, records: dict[str, Record] | None = None, reg: Any = None,
              contestants: ContestantPool | None = None) -> Iterator[tuple[Task, Outcome]]:
    """Results as trials finish; ``records[key] = (path, id, top k)`` records that trial;
    ``reg`` resolves worlds locally (built-ins and the catalog's plugin suites).
    An infrastructure failure that remains after :data:`RETRIES` comes in place
    of a result: the caller must not store it."""
    workers = workers or default_workers()
    records = records or {}
    if executor == "local":
        return run_local(tasks, limits, workers, records, reg, contestants)
    check_executor(executor)
    return run_dask(tasks, limits, workers, scheduler, records)
