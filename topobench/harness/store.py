"""The results store: one JSON line per finished trial, appended atomically.

Each line is written with a single ``write`` on an ``O_APPEND`` descriptor and
fsynced, so a SIGKILL at any moment leaves at most one *torn* last line: the
start of a record after the last newline.  When a key appears
twice (``--force``) the later record wins.

Reading never changes the file.  Every line is read with the bounded JSON
reader and validated strictly (:class:`StoredRecord`: ``"solved": "false"``
is refused, not counted as solved); a bad line that is not the last one is an
error naming the line and ``topobench results repair``.  A last line without
its final newline is a record like any other when it parses (it is kept, and
the newline is written before the next record), and *torn* when it is the
start of a record cut short — it begins with ``{`` and is not complete JSON.
(Anything else there, e.g. a whole JSON document that is not a record, is a
corrupt line like any other: a file that is not a results file is never
"repaired" away.)  A reader ignores a torn line (:attr:`ResultsStore.torn_line`
says where); a writer (``compete``, ``reproduce``) calls
:meth:`ResultsStore.drop_torn_line`, which cuts exactly those bytes before the
first append, and says so.
:func:`repair` is the explicit, stand-alone version (``topobench results repair``).

A writer takes an exclusive ``fcntl`` lock on the file (``lock=True``) before it
reads it and holds it until :meth:`ResultsStore.close`: two ``compete`` runs on
one results file would otherwise both run every trial and store every key
twice, and one could cut the other's half-written last line.  The second gets
a one-line error instead.  The lock is advisory and taken on the results file
itself, so it leaves nothing behind and dies with its process.

A full disk (``ENOSPC``/``EDQUOT``) is an infrastructure failure, not a trial's
result: :class:`~topobench.errors.InfrastructureError` ``disk-full``, with every
record written before it kept.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, StringConstraints, ValidationError

from ..errors import InfrastructureError, TopobenchError
from ..jsonio import NOT_JSON, first_error, parse_json
from ..names import Label, Name
from ..paths import write_whole
from ..protocols import TrialResult


class StoredResult(TrialResult):
    """A stored trial result: :class:`TrialResult` plus what the executor adds;
    fields added later by newer versions are kept as they are."""

    model_config = ConfigDict(extra="allow")
    peak_rss: int | None = None


class StoredRecord(BaseModel):
    """One line of a results file: its key and its result (any trial kind)."""

    model_config = ConfigDict(extra="allow")
    key: Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]
    result: StoredResult


class CompetitionRecord(StoredRecord):
    """A line written by ``compete``: the fields a leaderboard groups by, too."""

    competition: Name
    competition_version: Name
    track: Name
    suite: Name
    suite_version: str
    suite_hash: str
    entry: Label
    plugin: str
    plugin_version: str


def meta_path(results: Path) -> Path:
    """The file beside a results file that holds its run's environment and the entries' descriptions."""
    return results.with_name(results.name + ".meta.json")


def repair_hint(path: Path, corrupt: bool = False) -> str:
    return f"`topobench results repair {path}{' --drop-corrupt' if corrupt else ''}`"


@dataclass(frozen=True)
class Line:
    number: int  #: 1-based
    start: int  #: byte offset
    end: int  #: byte offset after its newline (or the end of the file)
    record: dict[str, Any] | None  #: None when the line is not a valid record
    problem: str | None
    cut: bool = False  #: starts like a record (``{``) but is not complete JSON

    def torn(self, data: bytes) -> bool:
        """Whether this is a torn last line of ``data`` (see the module docstring)."""
        return self.cut and self.end == len(data) and not data.endswith(b"\n")


def scan(data: bytes, model: type[StoredRecord] = StoredRecord) -> list[Line]:
    """Every non-blank line of a results file's bytes, validated against ``model``."""
    out = []
    pos = 0
    number = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        number += 1
        raw = data[pos:end]
        if raw.strip():
            record, problem, cut = None, None, False
            try:
                text = raw.decode("utf-8")
                obj = parse_json(text, "the line")
                # validated, with every field present (the defaults filled in)
                record = model.model_validate(obj, strict=True).model_dump(mode="json")
            except UnicodeDecodeError:
                problem = "not UTF-8 text"
            except TopobenchError as exc:
                problem = str(exc).removeprefix("the line: ")
                cut = problem.startswith(NOT_JSON) and raw.lstrip().startswith(b"{")
            except ValidationError as exc:
                problem = first_error(exc)
            out.append(Line(number, pos, end, record, problem, cut))
        pos = end
    return out


_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


