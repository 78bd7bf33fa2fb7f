"""The exploration tree, the managers and both engines."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topobench.errors import TreeTooLargeError
from topobench.harness.lineage import TrueLineage, lineage_rank
from topobench.mapping.managers import DSTOptions, FullOptions, HMAOptions, TreeManager, make_manager, replay
from topobench.mapping.policy import KEEP_ALL, KEEP_DST, Policy
from topobench.mapping.theta import DISPERSIONS
from topobench.protocols import Observation
from topobench.robot import Robot
from topobench.scoring import anchored_match, true_rank
from topobench.suites import load_builtin_suite
from topobench.worlds.features import draw_feature_means
from topobench.worlds.generators import generate

from helpers import cycle_world, triangle_with_tail


def random_log(world, steps, seed, sigma=None):
    """A uniformly random walk and its log (observations, actions)."""
    rng = np.random.default_rng(seed)
    if sigma is not None:
        world = world.with_features(draw_feature_means(world.n, sigma, rng))
    robot = Robot(world, 0, feature_rng=rng)
    obs = [robot.observe()]
    acts = []
    for _ in range(steps):
        a = int(rng.integers(obs[-1].degree))
        acts.append(a)
        obs.append(robot.move(a))
    return world, obs, acts


def run_manager(mgr, obs, acts):
    mgr.start(obs[0])
    for a, o in zip(acts, obs[1:]):
        mgr.update(a, o)
    return mgr


# --- the exploration tree, exactly ------------------------------------------------

def test_fig6_full_tree_sizes_on_a_cycle_with_r1():
    for engine in ("reference", "fast"):
        mgr = make_manager("full", FullOptions(engine=engine))
        obs = [Observation(degree=2)] * 5
        run_manager(mgr, obs, [1] * 4)
        assert mgr.level_sizes == [1, 1, 1, 2, 3], engine
        top = mgr.ranked()[0]   # the three-vertex closed triangle ranks first
        assert top["vertices"] == 3 and top["closed"]


def test_triangle_with_tail_hand_checked_tree():
    # start at 0 (deg 3), go to 1 (deg 2), on to 2 (deg 2), back to 0 (deg 3)
    obs = [Observation(degree=d) for d in (3, 2, 2, 3)]
    mgr = run_manager(make_manager("full", FullOptions()), obs, [0, 1, 1])
    # level 1: new vertex only; level 2: join to vertex 1? no (1 is the only deg-2 vertex and is v itself) -> new;
    # level 3: degree 3 -> vertex 0 (ports 1 or 2; 0 is adjacent to 2? no, 0 is joined to 1 only) or new.
    assert mgr.level_sizes == [1, 1, 1, 3]
    sizes = sorted(h["vertices"] for h in mgr.ranked())
    assert sizes == [3, 3, 4]


def _brute_force(obs, acts, multigraph=False):
    """Every partial map consistent with a log, by recursion over immutable states.

    Written apart from both engines: a state is (degrees tuple, frozenset of joined
    port pairs, position); the result is the set of final states."""
    def rec(t, degs, joins, pos):
        if t == len(acts):
            yield degs, joins, pos
            return
        v, q = pos
        p = (q + acts[t]) % degs[v]
        d = obs[t + 1].degree
        partner = {}
        for a, b in joins:
            partner[a], partner[b] = b, a
        if (v, p) in partner:
            w, s = partner[(v, p)]
            if degs[w] == d:
                yield from rec(t + 1, degs, joins, (w, s))
            return
        adjacent = {partner[(v, x)][0] for x in range(degs[v]) if (v, x) in partner}
        for w, dw in enumerate(degs):
            if dw != d or (not multigraph and (w == v or w in adjacent)):
                continue
            for s in range(dw):
                if (w, s) not in partner and (w, s) != (v, p):
                    yield from rec(t + 1, degs, joins | {((v, p), (w, s))}, (w, s))
        yield from rec(t + 1, degs + (d,), joins | {((v, p), (len(degs), 0))}, (len(degs), 0))

    out = []
    for degs, joins, pos in rec(0, (obs[0].degree,), frozenset(), (0, 0)):
        edges = sorted(list(min(a, b)) + list(max(a, b)) for a, b in joins)
        out.append((degs, tuple(map(tuple, edges)), pos))
    return out


def _canon(h):
    return tuple(h["degrees"]), tuple(tuple(e) for e in h["edges"]), tuple(h["position"])


@pytest.mark.parametrize("family, params, steps, seed", [
    ("cycle", {"n": 5}, 12, 1), ("prism", {"k": 3}, 10, 2), ("grid", {"rows": 2, "cols": 3}, 10, 3),
    ("delaunay", {"n": 6, "ratio": 1.4}, 9, 4), ("tree", {"n": 6}, 12, 5), ("deg24", {"k": 3, "subdivide": 2}, 9, 6),
    ("regular", {"n": 6, "d": 3}, 8, 7),
])
@pytest.mark.parametrize("multigraph", [False, True])
def test_full_tree_equals_brute_force_enumeration(family, params, steps, seed, multigraph):
    w = generate(family, seed, **params)
    _, obs, acts = random_log(w, steps, seed)
    expected = _brute_force(obs, acts, multigraph)
    for engine in ("reference", "fast"):
        mgr = run_manager(make_manager("full", FullOptions(engine=engine, multigraph=multigraph)), obs, acts)
        got = [_canon(h) for h in mgr.ranked()]
        assert len(got) == len(set(got)) == len(expected)
        assert set(got) == set(expected)
        # and at every level the size equals the brute force's on the prefix
        for t in (steps // 2, steps - 1):
            assert mgr.level_sizes[t] == len(_brute_force(obs[: t + 1], acts[:t], multigraph))


def test_the_truth_is_in_the_full_tree_at_every_step():
    w = load_builtin_suite("paper-10-1.2")[2]
    _, obs, acts = random_log(w, 30, 9)
    tl = TrueLineage(w)
    mgr = make_manager("full", FullOptions())
    mgr.start(obs[0])
    for a, o in zip(acts, obs[1:]):
        mgr.update(a, o)
        tl.move(a)
        assert lineage_rank(tl.export(), mgr.ranked()) is not None


# --- managers ---------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_hma_with_n_at_least_the_full_tree_equals_full(seed):
    w = generate("delaunay", seed, n=7, ratio=1.4)
    _, obs, acts = random_log(w, 25, seed)
    full = run_manager(make_manager("full", FullOptions()), obs, acts)
    hma = run_manager(make_manager("hma", HMAOptions(n=max(full.level_sizes))), obs, acts)
    assert hma.level_sizes == full.level_sizes
    assert hma.ranked() == full.ranked()


def _lockstep(obs, acts, *managers):
    """Start the managers on the log and step them together; yields, after each step,
    the smallest model the last manager held before it."""
    for m in managers:
        m.start(obs[0])
    for a, o in zip(acts, obs[1:]):
        before = min(h["vertices"] for h in managers[-1].ranked())
        for m in managers:
            m.update(a, o)
        yield before


@pytest.mark.parametrize("smallest", ["held", "level"])
@pytest.mark.parametrize("seed", range(6))
def test_dst_never_keeps_a_model_full_would_not(seed, smallest):
    w = generate("delaunay", 100 + seed, n=7, ratio=1.6)
    _, obs, acts = random_log(w, 18, seed)
    full, dst = make_manager("full", FullOptions()), make_manager("dst", DSTOptions(smallest=smallest))
    for before in _lockstep(obs, acts, full, dst):
        f = {_canon(h) for h in full.ranked()}
        d = [_canon(h) for h in dst.ranked()]
        assert set(d) <= f
        # s: the smallest model held before the step, or the smallest kept (= smallest candidate) after it
        s = before if smallest == "held" else min(h["vertices"] for h in dst.ranked())
        assert all(h["vertices"] <= 1.05 * s + 2 for h in dst.ranked())


def test_dst_readings_of_s_differ_by_a_vertex_of_slack():
    """The two readings of DST's s keep different sets on real walks (Table I: 0.81 vs 0.95
    solved at ratio 1.4); on the first step that differs, 'level' keeps everything 'held'
    keeps plus models exactly one vertex larger than held's threshold allows."""
    w = generate("delaunay", 7, n=10, ratio=1.4)
    _, obs, acts = random_log(w, 60, 3)
    held, level = make_manager("dst", DSTOptions(smallest="held")), make_manager("dst", DSTOptions(smallest="level"))
    for s in _lockstep(obs, acts, level, held):
        h_set, l_set = {_canon(h) for h in held.ranked()}, {_canon(h) for h in level.ranked()}
        if h_set != l_set:
            assert h_set < l_set
            extra = [h["vertices"] for h in level.ranked() if _canon(h) not in h_set]
            assert all(1.05 * s + 2 < v <= 1.05 * (s + 1) + 2 for v in extra)
            return
    pytest.fail("the two readings of s never differed")


