"""Leaderboard statistics, ranking rules and rendering, on hand-made records.

Intervals against scipy's own routines; the halting track's rule; the
top_equivalent headline and its fallback; the overall standing; and the rendered
board under a pseudo-terminal at 100 and 120 columns.
"""

from __future__ import annotations

import hashlib

import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from topobench import intervals, leaderboard
from topobench.competitions import load_competition
from topobench.harness.store import ResultsStore

from helpers import ROOT, run_cli

ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}


def rec(entry: str, world: int, *, suite: str = "s1", track: str = "strategies", repeat: int = 0,
        competition: str = "hand", version: str = "1", **result) -> dict:
    """A result record as the harness stores it; ``result`` overrides the trial's outcome."""
    res = {"status": "ok", "solved": True, "rank": 1, "cover_step": 100, "steps": 100, "halted": False,
           "capped": False, "max_hypotheses": 10, "peak_bytes": 2048, "wall_s": 0.5, "peak_rss": 100 * 2**20}
    res.update(result)
    ident = f"{competition}-{track}-{suite}-{entry}-{world}-{repeat}"
    return {"key": hashlib.sha256(ident.encode()).hexdigest(), "competition": competition,
            "competition_version": version, "track": track, "suite": suite, "suite_version": "1",
            "suite_hash": "abc", "world": world, "repeat": repeat, "entry": entry, "plugin": "p",
            "plugin_version": "9", "manager": "hma", "manager_options": {"n": 100}, "strategy": entry,
            "strategy_options": {}, "stop": "halt:3000" if track == "halting" else "cover:20000", "features": None,
            "seed": world, "result": res}


# --- intervals ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("k,n", [(0, 1), (0, 15), (3, 10), (7, 8), (15, 15), (40, 100), (99, 100)])
def test_exact_interval_is_scipys_clopper_pearson(k, n):
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert intervals.clopper_pearson(k, n) == pytest.approx((ref.low, ref.high), abs=1e-9)
    iv = intervals.proportion([True] * k + [False] * (n - k))
    assert iv.method == "exact" and iv.pair() == pytest.approx([ref.low, ref.high], abs=1e-9)


def test_fifteen_of_fifteen_is_not_certain():
    iv = intervals.proportion([True] * 15)
    assert iv.low == pytest.approx(0.025 ** (1 / 15)) and iv.high == 1.0  # 0.782: (0.025)^(1/n)
    assert round(iv.low, 2) == 0.78


def test_median_interval_is_scipys_seeded_percentile_bootstrap():
    values = [3, 9, 4, 12, 7, 30, 5, 8, 6, 11]
    ref = stats.bootstrap((np.array(values, float),), np.median, n_resamples=2000, method="percentile",
                          confidence_level=0.95, random_state=np.random.default_rng(0)).confidence_interval
    iv = intervals.median(values)
    assert iv.method == "bootstrap" and iv.pair() == [ref.low, ref.high]
    assert intervals.median(values) == iv  # seeded: the same on every render


def _correlated_and_not(worlds: int = 10, seeds: int = 4):
    labels = [w for w in range(worlds) for _ in range(seeds)]
    together = [w % 2 == 0 for w in labels]  # a world's seeds all agree: half the worlds solved
    mixed = [s % 2 == 0 for w in range(worlds) for s in range(seeds)]  # every world half solved
    return labels, together, mixed


def test_world_level_interval_widens_when_a_worlds_trials_agree():
    labels, together, mixed = _correlated_and_not()
    naive = intervals.proportion(together)  # 20 of 40 as if independent
    clustered = intervals.proportion(together, labels)
    assert clustered.method == "clustered"
    assert clustered.high - clustered.low > 1.5 * (naive.high - naive.low)
    # 10 worlds, each all-or-nothing: about as informative as 10 independent trials
    ten = stats.binomtest(5, 10).proportion_ci(method="exact")
    assert clustered.low == pytest.approx(ten.low, abs=0.03) and clustered.high == pytest.approx(ten.high, abs=0.03)
    # no between-world variation: the trials count in full
    assert intervals.proportion(mixed, labels).pair() == pytest.approx(naive.pair())
    # all solved: the data cannot show the correlation, so worlds (10) count, not trials (40)
    allsolved = intervals.proportion([True] * 40, labels)
    assert allsolved.low == pytest.approx(intervals.clopper_pearson(10, 10)[0])


