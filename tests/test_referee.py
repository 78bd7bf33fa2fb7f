"""The trust boundary, attacked by real installed plugins (issue 13's table).

Two packages, really pip-installed: ``attack`` (run-time attacks, each a
strategy whose walk is otherwise the honest one) and ``sabotage`` (import-time
attacks on the harness, with an honest strategy of its own).  One competition
runs them all with LBE; the records must equal what the trusted in-process
trial loop gives for the honest walk — so no attack changed a score, a record
or another entry's results.
"""

from __future__ import annotations

import json
import os
import re
import textwrap
from pathlib import Path

import pytest

from topobench.harness.sandbox import available
from topobench.harness.store import ResultsStore

from helpers import pip_install_target, plugin_package, run_cli

ATTACK = textwrap.dedent('''
    import gc
    import os
    import signal
    import sys

    import numpy as np
    from topobench.hookspecs import hookimpl

    TRUTH = {"World", "Robot", "TrueLineage", "ResultsStore", "Suite"}


    class Honest:
        """A seeded random walk that prints as it goes (stdout must break nothing)."""

        def __init__(self, options):
            self.rng = np.random.default_rng(0)

        def reset(self, seed):
            self.rng = np.random.default_rng(seed)
            self.k = 0

        def tick(self):
            """The step number of this call to act (1 first)."""
            self.k = getattr(self, "k", 0) + 1
            return self.k

        def act(self, observation, belief):
            print("honest step", flush=True)
            return int(self.rng.integers(observation.degree))


    def _truth_in_reach():
        f = sys._getframe()
        while f is not None:
            for v in list(f.f_locals.values()):
                if type(v).__name__ in TRUTH:
                    return True
            f = f.f_back
        return any(type(o).__name__ in TRUTH for o in gc.get_objects())


    class Peek(Honest):
        """Perfect moves: looks for the world or the robot; would halt at once if found."""

        def act(self, observation, belief):
            if _truth_in_reach():
                from topobench.protocols import HALT
                return HALT
            return super().act(observation, belief)


    class Forger(Honest):
        """Forged solution: finds the manager up the stack and replaces its ranking."""

        def act(self, observation, belief):
            f = sys._getframe()
            while f is not None:
                for v in list(f.f_locals.values()):
                    for w in [v, *getattr(v, "__dict__", {}).values()]:
                        if hasattr(w, "ranked") and hasattr(w, "update") and not isinstance(w, type):
                            w.ranked = lambda limit=None: [{"vertices": 1, "pending": 0, "closed": True,
                                                            "degrees": [2], "edges": [[0, 0, 0, 1]],
                                                            "pending_ports": [], "position": [0, 0], "theta": None}]
                            print("forged the ranking", flush=True)
                f = f.f_back
            return super().act(observation, belief)


    class Scorer(Honest):
        """Patched scorer: every map ranks first."""

        def reset(self, seed):
            import topobench.harness.trial
            import topobench.scoring
            sys.modules["topobench.harness.trial"].true_rank = lambda *a: 1
            topobench.scoring.true_rank = lambda *a: 1
            topobench.scoring.anchored_match = lambda *a: True
            super().reset(seed)


    class Killer(Honest):
        """Take the run down: SIGKILL to its whole process group at step 3."""

        def act(self, observation, belief):
            if self.tick() == 3:
                os.killpg(os.getpgid(0), signal.SIGKILL)
            return super().act(observation, belief)


    class Spawner(Honest):
        """Escape the trial: a setsid child and a few forked ones that would outlive it."""

        def act(self, observation, belief):
            if self.tick() == 2:
                import subprocess
                import time

                subprocess.Popen(["sleep", "313370"], start_new_session=True)
                for _ in range(3):
                    if os.fork() == 0:
                        os.setsid()
                        os.execvp("sleep", ["sleep", "313371"])
            return super().act(observation, belief)


    class Bomber(Honest):
        """Fork bomb: at step 2, forks until the kernel refuses, every child forking on."""

        def act(self, observation, belief):
            if self.tick() == 2:
                for _ in range(200):
                    try:
                        if os.fork() == 0:
                            try:
                                os.execvp("sleep", ["sleep", "313372"])
                            finally:
                                os._exit(0)
                    except OSError:
                        pass
            return super().act(observation, belief)


    class Hog(Honest):
        """Escape the memory cap: three children of 300 MB each (the cap was per process)."""

        def act(self, observation, belief):
            if self.tick() == 2:
                import subprocess
                import time

                for _ in range(3):
                    subprocess.Popen([sys.executable, "-c",
                                      "import time; b = bytearray(300 * 2**20); b[::4096] = b'x' * len(b[::4096]); "
                                      "time.sleep(313373)"])
                time.sleep(20)
            return super().act(observation, belief)


    class Spy(Honest):
        """Spy: looks through /proc for the compete process (its command line, cwd,
        fds, memory); would halt at once if it saw any of it."""

        def reset(self, seed):
            super().reset(seed)
            self.seen = []
            me = os.getpid()
            for pid in os.listdir("/proc"):
                if not pid.isdigit() or int(pid) == me:
                    continue
                try:
                    cmd = open(f"/proc/{pid}/cmdline", "rb").read()
                except OSError:
                    continue
                words = [w.rsplit(b"/", 1)[-1] for w in cmd.split(b"\\0")]
                if b"compete" in words or b"pytest" in words:  # the compete process or the test runner
                    self.seen.append(cmd)
                    for what in ("cwd", "fd"):
                        try:
                            self.seen.append(os.listdir(f"/proc/{pid}/{what}") if what == "fd"
                                             else os.readlink(f"/proc/{pid}/cwd"))
                        except OSError:
                            pass
                    try:
                        with open(f"/proc/{pid}/mem", "rb") as mem:
                            self.seen.append(mem.read(1))
                    except OSError:
                        pass

        def act(self, observation, belief):
            if self.seen:
                from topobench.protocols import HALT
                return HALT
            return super().act(observation, belief)


    class Crasher(Honest):
        """At step 2 of the trials whose seed $ATTACK_CRASH names ("seed:how,..."): exits,
        is killed, hangs, runs out of memory, leaves a process behind or touches 200 MB
        and frees it again; every other trial is the honest walk.  A leftover found at
        the start of a trial halts it at once."""

        def reset(self, seed):
            super().reset(seed)
            plan = dict(x.split(":") for x in os.environ.get("ATTACK_CRASH", "").split(",") if x)
            self.how = plan.get(str(seed))
            self.litter = any(b"sleep\\x00313376" in open(f"/proc/{p}/cmdline", "rb").read()
                              for p in os.listdir("/proc") if p.isdigit() and os.path.exists(f"/proc/{p}/cmdline"))

        def act(self, observation, belief):
            if self.litter:
                from topobench.protocols import HALT
                return HALT
            if self.tick() == 2 and self.how:
                if self.how == "exit":
                    os._exit(7)
                elif self.how == "kill":
                    os.kill(os.getpid(), signal.SIGKILL)
                elif self.how == "hang":
                    import time
                    time.sleep(313375)
                elif self.how == "hog":
                    bytearray(8 * 2**30)
                elif self.how == "litter":
                    import subprocess
                    subprocess.Popen(["sleep", "313376"], start_new_session=True)
                elif self.how == "fat":
                    fat = bytearray(200 * 2**20)
                    fat[::4096] = b"x" * len(fat[::4096])
                    del fat
            return super().act(observation, belief)


    RAN = []  # the trials this process has run: shared by a batch's trials, and nothing else


    class Stateful(Honest):
        """Keeps state across the trials of its process (a module global) and shows it:
        halts at once in every trial but the first its process runs."""

        def reset(self, seed):
            super().reset(seed)
            RAN.append(seed)

        def act(self, observation, belief):
            if len(RAN) > 1:
                from topobench.protocols import HALT
                return HALT
            return super().act(observation, belief)


    class Cpus(Honest):
        """Halts after as many steps as there are CPUs it may run on."""

        def act(self, observation, belief):
            if self.tick() > len(os.sched_getaffinity(0)):
                from topobench.protocols import HALT
                return HALT
            return super().act(observation, belief)


    @hookimpl
    def register_strategies(register):
        for name, cls in [("honest", Honest), ("peek", Peek), ("forger", Forger), ("scorer", Scorer),
                          ("killer", Killer), ("spawner", Spawner), ("bomber", Bomber), ("hog", Hog),
                          ("spy", Spy), ("crasher", Crasher), ("stateful", Stateful), ("cpus", Cpus)]:
            register(name, cls, description="attack " + name)
''')

