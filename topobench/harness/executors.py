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

import logging
import os
import queue
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from ..competitions import Task
from ..errors import InfrastructureError, OptionError, one_line
from .isolation import Limits, run_isolated

EXECUTORS = ("local", "dask")
#: an infrastructure failure of a trial (see :class:`~topobench.errors.InfrastructureError`)
#: is retried this many times, in a fresh process, before it is reported
RETRIES = 2
#: a trial's result, or the infrastructure failure that remained after the retries
Outcome = dict[str, Any] | InfrastructureError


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
              ) -> Iterator[tuple[Task, Outcome]]:
    finished: queue.SimpleQueue[tuple[Future[dict[str, Any]], Task]] = queue.SimpleQueue()
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        live: set[Future[dict[str, Any]]] = set()

        def submit(t: Task) -> None:
            f = pool.submit(run_isolated, t.spec, limits, records.get(t.key), t.kind)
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
        return client.submit(dask_trial, t.spec.model_dump_json(), limits.time_limit_s, limits.memory_mb,
                             records.get(t.key), t.kind, pure=False)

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


def run_tasks(executor: str, tasks: Sequence[Task], limits: Limits, workers: int | None = None,
              scheduler: str | None = None, records: dict[str, Record] | None = None
              ) -> Iterator[tuple[Task, Outcome]]:
    """Results as trials finish; ``records[key] = (path, id, top k)`` records that trial.

    A trial whose run failed for a reason outside it (:class:`InfrastructureError`)
    is retried :data:`RETRIES` times; if it still fails, the error is yielded in
    place of a result, and the caller must not store it."""
    workers = workers or default_workers()
    records = records or {}
    if executor == "local":
        return run_local(tasks, limits, workers, records)
    if executor == "dask":
        return run_dask(tasks, limits, workers, scheduler, records)
    raise OptionError(f"unknown executor {executor!r}; use one of: {', '.join(EXECUTORS)}")
