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
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import Any

from ..competitions import Task
from ..errors import OptionError
from .isolation import Limits, run_isolated
from .referee import ContestantPool

EXECUTORS = ("local", "dask")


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
        pool = ContestantPool(limits.sandbox, limits.memory_mb)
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
              contestants: ContestantPool | None = None) -> Iterator[tuple[Task, dict[str, Any]]]:
    """``contestants``: a pool the caller keeps (and closes); by default one for this run."""
    own = contestants is None
    boxes = contestants or ContestantPool(limits.sandbox, limits.memory_mb)
    try:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            futs = {pool.submit(run_one, t, limits, records.get(t.key), boxes, reg): t for t in tasks}
            try:
                for f in as_completed(futs):
                    yield futs[f], f.result()
            finally:
                for f in futs:
                    f.cancel()
    finally:
        if own:
            boxes.close()


def run_dask(tasks: Sequence[Task], limits: Limits, workers: int, scheduler: str | None,
             records: dict[str, Record]) -> Iterator[tuple[Task, dict[str, Any]]]:
    try:
        from distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError:
        raise OptionError("the dask executor needs the dask extra: pip install 'topobench[dask]'") from None
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        futs = client.map(dask_trial, [t.model_dump_json() for t in tasks], [limits] * len(tasks),
                          [records.get(t.key) for t in tasks], pure=False)
        index = {f.key: t for f, t in zip(futs, tasks)}
        for f in dask_completed(futs):
            yield index[f.key], f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def check_executor(executor: str) -> None:
    """Fail on an unknown executor name before anything is planned or written."""
    if executor not in EXECUTORS:
        raise OptionError(f"unknown executor {executor!r}; use one of: {', '.join(EXECUTORS)}")


def run_tasks(executor: str, tasks: Sequence[Task], limits: Limits, workers: int | None = None,
              scheduler: str | None = None, records: dict[str, Record] | None = None, reg: Any = None,
              contestants: ContestantPool | None = None) -> Iterator[tuple[Task, dict[str, Any]]]:
    """Results as trials finish; ``records[key] = (path, id, top k)`` records that trial;
    ``reg`` resolves worlds locally (built-ins and the catalog's plugin suites)."""
    workers = workers or default_workers()
    records = records or {}
    if executor == "local":
        return run_local(tasks, limits, workers, records, reg, contestants)
    check_executor(executor)
    return run_dask(tasks, limits, workers, scheduler, records)
