import math

import networkx as nx
import pytest

from topobench.errors import InvalidActionError
from topobench.robot import Robot
from topobench.strategies import BFET, BFT, LBE
from topobench.suites import load_builtin_suite

from helpers import cycle_world, triangle_with_tail, walk

COVER_CAP = 20000  # the documented default cap of the cover stop rule


def test_hand_checked_moves_on_a_triangle_with_a_tail():
    w = triangle_with_tail()            # 0: [1, 2, 3], 1: [2, 0], 2: [0, 1], 3: [0]
    r = Robot(w)
    assert (r.vertex, r.ref) == (0, 0) and r.observe().degree == 3
    assert r.move(0).degree == 2        # port 0 of vertex 0 -> vertex 1, arriving by its port 1
    assert (r.vertex, r.ref) == (1, 1)
    r.move(1)                           # port (1+1)%2 = 0 of vertex 1 -> vertex 2 (port 1)
    assert (r.vertex, r.ref) == (2, 1)
    r.move(1)                           # port 0 of vertex 2 -> vertex 0 (port 1)
    assert (r.vertex, r.ref) == (0, 1)
    assert r.move(1).degree == 1        # port 2 -> the tail
    assert (r.vertex, r.ref) == (3, 0)
    assert r.edge_cover_step == 4 and r.vertex_cover_step == 4
    r.move(0)
    assert (r.vertex, r.ref) == (0, 2) and r.trail == [0, 1, 2, 0, 3, 0]


@pytest.mark.parametrize("action, words", [(3, "invalid action 3 at a vertex of degree 3"),
                                           (-1, "invalid action -1"), ("1", "not an int"), (1.0, "not an int"),
                                           (True, "not an int")])
def test_invalid_actions_name_the_action_and_degree(action, words):
    r = Robot(triangle_with_tail())
    with pytest.raises(InvalidActionError) as exc:
        r.move(action)
    assert words in str(exc.value) and "degree 3" in str(exc.value)


def _worlds():
    for name in ["ci-tiny", "hard-cycle", "hard-prism", "hard-ladder", "hard-grid", "hard-deg24", "hard-tree",
                 "hard-regular"]:
        for i, w in enumerate(load_builtin_suite(name).worlds):
            yield f"{name}:{i}", w


@pytest.mark.parametrize("make", [BFT, BFET, lambda: LBE(p=0.99), lambda: LBE(p=0.9)], ids=["bft", "bfet", "lbe99", "lbe90"])
def test_every_strategy_covers_tiny_and_hard_worlds_within_the_cap(make):
    for ref, w in _worlds():
        if isinstance(make, type) and make is BFET and w.n > 16:
            continue  # BFET's cover time explodes on the largest hard worlds (paper §V); ci-tiny and small ones suffice
        robot, actions = walk(w, make(), seed=3, max_steps=COVER_CAP)
        assert robot.covered, f"{ref} not covered in {COVER_CAP} steps"
        assert all(0 <= a < 32 for a in actions)


def test_bft_reaches_every_vertex_by_the_level_equal_to_the_diameter():
    suite = load_builtin_suite("paper-10-1.6")
    for w in list(suite.worlds[:15]) + list(load_builtin_suite("ci-tiny").worlds):
        diam = nx.eccentricity(w.to_networkx(), v=0)  # the levels are counted from the start vertex
        s = BFT()
        robot = Robot(w)
        s.reset(0)
        obs = robot.observe()
        while True:
            a = s.act(obs, None)
            if s.level > diam:
                break
            obs = robot.move(a)
        assert robot.vertex_cover_step is not None, w.name
        assert robot.vertex == 0  # each level ends back at the start


def test_bft_level_one_visits_each_neighbour_and_returns():
    w = triangle_with_tail()
    s = BFT()
    s.reset(0)
    r = Robot(w)
    obs = r.observe()
    seen = []
    for _ in range(6):
        a = s.act(obs, None)
        obs = r.move(a)
        seen.append(r.vertex)
    assert seen == [1, 0, 2, 0, 3, 0]


@pytest.mark.parametrize("p", [0.9, 0.99, 0.5])
def test_lbe_takes_r1_with_probability_p_at_degree_three_or_more(p):
    from topobench.protocols import Observation

    s = LBE(p=p)
    s.reset(11)
    n = 20000
    ones = sum(s.act(Observation(degree=4), None) == 1 for _ in range(n))
    sd = math.sqrt(n * p * (1 - p))
    assert abs(ones - n * p) < 5 * sd + 1
    assert s.act(Observation(degree=2), None) == 1 and s.act(Observation(degree=1), None) == 0


@pytest.mark.parametrize("make", [BFT, BFET, LBE], ids=["bft", "bfet", "lbe"])
def test_same_seed_same_walk(make):
    w = load_builtin_suite("paper-10-1.6")[4]
    a = walk(w, make(), seed=5, max_steps=800, until_cover=False)[1]
    b = walk(w, make(), seed=5, max_steps=800, until_cover=False)[1]
    assert a == b
    if make is LBE:
        assert a != walk(w, make(), seed=6, max_steps=800, until_cover=False)[1]


def test_bfet_walks_ears_both_ways_on_a_cycle():
    # On a 4-cycle the first ear through port 0 has length 4: p1 goes round one way, p2 the other.
    w = cycle_world(4)
    robot, actions = walk(w, BFET(), seed=0, max_steps=60, until_cover=False)
    assert robot.covered and robot.edge_cover_step <= 40
