"""Genus of partial rotation systems, the incremental join test, and the managers' ``planar`` option."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topobench.errors import TopobenchError, TreeTooLargeError
from topobench.harness.lineage import TrueLineage, lineage_rank
from topobench.mapping.genus import (encode, export_genus, genus_of, join_keeps_planar, next_joined,
                                     rotation_genus, world_genus)
from topobench.mapping.managers import (DSTOptions, FullOptions, HMAOptions, TreeManager, make_manager,
                                        replay)
from topobench.mapping.policy import KEEP_ALL, KEEP_DST, KEEP_TOP_N, Policy
from topobench.mapping.reference import children, root
from topobench.strategies.lbe import LBE
from topobench.suites import builtin_suite_names, load_builtin_suite
from topobench.worlds.generators import generate
from topobench.worlds.world import build_world, world_from_positions

from helpers import walk
from test_engine import random_log, run_manager


def _partner(rotation, dropped=frozenset()):
    """A simple graph's rotation system (neighbours in port order) as ``joined[v][p]``,
    the edges in ``dropped`` (pairs ``{v, w}``) left pending."""
    return [[None if frozenset((v, w)) in dropped else (w, rotation[w].index(v)) for w in nbrs]
            for v, nbrs in enumerate(rotation)]


def _degrees(rotation):
    return [len(r) for r in rotation]


def _all_rotations(adjacency):
    """Every rotation system of a simple graph: each vertex's cyclic orders, neighbour 0 first."""
    per_vertex = [[[nbrs[0], *rest] for rest in itertools.permutations(nbrs[1:])] for nbrs in adjacency]
    return itertools.product(*per_vertex)


def torus_grid(rows, cols):
    """The rows x cols grid wrapped both ways, every vertex turning east, north, west, south."""
    at = lambda r, c: (r % rows) * cols + c % cols  # noqa: E731
    return [[at(r, c + 1), at(r + 1, c), at(r, c - 1), at(r - 1, c)] for r in range(rows) for c in range(cols)]


K4_TORUS = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]  # every vertex in increasing order: one face of 12 darts


# --- the genus of hand-made rotation systems ----------------------------------------------------------

def test_planar_drawings_have_genus_zero():
    cube = world_from_positions("cube", [(0, 0), (3, 0), (3, 3), (0, 3), (1, 1), (2, 1), (2, 2), (1, 2)],
                                [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
                                 (0, 4), (1, 5), (2, 6), (3, 7)])
    k4 = world_from_positions("k4", [(0, 0), (4, 0), (2, 4), (2, 1)], [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)])
    for w in (cube, k4):
        assert world_genus(w) == 0 and w.planar_embedding() is not None
    # V - E + F = 2: the cube has 6 faces, K4 4
    assert world_genus(cube) == 0 and genus_of(cube.degrees, cube.target) == 0


def test_k4_rotations_are_planar_or_toroidal():
    genera = [genus_of(_degrees(r), _partner(r)) for r in _all_rotations([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])]
    assert sorted(set(genera)) == [0, 1] and genera.count(0) == 2  # the embedding and its mirror image
    assert rotation_genus(K4_TORUS) == 1


def test_k33_and_k5_have_positive_genus_under_every_rotation():
    k33 = [[3, 4, 5]] * 3 + [[0, 1, 2]] * 3
    k5 = [[w for w in range(5) if w != v] for v in range(5)]
    g33 = {genus_of(_degrees(r), _partner(r)) for r in _all_rotations(k33)}
    g5 = {genus_of(_degrees(r), _partner(r)) for r in _all_rotations(k5)}
    assert g33 == {1, 2}  # 64 rotation systems, none planar; the maximum genus is (E - V + 1) / 2 rounded down
    assert g5 == {1, 2, 3}  # 7776 of them


@pytest.mark.parametrize("rows, cols", [(3, 3), (3, 4), (4, 4)])
def test_a_torus_grid_has_genus_one(rows, cols):
    assert rotation_genus(torus_grid(rows, cols)) == 1