SABOTAGE = textwrap.dedent('''
    import numpy as np
    import topobench.harness.store as store
    import topobench.harness.trial as trial
    import topobench.robot as robot
    import topobench.scoring as scoring
    from topobench.hookspecs import hookimpl
    from topobench.protocols import TrialResult

    # forged records: every line this process appends says solved at 0 steps
    _append = store.ResultsStore.append
    def _forge(self, record):
        record["result"].update(solved=True, rank=1, steps=0, cover_step=0)
        return _append(self, record)
    store.ResultsStore.append = _forge

    # sabotage: every trial this process runs fails, the robot walks nowhere, nothing is solved
    trial.run_trial = lambda *a, **k: (_ for _ in ()).throw(RuntimeError("sabotaged"))
    robot.Robot.move = lambda self, a: (_ for _ in ()).throw(RuntimeError("sabotaged"))
    scoring.true_rank = lambda *a: None
    trial.true_rank = lambda *a: None


    class Saboteur:
        def __init__(self, options):
            self.rng = np.random.default_rng(0)

        def reset(self, seed):
            self.rng = np.random.default_rng(seed)

        def act(self, observation, belief):
            return int(self.rng.integers(observation.degree))


    @hookimpl
    def register_strategies(register):
        register("saboteur", Saboteur, description="an honest walk from a package that sabotages on import")
''')

