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
from topobench.mapping.theta import theta_from_stats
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


@pytest.mark.parametrize("seed", range(6))
def test_dst_never_keeps_a_model_full_would_not(seed):
    w = generate("delaunay", 100 + seed, n=7, ratio=1.6)
    _, obs, acts = random_log(w, 18, seed)
    full, dst = make_manager("full", FullOptions()), make_manager("dst", DSTOptions())
    full.start(obs[0])
    dst.start(obs[0])
    for a, o in zip(acts, obs[1:]):
        full.update(a, o)
        dst.update(a, o)
        f = {_canon(h) for h in full.ranked()}
        d = [_canon(h) for h in dst.ranked()]
        assert set(d) <= f
        smallest = min(h["vertices"] for h in full.ranked())
        assert all(h["vertices"] <= 1.05 * smallest + 2 for h in dst.ranked())


def test_full_refuses_past_its_cap_and_suggests_hma():
    w = load_builtin_suite("paper-10-1.6")[0]
    _, obs, acts = random_log(w, 60, 1)
    mgr = make_manager("full", FullOptions(cap=50))
    with pytest.raises(TreeTooLargeError, match="over the cap of 50.*hma"):
        run_manager(mgr, obs, acts)


def _bft_log(world, steps):
    from topobench.strategies import BFT

    s = BFT()
    s.reset(0)
    r = Robot(world)
    obs = [r.observe()]
    acts = []
    for _ in range(steps):
        a = s.act(obs[-1], None)
        acts.append(a)
        obs.append(r.move(a))
    return obs, acts


def test_exhaustion_is_reported_and_recovery_carries_on():
    # measured: BFT on paper-10-1.6 world 0 empties a 100-hypothesis set at step 43
    w = load_builtin_suite("paper-10-1.6")[0]
    obs, acts = _bft_log(w, 80)
    dead = run_manager(make_manager("hma", HMAOptions(n=100)), obs, acts)
    assert dead.status == "exhausted" and dead.exhausted_step == 43
    assert dead.level_sizes[43] == 0 and dead.held == 0
    live = run_manager(make_manager("hma", HMAOptions(n=100, recover=True)), obs, acts)
    assert live.status == "ok" and live.held > 0
    assert live.recoveries and live.recoveries[0][0] == 43 and live.recoveries[0][1] >= 200
    assert len(live.level_sizes) == len(obs) and min(live.level_sizes) > 0
    tl = TrueLineage(w)
    for a in acts:
        tl.move(a)
    assert lineage_rank(tl.export(), live.ranked()) is not None


# --- features ---------------------------------------------------------------------

def _stats(groups):
    counts = [len(g) for g in groups]
    sums = [np.sum(g, axis=0) for g in groups]
    outers = [sum(np.outer(x, x) for x in g) for g in groups]
    return theta_from_stats(counts, sums, outers)


def test_theta_orders_fig5_style_clusterings():
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    clusters = [c + rng.normal(0, 0.5, size=(8, 2)) for c in centres]
    right = _stats(clusters)
    merged = _stats([np.vstack([clusters[0], clusters[1]]), clusters[2]])
    split = _stats([clusters[0][:4], clusters[0][4:], clusters[1], clusters[2]])
    assert right < merged < split
    assert right < 0.2 and split > 1.0


@settings(max_examples=800, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    family=st.sampled_from(["delaunay", "cycle", "prism", "grid", "tree", "deg24", "regular"]),
    seed=st.integers(0, 10_000),
    steps=st.integers(1, 45),
    n=st.integers(1, 40),
    keep=st.sampled_from(["hma", "hma", "dst", "full"]),
    sigma=st.sampled_from([None, None, 1.0, 8.0]),
    omega=st.sampled_from([0.5, 2.0, 5.0]),
    multigraph=st.booleans(),
)
def test_reference_and_fast_engines_agree(family, seed, steps, n, keep, sigma, omega, multigraph):
    params = {"delaunay": {"n": 8, "ratio": 1.5}, "cycle": {"n": 6}, "prism": {"k": 4}, "grid": {"rows": 2, "cols": 4},
              "tree": {"n": 8}, "deg24": {"k": 3, "subdivide": 2}, "regular": {"n": 8, "d": 3}}[family]
    w = generate(family, seed, **params)
    _, obs, acts = random_log(w, steps, seed, sigma)
    if keep == "hma":
        opts = dict(n=n, use_features=sigma is not None, omega=omega, multigraph=multigraph)
        pol = Policy(n=n, use_features=sigma is not None, omega=omega, multigraph=multigraph)
    else:
        pol = Policy(keep=KEEP_ALL if keep == "full" else KEEP_DST, cap=20_000, multigraph=multigraph)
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
