import subprocess
import sys

import pytest

from topobench.belief import Belief
from topobench.harness.trial import run_trial
from topobench.plugins import load_registry
from topobench.protocols import HALT, HypothesisView, Observation, TrialSpec

from topobench_infogain import InfoGain, InfoGainOptions, path_to_gateway, predict


def _view(degrees, edges, position, pending_ports=()):
    return HypothesisView(vertices=len(degrees), pending=len(pending_ports), closed=not pending_ports,
                          degrees=tuple(degrees), edges=tuple(edges), pending_ports=tuple(pending_ports),
                          position=position)


def _belief(*views):
    dicts = [v.model_dump() for v in views]
    return Belief(lambda k: dicts[:k] if k is not None else dicts, lambda: len(dicts))


def test_registered_and_passes_check():
    assert load_registry().get("strategy", "infogain").plugin == "infogain"
    r = subprocess.run([sys.executable, "-m", "topobench", "check", "infogain"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_picks_the_move_that_separates_two_hypotheses():
    # robot at vertex 0 (degree 3), arrived by port 0.  Port 1 leads to a degree-3 vertex in h1
    # but a degree-4 vertex in h2; ports 0 and 2 lead to the same degrees in both.
    h1 = _view([3, 2, 3, 2], [(0, 0, 1, 0), (0, 1, 2, 0), (0, 2, 3, 0), (1, 1, 2, 1), (2, 2, 3, 1)], (0, 0))
    h2 = _view([3, 2, 4, 2, 1, 1], [(0, 0, 1, 0), (0, 1, 2, 0), (0, 2, 3, 0), (1, 1, 2, 1), (2, 2, 4, 0),
                                     (2, 3, 5, 0), (3, 1, 3, 1)], (0, 0))
    assert predict(h1, 1) == 3 and predict(h2, 1) == 4 and predict(h1, 2) == predict(h2, 2)
    s = InfoGain(InfoGainOptions(epsilon=0.0))
    s.reset(0)
    assert s.act(Observation(degree=3), _belief(h1, h2)) == 1
    # the same with the reference one port round: now r = 0 separates them
    h1r, h2r = (h.model_copy(update={"position": (0, 1)}) for h in (h1, h2))
    s.reset(0)
    assert s.act(Observation(degree=3), _belief(h1r, h2r)) == 0


def test_heads_for_the_pending_gateway_of_a_nearly_closed_top_model():
    # a path 0 - 1 - 2; vertex 2 has a pending port; the robot is at 0
    h = _view([1, 2, 2], [(0, 0, 1, 0), (1, 1, 2, 0)], (0, 0), pending_ports=[(2, 1)])
    assert path_to_gateway(h) == 0
    s = InfoGain(InfoGainOptions(epsilon=0.0))
    s.reset(0)
    assert s.act(Observation(degree=1), _belief(h)) == 0


def test_never_halts_while_the_top_model_has_pending_gateways():
    h = _view([2, 2], [(0, 0, 1, 0)], (0, 0), pending_ports=[(0, 1), (1, 1)])
    s = InfoGain(InfoGainOptions(epsilon=0.0, halt_after=1))
    s.reset(0)
    assert all(s.act(Observation(degree=2), _belief(h)) is not HALT for _ in range(200))
    closed = _view([2, 2], [(0, 0, 1, 0), (0, 1, 1, 1)], (0, 0))
    s.reset(0)
    acts = [s.act(Observation(degree=2), _belief(closed)) for _ in range(3)]
    assert acts[-1] is HALT


class _Watch(InfoGain):
    """Records the belief's top model whenever it halts."""

    halts: list = []

    def act(self, observation, belief):
        a = super().act(observation, belief)
        if a is HALT:
            _Watch.halts.append(belief.top(1)[0])
        return a


@pytest.mark.parametrize("suite", ["ci-tiny", "hard-prism", "hard-tree", "hard-grid", "paper-10-1.4"])
def test_valid_actions_and_halts_only_on_closed_models_in_real_trials(suite):
    from topobench.plugins import Entry

    reg = load_registry()
    reg.entries["strategy"]["watch"] = Entry("strategy", "watch", _Watch, InfoGainOptions, "", "t", "0")
    _Watch.halts = []
    n = len(reg.get("suite", suite).create())
    for i in range(min(n, 5)):
        r = run_trial(TrialSpec(world=f"{suite}:{i}", strategy="watch", stop="halt:1500", seed=i), reg).result
        assert r.status in ("ok", "exhausted"), r.reason
    assert all(h.closed for h in _Watch.halts)
