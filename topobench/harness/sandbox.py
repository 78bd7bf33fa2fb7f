"""Running a contestant's processes in a sandbox: one budget, no view out, no survivor.

A contestant (the strategy, the manager and every plugin import) is untrusted
code.  :func:`launch` starts it in one of two sandboxes and returns a
:class:`Sandboxed` handle the referee polls, waits for and kills.

``bwrap`` (Linux, the ``bubblewrap`` package) -- what it guarantees:

* **Own PID namespace** (``--unshare-pid``): the contestant's ``/proc`` lists only
  its own processes, so the launcher, the referee and other contestants are
  invisible -- their command lines, fds and ``/proc/<pid>/mem`` cannot even be
  named, nor signalled.  When the namespace's first process dies the kernel
  kills every other one, so :meth:`Sandboxed.kill` leaves no survivor, whether
  it called ``setsid``, double-forked or set itself up as a subreaper.  bwrap
  runs in a new session and ``--new-session`` gives the command another one,
  so ``killpg(getpgid(0))`` or ``kill(-1)`` inside reach only the sandbox.
  ``--die-with-parent`` ties the sandbox to the launcher's lifetime.
* **No network** (``--unshare-net``): only a private loopback exists;
  ``127.0.0.1`` is not the host's.  IPC, UTS and cgroup namespaces are private.
* **Read-only filesystem** (``--ro-bind / /``) except the private ``scratch``
  folder (the working directory, also ``TMPDIR``); ``/tmp`` and ``/dev/shm``
  are fresh size-capped tmpfs mounts (the host's ``/tmp`` -- where other
  contestants' scratch folders live -- is hidden).
* **Unprivileged uid** without capabilities.  Started by root, bwrap sets up
  the namespaces and the command drops (``setpriv``) to a fresh uid of its own
  from :data:`UID_RANGE` with ``no_new_privs``: it cannot read root's private
  files, and the kernel's per-uid process count is that sandbox's alone.
  Started by another user, bwrap runs unprivileged in a user namespace (uid
  65534 there, nested user namespaces disabled) and outside it is that user,
  so it can read what the user can read outside the hidden folders.
* **Hidden folders**: ``/tmp`` and the launcher's home are fresh tmpfs mounts;
  the Python installation, venv, user site-packages and editable sources the
  command needs are bound back read-only (see :func:`_python_paths`).
* **One memory and process budget** for all its processes: cgroup v2 where the
  launcher may create a child cgroup with the ``memory`` and ``pids``
  controllers (``$TOPOBENCH_CGROUP`` names a delegated one); otherwise (as on
  machines whose controllers are all on cgroup v1 -- cgroup v1 is not used)
  rlimits -- ``RLIMIT_NPROC``, which the kernel counts per uid (the fresh one)
  or per user namespace, so per sandbox, and ``RLIMIT_AS`` per process -- plus
  a watcher thread in the
  launcher that sums the resident memory of every process in the namespace
  (and the bytes in its tmpfs mounts) and kills the whole sandbox when the sum
  exceeds the budget or the task count reaches it.  :meth:`Sandboxed.over_budget`
  then gives the reason and :meth:`Sandboxed.describe` names the method.

``process`` (the fallback: no bwrap, or not Linux) -- weaker, and says so in
:meth:`Sandboxed.describe`: a new session and process group, rlimits on each
process, the same watcher (finding processes by descendant walk, process group,
session and an environment marker), and :meth:`Sandboxed.kill` kills the group
and every descendant it found.  There is no namespace: the contestant runs as
the launcher's uid, sees every process, the network and the filesystem, and a
double-forked daemon that leaves the session between two watcher polls and
clears its environment can escape; if the launcher itself is killed, only the
command dies with it (``setpriv --pdeathsig``), not what it forked.

What neither sandbox does: it shares the kernel (a kernel exploit escapes
anything here); CPU time is not budgeted across processes (the referee's wall
time per trial and step bounds it); without cgroup v2 memory a process holds
outside its address space (pipe buffers, unmapped SysV shared memory, memfds)
is not counted, and the watcher polls every :data:`POLL_S` seconds, so a fast
allocation may briefly overshoot by what one process can touch in that time
(``RLIMIT_AS`` bounds each process); the PSS sum counts shared pages once.
"""

from __future__ import annotations

import ast
import errno
import functools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InfrastructureError, OptionError

SANDBOXES = ("auto", "bwrap", "process")
#: the Debian/Ubuntu package that provides ``bwrap``
BWRAP_PACKAGE = "bubblewrap"
#: the uid and gid inside a bwrap sandbox started by an ordinary user (in its own user namespace)
SANDBOX_UID = 65534
#: started by root, each bwrap sandbox runs as a uid of its own drawn from this range (no such
#: account exists), so the kernel's per-uid process count is that sandbox's alone
UID_RANGE = (1 << 30, (1 << 31) - 2)
#: seconds between two looks of the budget watcher
POLL_S = 0.1
#: address space a process may reserve beyond the memory budget (interpreters,
#: numba and thread stacks reserve far more virtual memory than they touch)
AS_HEADROOM_MB = 1024
#: environment variable carrying each sandbox's marker (how the process mode
#: finds daemons that left its session)
MARKER_ENV = "TOPOBENCH_SANDBOX_ID"
#: single-threaded numeric libraries: threads count against the task budget
#: (the kernel's RLIMIT_NPROC counts threads) and would share one CPU anyway
_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "NUMBA_NUM_THREADS": "1"}
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


