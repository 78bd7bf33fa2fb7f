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
    r = run_cli("run", "--world", "paper-10-1.2:1", "--seed", "4", "--record", str(rrd), "--json")  # covers at 122
    assert r.code == 0, r.err
    res = r.json()
    held = _scalars(rrd, "held")
    assert [s for s, _ in held] == list(range(res["steps"] + 1))  # one row per step on the step timeline
    nodes = _column(rrd, "/world", "GraphNodes:node_ids", timeline=None)
    edges = _column(rrd, "/world", "GraphEdges:edges", timeline=None)
    assert len(nodes[0][1]) == 10 and len(edges[0][1]) == 12          # paper-10-1.2: 10 vertices, 12 edges
    rank, held_flag = _scalars(rrd, "true_rank"), _scalars(rrd, "truth_held")
    assert [s for s, _ in held_flag] == list(range(res["steps"] + 1))
    assert res["solved"] == (held_flag[-1][1] == 1.0) and (rank[-1] == (res["steps"], res["rank"]) or not res["solved"])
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
    rank, held_flag = dict(_scalars(rrd, "true_rank")), dict(_scalars(rrd, "truth_held"))
    assert held_flag[res["steps"]] == 0.0 and max(held_flag.values()) == 1.0
    # a rank only while the truth is held: a lost truth is no point on the rank's axis
    assert set(rank) == {s for s, flag in held_flag.items() if flag == 1.0} and min(rank.values()) >= 1
    events = [t[0] for _, t in _column(rrd, "/events", "TextLog:text")]
    assert any("dropped out" in e for e in events) and any("exhausted" in e for e in events)
    assert events[-1] == "trial ended: exhausted, not solved, the true map not held"


def test_two_processes_recording_at_once_give_two_complete_files(tmp_path):
    cmds = [[sys.executable, "-m", "topobench", "run", "--world", f"paper-10-1.2:{i}", "--stop", "steps:200",
             "--record", str(tmp_path / f"{i}.rrd"), "--json"] for i in (2, 3)]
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


class _Spy:
    """Counts the scalar batches a recorder sends, per series."""

    def __init__(self, rec) -> None:
        self.calls: dict[str, list[int]] = {}
        send = rec.rec.send_columns

        def spy(entity, indexes, columns):
            self.calls.setdefault(entity.rsplit("/", 1)[1], []).append(len(indexes[0].as_arrow_array()))
            return send(entity, indexes=indexes, columns=columns)

        rec.rec.send_columns = spy


def test_scalars_are_streamed_in_batches_while_the_trial_runs(tmp_path):
    from topobench.harness.trial import run_trial
    from topobench.protocols import TrialSpec
    from topobench.recording import TrialRecorder

    rec = TrialRecorder(tmp_path / "b.rrd", "batches", top_k=1, flush_steps=10, flush_seconds=float("inf"))
    spy = _Spy(rec)
    out = run_trial(TrialSpec(world="paper-10-1.2:1", stop="steps:35", seed=2), observer=rec)
    assert out.result.steps == 35
    assert spy.calls["held"] == [10, 10, 10, 6]  # steps 0..35: three batches during the walk, the rest at the end
    assert [s for s, _ in _scalars(tmp_path / "b.rrd", "held")] == list(range(36))
    rec.close()  # again: nothing more is sent
    assert spy.calls["held"] == [10, 10, 10, 6]
    names = _column(tmp_path / "b.rrd", "/metrics/true_rank", "SeriesLines:names", timeline=None)
    assert names and names[0][1] == ["true map's rank"]


def _rerun(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).parent / "rerun"), *args], capture_output=True, text=True,
                          timeout=120)


def test_a_trial_killed_for_time_leaves_a_valid_recording_with_its_metrics(tmp_path):
    """The contestant's HMA with N = 100 000 on a 100-node world cannot finish in 3 s:
    the referee kills it; the recording (the referee's) is complete up to the end."""
    rrd = tmp_path / "slow.rrd"
    r = run_cli("run", "--world", "scale-100-1.2:0", "--manager-option", "n=100000", "--time-limit", "3",
                "--record", str(rrd), "--json")
    assert r.code == 1 and r.json()["status"] == "timeout", r.out + r.err  # (the result's reason, if not)
    verify = _rerun("rrd", "verify", str(rrd))
    assert verify.returncode == 0, verify.stderr
    held = _scalars(rrd, "held")
    steps = r.json()["steps"]  # the last step's update may be the one that timed out: unrecorded
    assert steps > 0 and [s for s, _ in held] == list(range(len(held))) and len(held) in (steps, steps + 1)
    events = [t[0] for _, t in _column(rrd, "/events", "TextLog:text")]
    assert events[-1].startswith("trial ended: timeout")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_run_connect_streams_to_a_running_server(tmp_path):
    import signal
    import socket
    import time

    port = _free_port()
    saved = tmp_path / "live.rrd"
    server = subprocess.Popen([str(Path(sys.executable).parent / "rerun"), "--port", str(port), "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(200):  # until it listens
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.05)
        r = run_cli("run", "--world", "paper-10-1.2:1", "--stop", "steps:30", "--connect",
                    f"rerun+http://127.0.0.1:{port}/proxy", "--json")
        assert r.code == 0, r.err
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(30)
    assert [s for s, _ in _scalars(saved, "held")] == list(range(31))
    both = run_cli("run", "--world", "ci-tiny:0", "--spawn", "--connect", "rerun+http://127.0.0.1:1/proxy")
    assert both.code == 2 and "--spawn starts a viewer" in both.err


def test_the_referees_rank_of_the_truth_is_the_rank_among_its_exported_maps():
    # a recording asks the refereed manager for the truth's rank and for a closed model at every
    # step; it answers on the validated models, and must give what the exported dicts give
    from topobench.harness.lineage import TrueLineage, lineage_rank
    from topobench.harness.referee import _SNAP, RemoteManager
    from topobench.harness.trial import run_trial
    from topobench.protocols import TrialSpec

    class Stub:  # the contestant's side as RemoteManager reads it: no final blob, a snapshot
        final = None

        def snap(self):
            return self.snapshot

    checked = {"steps": 0, "held": 0, "ranked": set()}

    class Compare:
        def on_start(self, world, robot, manager):
            self.lineage = TrueLineage(world)

        def on_step(self, step, action, obs, robot, manager):
            self.lineage.move(action)
            exported = manager.ranked()
            stub = Stub()
            stub.snapshot = _SNAP.validate_json(json.dumps({"held": len(exported), "ranked": exported,
                                                            "status": "ok", "recoveries": []}))  # as sent
            remote = RemoteManager.__new__(RemoteManager)
            remote._c = stub
            truth = self.lineage.export()
            assert remote.rank_of(truth) == lineage_rank(truth, exported)
            assert remote.has_closed() == any(h["closed"] for h in exported)
            checked["steps"] += 1
            checked["ranked"].add(remote.rank_of(truth))

        def on_end(self, result, robot, manager):
            pass

    spec = TrialSpec(world="paper-10-1.6:3", strategy="lbe", manager="hma", manager_options={"n": 20},
                     stop="steps:150", seed=4)
    run_trial(spec, observer=Compare())
    assert checked["steps"] == 150
    assert len(checked["ranked"]) > 2  # the truth moved through several ranks (and may have dropped)
