"""Rerun recordings, read back with rerun's own reader."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


from rerun.chunk import RrdReader  # rerun-sdk is a core dependency: never skip these

from helpers import run_cli  # noqa: E402


def _column(path: Path, entity: str, column: str, timeline: str | None = "step") -> list:
    out: list = []
    stream = RrdReader(str(path)).stream()
    chunks = stream.filter(content=entity, has_timeline=timeline) if timeline else stream.filter(content=entity)
    for ch in chunks:
        b = ch.to_record_batch()
        if column in b.schema.names and (timeline is not None or "step" not in b.schema.names):
            steps = b.column("step").to_pylist() if timeline else [None] * b.num_rows
            out += list(zip(steps, b.column(column).to_pylist()))
    return sorted(out, key=lambda x: (x[0] is None, x[0]))


def _scalars(path: Path, name: str) -> list[tuple[int, float]]:
    return [(s, v[0]) for s, v in _column(path, f"/metrics/{name}", "Scalars:scalars")]


def test_run_record_writes_a_complete_recording(tmp_path):
    rrd = tmp_path / "t.rrd"
    r = run_cli("run", "--world", "paper-10-1.2:1", "--seed", "2", "--record", str(rrd), "--json")
    assert r.code == 0, r.err
    res = r.json()
    held = _scalars(rrd, "held")
    assert [s for s, _ in held] == list(range(res["steps"] + 1))  # one row per step on the step timeline
    nodes = _column(rrd, "/world", "GraphNodes:node_ids", timeline=None)
    edges = _column(rrd, "/world", "GraphEdges:edges", timeline=None)
    assert len(nodes[0][1]) == 10 and len(edges[0][1]) == 12          # paper-10-1.2: 10 vertices, 12 edges
    rank = _scalars(rrd, "true_rank")
    assert rank[-1][1] == (res["rank"] or 0)
    assert res["solved"] == (rank[-1][1] >= 1)
    traversed = _column(rrd, "/world/traversed", "GraphEdges:edges")
    assert len(traversed[-1][1]) == 12 and traversed[-1][0] == res["cover_step"]
    events = [t[0] for _, t in _column(rrd, "/events", "TextLog:text")]
    assert any("edge coverage reached" in e for e in events) and any("closed model first appears" in e for e in events)
    rec = RrdReader(str(rrd)).recordings()[0]
    assert rec.application_id == "topobench"
    assert len(RrdReader(str(rrd)).blueprints()) == 1
    hyp = _column(rrd, "/hypotheses/0", "GraphNodes:node_ids")
    assert hyp and any(n.startswith("p") for n in hyp[0][1])  # pending gateways drawn at the start


def test_the_rank_series_shows_the_truth_dropping_out(tmp_path):
    rrd = tmp_path / "lost.rrd"
    r = run_cli("run", "--world", "paper-10-1.6:0", "--strategy", "bft", "--seed", "1", "--record", str(rrd), "--json")
    res = r.json()
    assert res["status"] == "exhausted" and not res["solved"]
    rank = _scalars(rrd, "true_rank")
    assert rank[-1][1] == 0 and max(v for _, v in rank) >= 1
    events = [t[0] for _, t in _column(rrd, "/events", "TextLog:text")]
    assert any("dropped out" in e for e in events) and any("exhausted" in e for e in events)
    assert events[-1] == "trial ended: exhausted, not solved, the true map not held"


def test_two_processes_recording_at_once_give_two_complete_files(tmp_path):
    cmds = [[sys.executable, "-m", "topobench", "run", "--world", f"paper-10-1.2:{i}", "--record",
             str(tmp_path / f"{i}.rrd"), "--json"] for i in (2, 3)]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cmds]
    outs = [json.loads(p.communicate(timeout=300)[0]) for p in procs]
    ids = set()
    for i, res in zip((2, 3), outs):
        path = tmp_path / f"{i}.rrd"
        assert len(_scalars(path, "held")) == res["steps"] + 1
        ids.add(RrdReader(str(path)).recordings()[0].recording_id)
    assert len(ids) == 2


def _comp(path: Path, manager_options: dict) -> Path:
    path.write_text(json.dumps({
        "name": "rec", "version": "1", "description": "recording test", "seed": 3, "time_limit_s": 60,
        "memory_mb": 1024, "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 3}],
                                       "manager": "full", "manager_options": manager_options, "stop": "cover:3000",
                                       "exclude": ["bfet", "bft"]}]}))
    return path


def test_compete_record_writes_the_files_its_option_asks_for(tmp_path):
    comp = _comp(tmp_path / "c.json", {"cap": 200})
    res = tmp_path / "r.jsonl"
    r = run_cli("compete", str(comp), "--results", str(res), "--out", str(tmp_path / "lb"), "--record",
                str(tmp_path / "failed"), "--record-only", "failed")
    assert r.code == 0, r.err
    records = [json.loads(x) for x in res.read_text().splitlines()]
    failed = {f"{x['world']}-{x['repeat']}-{x['entry']}" for x in records if x["result"]["status"] == "error"}
    assert failed and len(failed) < len(records)
    files = sorted((tmp_path / "failed").glob("*.rrd"))
    assert len(files) == len(failed)
    assert all(any(f"-{tag}-" in f.name for f in files) for tag in failed)
    sample = run_cli("compete", str(comp), "--results", str(tmp_path / "r2.jsonl"), "--out", str(tmp_path / "lb2"),
                     "--record", str(tmp_path / "sample"), "--record-only", "sample:2")
    assert sample.code == 0 and len(list((tmp_path / "sample").glob("*.rrd"))) == 2
    bad = run_cli("compete", str(comp), "--results", str(tmp_path / "r3.jsonl"), "--record", str(tmp_path / "x"),
                  "--record-only", "some")
    assert bad.code == 2 and "--record-only 'some'" in bad.err