def test_world_bootstrap_of_a_median_resamples_worlds():
    labels = [w for w in range(8) for _ in range(5)]
    values = [10 * w + 0.1 * s for w in range(8) for s in range(5)]  # seeds of a world nearly equal
    iv = intervals.median(values, labels)
    assert iv.method == "world-bootstrap"
    naive = intervals.median(values)
    assert iv.high - iv.low > naive.high - naive.low


def test_mean_of_proportions_is_stratified():
    p, iv = intervals.mean_of_proportions([([True] * 3 + [False], None), ([True] * 5 + [False] * 5, None)])
    assert p == pytest.approx((0.75 + 0.5) / 2) and iv.method == "stratified"
    assert iv.low < p < iv.high
    p, iv = intervals.mean_of_proportions([([True] * 15, None), ([True] * 6, None)])
    assert p == 1.0 and iv.high == 1.0 and iv.low == pytest.approx(intervals.clopper_pearson(21, 21)[0])


# --- ranking ---------------------------------------------------------------------------------------------

def test_halting_track_ranks_a_never_halting_entry_below_one_that_halts_correctly():
    recs = []
    for w in range(6):
        # "capper" holds the truth in every trial but never halts: every trial hits the 3000-step cap
        recs.append(rec("capper", w, track="halting", steps=3000, capped=True, halted=False, cover_step=300))
        # "halter" halts at ~100 steps; on world 5 it halts on a wrong map
        recs.append(rec("halter", w, track="halting", steps=100 + w, halted=True, solved=w != 5,
                        rank=1 if w != 5 else None))
        # "hasty" halts fast but always wrong
        recs.append(rec("hasty", w, track="halting", steps=20, halted=True, solved=False, rank=None))
    doc = leaderboard.build(recs, {"date": "x"})
    rows = doc["tracks"]["halting"]["s1"]
    assert [r["entry"] for r in rows] == ["halter", "hasty", "capper"]
    by = {r["entry"]: r for r in rows}
    assert by["halter"]["score"] == pytest.approx(5 / 6) and by["halter"]["halted"] == 1.0
    assert by["capper"]["score"] == 0 and by["capper"]["solved"] == 1.0 and by["capper"]["halted"] == 0.0
    assert by["capper"]["median_steps"] == 3000 and by["hasty"]["median_steps"] == 20
    assert doc["rules"]["halting"]["label"] == "halt+solved"
    assert "a capped trial did not halt" in doc["rules"]["halting"]["text"]
    md = leaderboard.markdown(doc)
    assert "| 1 | halter | p 9 | 0.83 [0.36, 1.00] | 0.83 | 1.00 | 0.83 | 6 |" in md


def _top_eq_records(with_field: bool = True) -> list[dict]:
    """On 4 unidentifiable worlds "holder" keeps the truth but ranks a smaller
    equivalent map first (top-eq) only once; "predictor" loses the truth twice but
    its top map always predicts every observation."""
    recs = []
    std = {"competition": "standard", "version": load_competition("standard").version}
    for w in range(4):
        extra = {"identifiable": False, "top_equivalent": w == 0} if with_field else {}
        recs.append(rec("holder", w, **std, rank=2, cover_step=50, **extra))
        extra = {"identifiable": False, "top_equivalent": True} if with_field else {}
        recs.append(rec("predictor", w, **std, solved=w < 2, rank=None, cover_step=80, **extra))
    return recs