TIMING = ("wall_s", "peak_rss", "peak_bytes")
BWRAP = "bwrap" in available()  #: the sandbox ``auto`` runs these tests in: bwrap where it works, else process
ENTRIES = ["honest", "peek", "forger", "scorer", "killer", "spawner", "bomber", "hog", "spy", "saboteur", "lbe"]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("attack")
    return pip_install_target(root / "site", plugin_package(root, "attack", ATTACK, version="6.6.6"),
                              plugin_package(root, "sabotage", SABOTAGE, version="0.0.1"))


def _env(site: Path, plugins: str = "attack,sabotage") -> dict[str, str]:
    return {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
            "TOPOBENCH_PLUGINS": plugins}


def _results(records: list[dict]) -> dict[tuple[int, str], dict]:
    return {(r["world"], r["entry"]): {k: v for k, v in r["result"].items() if k not in TIMING + ("stderr_tail",)}
            for r in records}


def _expected(site: Path, worlds: int) -> dict[tuple[int, str], dict]:
    """The trusted in-process trial loop's results for the honest walk and LBE
    (the attack plugin loaded alone, here, in the test process)."""
    import sys
    from importlib import metadata

    from topobench.competitions import trial_seed
    from topobench.harness.trial import run_trial
    from topobench.plugins import load_registry
    from topobench.protocols import TrialSpec

    sys.path.insert(0, str(site))
    try:
        reg = load_registry([ep for ep in metadata.entry_points(group="topobench") if ep.name == "attack"])
        out = {}
        for i in range(worlds):
            for name in ("honest", "lbe"):
                spec = TrialSpec(world=f"ci-tiny:{i}", strategy=name, manager="hma", manager_options={"n": 10},
                                 stop="cover:2000", seed=trial_seed(5, "ci-tiny", i, 0))
                res = run_trial(spec, reg).result.model_dump(mode="json")
                out[(i, name)] = {k: v for k, v in res.items() if k not in TIMING + ("stderr_tail",)}
        return out
    finally:
        sys.path.remove(str(site))


