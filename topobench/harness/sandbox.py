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
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InfrastructureError, OptionError
from .cgroup2 import CGROUP_ENV, Cgroup, cgroup_parent
from .numba_cache import THREAD_ENV, numba_cache_dir, prime_numba_cache, seed_numba_cache
from .procfs import Proc, all_pids, alive, children, descendants, has_marker, pss_bytes, read_stat, sigkill

__all__ = ["CGROUP_ENV", "SANDBOXES", "SandboxSpec", "Sandboxed", "available", "launch", "numba_cache_dir",
           "prime_numba_cache", "resolve"]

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


#: how long a round of kills waits for processes it has signalled to die: a SIGKILLed process with a large
#: address space takes a while to go (its memory is freed first), longer on a loaded machine
DYING_S = 5.0


class _Dying:
    """The rounds of a kill loop: SIGKILL whatever is found, until nothing is.  A
    round that finds a process not signalled before counts against the loop's
    limit (a fork bomb racing the kills: then the whole sandbox goes); a round
    that finds only processes already signalled and still dying does not, up to
    :data:`DYING_S`.  Counting those too made a trial killed for its time on a
    loaded machine look like one that killed its own zygote (status ``error``,
    seen in fresh-clone CI runs): the loop gave up on the dying child and
    killed the whole sandbox, zygote and all."""

    def __init__(self, racing_rounds: int) -> None:
        self.signalled: set[tuple[int, int]] = set()
        self.racing, self.racing_rounds = 0, racing_rounds
        self.deadline = time.monotonic() + DYING_S

    def waiting(self) -> bool:
        """Whether the loop goes on: fewer racing rounds than its limit, and time left."""
        return self.racing < self.racing_rounds and time.monotonic() < self.deadline

    def killed(self, procs: list[Proc]) -> None:
        """SIGKILL ``procs`` (this round's finds); a new one makes the round a racing one."""
        if any((p.pid, p.start) not in self.signalled for p in procs):
            self.racing += 1
        for p in procs:
            sigkill(p.pid)
            self.signalled.add((p.pid, p.start))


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


# -- the budget -------------------------------------------------------------------------------


def _make_cgroup(spec: SandboxSpec, overhead: int) -> tuple[Cgroup | None, str]:
    parent, why = cgroup_parent()
    if parent is None:
        return None, why
    try:
        return Cgroup(parent, spec.memory_mb, spec.max_procs, overhead), ""
    except OSError as exc:
        return None, f"cannot create a cgroup under {parent}: {exc.strerror or exc}"


def _budget_method(cgroup: Cgroup | None, rlimits: bool, why: str) -> dict[str, str]:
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
            if any(_under(folder, b) for b in bound):
                return  # the rest of the way is inside a folder bound back already
            if folder not in made:
                made.add(folder)
                out.extend(["--perms", "0755", "--dir", folder])

    for path in sorted(needed):
        if not any(_under(path, h) for h in hidden) or any(_under(path, b) for b in bound):
            continue
        lead_to(path)
        out.extend(["--ro-bind", path, path])
        bound.append(path)
    lead_to(str(scratch))
    out.extend(["--bind", str(scratch), str(scratch)])  # last: it may lie inside a read-only one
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


SCRATCH_PREFIX = "topobench-sandbox-"
_SCRATCH_LOCKS: dict[Path, int] = {}
_SWEPT = threading.Event()


def _new_scratch() -> Path:
    """A fresh private scratch folder in the temporary folder, marked in use by
    an ``flock`` on a sibling ``.lock`` file held until :func:`_drop_scratch`.
    The first call in a process removes the folders of launchers that died
    without cleaning up (their lock is free), whichever process they were."""
    import fcntl

    tmp = Path(tempfile.gettempdir())
    if not _SWEPT.is_set():
        _SWEPT.set()
        for lock in tmp.glob(f"{SCRATCH_PREFIX}*.lock"):
            try:
                fd = os.open(lock, os.O_RDONLY)
            except OSError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # a live launcher holds it
            finally:
                os.close(fd)
            shutil.rmtree(lock.with_suffix(""), ignore_errors=True)
            lock.unlink(missing_ok=True)
    while True:
        # the lock first: a sweeper that wins the race for it deletes only a folder not yet made
        fd, name = tempfile.mkstemp(prefix=SCRATCH_PREFIX, suffix=".lock")
        fcntl.flock(fd, fcntl.LOCK_EX)
        path = Path(name[: -len(".lock")])
        try:
            path.mkdir(mode=0o700)
        except FileExistsError:
            os.close(fd)
            os.unlink(name)
            continue
        _SCRATCH_LOCKS[path.resolve()] = fd
        return path