@dataclass(frozen=True)
class SandboxSpec:
    """What a sandbox is and how much it may use.

    ``memory_mb`` and ``max_procs`` are one budget for all the sandbox's
    processes together; ``max_procs`` counts tasks (processes and threads, as
    the kernel does), and reaching it ends the sandbox.  ``file_mb`` caps the
    size of any one file a process writes (its output included:
    ``RLIMIT_FSIZE``), so a printing loop cannot fill the disk.
    """

    mode: str
    memory_mb: int
    max_procs: int = 64
    network: bool = False
    file_mb: int = 256

    def __post_init__(self) -> None:
        if self.mode not in ("bwrap", "process"):
            raise OptionError(f"sandbox mode must be resolved to bwrap or process, not {self.mode!r}")
        for name in ("memory_mb", "max_procs", "file_mb"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise OptionError(f"sandbox {name} must be a positive integer, not {value!r}")

    @property
    def memory_bytes(self) -> int:
        return self.memory_mb * 1024 * 1024


# -- which sandboxes this machine has ---------------------------------------------------------


def _bwrap_exe() -> str | None:
    return shutil.which("bwrap") if sys.platform.startswith("linux") else None


def _as_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


def _fresh_uid() -> int:
    import secrets

    return UID_RANGE[0] + secrets.randbelow(UID_RANGE[1] - UID_RANGE[0])


def _bwrap_argv(exe: str, network: bool, mounts: list[str]) -> list[str]:
    """bwrap and its options up to ``--``.

    Started by root, bwrap sets up the namespaces with its privileges (so it can
    bind a Python installation from root's private home) and the command drops
    to a fresh uid through :func:`_drop_argv`; started by another user it runs
    unprivileged in a user namespace, as uid 65534 there."""
    if _as_root():
        ns = ["--unshare-pid", "--unshare-ipc", "--unshare-uts", "--unshare-cgroup-try",
              *([] if network else ["--unshare-net"]), "--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID"]
    else:
        ns = ["--unshare-all", "--unshare-user", "--disable-userns", "--uid", str(SANDBOX_UID),
              "--gid", str(SANDBOX_UID), *(["--share-net"] if network else [])]
    return [exe, *ns, "--die-with-parent", "--new-session", "--ro-bind", "/", "/", "--proc", "/proc",
            "--dev", "/dev", *mounts]


def _drop_argv(uid: int | None) -> list[str]:
    """``setpriv`` in front of the command (root only): the fresh uid, no groups,
    no capability left in any set, and ``no_new_privs`` (setuid binaries are inert)."""
    if uid is None:
        return []
    exe = shutil.which("setpriv") or "setpriv"
    return [exe, f"--reuid={uid}", f"--regid={uid}", "--clear-groups", "--inh-caps=-all", "--bounding-set=-all",
            "--no-new-privs", "--"]


@functools.cache
def _bwrap_problem() -> str | None:
    """Why bwrap cannot run a sandbox here, or None when it can (tried once per process)."""
    if not sys.platform.startswith("linux"):
        return f"bwrap needs Linux (this is {sys.platform})"
    exe = _bwrap_exe()
    if exe is None:
        return f"bwrap is not installed (install the {BWRAP_PACKAGE} package: apt-get install -y {BWRAP_PACKAGE})"
    for tool in ("prlimit", *(["setpriv"] if _as_root() else [])):
        if shutil.which(tool) is None:
            return f"{tool} (util-linux) is not installed"
    true = shutil.which("true") or "/bin/true"
    uid = _fresh_uid() if _as_root() else None
    try:
        done = subprocess.run([*_bwrap_argv(exe, False, []), "--", *_drop_argv(uid), true], capture_output=True,
                              text=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as exc:
        return f"bwrap cannot start: {exc}"
    if done.returncode != 0:
        lines = (done.stderr or done.stdout).strip().splitlines() or [f"exit status {done.returncode}"]
        return f"bwrap cannot create its namespaces here: {lines[-1]}"
    return None


@functools.cache
def _bwrap_version() -> str:
    exe = _bwrap_exe()
    try:
        out = subprocess.run([exe or "bwrap", "--version"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return "bwrap"
    return out.strip() or "bwrap"


def available() -> list[str]:
    """The sandbox modes that work on this machine, strongest first."""
    modes = [] if _bwrap_problem() else ["bwrap"]
    if os.name == "posix":
        modes.append("process")
    return modes


def resolve(mode: str) -> str:
    """``bwrap`` or ``process``: ``auto`` is the strongest available; a named mode
    that does not work here is an :class:`OptionError` saying why (and, for
    bwrap, which package to install)."""
    if mode not in SANDBOXES:
        raise OptionError(f"unknown sandbox {mode!r}: choose one of {', '.join(SANDBOXES)}")
    if mode == "auto":
        modes = available()
        if not modes:
            raise OptionError(f"no sandbox works on {sys.platform}: bwrap and process need a POSIX system")
        return modes[0]
    if mode == "bwrap" and (problem := _bwrap_problem()) is not None:
        raise OptionError(f"sandbox 'bwrap' is not available: {problem}")
    if mode == "process" and os.name != "posix":
        raise OptionError(f"sandbox 'process' is not available on {sys.platform}: it needs a POSIX system")
    return mode


# -- /proc ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Proc:
    pid: int
    ppid: int
    pgrp: int
    session: int
    state: str
    threads: int
    rss_bytes: int
    start: int  # clock ticks since boot: with pid, identifies a process across pid reuse


def _stat(pid: int) -> _Proc | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            raw = f.read().decode("ascii", "replace")
    except OSError:
        return None
    fields = raw[raw.rfind(")") + 2:].split()  # the command name may hold spaces and ')'
    try:
        return _Proc(pid, int(fields[1]), int(fields[2]), int(fields[3]), fields[0], int(fields[17]),
                     int(fields[21]) * _PAGE, int(fields[19]))
    except (IndexError, ValueError):
        return None


def _children(pid: int) -> list[int]:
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


def _descendants(root: int) -> Iterator[int]:
    seen = {root}
    todo = [root]
    while todo:
        pid = todo.pop()
        yield pid
        for child in _children(pid):
            if child not in seen:
                seen.add(child)
                todo.append(child)


def _all_pids() -> list[int]:
    try:
        return [int(name) for name in os.listdir("/proc") if name.isdigit()]
    except OSError:
        return []


def _has_marker(pid: int, marker: bytes) -> bool:
    try:
        with open(f"/proc/{pid}/environ", "rb") as f:
            return marker in f.read().split(b"\0")
    except OSError:
        return False


def _pss_bytes(pid: int) -> int:
    """Proportional set size (shared pages split among their users); RSS if unreadable."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    proc = _stat(pid)
    return proc.rss_bytes if proc else 0


def _kill(pid: int, sig: int = signal.SIGKILL) -> None:
    try:
        os.kill(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _alive(proc: _Proc) -> bool:
    now = _stat(proc.pid)
    return now is not None and now.start == proc.start and now.state not in ("Z", "X")


# -- the numba cache --------------------------------------------------------------------------


def numba_cache_dir() -> Path:
    """Where this installation's compiled numba kernels are cached for sandboxes
    (``TOPOBENCH_NUMBA_CACHE`` overrides): outside every sandbox, written only by
    :func:`prime_numba_cache`, which imports no plugin, so no contestant can
    poison what the others load."""
    override = os.environ.get("TOPOBENCH_NUMBA_CACHE")
    if override:
        return Path(override)
    import hashlib

    tag = hashlib.sha256(str(Path(__file__).resolve().parent.parent).encode()).hexdigest()[:12]
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "topobench" / f"numba-{tag}"


def _source_stamp() -> str:
    """Size and mtime of every topobench module: a changed kernel means a re-prime."""
    root = Path(__file__).resolve().parent.parent
    parts = []
    for path in sorted(root.rglob("*.py")):
        st = path.stat()
        parts.append(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}")
    import hashlib

    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


_PRIME_SCRIPT = """
from topobench.plugins import load_registry
from topobench.protocols import TrialSpec
from topobench.harness.trial import run_trial
reg = load_registry(entry_points=[])
run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", manager_options={"n": 4}, stop="steps:30"), reg)
run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", stop="steps:30", features={"sigma": 4.0},
                    manager_options={"n": 4, "use_features": True}), reg)
"""

_PRIME_LOCK = threading.Lock()
_PRIMED: dict[str, Path] = {}


def prime_numba_cache(python: str = sys.executable) -> Path:
    """Compile topobench's kernels into :func:`numba_cache_dir` (built-ins only,
    no plugin imported) unless it is current; returns the folder.  Safe to call
    from concurrent processes (an ``fcntl`` lock) and cheap when current."""
    import fcntl

    cache = numba_cache_dir()
    with _PRIME_LOCK:
        if python in _PRIMED:
            return _PRIMED[python]
        stamp = _source_stamp() + ":" + python
        cache.mkdir(parents=True, exist_ok=True)
        with open(cache / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            stamp_file = cache / ".stamp"
            if stamp_file.exists() and stamp_file.read_text() == stamp:
                _PRIMED[python] = cache
                return cache
            env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), **_THREAD_ENV}
            done = subprocess.run([python, "-c", _PRIME_SCRIPT], env=env, capture_output=True, text=True)
            if done.returncode != 0:
                tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
                raise InfrastructureError("sandbox", f"compiling the numba kernels for the sandbox failed: {tail}")
            stamp_file.write_text(stamp)
        _PRIMED[python] = cache
    return cache


_PRIME_FAILED: dict[str, str] = {}


def _seed_numba_cache(scratch: Path, uid: int | None, python: str) -> tuple[Path, str]:
    """A writable copy of the primed cache inside the scratch folder (numba
    refuses a read-only cache folder: "no locator available"), and how it went.
    If priming fails (say, ``python`` has no topobench) the folder starts empty
    -- numba then compiles inside the sandbox, slowly but correctly -- and the
    failure is not retried in this process."""
    target = scratch / ".numba-cache"
    note = _PRIME_FAILED.get(python)
    if note is None:
        try:
            source = prime_numba_cache(python)
            shutil.copytree(source, target, ignore=shutil.ignore_patterns(".lock", ".stamp"), dirs_exist_ok=True)
            note = "primed"
        except (InfrastructureError, OSError) as exc:
            note = _PRIME_FAILED[python] = f"empty: {exc}"
    target.mkdir(exist_ok=True)
    _chown_tree(target, uid)
    return target, note


def _chown_tree(path: Path, uid: int | None) -> None:
    if uid is None:
        return
    os.chown(path, uid, uid)
    for dirpath, dirnames, filenames in os.walk(path):
        for name in dirnames + filenames:
            os.chown(os.path.join(dirpath, name), uid, uid, follow_symlinks=False)


# -- cgroup v2 --------------------------------------------------------------------------------

#: a cgroup v2 folder delegated to topobench (used instead of the launcher's own cgroup)
CGROUP_ENV = "TOPOBENCH_CGROUP"


def _cgroup2_mount() -> Path | None:
    try:
        with open("/proc/self/mountinfo") as f:
            for line in f:
                left, _, right = line.partition(" - ")
                if right.split(" ", 1)[0] == "cgroup2":
                    return Path(left.split()[4])
    except OSError:
        pass
    return None


def _cgroup_parent() -> tuple[Path | None, str]:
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
        mount = _cgroup2_mount()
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


class _Cgroup:
    """One sandbox's cgroup v2: ``memory.max`` (no swap) and ``pids.max`` are the
    budget the kernel enforces on all its processes; ``cgroup.kill`` ends them."""

    def __init__(self, parent: Path, spec: SandboxSpec, tasks: int) -> None:
        self.path = parent / f"topobench-sandbox-{uuid.uuid4().hex[:16]}"
        self.path.mkdir()
        try:
            self._write("memory.max", spec.memory_bytes)
            self._write("pids.max", tasks)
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

    def over_budget(self, spec: SandboxSpec) -> str | None:
        """The kernel's verdict: an OOM kill at ``memory.max`` or a fork refused at ``pids.max``."""
        if self._counts("memory.events").get("oom_kill", 0) > 0:
            return f"memory budget exceeded: the cgroup reached memory.max = {spec.memory_mb} MB (kernel OOM kill)"
        if self._counts("pids.events").get("max", 0) > 0:
            return f"process budget exhausted: the cgroup refused a fork at pids.max = {spec.max_procs} tasks"
        return None

    def kill(self) -> None:
        try:
            self._write("cgroup.kill", 1)  # Linux >= 5.14: every process, atomically
        except OSError:
            pass
        for pid in self.pids():
            _kill(pid)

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


def _make_cgroup(spec: SandboxSpec, tasks: int) -> tuple[_Cgroup | None, str]:
    parent, why = _cgroup_parent()
    if parent is None:
        return None, why
    try:
        return _Cgroup(parent, spec, tasks), ""
    except OSError as exc:
        return None, f"cannot create a cgroup under {parent}: {exc.strerror or exc}"


def _budget_method(cgroup: _Cgroup | None, rlimits: bool, why: str) -> dict[str, str]:
    """How the budget is enforced, for :meth:`Sandboxed.describe` (and why not by a cgroup)."""
    parts = ["cgroup-v2"] if cgroup is not None else []
    parts += ["rlimits"] if rlimits else []
    parts += ["watcher"] if os.path.isdir("/proc/self/task") else []  # the watcher reads /proc (not on macOS)
    method = "+".join(parts) or "none"
    return {"budget": method, "cgroup": str(cgroup.path)} if cgroup is not None else {"budget": method, "budget_note": why}


# -- starting a sandbox -----------------------------------------------------------------------


def _under(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip("/") + "/")


_EDITABLE_MAPPING = re.compile(r"^MAPPING\s*(?::[^=]*)?=\s*(\{.*?\})", re.M | re.S)


def _python_paths(python: str) -> list[str]:
    """The installation a sandboxed Python needs to see: the interpreter's
    prefix, its venv, and the source folders of editable installs (paths in
    ``.pth`` files and in setuptools' ``__editable__`` finders), read as text --
    nothing of the installation is run outside the sandbox."""
    exe = Path(python)
    paths = {str(exe.parent.parent), str(exe.resolve().parent.parent)}
    user_site = Path.home() / ".local" / "lib"
    paths.update(str(site) for site in user_site.glob("python*/site-packages"))
    venv = exe.parent.parent
    if (venv / "pyvenv.cfg").exists():
        for site in venv.glob("lib/python*/site-packages"):
            for pth in site.glob("*.pth"):
                try:
                    lines = pth.read_text().splitlines()
                except OSError:
                    continue
                paths.update(ln.strip() for ln in lines if ln.startswith("/") and os.path.isdir(ln.strip()))
            for finder in site.glob("__editable__*_finder.py"):
                try:
                    found = _EDITABLE_MAPPING.search(finder.read_text())
                    mapping = ast.literal_eval(found.group(1)) if found else {}
                except (OSError, ValueError, SyntaxError):
                    continue
                paths.update(str(Path(v).parent) for v in mapping.values() if isinstance(v, str))
    return sorted(paths)


def _existing(paths: Iterable[str]) -> list[str]:
    """The absolute, resolved forms of those ``paths`` that exist."""
    return [str(Path(p).resolve()) for p in paths if p and os.path.exists(p)]


def _bind_back(hidden: list[str], needed: list[str], scratch: Path) -> list[str]:
    """bwrap mounts that put the ``needed`` paths lying under a ``hidden`` folder
    (a fresh tmpfs inside) back, read-only, and ``scratch`` read-write.  The
    folders leading to them are made 0755 (bwrap would make them 0700 root,
    which the sandbox uid could not pass)."""
    out: list[str] = []
    made: set[str] = set()
    bound: list[str] = []

    def lead_to(path: str) -> None:
        top = next((h for h in hidden if _under(path, h)), None)
        if top is None:
            return
        parts = Path(path).relative_to(top).parts[:-1]
        for i in range(len(parts)):
            folder = str(Path(top, *parts[: i + 1]))
            if folder not in made:
                made.add(folder)
                out.extend(["--perms", "0755", "--dir", folder])

    for path in sorted(needed):
        if not any(_under(path, h) for h in hidden) or any(_under(path, b) for b in bound):
            continue
        if _under(str(scratch), path):
            continue  # the scratch folder is bound read-write below
        lead_to(path)
        out.extend(["--ro-bind", path, path])
        bound.append(path)
    lead_to(str(scratch))
    out.extend(["--bind", str(scratch), str(scratch)])
    return out


def _rlimit_argv(spec: SandboxSpec, *, nproc: int | None) -> list[str]:
    """``prlimit`` in front of the command: limits set inside, before the command
    runs, without a ``preexec_fn`` (unsafe in a threaded launcher)."""
    exe = shutil.which("prlimit")
    if exe is None:
        return []
    limits = [f"--as={(spec.memory_mb + AS_HEADROOM_MB) * 1024 * 1024}",
              f"--fsize={spec.file_mb * 1024 * 1024}", "--core=0"]
    if nproc is not None:
        limits.append(f"--nproc={nproc}")
    return [exe, *limits, "--"]


def _preexec_rlimits(spec: SandboxSpec) -> Any:
    """The rlimits without ``prlimit`` (macOS): set in the child between fork and exec."""
    import resource

    def apply() -> None:
        for which, value in ((resource.RLIMIT_AS, (spec.memory_mb + AS_HEADROOM_MB) * 1024 * 1024),
                             (resource.RLIMIT_FSIZE, spec.file_mb * 1024 * 1024), (resource.RLIMIT_CORE, 0)):
            try:
                resource.setrlimit(which, (value, value))
            except (ValueError, OSError):
                pass

    return apply


def launch(argv: list[str], spec: SandboxSpec, *, env: dict[str, str], pass_fds: tuple[int, ...] = (),
           output_path: str, scratch: str | None = None, ro_paths: tuple[str, ...] = ()) -> Sandboxed:
    """Start ``argv`` (``argv[0]`` is a Python executable) in the sandbox ``spec``.

    stdin is ``/dev/null``; stdout and stderr of every process inside go to
    ``output_path`` (truncated); ``pass_fds`` stay open with their numbers.  The
    working directory and ``TMPDIR`` are ``scratch``, the only writable folder
    besides the private tmpfs ``/tmp`` (created, and removed once the sandbox is
    over, when None; a given folder is made the sandbox uid's and kept).  In
    bwrap mode ``NUMBA_CACHE_DIR`` points at a copy of the primed cache (see
    :func:`prime_numba_cache`) in ``scratch``.  What the command needs from the
    hidden folders (``/tmp``, the launcher's home) is bound back read-only:
    ``argv[0]``'s installation and editable sources, the folders on the
    ``PYTHONPATH`` of ``env``, and ``ro_paths``.
    Raises :class:`InfrastructureError` (kind ``sandbox``) if the sandbox cannot
    be set up -- never the contestant's fault.

    Treat what the contestant leaves in ``scratch`` as hostile (a symlink may
    point anywhere the launcher can read).

    The sandbox dies with the *thread* that launched it (bwrap's
    ``--die-with-parent``, ``setpriv --pdeathsig`` in process mode: the
    kernel's parent-death signal follows the forking thread), so launch from a
    thread that outlives it -- and a launcher killed by SIGKILL leaves nothing
    running.
    """
    if not argv:
        raise OptionError("a sandbox needs a command to run")
    argv = [shutil.which(argv[0]) or argv[0], *argv[1:]]
    uid = _fresh_uid() if spec.mode == "bwrap" and _as_root() else None
    own_scratch = scratch is None
    scratch_dir = Path(tempfile.mkdtemp(prefix="topobench-sandbox-") if own_scratch else scratch).resolve()
    try:
        scratch_dir.mkdir(parents=True, exist_ok=True)
        os.chmod(scratch_dir, 0o700)
        if uid is not None:
            os.chown(scratch_dir, uid, uid)
        marker = uuid.uuid4().hex
        full_env = {**_THREAD_ENV, **env, "TMPDIR": str(scratch_dir), MARKER_ENV: marker}
        extra: dict[str, str] = {}
        if spec.mode == "bwrap":
            cache, extra["numba_cache"] = _seed_numba_cache(scratch_dir, uid, argv[0])
            full_env["NUMBA_CACHE_DIR"] = str(cache)
            full_env["HOME"] = str(scratch_dir)
        out_fd = os.open(output_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
    except OSError as exc:
        if own_scratch:
            shutil.rmtree(scratch_dir, ignore_errors=True)
        raise InfrastructureError("sandbox", f"cannot prepare the sandbox: {exc}") from exc
    try:
        if spec.mode == "bwrap":
            readable = [*_python_paths(argv[0]), *_existing(env.get("PYTHONPATH", "").split(os.pathsep)),
                        *_existing(ro_paths)]
            return _launch_bwrap(argv, spec, full_env, pass_fds, out_fd, scratch_dir, own_scratch, uid, marker, extra,
                                 readable)
        return _launch_process(argv, spec, full_env, pass_fds, out_fd, scratch_dir, own_scratch, marker)
    except BaseException:
        if own_scratch:
            shutil.rmtree(scratch_dir, ignore_errors=True)
        raise
    finally:
        os.close(out_fd)


def _launch_bwrap(argv: list[str], spec: SandboxSpec, env: dict[str, str], pass_fds: tuple[int, ...], out_fd: int,
                  scratch: Path, own_scratch: bool, uid: int | None, marker: str, extra: dict[str, str],
                  readable: list[str]) -> Sandboxed:
    exe = _bwrap_exe()
    if exe is None or _bwrap_problem() is not None:
        raise InfrastructureError("sandbox", f"sandbox 'bwrap' is not available: {_bwrap_problem()}")
    tmpfs_bytes = str(spec.memory_bytes)
    home = str(Path.home().resolve())
    hidden = ["/tmp"] + ([home] if home != "/" and not _under("/tmp", home) and not _under(home, "/tmp") else [])
    mounts: list[str] = [arg for tmp in ("/tmp", "/dev/shm")
                         for arg in ("--perms", "1777", "--size", tmpfs_bytes, "--tmpfs", tmp)]
    mounts += [arg for home in hidden[1:] for arg in ("--tmpfs", home)]
    mounts += _bind_back(hidden, readable, scratch)
    mounts += [arg for home in hidden[1:] for arg in ("--remount-ro", home)]  # no unbudgeted tmpfs to fill
    mounts += ["--chdir", str(scratch)]
    # with a cgroup the processes are bwrap (outer), its reaper and the sandbox's tasks; without
    # one, nproc: started by root the fresh uid's count is the sandbox's alone, otherwise the
    # count is per user namespace and includes bwrap's reaper (pid 1)
    cgroup, why = _make_cgroup(spec, spec.max_procs + 2)
    limits = _rlimit_argv(spec, nproc=None if cgroup else spec.max_procs if uid is not None else spec.max_procs + 1)
    info_r, info_w = os.pipe()
    gate_r, gate_w = os.pipe() if cgroup else (-1, -1)  # the reaper waits there until it is in the cgroup
    gate = ["--block-fd", str(gate_r)] if cgroup else []
    command = [*_bwrap_argv(exe, spec.network, mounts), "--info-fd", str(info_w), *gate, "--", *_drop_argv(uid),
               *limits, *argv]
    try:
        popen = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, stdout=out_fd, stderr=out_fd,
                                 pass_fds=(*pass_fds, info_w, *([gate_r] if cgroup else [])), start_new_session=True)
    except OSError as exc:
        os.close(info_r)
        if cgroup:
            os.close(gate_w)
            cgroup.remove()
        raise InfrastructureError("sandbox", f"cannot start bwrap: {exc}") from exc
    finally:
        os.close(info_w)
        if cgroup:
            os.close(gate_r)
    info = b""
    with os.fdopen(info_r, "rb") as f:
        info = f.read()  # bwrap closes the fd after writing; the command never holds it
    try:
        init_pid = int(json.loads(info)["child-pid"])
        if cgroup:
            cgroup.add([popen.pid, *_descendants(init_pid)])
    except (ValueError, KeyError, TypeError, OSError) as exc:
        popen.kill()
        popen.wait()
        if cgroup:
            os.close(gate_w)
            cgroup.remove()
        why = f": {exc}" if isinstance(exc, OSError) else " (see the sandbox output)"
        raise InfrastructureError("sandbox", f"bwrap could not set up the sandbox{why}") from None
    if cgroup:
        os.write(gate_w, b"go")
        os.close(gate_w)
    init = _stat(init_pid)
    top = None
    deadline = time.monotonic() + 10.0
    while init is not None and top is None and popen.poll() is None and time.monotonic() < deadline:
        kids = _children(init_pid)
        top = _stat(kids[0]) if kids else None
        if top is None:
            time.sleep(0.0005)
    box = Sandboxed(spec, popen, scratch if own_scratch else None, marker, init=init, top=top, cgroup=cgroup,
                    describe={"tool": _bwrap_version(), "uid": uid if uid is not None else SANDBOX_UID,
                              "host_uid": uid if uid is not None else os.getuid(),
                              **_budget_method(cgroup, bool(limits), why), **extra})
    box._start_watcher()
    return box


def _launch_process(argv: list[str], spec: SandboxSpec, env: dict[str, str], pass_fds: tuple[int, ...], out_fd: int,
                    scratch: Path, own_scratch: bool, marker: str) -> Sandboxed:
    limits = _rlimit_argv(spec, nproc=None)
    tie = shutil.which("setpriv") if sys.platform.startswith("linux") else None
    # like bwrap's --die-with-parent: the command dies with the launching thread
    prefix = [tie, "--pdeathsig=KILL", "--", *limits] if tie else limits
    cgroup, why = _make_cgroup(spec, spec.max_procs)
    try:
        popen = subprocess.Popen([*prefix, *argv], env=env, stdin=subprocess.DEVNULL, stdout=out_fd, stderr=out_fd,
                                 pass_fds=pass_fds, cwd=scratch, start_new_session=True,
                                 preexec_fn=None if limits else _preexec_rlimits(spec))
    except OSError as exc:
        if cgroup:
            cgroup.remove()
        raise InfrastructureError("sandbox", f"cannot start the contestant: {exc}") from exc
    if cgroup:
        # no gate here: the command is still exec'ing its interpreter, and whatever it forked
        # meanwhile is found by the descendant walk and moved too
        try:
            cgroup.add(_descendants(popen.pid))
        except OSError as exc:
            popen.kill()
            popen.wait()
            cgroup.remove()
            raise InfrastructureError("sandbox", f"cannot move the contestant into its cgroup: {exc}") from exc
    top = _stat(popen.pid)
    box = Sandboxed(spec, popen, scratch if own_scratch else None, marker, init=None, top=top, cgroup=cgroup,
                    describe={"tool": "process group (no namespace, same uid)", "uid": os.getuid(),
                              "host_uid": os.getuid(), **_budget_method(cgroup, True, why)})
    box._start_watcher()
    return box


# -- a running sandbox ------------------------------------------------------------------------


class Sandboxed:
    """A running sandbox: its processes, its budget watcher, and how to end it."""

    def __init__(self, spec: SandboxSpec, popen: subprocess.Popen[bytes], own_scratch: Path | None, marker: str, *,
                 init: _Proc | None, top: _Proc | None, cgroup: _Cgroup | None, describe: dict[str, Any]) -> None:
        self.mode = spec.mode
        self.spec = spec
        self._popen = popen
        self._own_scratch = own_scratch
        self._marker = f"{MARKER_ENV}={marker}".encode()
        self._init = init  # bwrap: the namespace's pid 1 (its death ends every process inside)
        self._top = top  # the process running argv
        self._cgroup = cgroup
        self.pid = top.pid if top is not None else (init.pid if init is not None else popen.pid)
        self._known: dict[int, _Proc] = {}
        self._lock = threading.Lock()  # the watcher's measurements
        self._kill_lock = threading.RLock()  # one ending at a time; waiters see it finished
        self._reason: str | None = None
        self._memory = 0
        self._peak = 0
        self._tasks = 0
        self._polls = 0
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None
        self._ended = False
        self._describe = {"mode": self.mode, **describe,
                          "memory_mb": spec.memory_mb, "max_procs": spec.max_procs, "network": spec.network,
                          "isolation": (("pid, network, ipc, uts and mount namespaces, a fresh uid"
                                         if describe.get("uid") != SANDBOX_UID else
                                         "pid, network, ipc, uts, user and mount namespaces")
                                        + "; read-only filesystem" if self.mode == "bwrap" else
                                        "weaker: a process group and rlimits only -- no namespace, same uid, "
                                        "sees the host's processes, network and filesystem")}

    # processes ---------------------------------------------------------------------------

    def _members(self, full_scan: bool = False) -> list[_Proc]:
        """Every live process of the sandbox the launcher can find (bwrap: the
        namespace's pid 1 and all its descendants, which is the namespace)."""
        if self._init is not None:
            if not _alive(self._init):
                return []
            return [p for pid in _descendants(self._init.pid) if (p := _stat(pid)) and p.state not in ("Z", "X")]
        in_cgroup = [p for pid in self._cgroup.pids() if (p := _stat(pid))] if self._cgroup else []
        roots = [p for p in ([self._top] if self._top else []) + list(self._known.values()) + in_cgroup if _alive(p)]
        found: dict[int, _Proc] = {}
        for root in roots:
            for pid in _descendants(root.pid):
                if pid not in found and (p := _stat(pid)) and p.state not in ("Z", "X"):
                    found[pid] = p
        if full_scan and self._top is not None:
            group = {self._top.pgrp, self._top.session} - {os.getpgrp(), os.getsid(0)}  # never the launcher's
            for pid in _all_pids():
                if pid in found or pid == os.getpid():
                    continue
                p = _stat(pid)
                if p is None or p.state in ("Z", "X"):
                    continue
                if p.pgrp in group or p.session in group or _has_marker(pid, self._marker):
                    found.update({q: s for q in _descendants(pid) if (s := _stat(q)) and s.state not in ("Z", "X")})
        self._known = {pid: p for pid, p in found.items()}
        return list(found.values())

    def _sandbox_tasks(self, members: list[_Proc]) -> int:
        """Tasks counted against ``max_procs`` (bwrap's reaper excluded)."""
        init = self._init.pid if self._init is not None else None
        return sum(p.threads for p in members if p.pid != init)

    def _tmpfs_bytes(self) -> int:
        if self._init is None:
            return 0
        used = 0
        for mount in ("tmp", "dev/shm"):
            try:
                st = os.statvfs(f"/proc/{self._init.pid}/root/{mount}")
            except OSError:
                continue
            used += (st.f_blocks - st.f_bfree) * st.f_frsize
        return used

    def _measure(self, full_scan: bool = False) -> tuple[list[_Proc], int]:
        members = self._members(full_scan)
        total = sum(p.rss_bytes for p in members) + self._tmpfs_bytes()
        if total > self.spec.memory_bytes:  # RSS counts shared pages in every process: confirm with PSS
            total = sum(_pss_bytes(p.pid) for p in members) + self._tmpfs_bytes()
        return members, total

    # the watcher -------------------------------------------------------------------------

    def _start_watcher(self) -> None:
        self._watcher = threading.Thread(target=self._watch, name=f"sandbox-watcher-{self.pid}", daemon=True)
        self._watcher.start()

    def _watch(self) -> None:
        while not self._stop.is_set():
            self._check()
            if self._popen.poll() is not None:
                break
            self._stop.wait(POLL_S)

    def _check(self) -> None:
        with self._lock:
            if self._ended:
                return
            self._polls += 1
            members, total = self._measure(full_scan=self._init is None and self._polls % 10 == 1)
            tasks = self._sandbox_tasks(members)
            self._memory, self._tasks = total, tasks
            self._peak = max(self._peak, total)
            reason = self._cgroup.over_budget(self.spec) if self._cgroup else None
            if reason is not None:
                pass
            elif total > self.spec.memory_bytes:
                reason = (f"memory budget exceeded: {total / 2**20:.0f} MB in {len(members)} processes "
                          f"> {self.spec.memory_mb} MB")
            elif tasks >= self.spec.max_procs:
                reason = f"process budget exhausted: {tasks} tasks of {self.spec.max_procs}"
        if reason is not None and self._reason is None:
            self._reason = reason
            self.kill()

    # the interface -----------------------------------------------------------------------

    def poll(self) -> int | None:
        """The exit status of the command once the sandbox is over, else None."""
        rc = self._popen.poll()
        if rc is not None:
            self._end_of_command()
        return rc

    def wait(self, timeout: float | None = None) -> int | None:
        """Wait for the sandbox to end (at most ``timeout`` seconds); its exit status or None."""
        try:
            rc = self._popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        self._end_of_command()
        return rc

    def _end_of_command(self) -> None:
        """The command exited: return only once nothing of the sandbox is left
        (a kill under way in the watcher finishes first).  In process mode kill
        what the command left behind; in bwrap the namespace takes its processes
        with it once its pid 1 has gone."""
        with self._kill_lock:
            if self._ended:
                return
            if self._init is None:
                self._kill_process_members(keep=None)
            else:
                self._await_namespace_end()
            self._finish()

    def _await_namespace_end(self) -> None:
        """The namespace's pid 1 is gone, or a zombie: the kernel has then reaped
        every other process of the namespace (it waits for them before pid 1 exits)."""
        assert self._init is not None
        deadline = time.monotonic() + 10.0
        while _alive(self._init) and time.monotonic() < deadline:
            time.sleep(0.001)
        if _alive(self._init):
            raise InfrastructureError("sandbox", f"the sandbox's pid 1 ({self._init.pid}) survived SIGKILL")

    def kill(self) -> None:
        """Kill every process of the sandbox; returns once none is left."""
        with self._kill_lock:
            if self._ended:
                return
            if self._cgroup is not None:
                self._cgroup.kill()
            if self._init is not None:
                _kill(self._init.pid)  # the kernel kills the rest of the namespace
                _kill(self._popen.pid)
                self._popen.wait()
                self._await_namespace_end()
            else:
                self._kill_process_members(keep=None)
                self._popen.wait()
            self._finish()

    def kill_others(self) -> None:
        """Kill every process of the sandbox except the one running ``argv``
        (between two trials, so nothing a trial started outlives it).  If some
        still appear after repeated rounds (a fork bomb racing the kills) the
        whole sandbox is killed instead."""
        if self._top is None:
            return
        if self._init is not None:
            keep = {self._init.pid, self._top.pid}
            for _ in range(100):
                others = [p for p in self._members() if p.pid not in keep]
                if not others:
                    return
                for p in others:
                    _kill(p.pid)
                time.sleep(0.001)
            self.kill()
        elif not self._kill_process_members(keep=self._top):
            self.kill()

    def _kill_process_members(self, keep: _Proc | None) -> bool:
        """Process mode: SIGKILL the group and every process found, until none is
        found twice in a row.  True when only ``keep`` (if any) is left."""
        quiet = 0
        for _ in range(200):
            if keep is None and self._top is not None and self._top.pgrp != os.getpgrp():
                try:
                    os.killpg(self._top.pgrp, signal.SIGKILL)  # its own group: it leads a new session
                except (ProcessLookupError, PermissionError):
                    pass
            others = [p for p in self._members(full_scan=True)
                      if keep is None or p.pid != keep.pid]
            for p in others:
                _kill(p.pid)
            quiet = 0 if others else quiet + 1
            if quiet >= 2:
                return True
            time.sleep(0.002)
        return False

    def over_budget(self) -> str | None:
        """One line saying which budget the sandbox exceeded (it was then killed), or None."""
        return self._reason

    def memory_bytes(self) -> int:
        """Current memory of all its processes (PSS when near the budget) plus its tmpfs files."""
        if not self._ended:
            self._check()
        return self._memory

    def peak_bytes(self) -> int:
        """The largest :meth:`memory_bytes` the watcher saw."""
        return self._peak

    def describe(self) -> dict[str, Any]:
        """Provenance for the board: mode, tool and version, uid, budget method and sizes."""
        return dict(self._describe)

    def _finish(self) -> None:
        with self._lock:
            if self._ended:
                return
            self._ended = True
        self._stop.set()
        if self._cgroup is not None:
            self._cgroup.kill()  # the command is over: nothing of the sandbox may remain
            self._cgroup.remove()
        if self._own_scratch is not None:
            shutil.rmtree(self._own_scratch, ignore_errors=True)

    def __del__(self) -> None:  # a forgotten sandbox must not keep running
        try:
            if not self._ended and self._popen.poll() is None:
                self.kill()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
