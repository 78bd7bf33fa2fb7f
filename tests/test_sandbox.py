"""The contestant sandbox, exercised with real child programs.

Every test starts small Python programs through :func:`sandbox.launch` and
checks the process table (``/proc``) for what they left behind: each program
carries a unique token on its command line, which forked children inherit.

bwrap tests skip when bwrap is missing on a developer's machine, but fail in
CI (``CI`` set), where ``.ci/run`` installs the ``bubblewrap`` package.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest

from topobench.errors import InfrastructureError, OptionError
from topobench.harness import sandbox
from topobench.harness.cgroup2 import cgroup_parent
from topobench.harness.sandbox import SandboxSpec

MODES = ["bwrap", "process"]
MB = 1024 * 1024


def require(mode: str) -> None:
    if mode == "bwrap" and "bwrap" not in sandbox.available():
        problem = sandbox._bwrap_problem()
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the bwrap sandbox tests, but {problem}")
        pytest.skip(f"bwrap sandbox unavailable here: {problem}")


def pids_with(token: str, *, programs_only: bool = False) -> list[int]:
    """Live processes whose command line holds ``token`` (zombies have none);
    ``programs_only`` leaves out the bwrap processes around the program."""
    found = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/cmdline", "rb") as f:
                cmdline = f.read()
        except OSError:
            continue
        if token.encode() in cmdline and not (programs_only and cmdline.split(b"\0")[0].endswith(b"bwrap")):
            found.append(int(name))
    return found


def eventually(check: Callable[[], object], timeout: float = 20.0) -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := check():
            return value
        time.sleep(0.02)
    raise AssertionError(f"condition not met within {timeout} s: {check}")


class Run:
    """One sandboxed ``python -c code token`` and its output file."""

    def __init__(self, tmp_path: Path, mode: str, code: str, *, memory_mb: int = 600, max_procs: int = 64,
                 pass_fds: tuple[int, ...] = (), args: tuple[str, ...] = ()) -> None:
        self.token = f"sbx-{uuid.uuid4().hex}"
        self.output = tmp_path / f"{self.token}.out"
        self.scratch = tmp_path / "scratch"
        spec = SandboxSpec(mode, memory_mb=memory_mb, max_procs=max_procs)
        self.box = sandbox.launch([sys.executable, "-c", textwrap.dedent(code), self.token, *args], spec,
                                  env={"PATH": os.environ["PATH"]}, pass_fds=pass_fds,
                                  output_path=str(self.output), scratch=str(self.scratch))

    def text(self) -> str:
        return self.output.read_text()

    def wait_for(self, line: str, timeout: float = 20.0) -> None:
        eventually(lambda: line in self.text() or self.box.poll() is not None, timeout)
        assert line in self.text(), self.text()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.box.kill()


# -- choosing a sandbox -----------------------------------------------------------------------


def test_unknown_mode_is_an_option_error() -> None:
    with pytest.raises(OptionError, match="unknown sandbox 'docker': choose one of auto, bwrap, process"):
        sandbox.resolve("docker")


def test_missing_bwrap_names_the_package_and_auto_falls_back(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sandbox, "_bwrap_exe", lambda: None)
    sandbox._bwrap_problem.cache_clear()
    try:
        with pytest.raises(OptionError, match=r"sandbox 'bwrap' is not available: .*apt-get install -y bubblewrap"):
            sandbox.resolve("bwrap")
        assert sandbox.available() == ["process"]
        assert sandbox.resolve("auto") == "process"
    finally:
        sandbox._bwrap_problem.cache_clear()


def test_auto_is_the_strongest_available() -> None:
    require("bwrap")
    assert sandbox.available() == ["bwrap", "process"]
    assert sandbox.resolve("auto") == "bwrap"


@pytest.mark.parametrize("field,value", [("memory_mb", 0), ("max_procs", -1), ("file_mb", True)])
def test_spec_rejects_non_positive_budgets(field: str, value: object) -> None:
    with pytest.raises(OptionError, match=f"sandbox {field} must be a positive integer"):
        SandboxSpec("process", **{"memory_mb": 100, field: value})  # type: ignore[arg-type]


def test_spec_needs_a_resolved_mode() -> None:
    with pytest.raises(OptionError, match="resolved to bwrap or process, not 'auto'"):
        SandboxSpec("auto", memory_mb=100)


@pytest.mark.parametrize("mode", MODES)
def test_describe_names_the_mode_and_budget_method(tmp_path: Path, mode: str) -> None:
    require(mode)
    with Run(tmp_path, mode, "pass") as run:
        assert run.box.wait(20) == 0
        info = run.box.describe()
    assert info["mode"] == mode and info["memory_mb"] == 600 and info["max_procs"] == 64
    assert info["budget"] == ("cgroup-v2+rlimits+watcher" if cgroup_parent()[0] else "rlimits+watcher")
    if mode == "bwrap":
        assert info["tool"].startswith("bubblewrap ") and info["uid"] != 0 and info["host_uid"] != 0
        assert info["numba_cache"] == "primed"
    else:
        assert info["isolation"].startswith("weaker: ") and "same uid" in info["isolation"]


@pytest.mark.parametrize("mode,tasks", [("bwrap", 18), ("process", 16)])
def test_a_delegated_cgroup_v2_gets_the_budget(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str,
                                               tasks: int) -> None:
    """A plain folder stands in for a delegated cgroup v2 (these machines have
    none): this checks what the sandbox writes there and how it reads the
    kernel's verdict, not the kernel's enforcement.  In bwrap the pids budget
    also covers bwrap itself and its reaper (2 tasks)."""
    require(mode)
    fake = tmp_path / "cgroup"
    fake.mkdir()
    (fake / "cgroup.subtree_control").write_text("cpu memory pids\n")
    monkeypatch.setenv(sandbox.CGROUP_ENV, str(fake))
    with Run(tmp_path, mode, "import time; time.sleep(30)", memory_mb=300, max_procs=16) as run:
        (child,) = fake.glob("topobench-sandbox-*")
        assert (child / "memory.max").read_text() == f"{300 * MB}\n"
        assert (child / "pids.max").read_text() == f"{tasks}\n"
        moved = int((child / "cgroup.procs").read_text())
        assert moved in pids_with(run.token)  # the last process moved in is the sandbox's
        info = run.box.describe()
        assert info["budget"] == "cgroup-v2+rlimits+watcher" and info["cgroup"] == str(child)
        assert run.box.over_budget() is None
        (child / "memory.events").write_text("low 0\nhigh 0\nmax 4\noom 1\noom_kill 1\n")
        eventually(run.box.over_budget)
        assert run.box.over_budget() == ("memory budget exceeded: the cgroup reached memory.max = 300 MB "
                                         "(kernel OOM kill)")
        assert run.box.wait(10) is not None
    assert pids_with(run.token) == []
    assert (child / "cgroup.kill").read_text() == "1\n"


def test_without_memory_and_pids_controllers_the_cgroup_is_not_used(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    fake = tmp_path / "cgroup"
    fake.mkdir()
    (fake / "cgroup.subtree_control").write_text("cpu io\n")
    monkeypatch.setenv(sandbox.CGROUP_ENV, str(fake))
    with Run(tmp_path, "process", "pass") as run:
        assert run.box.wait(20) == 0
        info = run.box.describe()
    assert info["budget"] == "rlimits+watcher"
    assert info["budget_note"] == f"cgroup v2 at {fake} does not hand out the memory and pids controllers"
    assert list(fake.iterdir()) == [fake / "cgroup.subtree_control"]


# -- no survivor ------------------------------------------------------------------------------

ESCAPERS = """
import os, sys, time
if os.fork() == 0:                      # a child in a session of its own
    os.setsid(); time.sleep(60); os._exit(0)
