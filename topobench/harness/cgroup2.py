"""A sandbox's cgroup v2: the memory and task budget enforced by the kernel.

Used where the launcher may create child cgroups with the ``memory`` and
``pids`` controllers -- a folder delegated through ``$TOPOBENCH_CGROUP``, or
the launcher's own cgroup when it hands them out.  Machines with the
controllers on cgroup v1 only get None from :func:`cgroup_parent` (cgroup v1
is not used) and the sandbox falls back to rlimits and its watcher.
"""

from __future__ import annotations

import errno
import os
import time
import uuid
from collections.abc import Iterable
from pathlib import Path

from .procfs import sigkill

#: a cgroup v2 folder delegated to topobench (used instead of the launcher's own cgroup)
CGROUP_ENV = "TOPOBENCH_CGROUP"


def cgroup2_mount() -> Path | None:
    """Where the cgroup v2 hierarchy is mounted, if it is."""
    try:
        with open("/proc/self/mountinfo") as f:
            for line in f:
                left, _, right = line.partition(" - ")
                if right.split(" ", 1)[0] == "cgroup2":
                    return Path(left.split()[4])
    except OSError:
        pass
    return None


def cgroup_parent() -> tuple[Path | None, str]:
    """The cgroup v2 folder under which each sandbox gets a child with the
    ``memory`` and ``pids`` controllers, or None and why not.

    ``$TOPOBENCH_CGROUP`` names a delegated folder; otherwise the launcher's own
    cgroup is tried, which works only where it may have children with those
    controllers (the v2 rule: no processes in a cgroup that hands out
    controllers, so in practice the root of a container's cgroup namespace)."""
    explicit = os.environ.get(CGROUP_ENV)
    if explicit:
        folder = Path(explicit)
    else:
        mount = cgroup2_mount()
        if mount is None:
            return None, "no cgroup v2 mounted"
        try:
            own = next(line.split(":", 2)[2].strip() for line in open("/proc/self/cgroup") if line.startswith("0::"))
        except (OSError, StopIteration):
            return None, "no cgroup v2 membership"
        folder = mount / own.lstrip("/")
    try:
        enabled = set((folder / "cgroup.subtree_control").read_text().split())
    except OSError:
        return None, f"cgroup v2 folder {folder} is unreadable"
    if not {"memory", "pids"} <= enabled:
        return None, f"cgroup v2 at {folder} does not hand out the memory and pids controllers"
    if not os.access(folder, os.W_OK):
        return None, f"cgroup v2 at {folder} is not writable"
    return folder, ""


class Cgroup:
    """One sandbox's cgroup v2: ``memory.max`` (no swap) and ``pids.max`` are the
    budget the kernel enforces on all its processes; ``cgroup.kill`` ends them."""

    def __init__(self, parent: Path, memory_mb: int, max_procs: int, overhead: int = 0) -> None:
        """``pids.max`` is ``max_procs`` plus the ``overhead`` tasks of the sandbox's machinery."""
        self.memory_mb, self.max_procs = memory_mb, max_procs
        self.path = parent / f"topobench-sandbox-{uuid.uuid4().hex[:16]}"
        self.path.mkdir()
        try:
            self._write("memory.max", memory_mb * 1024 * 1024)
            self._write("pids.max", max_procs + overhead)
            if (self.path / "memory.swap.max").exists():
                self._write("memory.swap.max", 0)
        except OSError:
            self.remove()
            raise

    def _write(self, name: str, value: object) -> None:
        with open(self.path / name, "w") as f:
            f.write(f"{value}\n")

    def _counts(self, name: str) -> dict[str, int]:
        try:
            with open(self.path / name) as f:
                return {k: int(v) for k, v in (line.split() for line in f if line.strip())}
        except (OSError, ValueError):
            return {}

    def add(self, pids: Iterable[int]) -> None:
        for pid in pids:
            self._write("cgroup.procs", pid)

    def pids(self) -> list[int]:
        try:
            with open(self.path / "cgroup.procs") as f:
                return [int(x) for x in f.read().split()]
        except (OSError, ValueError):
            return []

    def over_budget(self) -> str | None:
        """The kernel's verdict: an OOM kill at ``memory.max`` or a fork refused at ``pids.max``."""
        if self._counts("memory.events").get("oom_kill", 0) > 0:
            return f"memory budget exceeded: the cgroup reached memory.max = {self.memory_mb} MB (kernel OOM kill)"
        if self._counts("pids.events").get("max", 0) > 0:
            return f"process budget exhausted: the cgroup refused a fork at pids.max = {self.max_procs} tasks"
        return None

    def kill(self) -> None:
        try:
            self._write("cgroup.kill", 1)  # Linux >= 5.14: every process, atomically
        except OSError:
            pass
        for pid in self.pids():
            sigkill(pid)

    def remove(self) -> None:
        deadline = time.monotonic() + 5.0
        while True:
            try:
                self.path.rmdir()
                return
            except OSError as exc:
                if exc.errno != errno.EBUSY or time.monotonic() > deadline:
                    return  # gone already, or not ours to remove
                time.sleep(0.005)  # its last processes are still exiting
