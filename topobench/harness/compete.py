"""``topobench compete``: plan, skip what is done, run the rest, append, rank.

Resumable: every finished trial is appended to the results file at once
(:mod:`.store`); a rerun skips keys it already has, so a killed competition
loses at most the trials in flight and its resumed leaderboard equals an
uninterrupted one (the leaderboard is built from the records of the planned
trials only, sorted, with no timing in the ranking keys but median cover).
``force=True`` reruns every planned trial.

Trials run in batches of one entry per contestant child (``batch``, see
:mod:`.executors`); each still has its own limits, status and record.

Progress: a live rich bar (done, failed, ETA) on a terminal; on a pipe, a
plain line every 5% so logs stay readable.  Either counts trials.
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
from ..competitions.validate import check_competition
from ..errors import InfrastructureError, InfrastructureFailures, OptionError
from ..paths import check_output_dir, check_output_file, same_file
from .catalog import Catalog, CatalogEntries, referee_registry
from .executors import FAIL_FAST, check_executor, default_workers, run_tasks
from .referee import ContestantPool
from .isolation import Limits
from .plan import plan
from .store import CompetitionRecord, ResultsStore, meta_path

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
        from ..recording import recording_id, recording_name

        return (str(self.folder / recording_name(task.ident, task.key)), recording_id(task.key), self.top_k)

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
    #: the planned trials' records, in plan order (those already in the results file too)
    records: list[dict[str, Any]]


#: where ``compete`` notes, in the folder it runs in, which leaderboard it wrote last;
#: ``topobench leaderboard`` with no argument renders that one
LAST_COMPETE = Path("results") / "last-compete.json"


def remember_last(board: Path, results: Path) -> None:
    """Note ``board`` (absolute, so it is found whatever ``--out`` said) as the last leaderboard written here."""
    LAST_COMPETE.parent.mkdir(parents=True, exist_ok=True)
    LAST_COMPETE.write_text(json.dumps({"board": str(board.resolve()), "results": str(results.resolve())}) + "\n")


def last_board() -> Path:
    """The leaderboard file the last ``compete`` in this folder wrote."""
    from ..errors import OptionError

    if not LAST_COMPETE.is_file():
        raise OptionError(f"no competition has run in this folder yet ({LAST_COMPETE} is missing); "
                          "run `topobench compete` here, or name a results file")
    board = Path(json.loads(LAST_COMPETE.read_text())["board"])
    if not board.is_file():
        raise OptionError(f"the last competition's leaderboard {board} is gone; name a results file")
    return board


def last_results() -> Path:
    """The results file the last ``compete`` in this folder wrote (``leaderboard --html``
    needs the records themselves, not only the board: they hold each failed trial)."""
    from ..errors import OptionError

    last_board()  # the same errors when no competition ran here
    results = Path(json.loads(LAST_COMPETE.read_text())["results"])
    if not results.is_file():
        raise OptionError(f"the last competition's results file {results} is gone; name a results file")
    return results


def record_of(task: Task, result: dict[str, Any]) -> dict[str, Any]:
    return {"key": task.key, **task.ident, "result": result}


def compete(comp: Competition, cat: Catalog, results: Path, out_dir: Path | None, console: Console,
            executor: str = "local", workers: int | None = None, scheduler: str | None = None,
            force: bool = False, tracks: list[str] | None = None, entries: list[str] | None = None,
            record: RecordPlan | None = None, all_installed: bool = False, sandbox: str = "auto",
            batch: int | None = None, only: bool = False) -> CompeteOutcome:
    check_executor(executor)
    check_competition(comp, CatalogEntries(cat), tracks, entries, all_installed, only)
    check_outputs(comp, results, out_dir, record)
    tasks = plan(comp, cat, tracks, entries, all_installed, only)
    with ResultsStore(results, model=CompetitionRecord, lock=True) as store:
        return _compete(comp, cat, tasks, store, results, out_dir, console, executor, workers, scheduler, force,
                        record, sandbox, batch)


def _compete(comp: Competition, cat: Catalog, tasks: list[Task], store: ResultsStore, results: Path,
             out_dir: Path | None, console: Console, executor: str, workers: int | None, scheduler: str | None,
             force: bool, record: RecordPlan | None, sandbox: str, batch: int | None = None) -> CompeteOutcome:
    reg = referee_registry(cat)
    refuse_foreign(store, comp)
    torn = store.drop_torn_line()
    if torn is not None:
        console.print(f"note: dropped the torn last line {torn} of {results} (an interrupted write)")
    todo = [t for t in tasks if force or t.key not in store]
    if todo and executor == "local":
        # the referees come from the trusted forkserver: its preload (the kernels, the
        # suites) overlaps with the contestants' start.  Not before: a competition that
        # fails its checks, or has nothing left to run, never pays for it.
        from .isolation import start_soon

        start_soon()
    skipped = len(tasks) - len(todo)
    limits = Limits(comp.time_limit_s, comp.memory_mb, step_limit_s=comp.step_time_limit_s, sandbox=sandbox)
    console.print(f"competition {comp.name} v{comp.version}: {len(tasks)} trials, {skipped} already in {results}, "
                  f"running {len(todo)} on {executor} (limits {comp.time_limit_s:g} s, {comp.memory_mb} MB per trial)")
    failed = 0
    recordings = record.upfront(todo) if record else {}
    with ContestantPool(limits.sandbox, limits.memory_mb, concurrent=workers or default_workers()) as boxes:
        if todo:
            failed = run_with_progress(todo, store, limits, console, executor, workers, scheduler, recordings, reg,
                                       boxes, batch)
        if record is not None and record.mode == "failed":
            bad = [t for t in todo if store.get(t.key)["result"]["status"] in FAILED]  # type: ignore[index]
            if bad:
                console.print(f"recording {len(bad)} failed trial(s) into {record.folder}")
                for _ in run_tasks(executor, bad, limits, workers, scheduler, {t.key: record.path(t) for t in bad},
                                   reg, boxes, batch):
                    pass
        sandbox_used = boxes.describe()
    env = leaderboard.environment()
    env["sandbox"] = sandbox_used  # provenance: how the contestants were confined
    descriptions = {e.name: e.description for e in cat.all() if e.kind != "suite"}
    mp = meta_path(results)
    try:
        mp.parent.mkdir(parents=True, exist_ok=True)
        # the descriptions go with the results so `topobench leaderboard` re-renders the same board
        mp.write_text(json.dumps({**env, "descriptions": descriptions}, indent=1) + "\n")
    except OSError as exc:  # the results are stored; only the provenance file failed
        raise OptionError(f"cannot write {mp}: {exc.strerror or exc}; the results are in {results}") from None
    records = [r for r in (store.get(t.key) for t in tasks) if r is not None]
    board = leaderboard.build(records, env, descriptions, comp.rank_by)
    files = leaderboard.write(board, out_dir) if out_dir is not None else None
    return CompeteOutcome(board, len(todo), skipped, failed, files, records)


def check_outputs(comp: Competition, results: Path, out_dir: Path | None, record: RecordPlan | None) -> None:
    """Every file and folder ``compete`` writes can be written, and none is another:
    checked before anything runs (``--results DIR`` is an error, not a traceback)."""
    check_output_file(results, "--results")
    check_output_file(meta_path(results), "--results (its .meta.json)")
    if out_dir is not None:
        check_output_dir(out_dir, "--out")
        for board in leaderboard.board_paths(comp.name, out_dir):
            check_output_file(board, "--out")
            if same_file(board, results) or same_file(board, meta_path(results)):
                raise OptionError(f"--out {out_dir}: the leaderboard file {board} would overwrite the results file")
    if record is not None:
        check_output_dir(record.folder, "--record")


def refuse_foreign(store: ResultsStore, comp: Competition) -> None:
    """A results file belongs to one competition (any of its versions): appending
    another's records would mix two boards in one file."""
    other = sorted({r["competition"] for r in store.values()} - {comp.name})
    if other:
        raise OptionError(f"results file {store.path} holds records of competition {other[0]!r}, not {comp.name!r}; "
                          "give another --results")


