import subprocess
import sys
from collections import Counter

from topobench.harness.trial import run_trial
from topobench.plugins import load_registry
from topobench.protocols import Observation, TrialSpec


def test_registered_through_the_entry_point():
    entry = load_registry().get("strategy", "random-walk")
    assert entry.plugin == "randomwalk" and entry.version == "0.1.0"


def test_uniform_over_non_reference_edges():
    s = load_registry().get("strategy", "random-walk").create({})
    s.reset(1)
    counts = Counter(s.act(Observation(degree=4), None) for _ in range(6000))
    assert set(counts) == {1, 2, 3} and min(counts.values()) > 1800
    assert s.act(Observation(degree=1), None) == 0


def test_back_option_and_determinism():
    s = load_registry().get("strategy", "random-walk").create({"back": 0.5})
    s.reset(2)
    a = [s.act(Observation(degree=3), None) for _ in range(2000)]
    s.reset(2)
    assert a == [s.act(Observation(degree=3), None) for _ in range(2000)]
    assert 850 < a.count(0) < 1150


def test_a_trial_runs_and_covers():
    r = run_trial(TrialSpec(world="ci-tiny:3", strategy="random-walk", seed=0), load_registry()).result
    assert r.status == "ok" and r.cover_step is not None


def test_topobench_check_passes():
    r = subprocess.run([sys.executable, "-m", "topobench", "check", "random-walk"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "PASS" in r.stdout
