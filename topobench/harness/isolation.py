"""Running one trial in its own process, under a wall-time and a memory limit.

Each trial is a fresh process forked from a *forkserver* (multiprocessing's
``forkserver`` context) that has preloaded topobench, the plugins and the
compiled kernels (:mod:`.warm`): isolation costs a fork, not an interpreter
start.  The forkserver is single-threaded, so forking is safe even when the
caller is a thread of a progress-bar process or of a Dask worker.

Inside the trial process:

* the address space is capped at its size at start plus ``memory_mb``
  (``RLIMIT_AS``), so a memory-hungry plugin hits ``MemoryError`` -> status
  ``oom`` (a process the kernel kills with SIGKILL is also reported ``oom``);
* stdout and stderr go to a temporary file whose tail is attached to failed
  trials (``stderr_tail``);
* peak resident memory is measured there (``ru_maxrss``), not in the parent.

The parent waits at most ``time_limit_s`` for the result, then kills the
process: status ``timeout``.  Nothing a plugin does in the trial process can
take the caller down.

The working folder is never on a trial's import path: a folder holding a clone
named ``topobench/`` would otherwise shadow the installed package (``python
-c``, which starts the forkserver, puts the working folder first).  The
forkserver starts with ``PYTHONSAFEPATH=1``, so it, the trials forked from it
and any Python a trial starts import only what is installed.  A preload that
fails is not a trial's failure: the trial process reports it and the caller
raises :class:`~topobench.errors.InfrastructureError` (kind ``preload``), which
no results file stores.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import resource
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import InfrastructureError, one_line
from ..protocols import TrialResult, TrialSpec

STDERR_TAIL = 2000
PRELOAD = "topobench.harness.warm"
_CTX: Any = None
_CTX_LOCK = threading.Lock()


@dataclass(frozen=True)
class Limits:
    time_limit_s: float = 120.0
    memory_mb: int = 2048
    step_limit_s: float | None = None  #: per step (referee); None: the trial's limit
    sandbox: str = "auto"  #: how contestants are confined (:mod:`.sandbox`)


def _context() -> Any:
    """The forkserver context, its server running (started again if it died)."""
    global _CTX
    with _CTX_LOCK:
        if _CTX is None:
            _CTX = mp.get_context("forkserver")
            _CTX.set_forkserver_preload([PRELOAD])
        _ensure_forkserver()
    return _CTX


def start_soon() -> None:
    """Start the forkserver in the background: its preload (the kernels and the
    built-in suites, about a second) then overlaps with what the caller does
    meanwhile (``compete`` starts the contestants' sandboxes) instead of
    delaying the first trial.  Nothing to do on failure: the first
    :func:`_context` tries again and reports it."""
    threading.Thread(target=_quietly_started, name="forkserver-start", daemon=True).start()


def _quietly_started() -> None:
    try:
        _context()
    except Exception:  # noqa: BLE001 - the caller's own start reports it
        pass


def _ensure_forkserver() -> None:
    """Start the forkserver, unless it runs, with ``PYTHONSAFEPATH=1`` in its
    environment (only there: this process's environment is restored at once).
    Done here, not left to ``Process.start``, which would start it without."""
    from multiprocessing import forkserver

    saved = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    try:
        forkserver.ensure_running()
    finally:
        if saved is None:
            del os.environ["PYTHONSAFEPATH"]
        else:
            os.environ["PYTHONSAFEPATH"] = saved


def preload_failure() -> str | None:
    """Why this trial process did not inherit a working preload, or None.

    multiprocessing's forkserver ignores an ImportError of its preload module,
    and :mod:`.warm` keeps any other failure in ``warm.FAILURE``: both are
    found here, before the trial runs."""
    warm = sys.modules.get(PRELOAD)
    if warm is not None:
        return getattr(warm, "FAILURE", None)
    try:
        importlib.import_module(PRELOAD)
    except BaseException as exc:  # noqa: BLE001 - whatever stopped the preload is the reason
        return f"cannot import {PRELOAD}: {one_line(exc)}"
    return f"{PRELOAD} was not preloaded"


def _vm_size() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def resolve_kind(kind: str) -> Callable[[TrialSpec], TrialResult]:
    """The function a task's ``kind`` (``"module:function"``) names."""
    module, sep, name = kind.partition(":")
    fn = getattr(importlib.import_module(module), name, None) if sep else None
    if not callable(fn):
        raise TypeError(f"trial kind {kind!r} does not name a function as module:function")
    return fn


def _child(conn: Any, spec_json: str, memory_mb: int, err_path: str, record: tuple[str, str, int] | None,
           kind: str | None) -> None:
    fd = os.open(err_path, os.O_WRONLY | os.O_TRUNC)
    os.dup2(fd, 1)  # a plugin's prints go with its stderr: both are in the tail
    os.dup2(fd, 2)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    payload: dict[str, Any]
    failure = preload_failure()
    if failure is not None:
        conn.send({"infrastructure": "preload", "reason": failure})
        conn.close()
        return
    try:
        limit = _vm_size() + memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        spec = TrialSpec.model_validate_json(spec_json)
        if kind is not None:
            payload = resolve_kind(kind)(spec).model_dump(mode="json")
        else:
            from .trial import run_trial

            observer = None
            if record is not None:
                from ..recording import TrialRecorder

                observer = TrialRecorder(record[0], recording_id=record[1], top_k=record[2])
            try:
                outcome = run_trial(spec, observer=observer)
            finally:
                if observer is not None:
                    observer.close()
            if outcome.traceback:
                sys.stderr.write(outcome.traceback)
            payload = outcome.result.model_dump(mode="json")
    except MemoryError:
        payload = TrialResult(status="oom", reason="the trial ran out of memory (MemoryError)").model_dump()
    except BaseException as exc:  # noqa: BLE001 - report anything as the trial's error
        traceback.print_exc()
        payload = TrialResult(status="error", reason=f"trial failed: {one_line(exc)}").model_dump()
    payload["peak_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    sys.stderr.flush()
    conn.send(payload)
    conn.close()


def _tail(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - STDERR_TAIL))
            text = f.read().decode("utf-8", "replace").strip()
    except OSError:
        return None
    return text or None


def run_isolated(spec: TrialSpec, limits: Limits = Limits(), record: tuple[str, str, int] | None = None,
                 kind: str | None = None) -> dict[str, Any]:
    """The trial's result as a dict (TrialResult fields plus ``peak_rss``).
    ``record = (path, recording id, top k)`` writes a rerun recording of it (plain
    trials only); ``kind`` runs another trial function (see ``Task.kind``)."""
    ctx = _context()
    recv, send = ctx.Pipe(duplex=False)
    fd, err_path = tempfile.mkstemp(prefix="topobench-trial-", suffix=".stderr")
    os.close(fd)
    proc = ctx.Process(target=_child, args=(send, spec.model_dump_json(), limits.memory_mb, err_path, record, kind), daemon=True)
    try:
        proc.start()
        send.close()
        payload: dict[str, Any] | None = None
        if recv.poll(limits.time_limit_s):
            try:
                payload = recv.recv()
            except EOFError:
                payload = None
            proc.join(10)
        else:
            proc.kill()
            proc.join()
            payload = TrialResult(status="timeout", reason=f"no result within the {limits.time_limit_s:g} s "
                                  "wall-time limit; the trial process was killed").model_dump()
        if payload is None:
            proc.join()
            code = proc.exitcode
            if code is not None and code < 0 and -code == signal.SIGKILL:
                payload = TrialResult(status="oom", reason="the trial process was killed by SIGKILL "
                                      "(the kernel's out-of-memory killer)").model_dump()
            else:
                payload = TrialResult(status="error", reason=f"the trial process died (exit code {code}) "
                                      "before reporting").model_dump()
        if "infrastructure" in payload:
            raise InfrastructureError(payload["infrastructure"],
                                      f"the trial server could not preload topobench: {payload['reason']}")
        if payload["status"] not in ("ok", "exhausted"):
            payload["stderr_tail"] = _tail(err_path)
        payload.setdefault("peak_rss", None)
        return payload
    finally:
        recv.close()
        if proc.is_alive():
            proc.kill()
        try:
            os.unlink(err_path)
        except OSError:
            pass
