"""Messages a user reads: coverage, a recording's last event, check's step times,
and the plugin template's own tests and README."""

from __future__ import annotations

import re
import types

from topobench.check import check_strategy
from topobench.plugins import Entry
from topobench.protocols import TrialResult
from topobench.recording import end_event
from topobench.strategies.base import NoOptions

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


class _Clock:
    """A stand-in for check's ``time``: every reading 1 us after the last, plus any ``advance``."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        self.now += 1e-6
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def test_check_does_not_report_a_first_call_warm_up_as_the_slowest_step(monkeypatch):
    import topobench.check as chk

    clock = _Clock()
    monkeypatch.setattr(chk, "time", types.SimpleNamespace(perf_counter=clock.perf_counter))
    warmed: list[bool] = []

    class WarmsUp:
        """Like a JIT-compiled strategy: its first call in the process costs a second."""

        def __init__(self, options):
            pass

        def reset(self, seed):
            pass

        def act(self, observation, belief):
            if not warmed:
                warmed.append(True)
                clock.advance(1.0)
            return 1 % observation.degree

    rep = check_strategy(Entry("strategy", "warmsup", WarmsUp, NoOptions, "", "test", "0"))
    assert rep.ok, rep.checks
    assert abs(rep.first_call_us - 1e6 - 1.0) < 1e-3
    assert abs(rep.step_us_max - 1.0) < 1e-6 and abs(rep.step_us_mean - 1.0) < 1e-6
    assert rep.to_json()["first_call_us"] == rep.first_call_us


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
