import subprocess
import sys

import pytest

from topobench.belief import Belief
from topobench.harness.trial import run_trial
from topobench.plugins import Entry, load_registry
from topobench.protocols import HALT, HypothesisView, Observation, TrialSpec

from topobench_refute import Model, Refute, RefuteOptions, best_plan, outcomes, path_to_gateway, predict, \
    score_sequence, UNKNOWN


def _view(degrees, edges, position, pending_ports=()):
    return HypothesisView(vertices=len(degrees), pending=len(pending_ports), closed=not pending_ports,
                          degrees=tuple(degrees), edges=tuple(edges), pending_ports=tuple(pending_ports),
                          position=position)


def _belief(*views):
    dicts = [v.model_dump() for v in views]
    return Belief(lambda k: dicts[:k] if k is not None else dicts, lambda: len(dicts))


# A star: the robot at vertex 0 (degree 3, arrived by port 0); ports 0, 1, 2 lead to leaves whose
# degrees differ between the models.
def _star(d0, d1, d2):
    degrees = [3, d0, d1, d2]
    edges = [(0, 0, 1, 0), (0, 1, 2, 0), (0, 2, 3, 0)]
    pending = [(v, p) for v in (1, 2, 3) for p in range(1, degrees[v])]
    return _view(degrees, edges, (0, 0), pending)


