"""The Python API (``topobench.run``, ``compete``, ``load_results``) and ``results export``."""

from __future__ import annotations

import json
import subprocess
import sys

import networkx as nx
import pandas as pd
import polars as pl
import pyarrow.parquet as pq
import pytest

import topobench
from helpers import ROOT, run_cli
from topobench.errors import OptionError, WorldError
from topobench.protocols import Observation
from topobench.results_table import columns, read_csv
from topobench.suites import load_builtin_suite

STANDARD = ROOT / "leaderboards" / "standard.results.jsonl"
ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}


def test_import_topobench_stays_light_and_the_api_is_there_on_use():
    code = ("import sys, topobench; light = not any(m in sys.modules for m in ('topobench.harness', 'numba', "
            "'pandas')); print(light, callable(topobench.run), 'topobench.api' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", "True", "True"]
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        topobench.nope  # noqa: B018


def test_run_scores_as_the_refereed_cli_does():
    mine = topobench.run("paper-10-1.6:3", "lbe", "hma", strategy_options={"p": 0.9}, manager_options={"n": 50},
                         stop="cover", seed=7)
    r = run_cli("run", "--world", "paper-10-1.6:3", "--strategy-option", "p=0.9", "--manager-option", "n=50",
                "--seed", "7", "--json")
    assert r.code == 0, r.err
    cli = r.json()
    for field in ("status", "solved", "rank", "top_equivalent", "steps", "cover_step", "max_hypotheses"):
        assert getattr(mine, field) == cli[field], field
    assert mine.status == "ok" and mine.steps == mine.cover_step > 0


class Clockwise:
    """A strategy object handed to run(): always the next port clockwise."""

    def reset(self, seed: int) -> None:
        self.seen = 0

    def act(self, observation: Observation, belief) -> int:
        self.seen += 1
        return 1 % observation.degree


def _same(a, b) -> bool:
    """Two results equal but for the manager's wall time."""
    return a.model_dump(exclude={"wall_s"}) == b.model_dump(exclude={"wall_s"})


def test_run_takes_networkx_graphs_worlds_and_objects():
    cube = nx.hypercube_graph(3)  # planar: its rotation comes from a planar embedding
    first = topobench.run(cube, "lbe", "hma", manager_options={"n": 200}, seed=1)
    assert _same(first, topobench.run(nx.hypercube_graph(3), "lbe", "hma", manager_options={"n": 200}, seed=1))
    assert first.status == "ok" and first.cover_step is not None and first.top_equivalent is not None
    world = load_builtin_suite("ci-tiny")[3]  # the 2x3 grid
    by_name = topobench.run("ci-tiny:3", "bft", "dst", stop="steps:40", seed=2)
    assert _same(topobench.run(world, "bft", "dst", stop="steps:40", seed=2), by_name)
    walker = Clockwise()
    res = topobench.run(world, walker, "hma", stop="steps:25")
    assert res.steps == 25 and walker.seen == 25 and res.status == "ok"
    with pytest.raises(WorldError, match="not int"):
        topobench.run(42)


def test_compete_returns_the_records_and_resumes(tmp_path):
    comp = tmp_path / "c.json"
    comp.write_text(json.dumps({"name": "api", "version": "1", "description": "d", "seed": 4, "tracks": [
        {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 2}], "stop": "steps:8",
         "manager_options": {"n": 10}, "entries": ["bft", {"name": "lbe", "grid": {"p": [0.5]}}]}]}))
    results = tmp_path / "r.jsonl"
    recs = topobench.compete(comp, results=results, workers=1)
    assert [(r["world"], r["entry"]) for r in recs] == [(0, "bft"), (0, "lbe[p=0.5]"), (1, "bft"), (1, "lbe[p=0.5]")]
    assert all(r["result"]["status"] == "ok" and r["result"]["steps"] == 8 for r in recs)
    assert topobench.compete(comp, results=results, workers=1) == recs  # nothing rerun: identical, timings too
    assert not (tmp_path / "results").exists() and results.is_file()
    table = topobench.load_results(results)
    assert sorted(table["entry"]) == sorted(r["entry"] for r in recs)


