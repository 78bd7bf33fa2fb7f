"""The results store: one JSON line per finished trial, appended atomically.

Each line is written with a single ``write`` on an ``O_APPEND`` descriptor and
fsynced, so a SIGKILL at any moment leaves at most one torn last line; opening
the store drops such a line (truncating the file back to its last newline)
before appending again.  When a key appears twice (``--force``) the later
record wins.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import TopobenchError


class ResultsStore:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.records: dict[str, dict[str, Any]] = {}
        self.dropped_torn_line = False
        if self.path.exists():
            self._load()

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
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)
        self.records[record["key"]] = record

    def values(self) -> Iterable[dict[str, Any]]:
        return self.records.values()
