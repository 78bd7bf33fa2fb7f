"""Where trials run: ``local`` (a pool on this machine) or ``dask`` (a cluster).

Both run each plain trial through :func:`~topobench.harness.referee.referee_trial`
— the referee in a thread of the executor's process, the contestant in a
sandboxed process forked from a per-slot zygote — and each trusted trial kind
through :func:`~topobench.harness.isolation.run_isolated`, so a trial's
processes, limits and result are the same wherever it runs; only the measured
times differ.  Results stream back as trials finish, and the caller appends
each to the store at once.

Batches.  Forking a contestant child and setting it up costs about as much as
a short trial, so plain trials run in *batches* (:func:`batches`): trials
whose contestant is built alike (the same strategy, manager, options and
plugins: one entry of one track, or of several tracks that use it alike) run
one after another on one child (:class:`~topobench.harness.referee.Batch`),
each with its own limits, status and peak memory; a trial that ends any way
but ``ok`` or ``exhausted`` ends its child, and the rest of the batch goes on
in a fresh one.  A batch takes consecutive such trials in plan order, at most
``batch`` of them (:data:`BATCH`; ``compete --batch 1`` is one child per
trial), and batches start in the order of their first trial, so one run's
batches are the same every time (a resumed run batches what is left).  The
count bounds how long one child lives and how much memory drift a child may
carry (it retires past
:data:`~topobench.contestant.RETIRE_GROWTH_MB` anyway); time is balanced
among local workers instead, since a worker with nothing left to start takes
the second half of the unstarted trials of the fullest running batch.
Results still come back one trial at a time, in the order they finish, so
progress bars count trials and an interrupted run loses only what was in
flight.

``local``: ``workers`` referee processes (default: one per core), each
refereeing one trial at a time against contestants from its own
:class:`ContestantPool`, pinned with them to a CPU of its own
(:class:`RefereeProcess` says why), and fed one trial at a time by a thread
here.

``dask``: ``client.submit(..., pure=False)`` per batch on a ``distributed``
cluster — the scheduler at ``scheduler`` or, without one, a ``LocalCluster``
of ``workers`` single-threaded worker processes.  A batch is one Dask task
(at most :data:`DASK_BATCH` trials: its results arrive together, and a lost
worker loses the whole batch, which is then retried).  Each worker keeps its
own pool and, before its first trial, checks that every plugin the trial
needs is installed there with the client's content hash (else an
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

import json
import logging
import os
import queue
import threading
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from ..competitions import Task
from ..errors import InfrastructureError, OptionError, one_line
from .isolation import Limits, run_isolated
from .referee import Batch, ContestantPool

EXECUTORS = ("local", "dask")
#: an infrastructure failure of a trial is retried this many times before it is reported
RETRIES = 2
#: a trial's result, or the infrastructure failure that remained after the retries
Outcome = dict[str, Any] | InfrastructureError
#: plain trials one contestant child runs in a row, at most (``compete --batch``)
BATCH = 16
#: the same on Dask, where a batch is one task whose results arrive together
DASK_BATCH = 8


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


Record = tuple[str, str, int] | None


def batch_key(task: Task) -> tuple[Any, ...] | None:
    """What a trial's contestant child is built from, or None for a trusted trial kind
    (never batched: each runs in a fresh process of the trusted forkserver)."""
    if task.kind is not None:
        return None
    s = task.spec
    return (s.strategy, json.dumps(s.strategy_options, sort_keys=True), s.manager,
            json.dumps(s.manager_options, sort_keys=True), tuple(sorted(task.plugins.items())))


def batches(tasks: Sequence[Task], size: int) -> list[list[Task]]:
    """``tasks`` in batches of at most ``size`` trials with one :func:`batch_key`, each
    taking the next such trials in plan order, listed in the order of their first."""
    out: list[list[Task]] = []
    growing: dict[tuple[Any, ...], list[Task]] = {}
    for t in tasks:
        key = batch_key(t)
        b = growing.get(key) if key is not None else None
        if b is None or len(b) >= size:
            b = []
            out.append(b)
            if key is not None:
                growing[key] = b
        b.append(t)
    return out


def run_one(task: Task, limits: Limits, record: Record, pool: "ContestantPool | RefereeProcess | None",
            reg: Any = None, batch: Batch | None = None) -> dict[str, Any]:
    """One task's result payload: a trial kind in the trusted forkserver, a plain
    trial refereed against a contestant from ``pool`` (on ``batch``'s child when it
    may) — here, or in a :class:`RefereeProcess`.  An option the contestant
    refuses becomes the entry's ``error``; an infrastructure failure propagates."""
    if task.kind is not None:
        return run_isolated(task.spec, limits, record, task.kind)
    if isinstance(pool, RefereeProcess):
        return pool.run(task, record, batch)
    from ..errors import OptionError
    from ..protocols import TrialResult
    from .referee import referee_trial

    observer = None
    if record is not None:
        from ..recording import TrialRecorder

        observer = TrialRecorder(record[0], recording_id=record[1], top_k=record[2])
    assert pool is not None, "a plain trial needs a contestant pool"
    try:
        return referee_trial(task.spec, limits, tuple(sorted(task.plugins)), pool, reg, observer, batch).payload()
    except OptionError as exc:
        return {**TrialResult(status="error", reason=str(exc)).model_dump(mode="json"), "peak_rss": None}
    finally:
        if observer is not None:
            observer.close()  # a complete file (footer) whatever ended the trial


