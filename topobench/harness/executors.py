"""Where trials run: ``local`` (a pool on this machine) or ``dask`` (a cluster).

Both call :func:`~topobench.harness.isolation.run_isolated` for each trial, so
a trial's process, limits and result are the same wherever it runs; only the
measured times differ.  Results stream back as trials finish, and the caller
appends each to the store at once.

``local``: ``workers`` threads in this process, each waiting on one isolated
trial process at a time (default: one per core).

``dask``: ``client.map(..., pure=False)`` on a ``distributed`` cluster — the
scheduler at ``scheduler`` or, without one, a ``LocalCluster`` of ``workers``
single-threaded worker processes.  Each Dask task runs its trial in its own
isolated process, forked from a forkserver inside the Dask worker.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import Any

from ..competitions import Task
from ..errors import OptionError
from .isolation import Limits, run_isolated

EXECUTORS = ("local", "dask")


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


Record = tuple[str, str, int] | None


def dask_trial(spec_json: str, time_limit_s: float, memory_mb: int, record: Record = None,
               kind: str | None = None) -> dict[str, Any]:
    """The task a Dask worker runs (importable by name, as Dask requires).

    Dask starts its worker processes as daemons, and multiprocessing refuses
    to start children from a daemon.  The refusal only protects against
    orphans at exit; every trial process here is joined or killed before the
    task returns, so the flag is cleared for this worker process.
    """
    import multiprocessing

    from ..protocols import TrialSpec

    proc = multiprocessing.current_process()
    if proc.daemon:
        proc._config["daemon"] = False  # type: ignore[attr-defined]

    return run_isolated(TrialSpec.model_validate_json(spec_json), Limits(time_limit_s, memory_mb), record, kind)


def run_local(tasks: Sequence[Task], limits: Limits, workers: int, records: dict[str, Record]
              ) -> Iterator[tuple[Task, dict[str, Any]]]:
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        futs = {pool.submit(run_isolated, t.spec, limits, records.get(t.key), t.kind): t for t in tasks}
        try:
            for f in as_completed(futs):
                yield futs[f], f.result()
        finally:
            for f in futs:
                f.cancel()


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
        futs = client.map(dask_trial, [t.spec.model_dump_json() for t in tasks],
                          [limits.time_limit_s] * len(tasks), [limits.memory_mb] * len(tasks),
                          [records.get(t.key) for t in tasks], [t.kind for t in tasks], pure=False)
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
              scheduler: str | None = None, records: dict[str, Record] | None = None
              ) -> Iterator[tuple[Task, dict[str, Any]]]:
    """Results as trials finish; ``records[key] = (path, id, top k)`` records that trial."""
    workers = workers or default_workers()
    records = records or {}
    if executor == "local":
        return run_local(tasks, limits, workers, records)
    check_executor(executor)
    return run_dask(tasks, limits, workers, scheduler, records)
