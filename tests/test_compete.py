"""The competition harness: isolation, resume after SIGKILL, executors, leaderboard."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from topobench import leaderboard
from topobench.harness.store import ResultsStore

from helpers import pip_install_target, plugin_package, run_cli

TIMING = ("wall_s", "peak_rss")
# Trial counts below depend on which strategies are registered: fix the plugin set.
ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}


def _competition(path: Path, tracks: list[dict], time_limit: float = 60, memory_mb: int = 1024) -> Path:
    path.write_text(json.dumps({"name": "testcomp", "version": "7", "description": "for tests", "seed": 5,
                                "time_limit_s": time_limit, "memory_mb": memory_mb, "tracks": tracks}))
    return path


def _strip(records):
    out = {}
    for r in records:
        res = {k: v for k, v in r["result"].items() if k not in TIMING}
        out[r["key"]] = {**{k: v for k, v in r.items() if k != "result"}, "result": res}
    return out


def _board_without_timing(doc):
    rows = {}
    for track, by_suite in doc["tracks"].items():
        for suite, rs in by_suite.items():
            rows[(track, suite)] = [{k: v for k, v in r.items() if k not in ("wall_s", "peak_rss_mb")} for r in rs]
    return rows


SMALL = [{"name": "strategies", "suites": [{"suite": "ci-tiny"}, {"suite": "paper-10-1.2", "worlds": 4}],
          "manager": "hma", "manager_options": {"n": 20}, "stop": "cover:5000", "entries": ["bft", "lbe", "random-walk"]}]


def test_resume_after_sigkill_equals_an_uninterrupted_run(tmp_path):
    comp = _competition(tmp_path / "c.json", SMALL)
    full = tmp_path / "full.jsonl"
    r = run_cli("compete", str(comp), "--results", str(full), "--out", str(tmp_path / "lb-full"), "--workers", "2", env=ENV)
    assert r.code == 0, r.err
    total = len(ResultsStore(full))
    assert total >= 24

    part = tmp_path / "part.jsonl"
    env = {**os.environ, "COLUMNS": "200", **ENV}
    proc = subprocess.Popen([sys.executable, "-m", "topobench", "compete", str(comp), "--results", str(part),
                             "--out", str(tmp_path / "lb-part"), "--workers", "2"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        if part.exists() and part.read_text().count("\n") >= total // 3:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(ResultsStore(part))
    assert 0 < done_before < total
    again = run_cli("compete", str(comp), "--results", str(part), "--out", str(tmp_path / "lb-part"), "--workers", "2", env=ENV)
    assert again.code == 0, again.err
    assert f"{done_before} already in" in again.out or f"{done_before - 1} already in" in again.out
    assert len(ResultsStore(part)) == total
    a = json.loads((tmp_path / "lb-full" / "testcomp.json").read_text())
    b = json.loads((tmp_path / "lb-part" / "testcomp.json").read_text())
    assert _board_without_timing(a) == _board_without_timing(b)
    assert _strip(ResultsStore(full).values()) == _strip(ResultsStore(part).values())


BAD_PLUGIN = textwrap.dedent('''
    import time
    from topobench.hookspecs import hookimpl


    class _Base:
        def __init__(self, options):
            pass

        def reset(self, seed):
            pass


    class Raiser(_Base):
        def act(self, observation, belief):
            print("about to fail", flush=True)
            raise RuntimeError("raised on purpose")


    class Hanger(_Base):
        def act(self, observation, belief):
            time.sleep(3600)


    class Invalid(_Base):
        def act(self, observation, belief):
            return observation.degree + 5


    class Hog(_Base):
        def act(self, observation, belief):
            hoard = []
            while True:
                hoard.append(bytearray(50 * 2**20))


    @hookimpl
    def register_strategies(register):
        for name, cls in [("raiser", Raiser), ("hanger", Hanger), ("invalid", Invalid), ("hog", Hog)]:
            register(name, cls)
''')


@pytest.fixture(scope="module")
def bad_site(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    return pip_install_target(root / "site", plugin_package(root, "bad", BAD_PLUGIN, version="0.0.1"))


def test_misbehaving_plugins_get_their_status_and_the_competition_completes(tmp_path, bad_site):
    comp = _competition(tmp_path / "c.json", [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 2}],
                                               "manager": "hma", "manager_options": {"n": 10}, "stop": "cover:3000",
                                               "entries": ["raiser", "hanger", "invalid", "hog", "lbe",
                                                           "random-walk"]}], time_limit=4, memory_mb=400)
    res = tmp_path / "r.jsonl"
    env = {"PYTHONPATH": os.pathsep.join([str(bad_site), os.environ.get("PYTHONPATH", "")]),
           "TOPOBENCH_PLUGINS": "bad,randomwalk"}
    r = run_cli("compete", str(comp), "--results", str(res), "--out", str(tmp_path / "lb"), "--workers", "2", env=env)
    assert r.code == 0, r.err
    by_entry: dict[str, list[dict]] = {}
    for rec in ResultsStore(res).values():
        by_entry.setdefault(rec["entry"], []).append(rec["result"])
    assert {x["status"] for x in by_entry["raiser"]} == {"error"}
    assert all("raised on purpose" in x["reason"] for x in by_entry["raiser"])
    assert all("about to fail" in x["stderr_tail"] and "RuntimeError" in x["stderr_tail"] for x in by_entry["raiser"])
    assert {x["status"] for x in by_entry["hanger"]} == {"timeout"}
    assert {x["status"] for x in by_entry["invalid"]} == {"invalid"}
    assert all("invalid action" in x["reason"] for x in by_entry["invalid"])
    assert {x["status"] for x in by_entry["hog"]} == {"oom"}
    assert {x["status"] for x in by_entry["lbe"]} == {"ok"} and {x["status"] for x in by_entry["random-walk"]} == {"ok"}
    board = json.loads((tmp_path / "lb" / "testcomp.json").read_text())
    rows = {row["entry"]: row for row in board["tracks"]["strategies"]["ci-tiny"]}
    assert rows["hanger"]["failures"] == {"timeout": 2} and rows["lbe"]["failures"] == {}
    assert [r["entry"] for r in board["tracks"]["strategies"]["ci-tiny"]][0] in ("lbe", "random-walk")


def test_local_and_dask_give_identical_records(tmp_path):
    comp = _competition(tmp_path / "c.json", [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 4}],
                                               "manager": "hma", "manager_options": {"n": 20}, "stop": "cover:3000",
                                               "entries": ["bft", "lbe", "random-walk"]}])
    a, b = tmp_path / "local.jsonl", tmp_path / "dask.jsonl"
    r1 = run_cli("compete", str(comp), "--results", str(a), "--out", str(tmp_path / "la"), "--workers", "2", env=ENV)
    r2 = run_cli("compete", str(comp), "--results", str(b), "--out", str(tmp_path / "lb"), "--workers", "2",
                 "--executor", "dask", env=ENV)
    assert r1.code == 0 and r2.code == 0, r2.err
    assert _strip(ResultsStore(a).values()) == _strip(ResultsStore(b).values())
    assert len(ResultsStore(a)) == 12


def _plan_tasks(tmp_path):
    from topobench.competitions import load_competition
    from topobench.harness.catalog import discover
    from topobench.harness.plan import plan

    comp = _competition(tmp_path / "c.json", [
        {**SMALL[0], "entries": ["bft", "lbe"]},
        {"name": "managers", "suites": [{"suite": "ci-tiny", "worlds": 3}], "strategy": "lbe", "stop": "cover:5000",
         "entries": ["hma", "dst"]}])
    return plan(load_competition(str(comp)), discover(plugins=False))


def test_batches_take_consecutive_trials_of_one_entry_in_plan_order(tmp_path):
    from topobench.competitions import Task
    from topobench.harness.executors import batch_key, batches

    tasks = _plan_tasks(tmp_path)  # strategies: 12 worlds x bft, lbe; managers: 3 worlds x hma, dst
    got = batches(tasks, 5)
    assert sorted(t.key for b in got for t in b) == sorted(t.key for t in tasks)  # each trial once
    assert all(len({batch_key(t) for t in b}) == 1 and len(b) <= 5 for b in got)
    order = {t.key: i for i, t in enumerate(tasks)}
    assert all([order[t.key] for t in b] == sorted(order[t.key] for t in b) for b in got)
    assert [order[b[0].key] for b in got] == sorted(order[b[0].key] for b in got)
    lbe = [b for b in got if b[0].spec.strategy == "lbe" and b[0].ident["track"] == "strategies"]
    assert [len(b) for b in lbe] == [5, 5, 2]  # filled in turn, the last one what is left
    assert batches(tasks, 5) == got and batches(tasks, 1) == [[t] for t in tasks]
    kind = Task(key="k" * 64, ident={}, spec=tasks[0].spec, kind="topobench.reproduce.kinds:table1")
    assert [len(b) for b in batches([kind, kind], 5)] == [1, 1]  # trusted trial kinds run alone


def test_an_idle_worker_takes_the_back_of_a_running_batch(tmp_path, monkeypatch):
    """One batch of slow trials and two workers: both run some of them, each once."""
    import threading

    import topobench.harness.executors as ex
    from topobench.harness.isolation import Limits

    tasks = [t for t in _plan_tasks(tmp_path) if t.spec.strategy == "lbe" and t.ident["track"] == "strategies"]
    ran: dict[str, int] = {}

    def slow(task, *args):
        time.sleep(0.1)
        ran[task.key] = threading.get_ident()
        return {"status": "ok"}

    monkeypatch.setattr(ex, "run_one", slow)
    done = [t.key for t, _ in ex.run_tasks("local", tasks, Limits(sandbox="process"), 2, batch=len(tasks))]
    assert sorted(done) == sorted(t.key for t in tasks) and len(ran) == len(tasks)
    assert len(set(ran.values())) == 2


def test_compete_on_a_pipe_is_readable(tmp_path):
    comp = _competition(tmp_path / "c.json", [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 3}],
                                               "manager": "hma", "manager_options": {"n": 10}, "stop": "cover:3000",
                                               "entries": ["lbe", "random-walk"]}])
    r = run_cli("compete", str(comp), "--results", str(tmp_path / "r.jsonl"), "--out", str(tmp_path / "lb"), env=ENV)
    assert r.code == 0, r.err
    assert "\x1b[" not in r.out
    assert "trials 6/6 done, 0 failed" in r.out
    assert "track strategies — suite ci-tiny" in r.out
    md = (tmp_path / "lb" / "testcomp.md").read_text()
    assert "| # | entry |" in md and "sha256" in md and "Python" in md
    again = run_cli("compete", str(comp), "--results", str(tmp_path / "r.jsonl"), "--out", str(tmp_path / "lb"), env=ENV)
    assert "6 already in" in again.out and "running 0" in again.out
    forced = run_cli("compete", str(comp), "--results", str(tmp_path / "r.jsonl"), "--out", str(tmp_path / "lb"),
                     "--force", env=ENV)
    assert "running 6" in forced.out
    lb = run_cli("leaderboard", str(tmp_path / "r.jsonl"), "--json", env=ENV)
    assert lb.code == 0 and lb.json()["competition"] == "testcomp"
    # compete stored the entries' descriptions beside the results, outside the environment
    assert lb.json()["descriptions"]["random-walk"] == "uniform random walk over the non-reference edges (baseline)"
    assert "descriptions" not in lb.json()["environment"]


def test_bad_competition_inputs(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x"}')
    r = run_cli("compete", str(bad), env=ENV)
    assert r.code == 2 and "version" in r.err and len(r.err.strip().splitlines()) == 1
    r = run_cli("compete", "no-such-competition", env=ENV)
    assert r.code == 2 and "unknown competition" in r.err
    comp = _competition(tmp_path / "c.json", SMALL)
    r = run_cli("compete", str(comp), "--executor", "slurm", "--results", str(tmp_path / "x.jsonl"), env=ENV)
    assert r.code == 2 and "unknown executor 'slurm'" in r.err
    (tmp_path / "junk.jsonl").write_text("not json\n")
    r = run_cli("leaderboard", str(tmp_path / "junk.jsonl"), env=ENV)
    assert r.code == 2 and "line 1 is not a result record" in r.err


# --- leaderboard arithmetic on hand-made records ---------------------------------------

def _rec(entry, solved, cover, status="ok", rank=1, hyps=10, suite="s1"):
    return {"key": f"{entry}-{suite}-{cover}-{status}-{solved}", "competition": "hand", "competition_version": "1",
            "track": "strategies", "suite": suite, "suite_version": "1", "suite_hash": "abc", "entry": entry,
            "plugin": "p", "plugin_version": "9",
            "result": {"status": status, "solved": solved, "rank": rank if solved else None, "cover_step": cover,
                       "steps": cover or 100, "max_hypotheses": hyps, "peak_bytes": 2048, "wall_s": 0.5,
                       "peak_rss": 100 * 2**20}}


def test_leaderboard_arithmetic():
    recs = [_rec("a", True, 10), _rec("a", True, 30), _rec("a", False, 20, rank=None),
            _rec("a", False, None, status="timeout", hyps=50),
            _rec("b", True, 100), _rec("b", True, 300, rank=2), _rec("b", False, 200), _rec("b", False, None),
            _rec("c", True, 5), _rec("c", True, 7)]
    doc = leaderboard.build(recs, {"date": "x"})
    rows = doc["tracks"]["strategies"]["s1"]
    assert [r["entry"] for r in rows] == ["c", "a", "b"]  # c solves all; a and b tie at 0.5, a covers faster
    a = rows[1]
    assert a["trials"] == 4 and a["solved"] == 0.5 and a["solved_count"] == 2
    assert a["median_cover"] == 20 and a["max_hypotheses"] == 50 and a["failures"] == {"timeout": 1}
    assert a["rank1"] == 0.5 and a["wall_s"] == 2.0 and a["peak_rss_mb"] == 100
    lo, hi = a["solved_ci"]
    assert 0.0 <= lo < 0.5 < hi <= 1.0
    assert rows[2]["rank1"] == 0.25
    assert rows[0]["solved_ci"] == [pytest.approx(0.025 ** 0.5), 1.0]  # exact (Clopper-Pearson) at 2 of 2
    assert leaderboard.build(recs, {"date": "x"}) == doc  # the bootstrap is seeded
    md = leaderboard.markdown(doc)
    assert "| 1 | c | p 9 | 1.00 [0.16, 1.00] | 1.00 | 2 | 6 [5, 7] |" in md