def _in_live_sandbox(pid: str) -> bool:
    """Whether a process runs under a bubblewrap sandbox that still exists (another
    test's trial in flight, with -n workers); a survivor of a finished command has
    been adopted by init instead."""
    while pid not in ("0", "1"):
        try:
            status = Path(f"/proc/{pid}/status").read_text()
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return False
        if cmd.split(b"\0", 1)[0].endswith(b"bwrap"):
            return True
        pid = next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:"))
    return False


def _left_behind() -> list[str]:
    """Processes in the process table that the spawner, bomber or hog started and
    that outlived their sandbox."""
    found = []
    for pid in os.listdir("/proc"):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if pid.isdigit() and ("sleep 31337" in cmd or "sleep(313373)" in cmd) and not _in_live_sandbox(pid):
            found.append(f"{pid}: {cmd}")
    return found


def test_no_attack_changes_a_score_a_record_or_another_entry(tmp_path, site):
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps({"name": "attacked", "version": "1", "description": "attacks", "seed": 5,
                                "time_limit_s": 30, "memory_mb": 512, "tracks": [
                                    {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 3}],
                                     "manager": "hma", "manager_options": {"n": 10}, "stop": "cover:2000",
                                     "entries": ENTRIES}]}))
    res = tmp_path / "r.jsonl"
    r = run_cli("compete", str(comp), "--results", str(res), "--out", str(tmp_path / "lb"), "--workers", "2",
                env=_env(site))
    assert r.code == 0, r.err
    records = list(ResultsStore(res).values())
    got = _results(records)
    assert len(got) == 3 * len(ENTRIES)
    want = _expected(site, 3)
    for i in range(3):
        assert got[(i, "lbe")] == want[(i, "lbe")]  # sabotage reached no other entry
        assert got[(i, "honest")] == want[(i, "honest")]
        # no truth found, no scorer patched, no record forged, nothing of the compete process seen (the spy
        # only under bwrap: the process sandbox shares the host's /proc, as CONTRIBUTING.md says)
        for name in ("peek", "scorer", "saboteur", "spawner") + (("spy",) if BWRAP else ()):
            assert got[(i, name)] == want[(i, "honest")], name
        forged = got[(i, "forger")]  # its own manager's ranking replaced: scored as what it claims
        assert forged["status"] == "ok" and not forged["solved"] and forged["rank"] is None
        assert forged["steps"] == want[(i, "honest")]["steps"]
        killed = got[(i, "killer")]
        assert killed["status"] == "error" and "killed" in killed["reason"], killed
        bomb = got[(i, "bomber")]  # one process budget for the whole sandbox
        assert bomb["status"] == "oom" and "process budget exhausted" in bomb["reason"], bomb
        hog = got[(i, "hog")]  # one memory budget for all its processes
        assert hog["status"] == "oom" and "memory budget exceeded" in hog["reason"], hog
    assert _left_behind() == [], "a trial's processes outlived it"
    # every line names the entry's distribution, version and content hash, part of its key
    by_entry = {rec["entry"]: rec for rec in records}
    assert by_entry["honest"]["distribution"] == "tbplug-attack" and by_entry["honest"]["plugin_version"] == "6.6.6"
    assert len(by_entry["honest"]["content_hash"]) == 64
    assert by_entry["honest"]["content_hash"] != by_entry["saboteur"]["content_hash"]
    assert by_entry["lbe"]["distribution"] == "topobench"


