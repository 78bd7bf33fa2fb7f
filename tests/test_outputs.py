"""Where ``compete``, ``reproduce`` and ``leaderboard`` write and read by default:
under the git-ignored ``results/``, never over a committed file."""

from __future__ import annotations

import json
import subprocess

import pytest

from topobench.reproduce.report import default_report

from helpers import ROOT, run_cli

ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}
TINY = {"name": "tiny", "version": "1", "description": "for tests", "seed": 3, "time_limit_s": 60, "memory_mb": 1024,
        "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 2}], "manager": "hma",
                    "manager_options": {"n": 10}, "stop": "cover:2000"}]}


def test_default_outputs_are_git_ignored():
    paths = ["results/standard.json", "results/standard.md", "results/standard.jsonl", "results/last-compete.json",
             str(default_report(False)), str(default_report(True)), "results/paper-reproduction-quick/fig8.png"]
    proc = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=ROOT, capture_output=True, text=True)
    assert proc.stdout.split() == paths
    assert default_report(True) != default_report(False)


def test_compete_writes_under_results_and_leaderboard_renders_the_last_one(tmp_path):
    here = tmp_path / "work"
    here.mkdir()
    (here / "tiny.json").write_text(json.dumps(TINY))
    r = run_cli("compete", "tiny.json", "--entry", "lbe", "--only", "--workers", "2", "--json", env=ENV, cwd=here)
    assert r.code == 0, r.err
    written = sorted(p.relative_to(here).as_posix() for p in here.rglob("*") if p.is_file())
    assert written == ["results/last-compete.json", "results/tiny.json", "results/tiny.jsonl",
                       "results/tiny.jsonl.meta.json", "results/tiny.md", "tiny.json"]
    board = json.loads((here / "results" / "tiny.json").read_text())
    assert r.json() == board

    shown = run_cli("leaderboard", "--json", env=ENV, cwd=here)
    assert shown.code == 0, shown.err
    assert shown.json() == board

    # --out elsewhere: the note is still kept here, with an absolute path
    r = run_cli("compete", "tiny.json", "--entry", "bft", "--only", "--workers", "2", "--out", str(tmp_path / "boards"),
                "--results", str(tmp_path / "other.jsonl"), env=ENV, cwd=here)
    assert r.code == 0, r.err
    shown = run_cli("leaderboard", "--json", env=ENV, cwd=here)
    assert shown.json() == json.loads((tmp_path / "boards" / "tiny.json").read_text())
    assert [row["entry"] for row in shown.json()["tracks"]["strategies"]["ci-tiny"]] == ["bft"]


def test_leaderboard_without_a_competition_here_is_one_error_line(tmp_path):
    r = run_cli("leaderboard", cwd=tmp_path)
    assert r.code == 2
    assert r.err.strip().splitlines() == [
        "topobench: error: no competition has run in this folder yet (results/last-compete.json is missing); "
        "run `topobench compete` here, or name a results file"]


def test_reproduce_quick_writes_its_own_report_and_never_replaces_a_full_one(tmp_path):
    r = run_cli("reproduce", "fig14", "--quick", env={"TOPOBENCH_PLUGINS": ""}, cwd=tmp_path)
    assert r.code == 0, r.err
    quick = tmp_path / "results" / "paper-reproduction-quick.md"
    assert "*Run:* quick" in quick.read_text()
    assert not (tmp_path / "results" / "paper-reproduction.md").exists()
    assert not (tmp_path / "leaderboards").exists()

    full = tmp_path / "full.md"
    full.write_text("# The paper's experiments, reproduced\n\n## Fig. 14\n\n*Run:* full (the paper’s counts), 2 trials.\n")
    before = full.read_text()
    r = run_cli("reproduce", "fig14", "--quick", "--out", str(full), env={"TOPOBENCH_PLUGINS": ""}, cwd=tmp_path)
    assert r.code == 2
    assert r.err.strip().splitlines() == [
        f"topobench: error: --quick would replace {full}, the report of a full run; give --out another file"]
    assert full.read_text() == before
    r = run_cli("reproduce", "fig14", "--worlds", "1", "--out", str(full), env={"TOPOBENCH_PLUGINS": ""}, cwd=tmp_path)
    assert r.code == 2 and r.err.strip().splitlines() == [
        f"topobench: error: --worlds would replace {full}, the report of a full run; give --out another file"]
    assert full.read_text() == before
    r = run_cli("reproduce", "fig14", "--worlds", "0", env={"TOPOBENCH_PLUGINS": ""}, cwd=tmp_path)
    assert r.code == 2 and len(r.err.strip().splitlines()) == 1 and "--worlds" in r.err, r.err


def test_a_whole_file_write_that_fails_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    import os

    from topobench.paths import write_whole

    target = tmp_path / "board.json"
    write_whole(target, "old\n")
    write_whole(target, b"new\n")
    assert target.read_text() == "new\n"

    def refuse(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError):
        write_whole(target, "half")
    assert target.read_text() == "new\n" and [p.name for p in tmp_path.iterdir()] == ["board.json"]