def _drop_scratch(path: Path) -> None:
    """Remove a folder made by :func:`_new_scratch`, and its lock."""
    shutil.rmtree(path, ignore_errors=True)
    fd = _SCRATCH_LOCKS.pop(path, None)
    if fd is not None:
        path.with_name(path.name + ".lock").unlink(missing_ok=True)
        os.close(fd)


def launch(argv: list[str], spec: SandboxSpec, *, env: dict[str, str], pass_fds: tuple[int, ...] = (),
           output_path: str, scratch: str | None = None, ro_paths: tuple[str, ...] = ()) -> Sandboxed:
    """Start ``argv`` (``argv[0]`` is a Python executable) in the sandbox ``spec``.

    stdin is ``/dev/null``; stdout and stderr of every process inside go to
    ``output_path`` (truncated); ``pass_fds`` stay open with their numbers.  The
    working directory and ``TMPDIR`` are ``scratch``, the only writable folder
    besides the private tmpfs ``/tmp`` (created, and removed once the sandbox is
    over, when None -- if the launcher dies first, by the next process's first
    launch; a given folder is made the sandbox uid's and kept).  In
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
    scratch_dir = (_new_scratch() if scratch is None else Path(scratch)).resolve()
    try:
        scratch_dir.mkdir(parents=True, exist_ok=True)
        os.chmod(scratch_dir, 0o700)
        if uid is not None:
            os.chown(scratch_dir, uid, uid)
        marker = uuid.uuid4().hex
        full_env = {**THREAD_ENV, **env, "TMPDIR": str(scratch_dir), MARKER_ENV: marker}
        extra: dict[str, str] = {}
        if spec.mode == "bwrap":
            cache, extra["numba_cache"] = seed_numba_cache(scratch_dir, uid, argv[0])
            full_env["NUMBA_CACHE_DIR"] = str(cache)
            full_env["HOME"] = str(scratch_dir)
        out_fd = os.open(output_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
    except OSError as exc:
        if own_scratch:
            _drop_scratch(scratch_dir)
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
            _drop_scratch(scratch_dir)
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
    cgroup, why = _make_cgroup(spec, overhead=2)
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
            cgroup.add([popen.pid, *descendants(init_pid)])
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
    init = read_stat(init_pid)
    top = None
    deadline = time.monotonic() + 10.0
    while init is not None and top is None and popen.poll() is None and time.monotonic() < deadline:
        kids = children(init_pid)
        top = read_stat(kids[0]) if kids else None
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
    cgroup, why = _make_cgroup(spec, overhead=0)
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
            cgroup.add(descendants(popen.pid))
        except OSError as exc:
            popen.kill()
            popen.wait()
            cgroup.remove()
            raise InfrastructureError("sandbox", f"cannot move the contestant into its cgroup: {exc}") from exc
    top = read_stat(popen.pid)
    box = Sandboxed(spec, popen, scratch if own_scratch else None, marker, init=None, top=top, cgroup=cgroup,
                    describe={"tool": "process group (no namespace, same uid)", "uid": os.getuid(),
                              "host_uid": os.getuid(), **_budget_method(cgroup, True, why)})
    box._start_watcher()
    return box


# -- a running sandbox ------------------------------------------------------------------------


class Sandboxed:
    """A running sandbox: its processes, its budget watcher, and how to end it."""

    def __init__(self, spec: SandboxSpec, popen: subprocess.Popen[bytes], own_scratch: Path | None, marker: str, *,
                 init: Proc | None, top: Proc | None, cgroup: Cgroup | None, describe: dict[str, Any]) -> None:
        self.mode = spec.mode
        self.spec = spec
        self._popen = popen
        self._own_scratch = own_scratch
        self._marker = f"{MARKER_ENV}={marker}".encode()
        self._init = init  # bwrap: the namespace's pid 1 (its death ends every process inside)
        self._top = top  # the process running argv
        self._cgroup = cgroup
        self.pid = top.pid if top is not None else (init.pid if init is not None else popen.pid)
        self._known: dict[int, Proc] = {}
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

    def _members(self, full_scan: bool = False) -> list[Proc]:
        """Every live process of the sandbox the launcher can find (bwrap: the
        namespace's pid 1 and all its descendants, which is the namespace)."""
        if self._init is not None:
            if not alive(self._init):
                return []
            return [p for pid in descendants(self._init.pid) if (p := read_stat(pid)) and p.state not in ("Z", "X")]
        in_cgroup = [p for pid in self._cgroup.pids() if (p := read_stat(pid))] if self._cgroup else []
        roots = [p for p in ([self._top] if self._top else []) + list(self._known.values()) + in_cgroup if alive(p)]
        found: dict[int, Proc] = {}
        for root in roots:
            for pid in descendants(root.pid):
                if pid not in found and (p := read_stat(pid)) and p.state not in ("Z", "X"):
                    found[pid] = p
        if full_scan and self._top is not None:
            group = {self._top.pgrp, self._top.session} - {os.getpgrp(), os.getsid(0)}  # never the launcher's
            for pid in all_pids():
                if pid in found or pid == os.getpid():
                    continue
                p = read_stat(pid)
                if p is None or p.state in ("Z", "X") or p.start < self._top.start:
                    continue  # gone, or older than the sandbox: not one of its processes
                if p.pgrp in group or p.session in group or has_marker(pid, self._marker):
                    found.update({q: s for q in descendants(pid) if (s := read_stat(q)) and s.state not in ("Z", "X")})
        self._known = {pid: p for pid, p in found.items()}
        return list(found.values())

    def _sandbox_tasks(self, members: list[Proc]) -> int:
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

    def _measure(self, full_scan: bool = False) -> tuple[list[Proc], int]:
        members = self._members(full_scan)
        total = sum(p.rss_bytes for p in members) + self._tmpfs_bytes()
        if total > self.spec.memory_bytes:  # RSS counts shared pages in every process: confirm with PSS
            total = sum(pss_bytes(p.pid) for p in members) + self._tmpfs_bytes()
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
            reason = self._cgroup.over_budget() if self._cgroup else None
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
                self._kill_process_members()
            else:
                self._await_namespace_end()
            self._finish()

    def _await_namespace_end(self) -> None:
        """The namespace's pid 1 is gone, or a zombie: the kernel has then reaped
        every other process of the namespace (it waits for them before pid 1 exits)."""
        assert self._init is not None
        deadline = time.monotonic() + 10.0
        while alive(self._init) and time.monotonic() < deadline:
            time.sleep(0.001)
        if alive(self._init):
            raise InfrastructureError("sandbox", f"the sandbox's pid 1 ({self._init.pid}) survived SIGKILL")

    def kill(self) -> None:
        """Kill every process of the sandbox; returns once none is left."""
        with self._kill_lock:
            if self._ended:
                return
            if self._cgroup is not None:
                self._cgroup.kill()
            if self._init is not None:
                sigkill(self._init.pid)  # the kernel kills the rest of the namespace
                sigkill(self._popen.pid)
                self._popen.wait()
                self._await_namespace_end()
            else:
                self._kill_process_members()
                self._popen.wait()
            self._finish()

    def command_children(self) -> list[Proc]:
        """The live children of the process running ``argv`` (host pids)."""
        if self._top is None or not alive(self._top):
            return []
        return [p for pid in children(self._top.pid) if (p := read_stat(pid)) and p.state not in ("Z", "X")]

    def kill_others(self, spare: int | None = None) -> bool:
        """Kill every process of the sandbox except the one running ``argv`` and
        ``spare`` (a host pid: a child that goes on to run another trial) — between
        two trials, so nothing a trial started outlives it.  If some still appear
        after repeated rounds (a fork bomb racing the kills) the whole sandbox is
        killed instead, and the answer is False."""
        if self._top is None:
            return True
        keep = {self._top.pid} | ({spare} if spare is not None else set())
        if self._init is not None:
            keep.add(self._init.pid)
            dying = _Dying(racing_rounds=100)
            while dying.waiting():
                others = [p for p in self._members() if p.pid not in keep]
                if not others:
                    return True
                dying.killed(others)
                time.sleep(0.001)
        elif self._kill_process_members(keep=frozenset(keep)):
            return True
        self.kill()
        return False

    def _kill_process_members(self, keep: frozenset[int] = frozenset()) -> bool:
        """Process mode: SIGKILL the group and every process found, until none is
        found twice in a row.  True when only the processes ``keep`` (if any) are left."""
        quiet = 0
        dying = _Dying(racing_rounds=200)
        while dying.waiting():
            if not keep and self._top is not None and self._top.pgrp != os.getpgrp():
                try:
                    os.killpg(self._top.pgrp, signal.SIGKILL)  # its own group: it leads a new session
                except (ProcessLookupError, PermissionError):
                    pass
            others = [p for p in self._members(full_scan=True) if p.pid not in keep]
            dying.killed(others)
            quiet = 0 if others else quiet + 1
            if quiet >= 2:
                return True
            time.sleep(0.002)
        return False

    def over_budget(self, now: bool = False) -> str | None:
        """One line saying which budget the sandbox exceeded (it was then killed), or None.

        ``now``: measure first instead of relying on the watcher's last poll —
        a trial that forked to its limit and ended before the next poll is still
        over budget at its end (its processes are still there)."""
        if now and not self._ended:
            self._check()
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
            _drop_scratch(self._own_scratch)

    def __del__(self) -> None:  # a forgotten sandbox must not keep running
        try:
            if not self._ended and self._popen.poll() is None:
                self.kill()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