def test_registered_and_passes_check():
    assert load_registry().get("strategy", "refute").plugin == "refute"
    r = subprocess.run([sys.executable, "-m", "topobench", "check", "refute"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_predict_and_outcomes_follow_the_frames():
    h = _star(1, 2, 3)
    assert [predict(h, r) for r in range(3)] == [1, 2, 3]
    # arrived by port 1: r counts from there
    h1 = h.model_copy(update={"position": (0, 1)})
    assert [predict(h1, r) for r in range(3)] == [2, 3, 1]
    t = outcomes(Model(h), 2)
    assert t[(0,)] == (1,) and t[(0, 0)] == (1, 3)   # to the leaf and back to the centre
    assert t[(1, 1)] == (2, UNKNOWN)                 # the leaf's pending port


def test_takes_the_move_that_splits_the_weighted_mass_not_the_top_pair():
    # The top two models agree on r = 0 and r = 1 and differ only on r = 2 (3 against 4); the
    # eight models below them all agree with model 0 on r = 2 but split 4 : 4 on r = 1.  A rule
    # that separates the top two takes r = 2 and refutes one model; r = 1 refutes half the mass.
    top = [_star(1, 2, 3), _star(1, 2, 4)]
    rest = [_star(1, 2, 3)] * 4 + [_star(1, 4, 3)] * 4
    models = [Model(h) for h in top + rest]
    w = [1.0] * len(models)
    assert score_sequence([(2,), (2,)] + [(2,)] * 4 + [(4,)] * 4, w) > score_sequence([(3,), (4,)] + [(3,)] * 8, w)
    assert best_plan(models, w, depth=1)[1] == (1,)
    s = Refute(RefuteOptions(halt=False, opening=0))
    s.reset(0)
    assert s.act(Observation(degree=3), _belief(*top, *rest)) == 1


def test_a_join_to_test_is_worth_moving_for():
    # Model A keeps the place apart (the move leaves by a pending gateway); model B claims it is
    # a known vertex of degree 2.  With test_joins the move scores (the place may have another
    # degree); without it, nothing can refute B.
    a = _view([3, 2], [(0, 0, 1, 0)], (0, 0), [(0, 1), (0, 2), (1, 1)])
    b = _view([3, 2], [(0, 0, 1, 0), (0, 1, 1, 1)], (0, 0), [(0, 2)])
    preds = [(UNKNOWN,), (2,)]
    assert score_sequence(preds, [1.0, 1.0], prior={2: 0.5, 3: 0.5}) > 0
    assert score_sequence(preds, [1.0, 1.0], prior=None) == 0
    assert best_plan([Model(a), Model(b)], [1.0, 1.0], 1, prior={2: 0.5, 3: 0.5})[1] == (1,)


def test_the_guard_refuses_a_move_that_would_overflow_n():
    # r = 1 splits ten known models 6 : 5 but sends four models, each with eight pending ports
    # a degree-2 arrival could join, through a gateway; r = 2 refutes less and sends none.
    known = [_star(1, 2, 3)] * 5 + [_star(1, 3, 3)] * 5 + [_star(1, 2, 4)]
    pend = [(0, 1), (2, 1), (2, 2)] + [(v, p) for v in (3, 4, 5, 6) for p in (0, 1)]
    branchy = _view([3, 1, 3, 2, 2, 2, 2], [(0, 0, 1, 0), (0, 2, 2, 0)], (0, 0), pend)
    models = [Model(h) for h in known + [branchy] * 4]
    w = [1.0] * len(models)
    prior = {2: 1.0}
    assert Model(branchy).growth(prior) == 8
    assert best_plan(models, w, 1, prior=prior)[1] == (1,)  # unguarded: r = 1 refutes most
    assert best_plan(models, w, 1, prior=prior, room=10)[1] == (2,)
    assert best_plan(models, w, 1, prior=prior, room=40)[1] == (1,)  # room enough: no change


def test_heads_for_a_pending_gateway_when_nothing_refutes():
    h = _view([1, 2, 2], [(0, 0, 1, 0), (1, 1, 2, 0)], (0, 0), pending_ports=[(2, 1)])
    assert path_to_gateway(h) == 0
    s = Refute(RefuteOptions(opening=0))
    s.reset(0)
    assert s.act(Observation(degree=1), _belief(h)) == 0


def test_never_halts_while_the_top_model_has_a_pending_gateway():
    h = _view([2, 2], [(0, 0, 1, 0)], (0, 0), pending_ports=[(0, 1), (1, 1)])
    s = Refute(RefuteOptions(halt_after=1))
    s.reset(0)
    assert all(s.act(Observation(degree=2), _belief(h)) is not HALT for _ in range(100))
    closed = _view([2, 2], [(0, 0, 1, 0), (0, 1, 1, 1)], (0, 0))
    s.reset(0)
    acts = [s.act(Observation(degree=2), _belief(closed)) for _ in range(3)]
    assert acts[-1] is HALT


def test_deterministic_under_its_seed():
    reg = load_registry()
    spec = TrialSpec(world="paper-10-1.6:1", strategy="refute", stop="halt:150", seed=7)
    a = run_trial(spec, reg).result
    b = run_trial(spec, reg).result
    assert (a.steps, a.solved, a.rank, a.cover_step) == (b.steps, b.solved, b.rank, b.cover_step)


class _Watch(Refute):
    """Checks every action and records the top model whenever it halts."""

    halts: list = []
    bad: list = []

    def act(self, observation, belief):
        a = super().act(observation, belief)
        if a is HALT:
            _Watch.halts.append(belief.top(1)[0])
        elif not (type(a) is int and 0 <= a < observation.degree):
            _Watch.bad.append(a)
        return a


def _suites():
    return sorted(load_registry().entries["suite"])


@pytest.mark.parametrize("suite", _suites())
def test_valid_actions_and_halts_only_on_closed_models_on_every_suites_first_world(suite):
    reg = load_registry()
    reg.entries["strategy"]["watch"] = Entry("strategy", "watch", _Watch, RefuteOptions, "", "t", "0")
    _Watch.halts, _Watch.bad = [], []
    r = run_trial(TrialSpec(world=f"{suite}:0", strategy="watch", stop="halt:120", seed=3), reg).result
    assert r.status in ("ok", "exhausted"), r.reason
    assert _Watch.bad == []
    assert all(h.closed and h.pending == 0 for h in _Watch.halts)


# The dense-world rules (opening, crowded, dense).  The top two stars differ only on r = 2, so the
# refuting move is 2 while the LBE move (p = 1) at a degree-3 vertex is r = 1.
def _split_on_2():
    return _belief(_star(1, 2, 3), _star(1, 2, 4))


def test_the_opening_takes_lbe_moves_then_refutes():
    s = Refute(RefuteOptions(opening=2, p=1.0, halt=False))
    s.reset(0)
    assert [s.act(Observation(degree=3), _split_on_2()) for _ in range(3)] == [1, 1, 2]
    s = Refute(RefuteOptions(p=1.0, halt=False))  # on by default: 80 steps on dense worlds
    s.reset(0)
    assert s.act(Observation(degree=3), _split_on_2()) == 1   # mean degree 3 >= dense 3.0: the LBE opening
    s = Refute(RefuteOptions(p=1.0, halt=False, opening=0))   # the 0.1.0 walk
    s.reset(0)
    assert s.act(Observation(degree=3), _split_on_2()) == 2


def test_dense_gates_the_opening_on_the_mean_degree_observed():
    s = Refute(RefuteOptions(opening=5, dense=3.5, p=1.0, halt=False))
    s.reset(0)
    assert s.act(Observation(degree=3), _split_on_2()) == 2   # mean degree 3 < 3.5: no opening
    s = Refute(RefuteOptions(opening=5, dense=3.0, p=1.0, halt=False))
    s.reset(0)
    assert s.act(Observation(degree=3), _split_on_2()) == 1   # mean 3 >= 3.0: the opening's LBE move


def test_crowded_takes_an_lbe_move_instead_of_exploring_but_still_refutes():
    # At vertex 0 (degree 3, arrived by port 0): ports 0 and 1 lead to known leaves, port 2 is
    # pending, so exploring is r = 2; nothing refutes (one model).
    h = _view([3, 1, 1], [(0, 0, 1, 0), (0, 1, 2, 0)], (0, 0), pending_ports=[(0, 2)])
    assert path_to_gateway(h) == 2
    s = Refute(RefuteOptions(p=1.0, halt=False, opening=0, crowded=0))
    s.reset(0)
    assert s.act(Observation(degree=3), _belief(h)) == 2
    s = Refute(RefuteOptions(crowded=0.01, opening=0, p=1.0, halt=False))  # 1 held >= 0.01 * 100
    s.reset(0)
    assert s.act(Observation(degree=3), _belief(h)) == 1
    s = Refute(RefuteOptions(crowded=0.5, opening=0, p=1.0, halt=False))   # 1 held < 50: explores
    s.reset(0)
    assert s.act(Observation(degree=3), _belief(h)) == 2
    # crowded, but a known-edge refutation exists: it is taken
    s = Refute(RefuteOptions(crowded=0.01, opening=0, p=1.0, halt=False))
    s.reset(0)
    assert s.act(Observation(degree=3), _split_on_2()) == 2


# The rivals rule (0.3.0).  Two 4-vertex stars, the top and its twin, differ only on r = 2 (3 against
# 4).  Eight 5-vertex models agree with the top on r = 2 but split 4 : 4 on r = 1, so the mass of
# the whole set (rule 3) prefers r = 1; the models that could be first at the end are the two stars.
def _big(d1):
    degrees = [3, 1, d1, 3, 1]
    edges = [(0, 0, 1, 0), (0, 1, 2, 0), (0, 2, 3, 0), (3, 1, 4, 0)]
    pending = [(2, p) for p in range(1, d1)] + [(3, 2)]
    return _view(degrees, edges, (0, 0), pending)


def _twins_and_larger():
    return _belief(_star(1, 2, 3), _star(1, 2, 4), *[_big(2)] * 4, *[_big(4)] * 4)


def test_rivals_settle_the_models_that_could_be_first_before_the_mass():
    s = Refute(RefuteOptions(opening=0, p=1.0, halt=False))  # rivals = 20 by default
    s.reset(0)
    assert s.decide(Observation(degree=3), _twins_and_larger()) == (2, "rival")
    s = Refute(RefuteOptions(opening=0, p=1.0, halt=False, rivals=0))  # refute 0.2.0: the mass
    s.reset(0)
    assert s.decide(Observation(degree=3), _twins_and_larger()) == (1, "refute")


def test_rivals_take_at_most_their_count_in_a_row_and_only_on_dense_worlds():
    s = Refute(RefuteOptions(opening=0, p=1.0, halt=False, rivals=2))
    s.reset(0)
    rules = [s.decide(Observation(degree=3), _twins_and_larger())[1] for _ in range(4)]
    assert rules == ["rival", "rival", "refute", "rival"]
    s = Refute(RefuteOptions(opening=0, p=1.0, halt=False, dense=3.5))  # mean degree 3 < 3.5
    s.reset(0)
    assert s.decide(Observation(degree=3), _twins_and_larger()) == (1, "refute")


def test_rivals_need_two_models_no_larger_than_the_top():
    # one 4-vertex star on top, the split among the larger models only: rule 3 decides
    s = Refute(RefuteOptions(opening=0, p=1.0, halt=False))
    s.reset(0)
    assert s.decide(Observation(degree=3), _belief(_star(1, 2, 3), *[_big(2)] * 4, *[_big(4)] * 4)) == (1, "refute")
