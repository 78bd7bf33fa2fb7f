"""``topobench reproduce --quick``: every implemented experiment produces its section."""

import pytest

from topobench.reproduce import EXPERIMENTS, tasks_of
from topobench.reproduce.report import section, summarise

from helpers import run_cli


def test_quick_reproduction_writes_every_section_beside_the_papers_numbers(tmp_path):
    report = tmp_path / "lb" / "paper-reproduction.md"
    r = run_cli("reproduce", "--quick", "--out", str(report), "--results", str(tmp_path / "res"),
                env={"TOPOBENCH_PLUGINS": ""}, timeout=900)
    assert r.code == 0, r.err
    text = report.read_text()
    for exp in EXPERIMENTS.values():
        assert f"## {exp.title}" in text and exp.paper in text
    assert "7027 of 10 000" in text and "0.2 / 0.5 / 1.0" in text
    assert (tmp_path / "lb" / "paper-reproduction" / "fig8.png").exists() or "![fig8]" not in text
    again = run_cli("reproduce", "fig14", "--quick", "--out", str(report), "--results", str(tmp_path / "res"),
                    env={"TOPOBENCH_PLUGINS": ""})
    assert "2 already done, running 0" in again.out


def test_unknown_experiment_is_a_one_line_error(tmp_path):
    r = run_cli("reproduce", "fig99", "--quick", "--results", str(tmp_path))
    assert r.code == 2 and "unknown experiment 'fig99'" in r.err


def test_summary_arithmetic_and_the_report_row():
    exp = EXPERIMENTS["table2"]
    recs = [{"labels": {"suite": "s"}, "result": {"status": "ok", "solved": s, "rank": 1 if s else None,
                                                  "cover_step": c, "wall_s": 0.1}}
            for s, c in [(True, 10), (True, 20), (False, 30), (True, None)]]
    recs[1]["result"]["rank"] = 2
    [row] = summarise(exp, recs)
    assert row["trials"] == 4 and row["solved"] == 0.75 and row["rank1_of_solved"] == pytest.approx(2 / 3)
    assert row["median_cover"] == 20 and row["ci"][0] < 0.75 < row["ci"][1]
    text = section(exp, True, [row], None, None)
    assert exp.paper in text and "| s | 4 | 0.75 |" in text


def test_quick_grids_are_smaller_and_keys_unique():
    for exp in EXPERIMENTS.values():
        quick, full = tasks_of(exp, True), tasks_of(exp, False)
        assert 0 < len(quick) <= len(full)
        assert len({t.key for t in full}) == len(full)
