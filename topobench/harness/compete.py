"""``topobench compete``: plan, skip what is done, run the rest, append, rank.

Resumable: every finished trial is appended to the results file at once
(:mod:`.store`); a rerun skips keys it already has, so a killed competition
loses at most the trials in flight and its resumed leaderboard equals an
uninterrupted one (the leaderboard is built from the records of the planned
trials only, sorted, with no timing in the ranking keys but median cover).
``force=True`` reruns every planned trial.

Progress: a live rich bar (done, failed, ETA) on a terminal; on a pipe, a
plain line every 5% so logs stay readable.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from .. import leaderboard
from ..competitions import Competition, Task
from ..errors import InfrastructureError, InfrastructureFailures
from ..plugins import Registry
from .executors import run_tasks
from .isolation import Limits
from .plan import plan
from .store import ResultsStore

FAILED = ("error", "timeout", "oom", "invalid")


@dataclass(frozen=True)
class RecordPlan:
    """``--record DIR --record-only failed|sample:K|all``.

    ``all`` and ``sample:K`` (the K trials with the smallest keys: a fixed,
    unbiased choice) are recorded as they run; ``failed`` re-runs each failed
    trial once more, isolated the same way and recording — trials are
    deterministic, so the recording shows the same failure — and the re-run's
    result is not stored.
    """

    folder: Path
    mode: str
    top_k: int = 3

    @staticmethod
    def parse(folder: Path, mode: str, top_k: int = 3) -> "RecordPlan":
        kind, _, k = mode.partition(":")
        if kind not in ("failed", "all", "sample") or (kind == "sample") != bool(k) or (k and not k.isdigit()):
            from ..errors import OptionError

            raise OptionError(f"--record-only {mode!r}: use failed, sample:K or all")
        return RecordPlan(folder, mode, top_k)

    def path(self, task: Task) -> tuple[str, str, int]:
        from ..recording import recording_id

        i = task.ident
        name = f"{i['track']}-{i['suite']}-{i['world']}-{i['repeat']}-{i['entry']}-{task.key[:10]}.rrd"
        return (str(self.folder / name), recording_id(task.key), self.top_k)

    def upfront(self, tasks: list[Task]) -> dict[str, tuple[str, str, int]]:
        if self.mode == "all":
            chosen = tasks
        elif self.mode.startswith("sample:"):
            chosen = sorted(tasks, key=lambda t: t.key)[: int(self.mode.split(":")[1])]
        else:
            chosen = []
        return {t.key: self.path(t) for t in chosen}


@dataclass
class CompeteOutcome:
    board: dict[str, Any]
    ran: int
    skipped: int
    failed: int
    files: tuple[Path, Path] | None


def meta_path(results: Path) -> Path:
    return results.with_name(results.name + ".meta.json")


def record_of(task: Task, result: dict[str, Any]) -> dict[str, Any]:
    return {"key": task.key, **task.ident, "result": result}


def compete(comp: Competition, reg: Registry, results: Path, out_dir: Path | None, console: Console,
            executor: str = "local", workers: int | None = None, scheduler: str | None = None,
            force: bool = False, tracks: list[str] | None = None, entries: list[str] | None = None,
            record: RecordPlan | None = None) -> CompeteOutcome:
    tasks = plan(comp, reg, tracks, entries)
    with ResultsStore(results, lock=True) as store:
        return _compete(comp, tasks, store, results, out_dir, console, executor, workers, scheduler, force, record)


def _compete(comp: Competition, tasks: list[Task], store: ResultsStore, results: Path, out_dir: Path | None,
             console: Console, executor: str, workers: int | None, scheduler: str | None, force: bool,
             record: RecordPlan | None) -> CompeteOutcome:
    if store.dropped_torn_line:
        console.print(f"note: dropped a torn last line of {results} (an interrupted write)")
    todo = [t for t in tasks if force or t.key not in store]
    skipped = len(tasks) - len(todo)
    limits = Limits(comp.time_limit_s, comp.memory_mb)
    console.print(f"competition {comp.name} v{comp.version}: {len(tasks)} trials, {skipped} already in {results}, "
                  f"running {len(todo)} on {executor} (limits {comp.time_limit_s:g} s, {comp.memory_mb} MB per trial)")
    failed = 0
    recordings = record.upfront(todo) if record else {}
    if todo:
        failed = run_with_progress(todo, store, limits, console, executor, workers, scheduler, recordings)
    if record is not None and record.mode == "failed":
        bad = [t for t in todo if store.get(t.key)["result"]["status"] in FAILED]  # type: ignore[index]
        if bad:
            console.print(f"recording {len(bad)} failed trial(s) into {record.folder}")
            for _ in run_tasks(executor, bad, limits, workers, scheduler, {t.key: record.path(t) for t in bad}):
                pass
    env = leaderboard.environment()
    mp = meta_path(results)
    mp.parent.mkdir(parents=True, exist_ok=True)
    mp.write_text(json.dumps(env, indent=1) + "\n")
    records = [store.get(t.key) for t in tasks]
    board = leaderboard.build([r for r in records if r is not None], env)
    files = leaderboard.write(board, out_dir) if out_dir is not None else None
    return CompeteOutcome(board, len(todo), skipped, failed, files)


def run_with_progress(todo: list[Task], store: ResultsStore, limits: Limits, console: Console, executor: str,
                      workers: int | None, scheduler: str | None, recordings: dict[str, Any]) -> int:
    """Run ``todo``, appending each result to ``store`` as it arrives, with progress
    on ``console``; returns how many failed (also used by ``reproduce``).

    A trial that still fails for a reason outside it after the executor's retries
    (:class:`~topobench.errors.InfrastructureError`) is not stored; once every
    other result is in, they are raised together as
    :class:`~topobench.errors.InfrastructureFailures`."""
    failed = 0
    unrun: list[InfrastructureError] = []
    t0 = time.monotonic()

    def take(task: Task, outcome: dict[str, Any] | InfrastructureError) -> None:
        nonlocal failed
        if isinstance(outcome, InfrastructureError):
            unrun.append(outcome)
            return
        store.append(record_of(task, outcome))
        failed += outcome["status"] in FAILED

    stream = run_tasks(executor, todo, limits, workers, scheduler, recordings)
    if console.is_terminal:
        cols = (TextColumn("[bold]trials"), BarColumn(), MofNCompleteColumn(), TextColumn("failed {task.fields[failed]}"),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
        with Progress(*cols, console=console, transient=False) as bar:
            job = bar.add_task("trials", total=len(todo), failed=0)
            for task, outcome in stream:
                take(task, outcome)
                bar.update(job, advance=1, failed=failed)
    else:
        every = max(1, len(todo) // 20)
        for k, (task, outcome) in enumerate(stream, 1):
            take(task, outcome)
            if k % every == 0 or k == len(todo):
                el = time.monotonic() - t0
                eta = el / k * (len(todo) - k)
                console.print(f"trials {k}/{len(todo)} done, {failed} failed, {el:.0f} s elapsed, ETA {eta:.0f} s")
    if unrun:
        raise InfrastructureFailures(unrun)
    return failed