def run_batch(tasks: Iterable[Task], limits: Limits, records: dict[str, Record],
              pool: "ContestantPool | RefereeProcess | None", reg: Any = None) -> Iterator[tuple[Task, Outcome]]:
    """Each of ``tasks`` (taken one at a time, so the iterable may grow or shrink
    meanwhile) run as one batch: its result, or the infrastructure failure that
    stopped it — the batch goes on either way."""
    with Batch() as batch:
        for task in tasks:
            try:
                outcome: Outcome = run_one(task, limits, records.get(task.key), pool, reg, batch)
            except InfrastructureError as exc:
                outcome = exc
            yield task, outcome


class RefereeProcess:
    """A local worker's referee in a process of its own, forked from the trusted
    forkserver (:mod:`.isolation`: it never imports a plugin), with its own
    contestant pool, pinned with its contestants to one CPU (``cpu``).

    Why a process and not a thread of this one: two referee threads of one
    process take turns holding the GIL, and each hand-over wakes the other
    thread on its CPU — the very wake-up that pinning a trial's two sides to one
    CPU avoids (measured here: 57 us per step for one pinned trial alone, 136 us
    for each of two at once in threads).  Tasks go one at a time, so retries,
    batches and the tail's stealing stay with the caller.  Started when its first
    trial comes; a process that dies is an infrastructure failure of the trial it
    ran (``worker-lost``) and is started anew for the next.
    """

    def __init__(self, limits: Limits, reg: Any, cpu: int | None, concurrent: int) -> None:
        self._args = (limits, reg, cpu, concurrent)
        self._conn: Any = None
        self._proc: Any = None
        self.described: dict[str, Any] | None = None  #: its pool's sandbox provenance, once a trial ran

    def _start(self) -> None:
        from .isolation import _context

        ctx = _context()
        self._conn, theirs = ctx.Pipe()
        self._proc = ctx.Process(target=_referee_process, args=(theirs, *self._args), daemon=True)
        self._proc.start()
        theirs.close()

    def run(self, task: Task, record: Record, batch: Batch | None) -> dict[str, Any]:
        """The task's payload, refereed there (within ``batch`` as its children allow)."""
        if self._proc is None or not self._proc.is_alive():
            self.close()
            self._start()
        try:
            self._conn.send((task.model_dump_json(), record, batch.serial if batch is not None else None))
            kind, value, self.described = self._conn.recv()
        except (EOFError, OSError):
            self._proc.join(1)
            code = self._proc.exitcode
            self.close()
            raise InfrastructureError("worker-lost", f"the referee process died (exit code {code})") from None
        if kind == "infrastructure":
            raise value
        if kind == "raised":
            raise RuntimeError(f"the referee process failed: {value}")
        return value

    def close(self) -> None:
        conn, proc, self._conn, self._proc = self._conn, self._proc, None, None
        if conn is not None:
            try:
                conn.send(None)
            except OSError:
                pass
            conn.close()
        if proc is not None:
            proc.join(30)  # it ends its batch and its sandboxes first
            if proc.is_alive():
                proc.kill()
                proc.join()