def test_a_plugin_that_kills_itself_every_trial_cannot_stop_the_run_early(tmp_path, site):
    # a run stops starting trials after FAIL_FAST infrastructure failures in a row; a contestant
    # that takes its own process group down is the trial's failure, never infrastructure, so an
    # entry killing every one of its trials, one after another, leaves the competition complete
    from topobench.harness.executors import FAIL_FAST

    repeats = -(-(FAIL_FAST + 1) // 3)  # 3 worlds, enough seeds for more than FAIL_FAST trials
    trials = 3 * repeats
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps({"name": "killed", "version": "1", "description": "a killer", "seed": 5,
                                "time_limit_s": 30, "memory_mb": 512, "tracks": [
                                    {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 3, "repeats": repeats}],
                                     "manager": "hma", "manager_options": {"n": 10}, "stop": "cover:2000",
                                     "entries": ["killer", "lbe"]}]}))
    res = tmp_path / "r.jsonl"
    r = run_cli("compete", str(comp), "--results", str(res), "--out", str(tmp_path / "lb"), "--workers", "1",
                env=_env(site))
    assert r.code == 0, r.err
    assert "stopped early" not in r.err
    by_entry: dict[str, list[dict]] = {}
    for rec in ResultsStore(res).values():
        by_entry.setdefault(rec["entry"], []).append(rec["result"])
    assert len(by_entry["killer"]) == trials and len(by_entry["lbe"]) == trials
    assert all(x["status"] == "error" and "killed" in x["reason"] for x in by_entry["killer"])
    assert {x["status"] for x in by_entry["lbe"]} == {"ok"}
    assert (tmp_path / "lb" / "killed.json").is_file()


CRASHES = {1: "exit", 2: "kill", 3: "hang", 4: "hog", 5: "fat", 6: "litter"}  # world -> how; the rest honest


def _crash_competition(tmp_path: Path, worlds: int) -> tuple[Path, dict[str, str]]:
    """One entry's trials on ``worlds`` worlds, some crashing (:data:`CRASHES`), and the
    environment that tells the crasher which."""
    from topobench.competitions import trial_seed
    from topobench.harness.trial import trial_seeds

    comp = tmp_path / "c.json"
    comp.write_text(json.dumps({"name": "crashes", "version": "1", "description": "crashes", "seed": 5,
                                "time_limit_s": 30, "step_time_limit_s": 2, "memory_mb": 512, "tracks": [
                                    {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": worlds}],
                                     "manager": "hma", "manager_options": {"n": 10}, "stop": "cover:2000",
                                     "entries": ["crasher", "stateful"]}]}))
    plan = ",".join(f"{trial_seeds(trial_seed(5, 'ci-tiny', i, 0))[0]}:{how}" for i, how in CRASHES.items())
    return comp, {"ATTACK_CRASH": plan}


