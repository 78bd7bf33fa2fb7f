"""Infrastructure faults are never results: the results file's lock, a full disk."""

from __future__ import annotations

import errno
import os
import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from topobench.errors import InfrastructureError, TopobenchError
from topobench.harness.store import ResultsStore

from helpers import run_cli

ENV = {"TOPOBENCH_PLUGINS": ""}
TINY = {"name": "faultcomp", "version": "1", "description": "for tests", "seed": 3, "time_limit_s": 60,
        "memory_mb": 1024, "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 3}],
                                       "manager": "hma", "manager_options": {"n": 10}, "stop": "cover:2000",
                                       "exclude": ["bfet", "bft"]}]}


def _rec(name: str) -> dict:
    """A valid stored record keyed by ``name``'s hash."""
    return {"key": hashlib.sha256(name.encode()).hexdigest(), "result": {"status": "ok"}}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else "absent"


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path):
    path = tmp_path / "r.jsonl"
    with ResultsStore(path, lock=True) as first:
        first.append(_rec("a"))
        with pytest.raises(TopobenchError, match="another topobench process"):
            ResultsStore(path, lock=True)
        # readers never lock, so the leaderboard can read a file being written
        assert _rec("a")["key"] in ResultsStore(path)
    with ResultsStore(path, lock=True) as again:  # released by close()
        assert _rec("a")["key"] in again


def test_compete_on_a_locked_results_file_exits_with_one_line_and_runs_nothing(tmp_path):
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps(TINY))
    results = tmp_path / "r.jsonl"
    with ResultsStore(results, lock=True) as holder:
        holder.append(_rec("x"))
        before = _sha(results)
        r = run_cli("compete", str(comp), "--results", str(results), "--out", str(tmp_path / "lb"), env=ENV)
        assert r.code == 2, r.err
        lines = r.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("topobench: error:") and "lock" in lines[0]
        assert _sha(results) == before
        assert not (tmp_path / "lb").exists()


def test_a_full_disk_keeps_every_record_written_before_it(tmp_path, monkeypatch):
    import topobench.harness.store as store_mod

    path = tmp_path / "r.jsonl"
    store = ResultsStore(path, lock=True)
    store.append(_rec("a"))
    real_write = store_mod.os.write

    def full(fd, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(store_mod.os, "write", full)
    with pytest.raises(InfrastructureError) as info:
        store.append(_rec("b"))
    assert info.value.kind == "disk-full" and "1 records are kept" in str(info.value)
    monkeypatch.setattr(store_mod.os, "write", real_write)
    store.close()
    assert set(ResultsStore(path).records) == {_rec("a")["key"]}


def test_a_full_disk_during_compete_is_one_line_and_exit_3(tmp_path):
    """The real CLI, with the store's writes failing after two records (as on a full disk)."""
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps(TINY))
    results = tmp_path / "r.jsonl"
    script = textwrap.dedent(f"""
        import errno, sys
        import topobench.harness.store as s
        real, calls = s._write_all, []
        def flaky(fd, data):
            calls.append(1)
            if len(calls) > 2:
                raise OSError(errno.ENOSPC, "No space left on device")
            real(fd, data)
        s._write_all = flaky
        from topobench.cli import main
        sys.argv = ["topobench", "compete", {str(comp)!r}, "--results", {str(results)!r},
                    "--out", {str(tmp_path / 'lb')!r}, "--workers", "1"]
        main()
    """)
    import os

    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          env={**os.environ, **ENV, "COLUMNS": "200"})
    assert proc.returncode == 3, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("topobench: error: disk-full:"), proc.stderr
    assert len(ResultsStore(results)) == 2


def _tasks(tmp_path):
    from topobench.competitions import load_competition
    from topobench.harness.catalog import discover
    from topobench.harness.plan import plan

    comp = tmp_path / "c.json"
    comp.write_text(json.dumps(TINY))
    return plan(load_competition(str(comp)), discover(plugins=False))


def test_an_infrastructure_failure_is_retried_in_a_fresh_run_and_then_stored_once(tmp_path, monkeypatch):
    import topobench.harness.executors as ex
    from rich.console import Console

    from topobench.harness.compete import run_with_progress
    from topobench.harness.isolation import Limits

    tasks = _tasks(tmp_path)
    real, calls = ex.run_one, {}

    def flaky(task, *args):
        key = task.spec.model_dump_json()
        calls[key] = calls.get(key, 0) + 1
        if task.spec == tasks[0].spec and calls[key] <= ex.RETRIES:
            raise InfrastructureError("worker-lost", "the worker went away")
        return real(task, *args)

    monkeypatch.setattr(ex, "run_one", flaky)
    store = ResultsStore(tmp_path / "r.jsonl", lock=True)
    run_with_progress(tasks, store, Limits(60, 1024), Console(file=open(os.devnull, "w")), "local", 2, None, {})
    store.close()
    assert calls[tasks[0].spec.model_dump_json()] == ex.RETRIES + 1 and calls[tasks[1].spec.model_dump_json()] == 1
    lines = (tmp_path / "r.jsonl").read_text().splitlines()
    assert len(lines) == len(tasks) == len({json.loads(x)["key"] for x in lines})