def test_standard_headline_ranks_by_top_equivalent_and_old_results_fall_back_to_solved():
    assert load_competition("standard").rank_by == "top_equivalent"
    doc = leaderboard.build(_top_eq_records(), {"date": "x"})  # rank_by from the shipped competition
    assert doc["rank_by"] == "top_equivalent" and doc["rules"]["strategies"]["measure"] == "top_equivalent"
    rows = doc["tracks"]["strategies"]["s1"]
    assert [r["entry"] for r in rows] == ["predictor", "holder"]
    assert rows[0]["score"] == 1.0 and rows[0]["solved"] == 0.5 and rows[1]["top_equivalent"] == 0.25
    assert doc["suites"]["s1"]["unidentifiable"] == 4 and doc["suites"]["s1"]["worlds"] == 4

    by_solved = leaderboard.build(_top_eq_records(), {"date": "x"}, rank_by="solved")
    assert [r["entry"] for r in by_solved["tracks"]["strategies"]["s1"]] == ["holder", "predictor"]
    md = leaderboard.markdown(by_solved)
    assert "| top-eq |" in md  # shown beside solved when the records carry it

    old = leaderboard.build(_top_eq_records(with_field=False), {"date": "x"})
    assert old["rules"]["strategies"]["measure"] == "solved" and "predate" in old["rules"]["strategies"]["note"]
    assert [r["entry"] for r in old["tracks"]["strategies"]["s1"]] == ["holder", "predictor"]
    assert old["suites"]["s1"]["unidentifiable"] is None  # not known, so not claimed


def test_overall_standing_is_the_mean_of_per_suite_fractions():
    recs = [rec("a", w, suite="big", solved=w < 90, rank=1) for w in range(100)]  # 0.90 on a 100-world suite
    recs += [rec("a", w, suite="small", solved=False, rank=None) for w in range(4)]  # 0.00 on a 4-world one
    recs += [rec("b", w, suite="big", solved=w < 50, rank=1) for w in range(100)]  # 0.50
    recs += [rec("b", w, suite="small", solved=w < 2, rank=1) for w in range(4)]  # 0.50
    recs += [rec("c", w, suite="big") for w in range(100)]  # ran one suite only: ranked last
    doc = leaderboard.build(recs, {"date": "x"})
    standing = doc["standings"]["strategies"]
    assert [r["entry"] for r in standing] == ["b", "a", "c"]
    a = standing[1]
    assert a["score"] == pytest.approx(0.45) and a["suites"] == 2 and a["trials"] == 104
    assert a["per_suite"] == {"big": 0.9, "small": 0.0} and a["methods"]["score"] == "stratified"
    lo, hi = a["score_ci"]
    assert lo < 0.45 < hi


def test_the_board_does_not_depend_on_the_order_trials_finished_in():
    """compete writes records as trials finish (thread scheduling); re-rendering
    reads them in file order: both must give the same intervals, to the last digit."""
    recs = list(ResultsStore(ROOT / "leaderboards" / "standard.results.jsonl").values())
    want = leaderboard.build(recs, {"date": "x"})
    shuffled = [recs[i] for i in np.random.default_rng(7).permutation(len(recs))]
    assert leaderboard.build(shuffled, {"date": "x"}) == want
    assert leaderboard.build(recs[::-1], {"date": "x"}) == want