def _referee_process(conn: Any, limits: Limits, reg: Any, cpu: int | None, concurrent: int) -> None:
    """A :class:`RefereeProcess`: answer each ``(task, record, batch serial)`` with
    ``(kind, payload or error, sandbox provenance)`` until ``None`` or the caller's end."""
    import signal
    import traceback

    from .isolation import preload_failure

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the caller's: it stops starting trials and ends us
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})  # this process's only thread; the sandbox watchers inherit it
    failure = preload_failure()
    pool = ContestantPool(limits.sandbox, limits.memory_mb, concurrent, cpus=[cpu] if cpu is not None else None)
    batch, serial = Batch(), None
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg is None:
                return
            task_json, record, for_batch = msg
            if for_batch != serial:
                batch.close()
                batch, serial = Batch(), for_batch
            reply: tuple[str, Any]
            try:
                if failure is not None:
                    raise InfrastructureError("preload", f"the trial server could not preload topobench: {failure}")
                reply = ("ok", run_one(Task.model_validate_json(task_json), limits, record, pool, reg, batch))
            except InfrastructureError as exc:
                reply = ("infrastructure", exc)
            except BaseException:  # noqa: BLE001 - a bug: the caller raises it
                reply = ("raised", traceback.format_exc(limit=-3))
            conn.send((*reply, pool.describe()))
    finally:
        batch.close()
        pool.close()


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


def _allow_children() -> None:
    """Dask starts its worker processes as daemons, and multiprocessing refuses
    to start children from a daemon.  The refusal only protects against
    orphans at exit; every trial process here is joined or killed before the
    task returns, so the flag is cleared for this worker process."""
    import multiprocessing

    proc = multiprocessing.current_process()
    if proc.daemon:
        proc._config["daemon"] = False  # type: ignore[attr-defined]


def dask_trial(task_json: str, limits: Limits, record: Record = None) -> dict[str, Any]:
    """One trial as a Dask task (importable by name, as Dask requires): its result,
    or the infrastructure failure raised."""
    outcome = dask_batch([task_json], limits, [record])[0]
    if isinstance(outcome, InfrastructureError):
        raise outcome
    return outcome


def dask_batch(tasks_json: list[str], limits: Limits, records: list[Record]) -> list[Outcome]:
    """A batch as one Dask task: each trial's outcome in order, an infrastructure
    failure in place of a result (:func:`run_batch`); a plugin that differs on
    this worker fails the whole batch (raised)."""
    _allow_children()
    tasks = [Task.model_validate_json(t) for t in tasks_json]
    plain = next((t for t in tasks if t.kind is None), None)
    pool, reg = _worker_state(limits, plain.plugins) if plain is not None else (None, None)
    by_key = {t.key: r for t, r in zip(tasks, records)}
    return [outcome for _, outcome in run_batch(tasks, limits, by_key, pool, reg)]


