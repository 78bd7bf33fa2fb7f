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