if os.fork() == 0:                      # a classic daemon: fork, setsid, fork, exit
    os.setsid()
    if os.fork() == 0:
        time.sleep(60); os._exit(0)
    os._exit(0)
time.sleep(0.3)
print("spawned", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("mode", MODES)
def test_kill_leaves_no_setsid_or_double_forked_survivor(tmp_path: Path, mode: str) -> None:
    require(mode)
    run = Run(tmp_path, mode, ESCAPERS)
    run.wait_for("spawned")
    # the program, the setsid child, the daemon (once its parent has exited)
    eventually(lambda: len(pids_with(run.token, programs_only=True)) == 3)
    run.box.kill()
    assert pids_with(run.token) == []
    assert run.box.poll() is not None


@pytest.mark.parametrize("mode", MODES)
def test_processes_left_behind_die_when_the_command_exits(tmp_path: Path, mode: str) -> None:
    require(mode)
    code = ESCAPERS.rsplit("time.sleep(60)", 1)[0]  # the command exits at once
    run = Run(tmp_path, mode, code)
    assert run.box.wait(20) == 0
    assert "spawned" in run.text()
    assert pids_with(run.token) == []


@pytest.mark.parametrize("mode", MODES)
def test_kill_others_keeps_only_the_command(tmp_path: Path, mode: str) -> None:
    require(mode)
    with Run(tmp_path, mode, ESCAPERS) as run:
        run.wait_for("spawned")
        top = run.box.pid
        run.box.kill_others()
        assert pids_with(run.token, programs_only=True) == [top]
        assert run.box.poll() is None


@pytest.mark.parametrize("mode", MODES)
def test_kill_others_waits_for_a_process_still_dying(tmp_path: Path, mode: str, monkeypatch) -> None:
    """A SIGKILLed process with a large address space takes a while to go (longer on
    a loaded machine).  Rounds that find only processes already signalled are
    not a fork bomb racing the kills: the sandbox, its command included, lives on
    (counting them, the loop gave up after 100 or 200 rounds and killed it all:
    a trial killed for its time then looked like one that killed its zygote)."""
    require(mode)
    ghost = sandbox.Proc(pid=2**22 + 7, ppid=1, pgrp=1, session=1, state="R", threads=1, rss_bytes=0, start=1)
    with Run(tmp_path, mode, ESCAPERS) as run:
        run.wait_for("spawned")
        real_members, real_kill = run.box._members, sandbox.sigkill
        rounds = {"n": 0}

        def members(full_scan: bool = False) -> list:
            rounds["n"] += 1
            return real_members(full_scan) + ([ghost] if rounds["n"] <= 400 else [])  # dying for 400 rounds

        monkeypatch.setattr(run.box, "_members", members)
        monkeypatch.setattr(sandbox, "sigkill", lambda pid, *sig: None if pid == ghost.pid else real_kill(pid, *sig))
        # the 400 rounds are counted, not timed: a loaded machine took over DYING_S for them (a fresh-clone CI run)
        monkeypatch.setattr(sandbox, "DYING_S", 120.0)
        assert run.box.kill_others() is True
        assert rounds["n"] > 400 and run.box.poll() is None
        assert pids_with(run.token, programs_only=True) == [run.box.pid]


@pytest.mark.parametrize("mode", MODES)
def test_a_fork_bomb_is_stopped_by_the_process_budget(tmp_path: Path, mode: str) -> None:
    require(mode)
    code = """
    import os, sys, time
    for i in range(12):
        try:
            if os.fork() == 0:
                time.sleep(60); os._exit(0)
        except OSError as exc:
            print("fork refused:", exc, flush=True)
    print("forked", flush=True)
    time.sleep(60)
    """
    run = Run(tmp_path, mode, code, max_procs=8)
    assert run.box.wait(20) is not None
    assert run.box.over_budget() is not None and run.box.over_budget().startswith("process budget exhausted: ")
    assert pids_with(run.token) == []
    if mode == "bwrap":
        assert "fork refused" in run.text()  # the kernel refused the 9th, before the watcher killed them


# -- one memory budget ------------------------------------------------------------------------

MEMORY = """
import os, sys, time
n = int(sys.argv[2])
for i in range(n):
    if os.fork() == 0:
        block = b"x" * (300 * 1024 * 1024)   # written, so resident
        print("touched", flush=True)
        time.sleep(30); os._exit(0)
time.sleep(30)
"""


@pytest.mark.parametrize("mode", MODES)
def test_three_children_of_300_mb_exceed_a_600_mb_budget(tmp_path: Path, mode: str) -> None:
    require(mode)
    run = Run(tmp_path, mode, MEMORY, memory_mb=600, args=("3",))
    assert run.box.wait(30) is not None
    reason = run.box.over_budget()
    assert reason is not None and reason.startswith("memory budget exceeded: ") and reason.endswith("> 600 MB")
    assert run.box.peak_bytes() > 600 * MB
    assert pids_with(run.token) == []


@pytest.mark.parametrize("mode", MODES)
def test_one_child_of_300_mb_fits_a_600_mb_budget(tmp_path: Path, mode: str) -> None:
    require(mode)
    with Run(tmp_path, mode, MEMORY, memory_mb=600, args=("1",)) as run:
        run.wait_for("touched")
        eventually(lambda: run.box.memory_bytes() > 300 * MB)
        time.sleep(3 * sandbox.POLL_S)
        assert run.box.over_budget() is None
        assert run.box.poll() is None
        assert 300 * MB < run.box.peak_bytes() < 600 * MB


def test_bwrap_counts_files_in_its_tmpfs_mounts(tmp_path: Path) -> None:
    """Files in /tmp and /dev/shm are memory no process maps: they count too."""
    require("bwrap")
    code = """
    import time
    for folder in ("/tmp", "/dev/shm"):
        with open(f"{folder}/fill", "wb") as f:
            f.write(b"x" * (200 * 1024 * 1024))
    print("filled", flush=True)
    time.sleep(30)
    """
    run = Run(tmp_path, "bwrap", code, memory_mb=300)
    assert run.box.wait(30) is not None
    reason = run.box.over_budget()
    assert reason is not None and reason.startswith("memory budget exceeded: ")
    assert pids_with(run.token) == []


# -- what a contestant sees -------------------------------------------------------------------

PROBE = """
import json, os, socket, sys
launcher, port, outside, home = int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
seen = {"uid": os.getuid(), "euid": os.geteuid(), "pids": sorted(int(p) for p in os.listdir("/proc") if p.isdigit()),
        "interfaces": [name for _, name in socket.if_nameindex()]}
def fails(action):
    try:
        action()
    except OSError as exc:
        return type(exc).__name__
    return False
seen["cmdline"] = fails(lambda: open(f"/proc/{launcher}/cmdline").read())
seen["mem"] = fails(lambda: open(f"/proc/{launcher}/mem", "rb").read(1))
seen["connect"] = fails(lambda: socket.create_connection(("127.0.0.1", port), timeout=2))
seen["write_cwd_parent"] = fails(lambda: open(os.path.join(os.path.dirname(os.getcwd()), "x"), "w"))
seen["write_python"] = fails(lambda: open(os.path.join(os.path.dirname(sys.executable), "x"), "w"))
seen["write_etc"] = fails(lambda: open("/etc/topobench-x", "w"))
seen["shadow"] = fails(lambda: open("/etc/shadow").read(1)) if os.path.exists("/etc/shadow") else "absent"
seen["write_home"] = fails(lambda: open(os.path.join(home, "topobench-x"), "w"))
seen["home_listing"] = sorted(os.listdir(home)) if os.path.isdir(home) else None
seen["host_tmp_visible"] = os.path.exists(outside)
seen["write_tmp"] = fails(lambda: open("/tmp/x", "w").write("ok"))
seen["write_scratch"] = fails(lambda: open("scratch-file", "w").write("ok"))
seen["cwd"] = os.getcwd()
print(json.dumps(seen), flush=True)
"""


def test_bwrap_hides_processes_network_and_filesystem(tmp_path: Path) -> None:
    require("bwrap")
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    outside = tmp_path / "host-only"
    outside.write_text("secret")
    try:
        with Run(tmp_path, "bwrap", PROBE, args=(str(os.getpid()), str(listener.getsockname()[1]),
                                                str(outside), str(Path.home()))) as run:
            assert run.box.wait(30) == 0, run.text()
            seen = json.loads(run.text().strip().splitlines()[-1])
    finally:
        listener.close()
    assert seen["uid"] != 0 and seen["euid"] != 0
    assert seen["shadow"] in ("PermissionError", "absent")  # even when the launcher is root
    assert os.getpid() not in seen["pids"] and max(seen["pids"]) < 10  # only the sandbox's few processes
    assert seen["cmdline"] and seen["mem"]  # the launcher cannot even be named
    assert seen["connect"] == "ConnectionRefusedError"  # 127.0.0.1 is the sandbox's own loopback
    assert seen["interfaces"] == ["lo"]
    assert seen["write_cwd_parent"] and seen["write_python"] and seen["write_etc"] and seen["write_home"]
    if not str(Path.home()).startswith("/tmp"):  # the launcher's home is hidden but for what Python needs
        needed = {Path(p).relative_to(Path.home()).parts[0] for p in sandbox._python_paths(sys.executable)
                  if sandbox._under(p, str(Path.home()))}
        assert seen["home_listing"] == sorted(needed)
    assert seen["host_tmp_visible"] is False
    assert seen["write_tmp"] is False and seen["write_scratch"] is False
    assert seen["cwd"] == str((tmp_path / "scratch").resolve())
    assert (tmp_path / "scratch" / "scratch-file").read_text() == "ok"


def test_bwrap_binds_back_the_pythonpath_and_ro_paths_under_hidden_folders(tmp_path: Path) -> None:
    """A plugin pip-installed with ``--target`` under /tmp (as the tests do) and
    a data folder named in ``ro_paths`` are readable, and only readable; a
    scratch folder inside the data folder is still writable.  (A folder bound
    back keeps its permissions: pytest's 0700 ``tmp_path`` itself would be
    closed to the sandbox uid.)"""
    require("bwrap")
    lib, data = tmp_path / "lib", tmp_path / "data"
    lib.mkdir()
    data.mkdir()
    (lib / "tb_sbx_probe.py").write_text("VALUE = 42\n")
    (data / "table.txt").write_text("7\n")
    (data / "table.txt").chmod(0o666)  # writable by anyone: only the read-only bind stops the write
    code = """
    import sys, tb_sbx_probe
    print(tb_sbx_probe.VALUE, open(sys.argv[2]).read().strip(), flush=True)
    try:
        open(sys.argv[2], "a")
    except OSError as exc:
        print(exc.strerror.replace(" ", "-"), flush=True)
    open("in-scratch", "w").write("ok")
    print("scratch-ok", flush=True)
    """
    token = f"sbx-{uuid.uuid4().hex}"
    box = sandbox.launch([sys.executable, "-c", textwrap.dedent(code), token, str(data / "table.txt")],
                         SandboxSpec("bwrap", memory_mb=300), env={"PYTHONPATH": str(lib)},
                         output_path=str(tmp_path / "out"), scratch=str(data / "scratch"),  # inside a read-only one
                         ro_paths=(str(data),))
    assert box.wait(30) == 0, (tmp_path / "out").read_text()
    assert (tmp_path / "out").read_text().split() == ["42", "7", "Read-only-file-system", "scratch-ok"]


def test_process_mode_writes_in_its_scratch_folder(tmp_path: Path) -> None:
    with Run(tmp_path, "process", "open('scratch-file', 'w').write('ok')") as run:
        assert run.box.wait(20) == 0, run.text()
    assert (tmp_path / "scratch" / "scratch-file").read_text() == "ok"


KILLPG = """
import os, signal, sys
sandbox_code = sys.argv[1]
from topobench.harness import sandbox
box = sandbox.launch([sys.executable, "-c", sandbox_code, sys.argv[4]], sandbox.SandboxSpec(sys.argv[2], memory_mb=300),
                     env={"PATH": os.environ["PATH"]}, output_path=sys.argv[3])
print("sandbox ended", box.wait(30), flush=True)
"""


@pytest.mark.parametrize("mode,attack", [("bwrap", "os.killpg(os.getpgid(0), signal.SIGKILL)"),
                                         ("bwrap", "os.kill(-1, signal.SIGKILL)"),
                                         ("process", "os.killpg(os.getpgid(0), signal.SIGKILL)")])
def test_killing_its_process_group_kills_only_the_sandbox(tmp_path: Path, mode: str, attack: str) -> None:
    """Run in a launcher process of its own, so a failure cannot take pytest down.
    (``kill(-1)`` is tried only in bwrap: in the process sandbox it would reach
    every process of the uid, which is the documented weakness of that mode.)"""
    require(mode)
    token = f"sbx-{uuid.uuid4().hex}"
    code = f"import os, signal, time\nif os.fork() == 0:\n    time.sleep(30)\n{attack}\ntime.sleep(2)\n"
    done = subprocess.run([sys.executable, "-c", KILLPG, code, mode, str(tmp_path / "out"), token],
                          capture_output=True, text=True, timeout=60, start_new_session=True)
    assert done.returncode == 0, done.stderr  # the launcher lived to report
    assert done.stdout.split()[:2] == ["sandbox", "ended"] and done.stdout.split()[2] != "None"
    assert pids_with(token) == []


LAUNCHER = """
import os, sys, time
from topobench.harness import sandbox
box = sandbox.launch([sys.executable, "-c", "import time; time.sleep(60)", sys.argv[2]],
                     sandbox.SandboxSpec(sys.argv[1], 300), env={}, output_path=sys.argv[3])
print("launched", box._own_scratch, flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("mode", MODES)
def test_the_sandbox_dies_with_its_launcher(tmp_path: Path, mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Nothing keeps running, and the scratch folder the dead launcher could
    not remove goes at the next process's first launch (its lock is free).
    The launcher and this test use a temporary folder of their own: the first
    launch of any other test's process sweeps the shared one, and in a
    parallel run it could take the dead launcher's folder before this test
    looked."""
    require(mode)
    token = f"sbx-{uuid.uuid4().hex}"
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER, mode, token, str(tmp_path / "out")],
                                stdout=subprocess.PIPE, text=True, start_new_session=True,
                                env={**os.environ, "TMPDIR": str(tmp)})
    try:
        assert launcher.stdout is not None
        said, scratch = launcher.stdout.readline().split()
        assert said == "launched" and Path(scratch).is_dir() and Path(scratch).parent == tmp
        assert pids_with(token, programs_only=True)
    finally:
        launcher.kill()
        launcher.wait()
    eventually(lambda: pids_with(token) == [])
    assert Path(scratch).is_dir()
    monkeypatch.setattr(sandbox, "_SWEPT", threading.Event())  # as in a fresh process
    box = sandbox.launch([sys.executable, "-c", "pass"], SandboxSpec("process", memory_mb=300), env={},
                         output_path=str(tmp_path / "next"))  # a scratch folder of its own: the sweep runs
    assert box.wait(20) == 0
    assert not Path(scratch).exists() and not Path(scratch + ".lock").exists()