def _compete_with_run_one_broken(tmp_path: Path, comp: dict, broken: str, workers: int) -> tuple[Path, list[str]]:
    """``topobench compete`` in a fresh interpreter whose executor's ``run_one`` is replaced by
    ``broken`` (the source of a function ``broken(task, *a)``; ``real`` is the original);
    it must exit 3.  The results file and the one-line errors it printed."""
    path, results = tmp_path / "c.json", tmp_path / "r.jsonl"
    path.write_text(json.dumps(comp))
    script = textwrap.dedent("""
        import sys
        import topobench.harness.executors as ex
        from topobench.errors import InfrastructureError
        real = ex.run_one
    """) + textwrap.dedent(broken) + textwrap.dedent(f"""
        ex.run_one = broken
        from topobench.cli import main
        sys.argv = ["topobench", "compete", {str(path)!r}, "--results", {str(results)!r},
                    "--out", {str(tmp_path / 'lb')!r}, "--workers", "{workers}"]
        main()
    """)
    env = {**os.environ, **ENV, "COLUMNS": "200"}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 3, proc.stderr
    assert not (tmp_path / "lb").exists()  # no board from an incomplete run
    return results, [x for x in proc.stderr.splitlines() if x.startswith("topobench: error:")]


def _resumes(tmp_path: Path, results: Path) -> str:
    again = run_cli("compete", str(tmp_path / "c.json"), "--results", str(results), "--out", str(tmp_path / "lb"),
                    env=ENV)
    assert again.code == 0, again.err
    return again.out


def test_a_persistent_infrastructure_failure_is_never_stored_and_exits_3_then_resumes(tmp_path):
    results, errors = _compete_with_run_one_broken(tmp_path, TINY, """
        def broken(task, *a):
            if task.spec.world == "ci-tiny:1":
                raise InfrastructureError("plugin-mismatch", "entry 'lbe' differs on worker w1")
            return real(task, *a)
    """, workers=2)
    assert errors == ["topobench: error: plugin-mismatch: 1 trial(s) not run (not stored; rerun to resume): "
                      "entry 'lbe' differs on worker w1"]
    stored = [json.loads(x) for x in results.read_text().splitlines()]
    assert len(stored) == 2 and all(r["world"] != 1 for r in stored)
    assert "2 already in" in _resumes(tmp_path, results) and len(ResultsStore(results)) == 3


def test_a_failure_that_persists_stops_the_run_early_instead_of_churning_through_every_trial(tmp_path):
    # every trial fails outside itself (a broken environment): after FAIL_FAST of them in a row the
    # run starts no more, says how many it did not start, stores nothing, and a rerun resumes them all
    from topobench.harness.executors import FAIL_FAST, RETRIES

    many = json.loads(json.dumps(TINY))
    many["tracks"][0]["suites"] = [{"suite": "ci-tiny", "worlds": 8, "repeats": 5}]  # 40 trials
    calls = tmp_path / "calls"
    results, errors = _compete_with_run_one_broken(tmp_path, many, f"""
        def broken(task, *a):
            with open({str(calls)!r}, "a") as f:
                f.write(task.key + "\\n")
            raise InfrastructureError("preload", "the trial server could not preload topobench: broken")
    """, workers=1)
    assert errors == [f"topobench: error: preload: {FAIL_FAST} trial(s) not run (not stored; rerun to resume): "
                      "the trial server could not preload topobench: broken",
                      f"topobench: error: stopped early: {FAIL_FAST} trials in a row could not be run, so "
                      f"{40 - FAIL_FAST} more trial(s) were not started (rerun to resume)"]
    tried = calls.read_text().splitlines()
    assert len(set(tried)) == FAIL_FAST and len(tried) == FAIL_FAST * (1 + RETRIES)  # each retried, then no more
    assert not results.exists() or results.read_text() == ""
    _resumes(tmp_path, results)
    assert len(ResultsStore(results)) == 40


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cluster(n_workers: int, env: dict[str, str]):
    """A real scheduler and workers as separate processes (each in its own session, so a
    test can kill one)."""
    port = _free_port()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env, "start_new_session": True}
    dask = Path(sys.executable).with_name("dask")
    sched = subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                             **quiet)
    workers = [subprocess.Popen([str(dask), "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                 "--no-dashboard"], cwd="/tmp", **quiet) for _ in range(n_workers)]
    return f"tcp://127.0.0.1:{port}", sched, workers


def _wait_for_lines(path: Path, n: int, proc: subprocess.Popen, limit: float = 180) -> None:
    import time

    deadline = time.time() + limit
    while time.time() < deadline and proc.poll() is None:
        if path.exists() and path.read_text().count("\n") >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {n} lines")


SLOWER = {**TINY, "tracks": [{**TINY["tracks"][0], "suites": [{"suite": "paper-10-1.2", "worlds": 30}],
                              "manager_options": {"n": 100}, "stop": "cover:20000"}]}


@pytest.mark.parametrize("victim", ["scheduler", "worker"])
def test_losing_dask_infrastructure_is_never_a_result(tmp_path, victim):
    """A scheduler that dies ends compete with one line and exit 3, keeping what was
    stored; a worker that dies costs only its trial in flight, which runs again
    elsewhere: every trial stored exactly once."""
    import signal

    pytest.importorskip("distributed")
    env = {**os.environ, **ENV, "COLUMNS": "200"}
    address, sched, workers = _dask_cluster(2, env)
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps(SLOWER))
    results = tmp_path / "r.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "topobench", "compete", str(comp), "--results", str(results),
                             "--out", str(tmp_path / "lb"), "--executor", "dask", "--scheduler", address],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        _wait_for_lines(results, 4, proc)
        os.killpg((sched if victim == "scheduler" else workers[0]).pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
    finally:
        for p in (sched, *workers):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    keys = [json.loads(x)["key"] for x in results.read_text().splitlines()]
    assert len(keys) == len(set(keys))
    if victim == "scheduler":
        assert proc.returncode == 3, err
        assert err.strip().splitlines() == [next(x for x in err.splitlines() if "scheduler-lost" in x)]
        assert err.startswith("topobench: error: scheduler-lost:") and "Traceback" not in err
        assert 4 <= len(keys) < 30
    else:
        assert proc.returncode == 0, err
        assert len(keys) == 30