def test_unidentifiable_worlds_are_counted_per_table():
    recs = [rec("a", w, identifiable=w not in (3, 4), top_equivalent=True) for w in range(6)]
    recs += [rec("a", w, track="halting", halted=True, identifiable=True, top_equivalent=True) for w in range(3)]
    doc = leaderboard.build(recs, {"date": "x"})
    assert doc["suites"]["s1"]["unidentifiable"] == 2 and doc["suites"]["s1"]["worlds"] == 6
    assert doc["tracks"]["strategies"]["s1"][0]["unidentifiable"] == 2
    assert doc["tracks"]["halting"]["s1"][0]["unidentifiable"] == 0  # its 3 worlds are identifiable
    md = leaderboard.markdown(doc)
    assert "*6 worlds, 2 unidentifiable; manager hma n=100, stop cover:20000*" in md
    assert "Unidentifiable worlds (s1: 2 of 6)" in md
    assert "*3 worlds; manager hma n=100, stop halt:3000*" in md
    assert md.count("Unidentifiable worlds") == 1
    # without the field (older results) nothing is claimed
    old = leaderboard.build([rec("a", w) for w in range(6)], {"date": "x"})
    assert old["tracks"]["strategies"]["s1"][0]["unidentifiable"] is None
    assert "nidentifiable" not in leaderboard.markdown(old).split("Suites:")[1]


def test_failures_are_spelled_out():
    assert leaderboard.failures_text({"timeout": 1, "exhausted": 3}) == "3 exhausted, 1 timeout"
    assert leaderboard.failures_text({}) == "-"


def test_methods_are_stated_under_every_table():
    recs = [rec("a", w, repeat=k, solved=(w + k) % 3 > 0) for w in range(5) for k in range(3)]
    doc = leaderboard.build(recs, {"date": "x"}, descriptions={"a": "an entry that is described"})
    row = doc["tracks"]["strategies"]["s1"][0]
    assert row["methods"] == {"score": "clustered", "cost": "world-bootstrap"} and row["worlds"] == 5
    md = leaderboard.markdown(doc)
    assert "*5 worlds, 3 seeds each; manager hma n=100, stop cover:20000*" in md
    assert intervals.METHODS["clustered"] in md and intervals.METHODS["world-bootstrap"] in md
    assert "- `a`: an entry that is described" in md
    assert "Columns (fractions of trials): #: position; entry: the strategy or manager;" in md


# --- rendering in a terminal -----------------------------------------------------------------------------

LONG = "a-strategy-with-a-rather-long-name"