def test_load_results_is_flat_typed_and_the_same_for_every_record():
    df = topobench.load_results(STANDARD)
    rows = topobench.load_results(STANDARD, backend="records")
    assert isinstance(df, pd.DataFrame) and len(df) == len(rows) == len(STANDARD.read_text().splitlines())
    assert list(df.columns) == [c for c, _ in columns()] and all(list(r) == list(df.columns) for r in rows)
    want = {"bool": "boolean", "int": "Int64", "uint": "UInt64", "float": "Float64", "str": "string",
            "json": "string"}
    assert {c: str(df[c].dtype) for c in df.columns} == {c: want[t] for c, t in columns()}
    assert df["features_sigma"].isna().all() and df["rank"].isna().any() and df["rank"].notna().any()
    assert df["seed"].max() < 2**64 and (df["steps"] >= 0).all()
    first = json.loads(STANDARD.read_text().splitlines()[0])
    assert rows[0]["status"] == first["result"]["status"] and rows[0]["steps"] == first["result"]["steps"]
    assert json.loads(rows[0]["manager_options"]) == first["manager_options"]
    polars = topobench.load_results(STANDARD, backend="polars")
    assert polars.height == len(rows) and polars.schema["solved"] == pl.Boolean and polars.schema["seed"] == pl.UInt64
    assert polars.to_dicts() == rows
    with pytest.raises(OptionError, match="backend 'arrow'"):
        topobench.load_results(STANDARD, backend="arrow")


def test_reproduce_lines_have_their_own_columns_and_kinds_never_mix(tmp_path):
    line = {"key": "a" * 64, "experiment": "fig8", "quick": True, "labels": {"ratio": 1.2},
            "spec": {"world": "paper-10-1.2:0", "strategy": "lbe", "strategy_options": {"p": 0.9}, "manager": "hma",
                     "manager_options": {"n": 100}, "stop": "cover", "features": {"sigma": 2.0, "m": 4},
                     "seed": 2**64 - 1}, "topobench": "0.3.0",
            "result": {"status": "ok", "solved": True, "steps": 12}}
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(line) + "\n")
    (row,) = topobench.load_results(path, backend="records")
    assert row["spec_features_sigma"] == 2.0 and row["spec_seed"] == 2**64 - 1 and row["labels"] == '{"ratio":1.2}'
    assert row["rank"] is None and row["steps"] == 12 and "entry" not in row
    df = topobench.load_results(path)
    assert int(df["spec_seed"][0]) == 2**64 - 1
    path.write_text(json.dumps(line) + "\n" + STANDARD.read_text().splitlines()[0] + "\n")
    with pytest.raises(OptionError, match="mixes competition and reproduce records"):
        topobench.load_results(path)


def test_export_round_trips_through_csv_and_parquet(tmp_path):
    rows = topobench.load_results(STANDARD, backend="records")
    r = run_cli("results", "export", str(STANDARD), "--format", "csv", "--out", str(tmp_path / "s.csv"))
    assert r.code == 0 and "(531 rows)" in r.out, r.err
    assert read_csv(tmp_path / "s.csv") == rows
    back = pd.read_csv(tmp_path / "s.csv")
    assert len(back) == len(rows) and list(back.columns) == [c for c, _ in columns()]
    copy = tmp_path / "std.results.jsonl"
    copy.write_bytes(STANDARD.read_bytes())
    r = run_cli("results", "export", str(copy), "--format", "parquet")
    assert r.code == 0, r.err
    table = pq.read_table(tmp_path / "std.results.parquet")  # the default: the results file's name, new suffix
    assert table.to_pylist() == rows
    assert str(table.schema.field("seed").type) == "uint64" and str(table.schema.field("rank").type) == "int64"
    for args, words in ((["--format", "xlsx"], "--format 'xlsx': use one of csv, parquet"),
                        (["--format", "csv", "--out", str(copy)], "that is the results file itself")):
        bad = run_cli("results", "export", str(copy), *args)
        assert bad.code == 2 and bad.err.count("\n") == 1 and words in bad.err, bad.err
    missing = run_cli("results", "export", str(tmp_path / "nope.jsonl"), "--format", "csv")
    assert missing.code == 2 and "no such file" in missing.err
    assert copy.read_bytes() == STANDARD.read_bytes()


def test_the_worked_example_in_docs_api_md_shows_what_the_committed_results_give():
    doc = (ROOT / "docs" / "api.md").read_text()
    t = topobench.load_results(STANDARD)
    assert f"{t.shape}" in doc
    s = t[t.track == "strategies"]
    for entry, value in s.groupby("entry")["top_equivalent"].mean().round(2).items():
        assert f"{entry:<14} {value:.2f}" in doc, entry
    for entry, value in s.groupby("entry")["cover_step"].median().items():
        assert f"{entry:<14}{value:>6.1f}" in doc, entry
    r = topobench.run("paper-10-1.6:3", "lbe", "hma", manager_options={"n": 100})
    assert f"{(r.status, r.solved, r.rank, r.steps, r.max_hypotheses)}" in doc
    assert f"{len(STANDARD.read_text().splitlines())}, 'bft')" in doc