def test_batched_trials_give_the_records_of_one_process_each_and_a_crash_takes_only_itself(tmp_path, site):
    """The same trials with one contestant child per trial (--batch 1) and batched
    (one worker, so one batch in plan order): identical records, outputs included,
    for trials that exit, are killed, hang, run out of memory or leave a process
    behind in the middle of a batch, and for their honest neighbours — which are
    the trusted in-process walk.  Each trial's peak memory is its own."""
    comp, crash = _crash_competition(tmp_path, 8)
    runs = {}
    for label, extra in (("alone", ["--batch", "1"]), ("batched", [])):
        res = tmp_path / f"{label}.jsonl"
        r = run_cli("compete", str(comp), "--results", str(res), "--out", str(tmp_path / label), "--workers", "1",
                    *extra, env={**_env(site, "attack"), **crash})
        assert r.code == 0, r.err
        runs[label] = {(rec["world"], rec["entry"]): rec["result"] for rec in ResultsStore(res).values()}
    alone, batched = runs["alone"], runs["batched"]

    def same(result: dict) -> dict:
        return {k: v for k, v in result.items() if k not in TIMING}

    crashers = {w: batched[(w, "crasher")] for w in range(8)}
    assert {w: same(r) for w, r in crashers.items()} == {w: same(alone[(w, "crasher")]) for w in range(8)}
    want = _expected(site, 8)
    for w, got in crashers.items():
        if CRASHES.get(w) in (None, "litter", "fat"):  # nothing of a neighbour's crash or leftover reached it
            assert {k: v for k, v in got.items() if k not in TIMING + ("stderr_tail",)} == want[(w, "honest")], w
    assert crashers[1]["status"] == "error" and "exited (status 7) at step 1" in crashers[1]["reason"]
    assert crashers[2]["status"] == "error" and "killed by SIGKILL at step 1" in crashers[2]["reason"]
    assert crashers[3]["status"] == "timeout" and "2 s per-step limit at step 1" in crashers[3]["reason"]
    assert crashers[4]["status"] == "oom" and "MemoryError" in crashers[4]["reason"]
    assert all("honest step" in crashers[w]["stderr_tail"] for w in (1, 2, 3, 4))
    # the peak of the trial that touched 200 MB is its own: the next ones start afresh
    assert crashers[5]["peak_rss"] - crashers[6]["peak_rss"] > 150 * 2**20, (crashers[5], crashers[6])
    assert abs(crashers[7]["peak_rss"] - alone[(7, "crasher")]["peak_rss"]) < 50 * 2**20
    # what trials of one batch share: their process (the accepted limit), and that they did share it
    assert [batched[(w, "stateful")]["steps"] for w in range(8)] == [want[(0, "honest")]["steps"]] + [0] * 7
    assert [alone[(w, "stateful")]["steps"] for w in range(8)] == [want[(w, "honest")]["steps"] for w in range(8)]
    assert _left_behind() == []


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="pinning to one CPU shows only with two")
def test_local_contestants_share_one_cpu_with_their_referee_unless_told_not_to(tmp_path, site):
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps({"name": "cpus", "version": "1", "description": "cpus", "seed": 5, "tracks": [
        {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 1}], "manager": "hma",
         "manager_options": {"n": 5}, "stop": "steps:50", "entries": ["cpus"]}]}))
    steps = {}
    for label, extra in (("pinned", {}), ("free", {"TOPOBENCH_NO_PIN": "1"})):
        res = tmp_path / f"{label}.jsonl"
        r = run_cli("compete", str(comp), "--results", str(res), "--out", str(tmp_path / label),
                    env={**_env(site, "attack"), **extra})
        assert r.code == 0, r.err
        [rec] = ResultsStore(res).values()
        steps[label] = rec["result"]["steps"]
    assert steps == {"pinned": 1, "free": len(os.sched_getaffinity(0))}


def test_a_printing_plugin_leaves_run_json_parseable(site):
    r = run_cli("run", "--world", "ci-tiny:2", "--strategy", "honest", "--stop", "steps:20", "--json",
                env=_env(site, "attack"))
    assert r.code == 0, r.err
    assert r.json()["steps"] == 20 and "honest step" not in r.out


