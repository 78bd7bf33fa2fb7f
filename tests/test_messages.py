"""Messages a user reads: coverage, a recording's last event, check's step times,
and the plugin template's own tests and README."""

from __future__ import annotations

import re

from topobench.protocols import TrialResult
from topobench.recording import end_event

from helpers import run_cli, run_package_tests


def test_run_says_where_coverage_was_reached_or_that_it_was_not():
    short = run_cli("run", "--world", "ci-tiny:0", "--stop", "steps:1")
    assert short.code == 0, short.err
    assert "1 steps; edge coverage not reached; vertex coverage not reached" in short.out
    full = run_cli("run", "--world", "ci-tiny:0", "--json").json()
    text = run_cli("run", "--world", "ci-tiny:0").out
    assert (f"edge coverage at step {full['cover_step']}; vertex coverage at step {full['vertex_cover_step']}"
            in text)
    assert "at not" not in short.out + text


def test_a_recordings_last_event_says_where_the_true_map_stands():
    assert end_event(TrialResult(status="ok", solved=True, rank=2)) == \
        "trial ended: ok, solved, the true map ranked 2"
    assert end_event(TrialResult(status="exhausted", solved=False, rank=None)) == \
        "trial ended: exhausted, not solved, the true map not held"


def test_check_does_not_report_a_first_call_warm_up_as_the_slowest_step():
    """The contestant's clock keeps a walk's first call (imports, JIT compiles,
    caches: no step's cost) out of the max that check reports."""
    from topobench.check import Report
    from topobench.contestant import _Clock

    walk = _Clock()
    for seconds in (1.0, 2e-6, 1e-6, 3e-6):  # a one-second warm-up, then three steps
        walk.add(seconds)
    other = _Clock()
    for seconds in (0.5, 4e-6):
        other.add(seconds)
    rep = Report("warmsup", "strategy", "test")
    rep.timing([tuple(walk.doc()), tuple(other.doc())])
    assert abs(rep.step_us_max - 4.0) < 1e-9
    assert rep.to_json()["step_us_max"] == rep.step_us_max


def test_the_template_tests_pass_whatever_options_the_strategy_has(tmp_path):
    """An author replaces the template's strategy (here: its option renamed): the
    package's own tests must still pass, so they may not name the template's options."""
    r = run_cli("new-plugin", "my-step", "--dir", str(tmp_path))
    assert r.code == 0, r.err
    pkg = tmp_path / "topobench-my-step"
    module = pkg / "topobench_my_step" / "__init__.py"
    module.write_text(re.sub(r"\bturn\b", "stride", module.read_text()))
    assert not re.findall(r"\bturn\b", (pkg / "tests" / "test_topobench_my_step.py").read_text())
    readme = (pkg / "README.md").read_text()
    assert not re.findall(r"https?://", readme)  # the project is on no package index to link to
    t = run_package_tests(pkg, tmp_path)
    assert t.returncode == 0, t.stdout + t.stderr
    assert "3 passed" in t.stdout


def test_help_joins_a_docstrings_lines_into_sentences():
    """Command help is flowed to the terminal's width, not broken where the docstring's lines end."""
    r = run_cli("--help", env={"COLUMNS": "200"})
    assert r.code == 0
    assert "refereed as in a competition: the strategy and manager run in a sandboxed contestant process" in r.out