class ResultsStore:
    def __init__(self, path: str | Path, model: type[StoredRecord] = StoredRecord, lock: bool = False) -> None:
        self.path = Path(path)
        self.records: dict[str, dict[str, Any]] = {}
        self.torn_line: int | None = None  #: the torn last line's number, while it is in the file
        self._torn_at: int | None = None
        self._needs_newline = False
        self._fd: int | None = None
        if lock:
            self._lock()
        try:
            if self.path.exists():
                self._load(model)
        except BaseException:
            self.close()
            raise

    def _lock(self) -> None:
        """Open the file for appending and take its exclusive lock, or fail at once."""
        if self.path.is_dir():
            raise TopobenchError(f"results file {self.path} is a directory")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise self._os_error(exc, "open") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise TopobenchError(f"results file {self.path} is being written by another topobench process "
                                 "(it holds the file's lock); wait for it to finish or use another --results") from None
        self._fd = fd

    def close(self) -> None:
        """Release the lock (closing the descriptor releases it)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "ResultsStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _os_error(self, exc: OSError, what: str) -> TopobenchError:
        if exc.errno in _DISK_FULL:
            return InfrastructureError("disk-full", f"results file {self.path}: no space left on the device "
                                       f"({len(self.records)} records are kept; free space and rerun to resume)")
        return TopobenchError(f"results file {self.path}: cannot {what}: {exc.strerror or exc}")

    def drop_torn_line(self) -> int | None:
        """Cut a torn last line off the file (nothing else); its number, or None."""
        if self._torn_at is None:
            return None
        with open(self.path, "r+b") as f:
            f.truncate(self._torn_at)
        dropped, self.torn_line, self._torn_at = self.torn_line, None, None
        return dropped

    def _load(self, model: type[StoredRecord]) -> None:
        if self.path.is_dir():
            raise TopobenchError(f"results file {self.path} is a directory")
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise TopobenchError(f"results file {self.path}: cannot read: {exc.strerror or exc}") from None
        lines = scan(data, model)
        for line in lines:
            if line.record is not None:
                self.records[line.record["key"]] = line.record
            elif line.torn(data):
                self.torn_line, self._torn_at = line.number, line.start
            else:
                raise TopobenchError(
                    f"results file {self.path}: line {line.number} is not a result record ({line.problem}); "
                    f"fix or delete that line, or run {repair_hint(self.path, corrupt=True)}")
        self._needs_newline = bool(data) and not data.endswith(b"\n") and self._torn_at is None

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def get(self, key: str) -> dict[str, Any] | None:
        return self.records.get(key)

    def __len__(self) -> int:
        return len(self.records)

    def append(self, record: dict[str, Any]) -> None:
        if self._torn_at is not None:
            raise TopobenchError(f"results file {self.path} ends in a torn line {self.torn_line}; "
                                 f"drop it first (drop_torn_line) or run {repair_hint(self.path)}")
        # allow_nan=False: never write a line the bounded reader would refuse
        line = (json.dumps(record, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n").encode()
        if self._needs_newline:
            line = b"\n" + line
        try:
            if self._fd is not None:
                _write_all(self._fd, line)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
                try:
                    _write_all(fd, line)
                finally:
                    os.close(fd)
        except OSError as exc:
            raise self._os_error(exc, "append") from None
        self._needs_newline = False
        self.records[record["key"]] = record

    def values(self) -> Iterable[dict[str, Any]]:
        return self.records.values()


def _write_all(fd: int, data: bytes) -> None:
    """One record, fsynced; a short write (rare, e.g. a signal) continues where it stopped."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


@dataclass(frozen=True)
class Repair:
    torn: int | None  #: the torn last line dropped, if any
    corrupt: list[int]  #: the corrupt lines dropped (with ``drop_corrupt``)
    kept: int  #: records left
    aside: Path | None  #: where the dropped bytes went


def repair(path: str | Path, drop_corrupt: bool = False) -> Repair:
    """Drop a torn last line (and, with ``drop_corrupt``, every line that is not a
    valid record), keeping the dropped bytes in ``<file>.dropped``.  Valid records
    are never touched; without ``drop_corrupt`` a corrupt line other than a torn
    last one is an error and nothing changes."""
    p = Path(path)
    if not p.is_file():
        raise TopobenchError(f"results file {p}: {'is a directory' if p.is_dir() else 'no such file'}")
    data = p.read_bytes()
    lines = scan(data)
    torn = lines[-1] if lines and lines[-1].torn(data) else None
    bad = [ln for ln in lines if ln.record is None and ln is not torn]
    if bad and not drop_corrupt:
        raise TopobenchError(f"results file {p}: line {bad[0].number} is not a result record ({bad[0].problem}); "
                             f"{repair_hint(p, corrupt=True)} drops it (into {p}.dropped)")
    dropped = bad + ([torn] if torn else [])
    kept = sum(ln.record is not None for ln in lines)
    if not dropped:
        return Repair(None, [], kept, None)
    aside = p.with_name(p.name + ".dropped")
    with open(aside, "ab") as f:
        for ln in dropped:
            chunk = data[ln.start:ln.end]
            f.write(chunk if chunk.endswith(b"\n") else chunk + b"\n")
    if not bad:  # only the torn tail: shorten the file, every byte before it unchanged
        with open(p, "r+b") as f:
            f.truncate(torn.start)  # type: ignore[union-attr]
    else:
        drop = {ln.number for ln in dropped}
        keep = b"".join(data[ln.start:ln.end] for ln in lines if ln.number not in drop)
        write_whole(p, keep)
    return Repair(torn.number if torn else None, [ln.number for ln in bad], kept, aside)