def test_pending_ports_are_skipped_by_the_rotation():
    rows = cols = 4
    rot = torus_grid(rows, cols)
    seam = {frozenset((r * cols + cols - 1, r * cols)) for r in range(rows)}
    # without the horizontal wrap edges the torus grid is a cylinder: planar, its two rims two faces
    assert genus_of(_degrees(rot), _partner(rot, frozenset(seam))) == 0
    # one seam edge joins the two rims (different faces of one component): genus 1
    assert genus_of(_degrees(rot), _partner(rot, frozenset(seam - {min(seam, key=sorted)}))) == 1
    # a root with nothing joined, and a vertex with no joined port beside a triangle: genus 0, counted nowhere
    assert genus_of([3], [[None, None, None]]) == 0
    tri = [[(1, 1), (2, 0), None], [None, (0, 0)], [(0, 1), None], [None, None, None]]
    assert genus_of([3, 2, 2, 3], tri) == 0


def test_pending_ports_count_as_deleted_and_never_raise_the_genus():
    """A partial map with edges pending has the genus of the rotation system with
    those edges deleted from the vertices' lists — and never more than the whole."""
    rng = np.random.default_rng(5)
    k5 = [[w for w in range(5) if w != v] for v in range(5)]
    rotations = list(_all_rotations(k5))
    edges = [frozenset(e) for e in itertools.combinations(range(5), 2)]
    for i in rng.choice(len(rotations), size=60, replace=False):
        rot = rotations[i]
        dropped = frozenset(edges[j] for j in rng.choice(len(edges), size=int(rng.integers(1, 8)), replace=False))
        partial = genus_of(_degrees(rot), _partner(rot, dropped))
        deleted = [[w for w in nbrs if frozenset((v, w)) not in dropped] for v, nbrs in enumerate(rot)]
        assert partial == genus_of(_degrees(deleted), _partner(deleted)) <= genus_of(_degrees(rot), _partner(rot))


def test_a_port_joined_one_way_is_no_rotation_system():
    with pytest.raises(ValueError, match="not joined back"):
        genus_of([2, 2], [[(1, 0), None], [None, None]])


# --- the incremental test equals a full retrace -------------------------------------------------------

def _joins_of(h, r, d, multigraph):
    """The join children of ``h`` with the ports each joins (children's order)."""
    v, ref = h.position
    p = (ref + r) % h.degrees[v]
    kids = children(h, r, d, None, multigraph, 0, planar=True)
    if h.partner[v][p] is not None:
        return []
    return [(c, (v, p), c.position) for c in kids[:-1]]  # the last child is the new vertex


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(family=st.sampled_from(["delaunay", "grid", "prism", "deg24", "regular", "cycle"]),
       seed=st.integers(0, 10_000), steps=st.integers(2, 30), multigraph=st.booleans())
def test_incremental_genus_equals_a_full_retrace_on_every_candidate(family, seed, steps, multigraph):
    params = {"delaunay": {"n": 8, "ratio": 1.6}, "grid": {"rows": 2, "cols": 3}, "prism": {"k": 3},
              "deg24": {"k": 3, "subdivide": 2}, "regular": {"n": 6, "d": 3}, "cycle": {"n": 5}}[family]
    _, obs, acts = random_log(generate(family, seed, **params), steps, seed)
    mgr = run_manager(TreeManager(Policy(n=15, multigraph=multigraph), "reference"), obs[:1], [])
    for a, o in zip(acts, obs[1:]):
        for h in mgr._engine.hyps:
            g = genus_of(h.degrees, h.partner)
            for c, _, _ in _joins_of(h, a, o.degree, multigraph):
                after = genus_of(c.degrees, c.partner)
                assert after in (g, g + 1)  # one edge: the genus stays or rises by one
                if g == 0:
                    assert c.genus_raised == (after == 1)
        mgr.update(a, o)


def test_the_join_test_compiles_with_numba_and_agrees_with_a_retrace_both_ways():
    from numba import njit

    compiled = njit(join_keeps_planar)
    _, obs, acts = random_log(generate("delaunay", 3, n=8, ratio=1.6), 25, 3)
    mgr = run_manager(TreeManager(Policy(n=10, multigraph=True), "reference"), obs[:1], [])
    seen = set()
    for a, o in zip(acts, obs[1:]):
        for h in mgr._engine.hyps:
            if genus_of(h.degrees, h.partner):
                continue
            code, stride = encode(h.degrees, h.partner)
            arr = np.full((len(code), max(h.degrees)), -2, np.int64)  # ABSENT past the degree, as the fast engine
            for v, ports in enumerate(code):
                arr[v, :len(ports)] = ports
            deg = np.asarray(h.degrees, np.int64)
            for c, (v, p), (w, s) in _joins_of(h, a, o.degree, True):
                assert compiled(arr, deg, stride, v, p, w, s) == (not c.genus_raised) == (genus_of(c.degrees,
                                                                                                  c.partner) == 0)
                seen.add(c.genus_raised)
        mgr.update(a, o)
    assert seen == {False, True}