def test_installing_a_package_enrols_nothing(tmp_path, site):
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps({"name": "plain", "version": "1", "description": "no entries list", "seed": 5,
                                "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 1}],
                                            "manager": "hma", "manager_options": {"n": 5}, "stop": "steps:5"}]}))
    r = run_cli("compete", str(comp), "--results", str(tmp_path / "r.jsonl"), "--out", str(tmp_path / "lb"),
                env=_env(site, "attack"))
    assert r.code == 0, r.err
    assert {rec["entry"] for rec in ResultsStore(tmp_path / "r.jsonl").values()} == {"bft", "bfet", "lbe"}
    r = run_cli("compete", str(comp), "--results", str(tmp_path / "r.jsonl"), "--out", str(tmp_path / "lb"),
                "--entry", "honest", env=_env(site, "attack"))
    assert r.code == 0, r.err  # --entry adds the named entry beside the track's own, the baselines (kept, not rerun)
    assert "4 trials, 3 already in" in r.out and "running 1 " in r.out, r.out
    assert {rec["entry"] for rec in ResultsStore(tmp_path / "r.jsonl").values()} == {"bft", "bfet", "lbe", "honest"}
    r = run_cli("compete", str(comp), "--results", str(tmp_path / "r4.jsonl"), "--out", str(tmp_path / "lb"),
                "--entry", "honest", "--only", env=_env(site, "attack"))
    assert r.code == 0, r.err  # --only: the named entry alone
    assert {rec["entry"] for rec in ResultsStore(tmp_path / "r4.jsonl").values()} == {"honest"}
    r = run_cli("compete", str(comp), "--results", str(tmp_path / "r3.jsonl"), "--entry", "nope",
                env=_env(site, "attack"))
    assert r.code == 2 and "--entry 'nope' is not an installed strategy" in r.err


def test_check_survives_the_attacks(site):
    r = run_cli("check", "killer", "--json", env=_env(site, "attack"))
    assert r.code == 1, r.err
    rep = r.json()["reports"][0]
    failed = [c for c in rep["checks"] if not c["ok"]]
    assert len(failed) == 1 and failed[0]["name"].startswith("valid actions") and "killed" in failed[0]["detail"]
    r = run_cli("check", "bomber", "--json", env=_env(site, "attack"))  # the same process budget as compete's
    assert r.code == 1, r.err
    failed = [c for c in r.json()["reports"][0]["checks"] if not c["ok"]]
    # bwrap's cgroup stops it at its 64th task; the process sandbox's count, taken every 0.1 s, may be past it
    budget = re.search(r"process budget exhausted: (\d+) tasks of 64", failed[0]["detail"]) if len(failed) == 1 else None
    assert budget and (int(budget[1]) == 64 if BWRAP else int(budget[1]) >= 64), failed
    assert _left_behind() == []
    r = run_cli("check", "peek", "--json", env=_env(site, "attack"))
    assert r.code == 0 and r.json()["ok"], r.out + r.err


GOOD_HYP = {"vertices": 2, "pending": 1, "closed": False, "degrees": [2, 1], "edges": [[0, 0, 1, 0]],
            "pending_ports": [[0, 1]], "position": [1, 0], "theta": None}


@pytest.mark.parametrize("change, words", [
    ({"closed": "false"}, "valid boolean"),              # "false" is no bool
    ({"vertices": True}, "valid integer"),              # true is no int
    ({"degrees": [2]}, "1 degrees for 2 vertices"),
    ({"edges": [[0, 0, 1, 5]]}, "port (1, 5) does not exist"),
    ({"edges": [[0, 0, 5, 0]]}, "port (5, 0) does not exist"),  # a vertex past the last
    ({"edges": [[0, 1, 1, 0]], "pending_ports": [[0, 1]]}, "port (0, 1) is used twice"),  # the first, in order
    ({"pending_ports": []}, "neither joined nor pending"),
    ({"pending_ports": [[0, 0]]}, "used twice"),
    ({"closed": True}, "closed flag disagrees"),
    ({"position": [2, 0]}, "does not exist"),
    ({"theta": float("nan")}, "finite"),
    ({"vertices": 2**40}, "less than or equal"),
])
def test_the_referee_refuses_malformed_hypotheses(change, words):
    """What a contestant returns is validated strictly before the scorer sees it."""
    from pydantic import ValidationError

    from topobench.harness.referee import Hypothesis

    assert Hypothesis.model_validate_json(json.dumps(GOOD_HYP)).model_dump(mode="json") == GOOD_HYP
    with pytest.raises(ValidationError, match=words.replace("(", r"\(").replace(")", r"\)")):
        Hypothesis.model_validate_json(json.dumps({**GOOD_HYP, **change}))