class _Pending:
    """A running batch's trials not yet started: taken from the front by the worker
    running it, a retry put back in front, the back half taken by an idle worker."""

    def __init__(self, tasks: Iterable[Task], stop: threading.Event) -> None:
        self._todo = deque(tasks)
        self._stop = stop
        self._lock = threading.Lock()
        #: the plugins its contestants load: a worker that has their zygote saves starting one
        self.plugins = _plugins(self._todo[0]) if self._todo else None

    def __len__(self) -> int:
        return len(self._todo)

    def __iter__(self) -> Iterator[Task]:
        while not self._stop.is_set():
            with self._lock:
                if not self._todo:
                    return
                task = self._todo.popleft()
            yield task

    def put_back(self, task: Task) -> None:
        with self._lock:
            self._todo.appendleft(task)

    def split(self) -> list[Task]:
        """The back half of what is not yet started (rounded up), taken out."""
        with self._lock:
            n = (len(self._todo) + 1) // 2
            return [self._todo.pop() for _ in range(n)][::-1]


def _plugins(task: Task) -> tuple[str, ...] | None:
    return None if task.kind is not None else tuple(sorted(task.plugins))


class _Work:
    """The batches of a local run for its worker threads.

    A worker takes the first batch left whose plugins it has a zygote for, else
    the first whose plugins no worker has, else the first (starting a zygote
    costs about a second, as much as dozens of short trials); once none is
    left, the back half of the fullest running batch, one of its own plugins if
    any runs.
    """

    def __init__(self, batches: list[list[Task]], stop: threading.Event) -> None:
        self._queue = [_Pending(b, stop) for b in batches]
        self._running: list[_Pending] = []
        self._stop = stop
        self._lock = threading.Lock()
        self._held: list[set[tuple[str, ...] | None]] = []  # each worker's plugin sets

    def worker(self) -> set[tuple[str, ...] | None]:
        """A new worker's record of the plugin sets it has zygotes for."""
        have: set[tuple[str, ...] | None] = set()
        with self._lock:
            self._held.append(have)
        return have

    def take(self, have: set[tuple[str, ...] | None]) -> _Pending | None:
        with self._lock:
            if self._stop.is_set():
                return None
            if self._queue:
                anyone = set().union(*self._held)
                i = next((i for i, b in enumerate(self._queue) if b.plugins in have),
                         next((i for i, b in enumerate(self._queue) if b.plugins not in anyone), 0))
                todo = self._queue.pop(i)
            else:
                left = [b for b in self._running if len(b)]
                fullest = max(left, key=lambda b: (b.plugins in have, len(b)), default=None)
                if fullest is None:
                    return None
                todo = _Pending(fullest.split(), self._stop)
            self._running.append(todo)
            have.add(todo.plugins)
            return todo

    def done(self, todo: _Pending) -> None:
        with self._lock:
            self._running.remove(todo)


def run_local(tasks: Sequence[Task], limits: Limits, workers: int, records: dict[str, Record], reg: Any = None,
              contestants: ContestantPool | None = None, batch: int = BATCH) -> Iterator[tuple[Task, Outcome]]:
    """``workers`` threads here, each feeding its own :class:`RefereeProcess` (pinned
    to the CPUs :func:`~.referee.pin_cpus` gives, in turn); ``contestants``, a pool
    the caller keeps, learns the sandboxes' provenance (:meth:`ContestantPool.describe`)."""
    from .referee import pin_cpus

    stop = threading.Event()
    work = _Work(batches(tasks, batch), stop)
    tries = dict.fromkeys((t.key for t in tasks), 1)
    cpus = pin_cpus()
    n = max(1, workers)
    referees = [RefereeProcess(limits, reg, cpus[i % len(cpus)] if cpus else None, n) for i in range(n)]
    #: a result, a worker's unexpected exception, or None when a worker has finished
    finished: queue.SimpleQueue[tuple[Task, Outcome] | BaseException | None] = queue.SimpleQueue()

    def worker(referee: RefereeProcess) -> None:
        have = work.worker()
        try:
            while (todo := work.take(have)) is not None:
                try:
                    for task, outcome in run_batch(todo, limits, records, referee, reg):
                        if isinstance(outcome, InfrastructureError) and tries[task.key] <= RETRIES:
                            tries[task.key] += 1
                            todo.put_back(task)  # run again next, on a fresh child
                        else:
                            finished.put((task, outcome))
                finally:
                    work.done(todo)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            finished.put(exc)
        finally:
            referee.close()
            if contestants is not None and referee.described is not None:
                contestants.remember(referee.described)
            finished.put(None)

    with ThreadPoolExecutor(max_workers=n) as pool:
        for referee in referees:
            pool.submit(worker, referee)
        try:
            running = n
            while running:
                item = finished.get()
                if item is None:
                    running -= 1
                elif isinstance(item, BaseException):
                    raise item
                else:
                    yield item
        finally:
            stop.set()  # workers start nothing more; the trials in flight finish