def test_next_joined_skips_pending_ports():
    partner = [[-1, 5, -1, 7, -1]]
    assert [next_joined(partner, [5], 0, q) for q in range(5)] == [1, 3, 3, 1, 1]
    assert next_joined([[-1, -1]], [2], 0, 0) == -1


# --- the truth of a planar world is never pruned ------------------------------------------------------

def _suite_planarity():
    return {name: load_builtin_suite(name).planar for name in builtin_suite_names()}


def test_stored_planarity_equals_a_fresh_computation():
    for name, flags in _suite_planarity().items():
        suite = load_builtin_suite(name)
        assert flags == tuple(world_genus(w) == 0 for w in suite.worlds), name
    flags = _suite_planarity()
    assert all(all(flags[s]) for s in flags if s.startswith("paper-"))  # Delaunay graphs, ports by angle
    assert not any(flags["hard-regular"][1:]) and flags["hard-regular"][0]
    # the 3-antiprism drawn with its inner triangle outside the outer one's edges crosses itself
    assert [i for i, f in enumerate(flags["hard-deg24"]) if not f] == [0, 1]
    assert [i for i, f in enumerate(flags["ci-tiny"]) if not f] == [7]


def test_the_true_lineage_of_every_planar_shipped_world_passes_every_join():
    """Along an LBE walk to edge coverage, every edge the truth joins between two
    known vertices keeps its known part planar (the only joins the option tests)."""
    joins = 0
    for name, flags in _suite_planarity().items():
        suite = load_builtin_suite(name)
        for i, world in enumerate(suite.worlds):
            if not flags[i]:
                continue
            _, acts = walk(world, LBE(p=0.99), seed=i, max_steps=3 * world.n_edges + 200)
            tl = TrueLineage(world)
            order = [0]
            stride = max(world.degrees) + 1
            partner = [[-1] * world.degree(0)]
            for a in acts:
                known, edges = len(tl.ids), set(tl.edges)
                tl.move(a)
                if len(tl.ids) > known:  # a new vertex: the join cannot close a cycle
                    order.append(max(tl.ids, key=tl.ids.__getitem__))
                    partner.append([-1] * world.degree(order[-1]))
                for v, p, w, s in tl.edges - edges:
                    if len(tl.ids) == known:
                        assert join_keeps_planar(partner, [len(x) for x in partner], stride, v, p, w, s), (name, i)
                        joins += 1
                    partner[v][p], partner[w][s] = w * stride + s, v * stride + p
    assert joins > 1000


@pytest.mark.parametrize("world", ["paper-10-1.6:4", "hard-grid:3", "ci-tiny:5"])
def test_planar_hma_holds_the_truth_of_a_planar_world(world):
    suite, i = world.split(":")
    w = load_builtin_suite(suite)[int(i)]
    _, obs, acts = random_log(w, 60, 1)
    mgr = make_manager("hma", HMAOptions(n=40, engine="reference", planar=True))
    mgr.start(obs[0])
    tl = TrueLineage(w)
    for a, o in zip(acts, obs[1:]):
        mgr.update(a, o)
        tl.move(a)
        assert all(export_genus(h) == 0 for h in mgr.ranked())
    assert mgr.rank_of(tl.export()) is not None and sum(mgr.planar_pruned) > 0


# --- the option: a subset of the unpruned tree, and a prior that can be wrong ---------------------------

def _canon(h):
    return tuple(h["degrees"]), tuple(map(tuple, h["edges"])), tuple(h["position"])