@settings(max_examples=800, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    family=st.sampled_from(["delaunay", "cycle", "prism", "grid", "tree", "deg24", "regular"]),
    seed=st.integers(0, 10_000),
    steps=st.integers(1, 45),
    n=st.integers(1, 40),
    keep=st.sampled_from(["hma", "hma", "dst", "dst-level", "full"]),
    sigma=st.sampled_from([None, None, 1.0, 8.0]),
    omega=st.sampled_from([0.5, 2.0, 5.0]),
    multigraph=st.booleans(),
    dispersion=st.sampled_from(DISPERSIONS),
)
def test_reference_and_fast_engines_agree(family, seed, steps, n, keep, sigma, omega, multigraph, dispersion):
    params = {"delaunay": {"n": 8, "ratio": 1.5}, "cycle": {"n": 6}, "prism": {"k": 4}, "grid": {"rows": 2, "cols": 4},
              "tree": {"n": 8}, "deg24": {"k": 3, "subdivide": 2}, "regular": {"n": 8, "d": 3}}[family]
    w = generate(family, seed, **params)
    _, obs, acts = random_log(w, steps, seed, sigma)
    if keep == "hma":
        pol = Policy(n=n, use_features=sigma is not None, omega=omega, multigraph=multigraph, dispersion=dispersion)
    else:
        pol = Policy(keep=KEEP_ALL if keep == "full" else KEEP_DST, cap=20_000, multigraph=multigraph,
                     dst_smallest="level" if keep == "dst-level" else "held")
    try:
        ref = replay(pol, "reference", obs, acts)
    except TreeTooLargeError:
        with pytest.raises(TreeTooLargeError):
            replay(pol, "fast", obs, acts)
        return
    fast = replay(pol, "fast", obs, acts)
    assert ref[0] == fast[0] and ref[1] == fast[1]
    assert ref[2].export() == fast[2].export()