def run_dask(tasks: Sequence[Task], limits: Limits, workers: int, scheduler: str | None,
             records: dict[str, Record], batch: int = DASK_BATCH) -> Iterator[tuple[Task, Outcome]]:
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
        yield from _dask_stream(client, tasks, limits, records, batch)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _dask_stream(client: Any, tasks: Sequence[Task], limits: Limits, records: dict[str, Record], batch: int
                 ) -> Iterator[tuple[Task, Outcome]]:
    """Results as their batches arrive; each future is released as soon as its
    results are taken (the scheduler would otherwise keep every finished result,
    and recompute them all when a worker that held some dies)."""
    from distributed import as_completed as dask_completed

    def submit(b: list[Task]) -> Any:
        return client.submit(dask_batch, [t.model_dump_json() for t in b], limits,
                             [records.get(t.key) for t in b], pure=False)

    pending: dict[str, tuple[Any, list[Task]]] = {}
    for b in batches(tasks, batch):
        f = submit(b)
        pending[f.key] = (f, b)
    tries = dict.fromkeys((t.key for t in tasks), 1)
    stream = dask_completed([f for f, _ in pending.values()])
    for f in stream:
        _, done = pending.pop(f.key)
        try:
            outcomes: list[Outcome] = f.result()
        except InfrastructureError as exc:
            outcomes = [exc] * len(done)
        except Exception as exc:  # noqa: BLE001 - what Dask raises when it, not the trial, failed
            outcomes = [_dask_failure(exc)] * len(done)
        finally:
            f.release()
        again: list[Task] = []
        for k, (task, outcome) in enumerate(zip(done, outcomes)):
            if isinstance(outcome, InfrastructureError) and outcome.kind == "scheduler-lost":
                # nothing more can run: every trial still out is unrun, not retried
                for t in done[k:] + [t for _, b in pending.values() for t in b]:
                    yield t, outcome
                return
            if isinstance(outcome, InfrastructureError) and tries[task.key] <= RETRIES:
                tries[task.key] += 1
                again.append(task)
                continue
            yield task, outcome
        if again:
            f = submit(again)
            pending[f.key] = (f, again)
            stream.add(f)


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
              contestants: ContestantPool | None = None, batch: int | None = None) -> Iterator[tuple[Task, Outcome]]:
    """Results as trials finish; ``records[key] = (path, id, top k)`` records that trial;
    ``reg`` resolves worlds locally (built-ins and the catalog's plugin suites);
    ``batch`` bounds a batch (default :data:`BATCH`, on Dask :data:`DASK_BATCH`).
    An infrastructure failure that remains after :data:`RETRIES` comes in place
    of a result: the caller must not store it."""
    workers = workers or default_workers()
    records = records or {}
    if executor == "local":
        return run_local(tasks, limits, workers, records, reg, contestants, batch or BATCH)
    check_executor(executor)
    return run_dask(tasks, limits, workers, scheduler, records, batch or DASK_BATCH)