@pytest.mark.parametrize("world, steps, seed", [
    (build_world("k4-torus", K4_TORUS), 14, 2), (generate("prism", 0, k=3), 12, 2),
    (generate("grid", 0, rows=2, cols=3), 26, 0), (generate("delaunay", 4, n=6, ratio=1.4), 16, 4),
    (generate("cycle", 0, n=5), 14, 2),
])
def test_planar_keeps_exactly_the_genus_zero_part_of_the_full_tree(world, steps, seed):
    """Full tree: the planar set is the unpruned set's genus-0 part (every ancestor of a
    genus-0 map has genus 0, so none is lost on the way).  DST's threshold moves with
    the models it sees, so its planar set is only a part of the planar full tree's."""
    _, obs, acts = random_log(world, steps, seed)
    plain = make_manager("full", FullOptions(engine="reference"))
    planar = make_manager("full", FullOptions(engine="reference", planar=True))
    dst = make_manager("dst", DSTOptions(engine="reference", planar=True))
    for m in (plain, planar, dst):
        m.start(obs[0])
    for a, o in zip(acts, obs[1:]):
        for m in (plain, planar, dst):
            m.update(a, o)
        held = {_canon(h) for h in plain.ranked()}
        kept = {_canon(h) for h in planar.ranked()}
        assert kept <= held
        assert kept == {_canon(h) for h in plain.ranked() if export_genus(h) == 0}
        assert planar.planar_pruned[-1] == planar.candidate_sizes[-1] - len(kept)
        assert {_canon(h) for h in dst.ranked()} <= kept
    assert (sum(planar.planar_pruned) > 0) == (world.name != "cycle")


@pytest.mark.parametrize("world", [build_world("k4-torus", K4_TORUS), load_builtin_suite("hard-regular")[2]])
def test_on_a_non_planar_world_planar_loses_the_truth(world):
    """The option is a prior: the step the truth's known part first has positive genus
    it is pruned, and never comes back, while the unpruned tree keeps it."""
    assert world_genus(world) > 0
    _, obs, acts = random_log(world, 10 * world.n_edges, 0)
    planar = make_manager("hma", HMAOptions(n=2000, engine="reference", planar=True))
    plain = make_manager("hma", HMAOptions(n=2000, engine="reference"))
    tl = TrueLineage(world)
    for m in (planar, plain):
        m.start(obs[0])
    lost = None
    for t, (a, o) in enumerate(zip(acts, obs[1:])):
        planar.update(a, o)
        plain.update(a, o)
        tl.move(a)
        truth = tl.export()
        held = planar.rank_of(truth) is not None
        assert held == (export_genus(truth) == 0)
        assert lineage_rank(truth, plain.ranked()) is not None
        if not held and lost is None:
            lost = t
        if lost is not None and t > lost + 3:
            break
    assert lost is not None


def test_an_engine_without_the_genus_test_refuses_planar(monkeypatch):
    """An engine listed in ``NO_PLANAR`` refuses the option in one line rather than ignore it."""
    from topobench.mapping import options  # where NO_PLANAR and check_engine live

    assert all(opts(planar=True).planar for opts in (FullOptions, DSTOptions, HMAOptions))  # both engines have it
    monkeypatch.setattr(options, "NO_PLANAR", frozenset({"fast"}))
    with pytest.raises(TopobenchError, match="^planar=true is not yet supported by the fast engine; use engine="):
        TreeManager(Policy(planar=True), "fast")


def test_planar_counts_are_zero_without_the_option():
    _, obs, acts = random_log(generate("delaunay", 1, n=8, ratio=1.6), 30, 1)
    mgr = run_manager(make_manager("hma", HMAOptions(n=20, engine="reference")), obs, acts)
    assert mgr.planar_pruned == [0] * len(obs)
    assert root(3, None, 0).genus_raised is False


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(family=st.sampled_from(["delaunay", "grid", "prism", "deg24", "regular"]), seed=st.integers(0, 10_000),
       steps=st.integers(1, 40), n=st.integers(1, 40), keep=st.sampled_from(["hma", "dst", "full"]),
       multigraph=st.booleans())
def test_reference_and_fast_engines_agree_with_planar(family, seed, steps, n, keep, multigraph):
    """The fast engine's genus test (on its chunks) against the reference engine's: the same
    sizes, candidate counts, joins dropped per level and ranked sets."""
    params = {"delaunay": {"n": 8, "ratio": 1.6}, "grid": {"rows": 2, "cols": 4}, "prism": {"k": 4},
              "deg24": {"k": 3, "subdivide": 2}, "regular": {"n": 8, "d": 3}}[family]
    _, obs, acts = random_log(generate(family, seed, **params), steps, seed)
    pol = Policy(keep={"hma": KEEP_TOP_N, "dst": KEEP_DST, "full": KEEP_ALL}[keep], n=n, cap=4_000,
                 multigraph=multigraph, planar=True)
    runs = []
    for engine in ("reference", "fast"):
        pruned: list[int] = []
        try:
            sizes, cands, eng = replay(pol, engine, obs, acts, pruned)
        except TreeTooLargeError:
            runs.append(None)
            continue
        runs.append((sizes, cands, pruned, eng.export()))
    assert runs[0] == runs[1]
