"""Trials import only the installed project, from any working folder; a broken
preload is one error line, never a stored trial result."""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from topobench.errors import InfrastructureError, TopobenchError
from topobench.harness.isolation import run_isolated
from topobench.protocols import TrialSpec

from helpers import ROOT, run_cli

ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}
TINY = {"name": "tiny", "version": "1", "description": "for tests", "seed": 3, "time_limit_s": 60, "memory_mb": 1024,
        "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 3}], "manager": "hma",
                    "manager_options": {"n": 10}, "stop": "cover:2000"}]}


def _competition(folder: Path) -> Path:
    path = folder / "tiny.json"
    path.write_text(json.dumps(TINY))
    return path


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_compete_from_the_folder_holding_a_clone_named_topobench(tmp_path, executor):
    subprocess.run(["git", "clone", "--quiet", "--depth", "1", f"file://{ROOT}", str(tmp_path / "topobench")],
                   check=True, capture_output=True)
    assert (tmp_path / "topobench" / "topobench" / "__init__.py").is_file()
    comp = _competition(tmp_path)
    script = Path(sys.executable).parent / "topobench"  # the installed command, as a user runs it
    proc = subprocess.run([str(script), "compete", str(comp), "--entry", "lbe", "--entry", "bft", "--only", "--executor",
                           executor, "--workers", "1", "--results", "r.jsonl", "--out", "board"], cwd=tmp_path,
                          env={**os.environ, **ENV}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    if executor == "local":  # (a loaded machine can make distributed log a missed heartbeat)
        assert "Traceback" not in proc.stderr
    statuses = [json.loads(line)["result"]["status"] for line in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert len(statuses) == 6 and set(statuses) <= {"ok", "exhausted"}, statuses


# Installed only in the forkserver (its command line names multiprocessing.forkserver):
# the parent imports everything as usual, the trial server's preload breaks.
HOOK = '''
import sys
if "multiprocessing.forkserver" in " ".join(getattr(sys, "orig_argv", [])):
    class _Break:
        def find_spec(self, name, path=None, target=None):
            if name == {module!r}:
                raise {exc}("simulated: {module} broken in the trial server")
            return None
    sys.meta_path.insert(0, _Break())
'''


@pytest.mark.parametrize("module, exc", [
    ("topobench.harness.warm", "ImportError"),   # the ImportError multiprocessing swallows
    ("topobench.harness.trial", "RuntimeError"),  # a failure inside the warm-up
])
def test_a_preload_failure_is_one_error_line_and_no_result(tmp_path, module, exc):
    """The trusted trial server (the forkserver of ``reproduce``'s trial kinds; plain
    trials run refereed against a contestant) cannot preload: an infrastructure
    failure, retried, then one line and exit 3, and no result stored."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(textwrap.dedent(HOOK.format(module=module, exc=exc)))
    results = tmp_path / "res"
    r = run_cli("reproduce", "table1", "--quick", "--worlds", "1", "--workers", "2", "--results", str(results),
                "--out", str(tmp_path / "report.md"), env={**ENV, "PYTHONPATH": str(hook)})
    assert r.code == 3, r.err
    lines = [x for x in r.err.strip().splitlines() if not x.startswith("topobench: compiling")]
    assert len(lines) == 1, r.err
    assert lines[0].startswith("topobench: error: preload: ")
    assert "the trial server could not preload topobench: " in lines[0]
    assert f"{exc}: simulated: {module} broken in the trial server" in lines[0]
    assert all(p.read_text() == "" for p in results.glob("*.jsonl"))
    assert not (tmp_path / "report.md").exists()


def test_infrastructure_errors_survive_pickling():
    """Dask pickles a worker's exception back to the client."""
    back = pickle.loads(pickle.dumps(InfrastructureError("preload", "the trial server could not preload")))
    assert isinstance(back, TopobenchError) and back.kind == "preload"
    assert str(back) == "the trial server could not preload"


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(kv.decode().partition("=")[::2] for kv in raw if kv)


def test_the_forkserver_starts_with_a_safe_path_also_when_started_again():
    from multiprocessing import forkserver

    spec = TrialSpec(world="ci-tiny:1", strategy="bft", manager="hma", manager_options={"n": 5}, stop="steps:20")
    assert run_isolated(spec)["status"] == "ok"
    first = forkserver._forkserver._forkserver_pid
    assert _environ(first).get("PYTHONSAFEPATH") == "1"
    os.kill(first, signal.SIGKILL)
    while Path(f"/proc/{first}/stat").read_text().split()[2] != "Z":  # dead, not yet reaped
        time.sleep(0.01)
    assert run_isolated(spec)["status"] == "ok"
    second = forkserver._forkserver._forkserver_pid
    assert second != first and _environ(second).get("PYTHONSAFEPATH") == "1"


def test_the_forkserver_environment_does_not_leak_into_the_caller():
    had = "PYTHONSAFEPATH" in os.environ
    result = run_isolated(TrialSpec(world="ci-tiny:0", strategy="lbe", manager="hma", manager_options={"n": 5},
                                    stop="cover:500"))
    assert result["status"] == "ok"
    assert ("PYTHONSAFEPATH" in os.environ) == had
