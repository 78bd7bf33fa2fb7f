"""The results store: one JSON line per finished trial, appended atomically.

Each line is written with a single ``write`` on an ``O_APPEND`` descriptor and
fsynced, so a SIGKILL at any moment leaves at most one torn last line; opening
the store drops such a line (truncating the file back to its last newline)
before appending again.  When a key appears twice (``--force``) the later
record wins.

A writer takes an exclusive ``fcntl`` lock on the file (``lock=True``) before it
reads it and holds it until :meth:`ResultsStore.close`: two ``compete`` runs on
one results file would otherwise both run every trial and store every key
twice, and one could drop the other's half-written last line.  The second gets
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
from pathlib import Path
from typing import Any

from ..errors import InfrastructureError, TopobenchError

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


class ResultsStore:
    def __init__(self, path: str | Path, lock: bool = False) -> None:
        self.path = Path(path)
        self.records: dict[str, dict[str, Any]] = {}
        self.dropped_torn_line = False
        self._fd: int | None = None
        if lock:
            self._lock()
        if self.path.exists():
            self._load()

    def _lock(self) -> None:
        """Open the file for appending and take its exclusive lock, or fail at once."""
        if self.path.is_dir():
            raise TopobenchError(f"results file {self.path} is a folder")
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
        return TopobenchError(f"results file {self.path}: cannot {what}: {exc.strerror}")

    def _load(self) -> None:
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            self.dropped_torn_line = True
            with open(self.path, "r+b") as f:
                f.truncate(end)
            data = data[:end]
        for n, line in enumerate(data.decode().splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                self.records[rec["key"]] = rec
            except (json.JSONDecodeError, KeyError, TypeError):
                raise TopobenchError(f"results file {self.path}: line {n} is not a result record") from None

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def get(self, key: str) -> dict[str, Any] | None:
        return self.records.get(key)

    def __len__(self) -> int:
        return len(self.records)

    def append(self, record: dict[str, Any]) -> None:
        line = (json.dumps(record, sort_keys=True, separators=(",", ":")) + "\n").encode()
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
        self.records[record["key"]] = record

    def values(self) -> Iterable[dict[str, Any]]:
        return self.records.values()


def _write_all(fd: int, data: bytes) -> None:
    """One record, fsynced; a short write (rare, e.g. a signal) continues where it stopped."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)
