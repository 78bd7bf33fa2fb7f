"""The tabular-policy plugin: installed through its entry point, conformant, competing, reproducible."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

from topobench.belief import Belief
from topobench.gym import PolicyStrategy, TopoMapEnv
from topobench.plugins import load_registry
from topobench.protocols import HALT, Observation

from topobench_tabular import PARAMS_FILE, STATES, TabularPolicy, load_params

HERE = Path(__file__).resolve().parents[1]


def _train_module():
    spec = importlib.util.spec_from_file_location("tabular_train", HERE / "train.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def _topobench(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "TOPOBENCH_PLUGINS": "tabular", "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "topobench", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=600)


def test_registered_through_the_entry_point_as_a_policy_strategy():
    entry = load_registry().get("strategy", "tabular-policy")
    assert entry.plugin == "tabular" and entry.version == "0.1.0"
    s = entry.create({})
    assert isinstance(s, PolicyStrategy) and isinstance(s.policy, TabularPolicy)


def test_the_table_decides_and_halt_waits_for_patience():
    table = {s: "gateway" for s in STATES}
    table["closed=1,pending=0,route=0"] = "halt"
    s = PolicyStrategy(TabularPolicy({"table": table, "patience": 2.0, "epsilon": 0.0}))
    s.reset(0)
    # no belief: state closed=0,pending=0,route=0 -> gateway, nothing pending -> a random port, not back
    assert {s.act(Observation(degree=3), None) for _ in range(30)} == {1, 2}
    assert s.act(Observation(degree=1), None) == 0
    # a pending gateway at port 2 of the robot's vertex: the gateway rule takes it
    open_map = [{"vertices": 1, "pending": 1, "closed": False, "degrees": [3], "edges": [[0, 0, 0, 1]],
                 "pending_ports": [[0, 2]], "position": [0, 0], "theta": None}]
    s.reset(0)
    assert s.act(Observation(degree=3), Belief(lambda k: open_map, lambda: 1)) == 2
    # a closed best map of two edges: halt, but only from step 2 * 2 = 4 on
    closed = [{"vertices": 2, "pending": 0, "closed": True, "degrees": [2, 2], "edges": [[0, 0, 1, 0], [0, 1, 1, 1]],
               "pending_ports": [], "position": [0, 0], "theta": None}]
    belief = Belief(lambda k: closed, lambda: 1)
    s.reset(0)
    assert [s.act(Observation(degree=2), belief) is HALT for _ in range(6)] == [False] * 4 + [True] * 2


def test_topobench_check_passes():
    r = _topobench("check", "tabular-policy")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "PASS strategy tabular-policy" in r.stdout


def test_it_competes(tmp_path):
    comp = tmp_path / "tiny.json"
    comp.write_text(json.dumps({
        "name": "tiny", "version": "1", "description": "the tabular policy on two tiny worlds", "seed": 3,
        "time_limit_s": 60, "memory_mb": 1024, "rank_by": "top_equivalent",
        "tracks": [{"name": "halting", "entries": ["lbe"],  # --entry --only: the plugin instead
                    "suites": [{"suite": "ci-tiny", "worlds": 2}],
                    "manager": "hma", "manager_options": {"n": 20}, "stop": "halt:300"}]}))
    res = tmp_path / "r.jsonl"
    r = _topobench("compete", str(comp), "--entry", "tabular-policy", "--only", "--results", str(res), "--out",
                   str(tmp_path / "lb"), "--workers", "1", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    records = [json.loads(line) for line in res.read_text().splitlines()]
    assert len(records) == 2 and {x["entry"] for x in records} == {"tabular-policy"}
    assert all(x["result"]["status"] == "ok" for x in records), records
    board = json.loads((tmp_path / "lb" / "tiny.json").read_text())
    assert [row["entry"] for row in board["tracks"]["halting"]["ci-tiny"]] == ["tabular-policy"]


def test_the_shipped_parameters_are_what_train_py_found():
    train = _train_module()
    params = load_params()
    assert params["trained"]["worlds"] == train.WORLDS and {k: params["trained"][k] for k in train.ENV} == train.ENV
    env = TopoMapEnv(world=train.WORLDS, **train.ENV)
    assert round(train.evaluate(params, env, list(range(params["trained"]["episodes"]))), 2) == params["mean_return"]


def test_train_py_runs_and_writes_loadable_parameters(tmp_path):
    out = tmp_path / "params.json"
    assert _train_module().main(["--candidates", "1", "--episodes", "1", "--worlds", "1", "--out", str(out)]) == 0
    params = load_params(out)
    assert set(params["table"]) == set(STATES) and params["trained"]["worlds"] == ["paper-10-1.4:0"]
    assert out != PARAMS_FILE