@pytest.mark.parametrize("mode", MODES)
def test_pass_fds_keep_their_numbers(tmp_path: Path, mode: str) -> None:
    require(mode)
    r, w = os.pipe()
    os.set_inheritable(w, False)
    high = os.dup2(w, 57, inheritable=False)
    os.close(w)
    try:
        with Run(tmp_path, mode, "import os; os.write(57, b'through fd 57'); os.close(57)", pass_fds=(high,)) as run:
            os.close(high)
            assert run.box.wait(20) == 0, run.text()
            assert os.read(r, 100) == b"through fd 57"
    finally:
        os.close(r)


@pytest.mark.parametrize("mode", MODES)
def test_output_of_every_process_lands_in_output_path(tmp_path: Path, mode: str) -> None:
    require(mode)
    code = """
    import os, subprocess, sys
    print("from the command", flush=True)
    if os.fork() == 0:
        print("from a forked child", flush=True); os._exit(0)
    os.wait()
    subprocess.run(["sh", "-c", "echo from a shell >&2"])
    print("to stderr", file=sys.stderr, flush=True)
    """
    with Run(tmp_path, mode, code) as run:
        assert run.box.wait(20) == 0
        lines = set(run.text().splitlines())
    assert {"from the command", "from a forked child", "from a shell", "to stderr"} <= lines


