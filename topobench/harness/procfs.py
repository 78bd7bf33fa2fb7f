"""Reading the process table from ``/proc`` (Linux): what the sandbox watcher
and its kill loops need to find, measure and signal a sandbox's processes.

Every reader tolerates a process vanishing mid-read (it returns None, an
empty list or 0): processes come and go while they are being looked at.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from dataclasses import dataclass

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


@dataclass(frozen=True)
class Proc:
    """One line of ``/proc/<pid>/stat``, the fields the sandbox uses."""

    pid: int
    ppid: int
    pgrp: int
    session: int
    state: str
    threads: int
    rss_bytes: int
    start: int  # clock ticks since boot: with pid, identifies a process across pid reuse


def read_stat(pid: int) -> Proc | None:
    """The process ``pid`` now, or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            raw = f.read().decode("ascii", "replace")
    except OSError:
        return None
    fields = raw[raw.rfind(")") + 2:].split()  # the command name may hold spaces and ')'
    try:
        return Proc(pid, int(fields[1]), int(fields[2]), int(fields[3]), fields[0], int(fields[17]),
                     int(fields[21]) * _PAGE, int(fields[19]))
    except (IndexError, ValueError):
        return None


def children(pid: int) -> list[int]:
    """Children of every thread of ``pid`` (the kernel's own list, not a /proc scan)."""
    out: list[int] = []
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out.extend(int(c) for c in f.read().split())
        except (OSError, ValueError):
            pass
    return out


def descendants(root: int) -> Iterator[int]:
    """``root`` and every process below it (a pid namespace's pid 1: the whole namespace)."""
    seen = {root}
    todo = [root]
    while todo:
        pid = todo.pop()
        yield pid
        for child in children(pid):
            if child not in seen:
                seen.add(child)
                todo.append(child)


def all_pids() -> list[int]:
    """Every pid this process can see."""
    try:
        return [int(name) for name in os.listdir("/proc") if name.isdigit()]
    except OSError:
        return []


def has_marker(pid: int, marker: bytes) -> bool:
    """Whether ``marker`` (``NAME=value``) is in the environment ``pid`` started with."""
    try:
        with open(f"/proc/{pid}/environ", "rb") as f:
            return marker in f.read().split(b"\0")
    except OSError:
        return False


def pss_bytes(pid: int) -> int:
    """Proportional set size (shared pages split among their users); RSS if unreadable."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    proc = read_stat(pid)
    return proc.rss_bytes if proc else 0


def sigkill(pid: int, sig: int = signal.SIGKILL) -> None:
    """Signal ``pid``, ignoring that it may be gone already."""
    try:
        os.kill(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def alive(proc: Proc) -> bool:
    """Whether that very process (not a reuse of its pid) still runs (zombies do not)."""
    now = read_stat(proc.pid)
    return now is not None and now.start == proc.start and now.state not in ("Z", "X")
