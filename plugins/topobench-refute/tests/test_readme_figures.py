"""The README's table of board figures is what the committed paper board says.

The board lives in the topobench repository that ships this plugin
(``leaderboards/paper.json``); installed elsewhere, the test is skipped.
"""

from __future__ import annotations

import json
import re
from importlib.metadata import version
from pathlib import Path

import pytest

REFUTE_VERSION = version("topobench-refute")

HERE = Path(__file__).resolve().parent.parent
BOARD = HERE.parent.parent / "leaderboards" / "paper.json"
SECTION = "## On the committed boards"
# "0.98 [0.93, 1.00] (0.96), 143" or "1.00 (0.98), 1 453": solved, its interval, top-eq, median cover
CELL = re.compile(r"^(\d\.\d\d)(?: \[(\d\.\d\d), (\d\.\d\d)\])? \((\d\.\d\d)\), ([\d ]+(?:\.\d)?)$")


def _rows() -> list[tuple[str, str, str]]:
    text = (HERE / "README.md").read_text()
    assert SECTION in text
    body = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    assert f"({REFUTE_VERSION})" in text.split(SECTION, 1)[1].splitlines()[0]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in body.splitlines()
            if line.startswith("| paper-")]
    assert len(rows) == 8
    return [(r[0], r[1], r[2]) for r in rows]


@pytest.mark.skipif(not BOARD.is_file(), reason="the committed paper board is not beside this plugin")
def test_the_readme_board_table_is_the_committed_paper_board():
    board = json.loads(BOARD.read_text())["tracks"]["strategies"]
    for suite, refute_cell, lbe_cell in _rows():
        by_entry = {row["entry"]: row for row in board[suite]}
        assert by_entry["refute"]["version"] == REFUTE_VERSION
        for entry, cell in (("refute", refute_cell), ("lbe", lbe_cell)):
            m = CELL.match(cell)
            assert m, (suite, cell)
            row = by_entry[entry]
            solved, lo, hi, top_eq, cover = m.groups()
            assert solved == f"{row['solved']:.2f}", (suite, entry)
            if lo is not None:
                assert [lo, hi] == [f"{x:.2f}" for x in row["solved_ci"]], (suite, entry)
            assert top_eq == f"{row['top_equivalent']:.2f}", (suite, entry)
            cover = cover.replace(" ", "")  # as the board prints it: whole steps unless given
            assert cover == (f"{row['median_cover']:.1f}" if "." in cover else f"{row['median_cover']:.0f}"), \
                (suite, entry)


# --- the "Against the goal" table: refute's beyond2 trials paired with LBE's ------------------

GOAL = "## Against the goal"
RESULTS = HERE / "results"
OURS = RESULTS / f"beyond2-refute-{REFUTE_VERSION}.results.jsonl"
THEIRS = RESULTS / "beyond2.results.jsonl"  # LBE's (and infogain's) rows of the same competition
TRACKS = {"coverage": "strategies", "halting": "halting"}
# "0.98 vs 0.96 (+0.02 [+0.00, +0.05])": refute, LBE, the paired difference and its interval
PAIR = re.compile(r"^(\d\.\d\d) vs (\d\.\d\d) \(([+−-]\d\.\d\d) \[([+−-]\d\.\d\d), ([+−-]\d\.\d\d)\]\)$")
# "142 (1 323)": refute's median steps (LBE's)
STEPS = re.compile(r"^([\d ]+) \(([\d ]+)\)$")
# "yes (1/9)": at most a fifth of LBE's median, and the ratio rounded
FIFTH = re.compile(r"^(yes|no) \(1/(\d+)\)$")


def _compare():
    import importlib.util
    spec = importlib.util.spec_from_file_location("refute_compare", HERE / "compare.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _goal_rows() -> list[list[str]]:
    text = (HERE / "README.md").read_text()
    assert GOAL in text
    section = text.split(GOAL, 1)[1]
    assert f"({REFUTE_VERSION})" in section.splitlines()[0]
    body = section.split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in body.splitlines()
            if line.startswith(("| coverage", "| halting"))]
    rows = [r for r in rows if len(r) == 6]  # the goal table, not compare.py's whole table below it
    assert len(rows) == 4
    return rows


def _signed(x: str) -> str:
    return x.replace("−", "-")


@pytest.mark.skipif(not (OURS.is_file() and THEIRS.is_file()), reason="the beyond2 results are not beside the README")
def test_the_readme_goal_table_is_the_committed_beyond2_results():
    import numpy as np

    compare = _compare()
    data = compare.load([THEIRS, OURS], {"refute": REFUTE_VERSION})
    for track, suite, solved_cell, top_cell, steps_cell, fifth_cell in _goal_rows():
        by = data[(TRACKS[track], suite)]
        worlds = sorted(by["refute"])
        assert worlds == sorted(by["lbe"]) and len(worlds) == 100, (track, suite)
        ours = [by["refute"][w] for w in worlds]
        lbe = [by["lbe"][w] for w in worlds]
        for i, cell in ((0, solved_cell), (1, top_cell)):
            m = PAIR.match(cell)
            assert m, (track, suite, cell)
            a = np.array([r[i] for r in ours]); b = np.array([r[i] for r in lbe])
            mean, lo, hi = compare.paired(a, b)
            assert list(m.groups()[:2]) == [f"{a.mean():.2f}", f"{b.mean():.2f}"], (track, suite, i)
            assert [_signed(x) for x in m.groups()[2:]] == [f"{mean:+.2f}", f"{lo:+.2f}", f"{hi:+.2f}"], \
                (track, suite, i)
        m = STEPS.match(steps_cell)
        assert m, (track, suite, steps_cell)
        med = float(np.median([r[2] for r in ours])); lmed = float(np.median([r[2] for r in lbe]))
        assert [x.replace(" ", "") for x in m.groups()] == [f"{med:.0f}", f"{lmed:.0f}"], (track, suite)
        m = FIFTH.match(fifth_cell)
        assert m, (track, suite, fifth_cell)
        assert m.group(1) == ("yes" if med <= lmed / 5 else "no"), (track, suite)
        assert int(m.group(2)) == round(lmed / med), (track, suite)