@pytest.mark.parametrize("mode", MODES)
def test_output_stops_at_the_file_size_limit(tmp_path: Path, mode: str) -> None:
    """A printing loop cannot fill the disk: writing past ``file_mb`` fails
    (Python ignores SIGXFSZ, so it sees EFBIG and exits 120 when it cannot
    flush its output)."""
    require(mode)
    token = f"sbx-{uuid.uuid4().hex}"
    out = tmp_path / "out"
    box = sandbox.launch([sys.executable, "-c", "import sys\nwhile True: sys.stdout.write('x' * 65536)", token],
                         SandboxSpec(mode, memory_mb=300, file_mb=1), env={}, output_path=str(out))
    assert box.wait(30) == 120
    assert out.stat().st_size == 1024 * 1024


def test_bwrap_loads_the_primed_numba_cache(tmp_path: Path) -> None:
    """The kernels run inside the read-only sandbox from a copy of the cache
    primed outside (numba refuses a read-only cache folder)."""
    require("bwrap")
    code = """
    import os, sys
    cache = os.environ["NUMBA_CACHE_DIR"]
    before = sum(len(files) for _, _, files in os.walk(cache))
    from topobench.plugins import load_registry
    from topobench.protocols import TrialSpec
    from topobench.harness.trial import run_trial
    out = run_trial(TrialSpec(world="ci-tiny:2", strategy="lbe", manager="hma", manager_options={"n": 4},
                              stop="steps:30"), load_registry(entry_points=[]))
    after = sum(len(files) for _, _, files in os.walk(cache))
    print("cache", cache.startswith(os.getcwd()), before > 0, before == after, out.result.status, flush=True)
    """
    with Run(tmp_path, "bwrap", code, memory_mb=2048) as run:
        assert run.box.wait(120) == 0, run.text()
    assert run.text().splitlines()[-1] == "cache True True True ok"


def test_wait_times_out_and_kill_reports_a_signal(tmp_path: Path) -> None:
    with Run(tmp_path, "process", "import time; time.sleep(30)") as run:
        assert run.box.wait(0.2) is None
        run.box.kill()
        assert run.box.wait(5) == -signal.SIGKILL


def test_a_sandbox_that_cannot_start_is_an_infrastructure_error(tmp_path: Path) -> None:
    with pytest.raises(InfrastructureError, match="cannot prepare the sandbox") as err:
        sandbox.launch([sys.executable, "-c", "pass"], SandboxSpec("process", memory_mb=100), env={},
                       output_path=str(tmp_path / "missing" / "out"))
    assert err.value.kind == "sandbox"