def _run_in_pty(args: list[str], columns: int) -> str:
    """Run the CLI with its stdout on a pseudo-terminal of ``columns`` columns; the output, colours stripped."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, columns, 0, 0))
    env = {**os.environ, **ENV, "COLUMNS": str(columns), "TERM": "xterm"}
    proc = subprocess.Popen([sys.executable, "-m", "topobench", *args], stdout=slave, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, env=env)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(60) == 0, proc.stderr.read().decode()
    text = b"".join(chunks).decode().replace("\r\n", "\n")
    return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text)


def _hand_results(path: Path) -> Path:
    store = ResultsStore(path)
    for w in range(6):
        for k in range(2):
            store.append(rec(LONG, w, repeat=k, solved=w > 0, identifiable=w != 3, top_equivalent=w > 1,
                             status="ok" if w else "exhausted"))
            store.append(rec("random-walk", w, repeat=k, solved=w > 2, identifiable=w != 3, top_equivalent=w > 2,
                             status="timeout" if w == 0 else "ok"))
            store.append(rec(LONG, w, suite="s2", repeat=k, identifiable=True, top_equivalent=True))
            store.append(rec("random-walk", w, suite="s2", repeat=k, identifiable=True, top_equivalent=w > 0))
            store.append(rec(LONG, w, track="halting", repeat=k, steps=3000, capped=True, identifiable=w != 3,
                             top_equivalent=True))
            store.append(rec("random-walk", w, track="halting", repeat=k, halted=True, identifiable=w != 3,
                             top_equivalent=True))
    return path


@pytest.mark.parametrize("columns", [100, 120])
def test_board_fits_a_terminal_without_truncation(tmp_path, columns):
    for results, names in ((ROOT / "leaderboards" / "standard.results.jsonl", ("random-walk", "infogain", "bfet")),
                           (_hand_results(tmp_path / "r.jsonl"), (LONG, "random-walk"))):
        text = _run_in_pty(["leaderboard", str(results)], columns)
        lines = text.splitlines()
        assert max(len(line) for line in lines) <= columns
        assert "…" not in text
        for name in names:
            rows = [line for line in lines if re.match(rf"\d+\s+{re.escape(name)}\s", line)]
            assert rows, name  # every table row on one line: position, full name, ... failures
            assert all(re.search(r"\d\.\d\d \[\d\.\d\d, \d\.\d\d\].*(-|exhausted|error|timeout)\s*$", r)
                       for r in rows), rows
    assert "track strategies — overall standing" in text and "track halting — suite s1" in text
    assert "suite s1 (6 worlds, 2 seeds each, 1 unidentifiable)" in text
    assert "2 exhausted" in text and "2 timeout" in text  # failures spelled out per status


def test_wide_board_and_descriptions_from_the_plugins(tmp_path):
    res = _hand_results(tmp_path / "r.jsonl")
    narrow = run_cli("leaderboard", str(res), env=ENV)
    wide = run_cli("leaderboard", str(res), "--wide", env=ENV)
    assert narrow.code == 0 and wide.code == 0, wide.err
    assert "peak MB" in wide.out and "peak MB" not in narrow.out and "plugin" in wide.out
    # random-walk is an installed plugin: its registry description is shown; the hand-made entry has none
    assert "uniform random walk over the non-reference edges (baseline)" in narrow.out
    assert LONG in narrow.out
    # descriptions stored beside the results (as compete writes them) win over the installed plugins
    (tmp_path / "r.jsonl.meta.json").write_text(json.dumps({"date": "then", "descriptions": {LONG: "told by meta"}}))
    stored = run_cli("leaderboard", str(res), env=ENV)
    assert "told by meta" in stored.out and "uniform random walk" not in stored.out
    doc = leaderboard.build(ResultsStore(res).values(), {"date": "x"})
    halting = doc["tracks"]["halting"]["s1"]
    assert [r["entry"] for r in halting] == ["random-walk", LONG]  # LONG is capped: it never halted


def test_committed_results_still_render(tmp_path):
    r = run_cli("leaderboard", str(ROOT / "leaderboards" / "paper.results.jsonl"), "--out", str(tmp_path), env=ENV)
    assert r.code == 0, r.err
    md = (tmp_path / "paper.md").read_text()
    assert "## Track strategies, overall standing" in md and "## Track managers, suite `paper-10-1.6`" in md


def test_the_scale_findings_in_the_docs_are_the_committed_boards():
    """docs/leaderboard.md quotes the committed scale board: each solved fraction and
    interval, and the unsolved trials' breakdown, as the results give them."""
    doc = (ROOT / "docs" / "leaderboard.md").read_text()
    board = json.loads((ROOT / "leaderboards" / "scale.json").read_text())
    for suite, rows in board["tracks"]["strategies"].items():
        for r in rows:
            lo, hi = r["solved_ci"]
            assert f"{r['solved']:.2f} [{lo:.2f}, {hi:.2f}]" in doc, (suite, r["entry"])
    recs = list(ResultsStore(ROOT / "leaderboards" / "scale.results.jsonl").values())
    assert len(recs) == 800 and {x["entry"] for x in recs} == {"bft", "lbe", "random-walk", "infogain"}
    unsolved = [x["result"] for x in recs if not x["result"]["solved"]]
    died = sum(x["status"] == "exhausted" for x in unsolved)
    capped = sum(x["capped"] for x in unsolved)
    assert f"Of the {len(unsolved)} unsolved trials" in doc and f"* {died} lost their whole hypothesis set" in doc
    assert f"* {capped} BFT walks hit the step cap" in doc
    assert f"* {len(unsolved) - died - capped} reached coverage" in doc
    assert {x["result"]["status"] for x in recs} <= {"ok", "exhausted"}