# --- scoring ----------------------------------------------------------------------

def test_solved_for_the_true_lineage_and_not_for_a_wrong_closed_model():
    w = load_builtin_suite("ci-tiny")[2]  # a triangular prism: every degree is 3
    _, obs, acts = random_log(w, 200, 4)
    tl = TrueLineage(w)
    r = Robot(w)
    for a in acts:
        tl.move(a)
        r.move(a)
    truth = tl.export()
    assert truth["closed"]
    assert anchored_match(w, truth, (r.vertex, r.ref))
    assert true_rank(w, [dict(truth, position=[0, 0])] + [truth], (r.vertex, r.ref)) in (1, 2)
    # the same graph with the robot placed one port round is a different anchored map
    wrong_pos = dict(truth, position=[truth["position"][0], (truth["position"][1] + 1) % 3])
    assert not anchored_match(w, wrong_pos, (r.vertex, r.ref))
    # swap the far ends of two edges: still closed, same degrees, not the world
    e = [list(x) for x in truth["edges"]]
    e[0][2:], e[1][2:] = e[1][2:], e[0][2:]
    wrong = dict(truth, edges=sorted(e))
    assert not anchored_match(w, wrong, (r.vertex, r.ref))


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_rank_of_and_has_closed_agree_with_the_export(engine):
    w = load_builtin_suite("paper-10-1.2")[3]
    _, obs, acts = random_log(w, 120, 2)
    tl = TrueLineage(w)
    mgr = make_manager("hma", HMAOptions(n=30, engine=engine))
    mgr.start(obs[0])
    ranks = []
    for a, o in zip(acts, obs[1:]):
        mgr.update(a, o)
        tl.move(a)
        ranked = mgr.ranked()
        assert mgr.rank_of(tl.export()) == lineage_rank(tl.export(), ranked)
        assert mgr.has_closed() == any(h["closed"] for h in ranked)
        ranks.append(mgr.rank_of(tl.export()))
    assert any(r is not None for r in ranks)
    assert mgr.rank_of(dict(tl.export(), position=[99, 0])) is None