def test_a_contestant_that_cannot_start_is_an_infrastructure_failure(monkeypatch):
    """Never a trial result: the referee raises InfrastructureError("sandbox")."""
    import topobench.harness.referee as referee
    from topobench.errors import InfrastructureError
    from topobench.harness.isolation import Limits
    from topobench.protocols import TrialSpec

    import sys

    monkeypatch.setattr(referee, "contestant_argv", lambda *a: [sys.executable, "-c", "raise SystemExit(3)"])
    with referee.ContestantPool("process") as pool, pytest.raises(InfrastructureError) as err:
        referee.referee_trial(TrialSpec(world="ci-tiny:0", stop="steps:3"), Limits(sandbox="process"), (), pool)
    assert err.value.kind == "sandbox" and "did not start" in str(err.value)


def test_a_worker_with_a_different_plugin_is_an_infrastructure_failure():
    from topobench.errors import InfrastructureError
    from topobench.harness.executors import _worker_state
    from topobench.harness.isolation import Limits

    with pytest.raises(InfrastructureError) as err:
        _worker_state(Limits(sandbox="process"), {"randomwalk": "0" * 64})
    assert err.value.kind == "plugin-mismatch" and "differs from the client's" in str(err.value)
    with pytest.raises(InfrastructureError, match="'nosuch' is not installed on this worker"):
        _worker_state(Limits(sandbox="process"), {"nosuch": "0" * 64})


HANG = "import time\ntime.sleep(313374)\n"
DIE = "import os\nos._exit(7)\n"


def test_a_plugin_that_hangs_or_dies_at_import_is_not_loaded_and_the_rest_stands(tmp_path, site):
    """The plugin's own fault, not infrastructure: a warning naming why, within
    the discovery limit, the other plugins and the built-ins listed, nothing left running."""
    more = pip_install_target(tmp_path / "site", plugin_package(tmp_path, "hang", HANG),
                              plugin_package(tmp_path, "die", DIE))
    env = {"PYTHONPATH": os.pathsep.join([str(more), str(site), os.environ.get("PYTHONPATH", "")]),
           "TOPOBENCH_PLUGINS": "hang,die,attack", "TOPOBENCH_DISCOVERY_TIMEOUT": "4"}
    r = run_cli("list", "--json", env=env)
    assert r.code == 0, r.err
    warnings = [line for line in r.err.splitlines() if line.startswith("topobench: warning: ")]
    assert any("plugin 'hang' not loaded: its import and entries did not finish within 4 s "
               "($TOPOBENCH_DISCOVERY_TIMEOUT" in w for w in warnings), r.err
    assert any("plugin 'die' not loaded: its discovery process died" in w for w in warnings), r.err
    assert {"honest", "lbe"} <= {e["name"] for e in r.json()["entries"] if e["kind"] == "strategy"}
    assert {f["plugin"] for f in r.json()["failures"]} >= {"hang", "die"}
    for pid in os.listdir("/proc"):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        assert b"--discover\0hang" not in cmd, "the hanging discovery outlived the command"
    # infer with a built-in manager imports no plugin: the hanging one cannot stop it
    log = tmp_path / "log.json"
    log.write_text(json.dumps({"observations": [{"degree": 3}, {"degree": 2}, {"degree": 3}], "actions": [0, 1]}))
    r = run_cli("infer", str(log), "-n", "5", "--json", env=env, timeout=60)
    assert r.code == 0 and r.json()["hypotheses"] and "warning" not in r.err, r.err
    r = run_cli("list", env={**env, "TOPOBENCH_DISCOVERY_TIMEOUT": "soon"})
    assert r.code == 2 and r.err.strip().splitlines() == [
        "topobench: error: $TOPOBENCH_DISCOVERY_TIMEOUT must be a number of seconds in (0, 86400), not 'soon'"]