def run_with_progress(todo: list[Task], store: ResultsStore, limits: Limits, console: Console, executor: str,
                      workers: int | None, scheduler: str | None, recordings: dict[str, Any], reg: Any = None,
                      contestants: ContestantPool | None = None, batch: int | None = None) -> int:
    """Run ``todo``, appending each result to ``store`` as it arrives, with progress
    on ``console``; returns how many failed (also used by ``reproduce``).

    A trial that still fails for a reason outside it after the executor's retries
    (:class:`~topobench.errors.InfrastructureError`) is not stored; once every
    other result is in, they are raised together as
    :class:`~topobench.errors.InfrastructureFailures`, which also says how many
    trials the executor never started because such failures persisted
    (:data:`~topobench.harness.executors.FAIL_FAST` in a row: the only way a stream
    ends before every task has come back)."""
    failed = 0
    unrun: list[InfrastructureError] = []
    seen = 0
    t0 = time.monotonic()

    def take(task: Task, outcome: dict[str, Any] | InfrastructureError) -> None:
        nonlocal failed, seen
        seen += 1
        if isinstance(outcome, InfrastructureError):
            unrun.append(outcome)
            return
        store.append(record_of(task, outcome))
        failed += outcome["status"] in FAILED

    stream = run_tasks(executor, todo, limits, workers, scheduler, recordings, reg, contestants, batch)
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
        for task, outcome in stream:
            take(task, outcome)
            if seen % every == 0 or seen == len(todo):
                el = time.monotonic() - t0
                eta = el / seen * (len(todo) - seen)
                console.print(f"trials {seen}/{len(todo)} done, {failed} failed, {el:.0f} s elapsed, ETA {eta:.0f} s")
    if unrun:
        raise InfrastructureFailures(unrun, not_started=len(todo) - seen, streak=FAIL_FAST)
    return failed
