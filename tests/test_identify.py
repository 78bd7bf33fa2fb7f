"""Identifiability of worlds and predictive correctness of the top map (topobench.identify)."""

from __future__ import annotations

import json
from itertools import product

import networkx as nx
import numpy as np
import pytest

from helpers import cycle_world
from topobench.harness.lineage import TrueLineage
from topobench.harness.trial import run_trial
from topobench.identify import (
    PortGraph, equivalent, minimal_model, minimise, realisations, source_identifiability, top_equivalent,
    world_facts,
)
from topobench.mapping.policy import KEEP_ALL, Policy
from topobench.mapping.reference import ReferenceEngine
from topobench.protocols import TrialSpec
from topobench.robot import Robot
from topobench.suites import builtin_suite_names, identifiability_entries, load_builtin_suite
from topobench.worlds.generators import generate
from topobench.worlds.world import World, build_world, world_from_positions


def path_world(n: int) -> World:
    return build_world(f"path{n}", [[w for w in (v - 1, v + 1) if 0 <= w < n] for v in range(n)])


def k4() -> World:
    """K4 drawn planar: the outer triangle 0,1,2 counter-clockwise, 3 in the middle."""
    pos = [(0.0, 0.0), (2.0, 0.0), (1.0, 2.0), (1.0, 0.7)]
    return world_from_positions("k4", pos, [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)])


def observations(g: PortGraph, actions: tuple[int, ...]) -> list[int] | None:
    """Degrees seen along ``actions`` from the anchor (None if an action is out of range)."""
    v, q = g.anchor
    seen = [g.degrees[v]]
    for r in actions:
        if r >= g.degrees[v]:
            return None
        v, q = g.target[v][(q + r) % g.degrees[v]]
        seen.append(g.degrees[v])
    return seen


def walks_agree(a: PortGraph, b: PortGraph, length: int) -> bool:
    """Every action sequence of ``length`` steps, run side by side, shows the same degrees."""
    top = max(max(a.degrees), max(b.degrees))
    for actions in product(range(top), repeat=length):
        oa, ob = observations(a, actions), observations(b, actions)
        if oa != ob:
            return False
    return True


HAND = {  # world -> (simple: identifiable, minimal), (multigraph: identifiable, minimal)
    "C6": (cycle_world(6), (False, 3), (False, 1)),
    "C3": (cycle_world(3), (True, 3), (False, 1)),
    "prism3": (generate("prism", 0, k=3), (False, 4), (False, 2)),
    "prism5": (generate("prism", 0, k=5), (False, 4), (False, 2)),
    "K4": (k4(), (True, 4), (False, 2)),
    "P2": (path_world(2), (True, 2), (True, 2)),
    "P5": (path_world(5), (True, 5), (True, 5)),
    "tree8": (generate("tree", 3, n=8), (True, 8), (True, 8)),
    "grid4x4": (generate("grid", 0, rows=4, cols=4), (False, 12), (False, 4)),
    "ladder4": (generate("ladder", 0, k=4), (True, 8), (False, 4)),
}


@pytest.mark.parametrize("name", sorted(HAND))
def test_hand_cases(name):
    world, simple, multi = HAND[name]
    f = world_facts(world)
    assert (f["simple"]["identifiable"], f["simple"]["minimal_vertices"]) == simple
    assert (f["multigraph"]["identifiable"], f["multigraph"]["minimal_vertices"]) == multi


@pytest.mark.parametrize("name", sorted(HAND))
def test_found_models_walk_side_by_side_with_the_world(name):
    world, simple, multi = HAND[name]
    g = PortGraph.of_world(world)
    for is_simple, (_, size) in ((True, simple), (False, multi)):
        m = minimal_model(g, simple=is_simple)
        assert m.n == size
        assert m.simple or not is_simple
        assert equivalent(g, m) and equivalent(m, g)
        assert walks_agree(g, m, 6)


@pytest.mark.parametrize("name", sorted(HAND))
def test_enumerating_every_equivalent_map_confirms_the_minimum(name):
    """Brute force, independent of the closed form and the 0/1 search: no map of the
    class below minimal_vertices is equivalent, and one of that size is."""
    world, simple, multi = HAND[name]
    g = PortGraph.of_world(world)
    for is_simple, (_, size) in ((True, simple), (False, multi)):
        assert realisations(g, size - 1, is_simple) == []
        (m,) = realisations(g, size, is_simple, stop_after=1)
        assert m.n == size and equivalent(g, m) and (m.simple or not is_simple)


def test_enumeration_finds_each_anchored_map_once():
    c6 = PortGraph.of_world(cycle_world(6))
    assert sorted(m.n for m in realisations(c6, 6, simple=True)) == [3, 4, 5, 6]   # C3..C6
    # a vertex with a self-loop, and two vertices joined twice
    assert sorted(m.n for m in realisations(c6, 2, simple=False)) == [1, 2]


def test_uniqueness():
    facts = {name: world_facts(w) for name, (w, _, _) in HAND.items()}
    assert facts["C3"]["simple"]["unique"] and facts["P5"]["simple"]["unique"] and facts["tree8"]["multigraph"]["unique"]
    assert not facts["C6"]["simple"]["unique"]   # not identifiable, so not unique
    # K4: identifiable, but its other rotation systems look the same (8 anchored maps of 4 vertices)
    assert facts["K4"]["simple"]["identifiable"] and not facts["K4"]["simple"]["unique"]
    assert len(realisations(PortGraph.of_world(k4()), 4, simple=True)) == 8
    # the 2x3 grid looks exactly like two triangles joined by an edge
    grid = load_builtin_suite("ci-tiny")[3]
    f = world_facts(grid)["simple"]
    assert f["identifiable"] and not f["unique"]
    graphs = [nx.Graph([(v, w) for v, ports in enumerate(m.target) for w, _ in ports])
              for m in realisations(PortGraph.of_world(grid), 6, simple=True)]
    bowtie = nx.Graph([(0, 1), (1, 2), (2, 0), (2, 3), (3, 4), (4, 5), (5, 3)])
    assert any(nx.is_isomorphic(h, bowtie) for h in graphs) and any(nx.is_isomorphic(h, grid.to_networkx()) for h in graphs)


def test_uniqueness_past_the_search_budget_is_undecided(monkeypatch):
    import topobench.identify as identify

    grid = generate("grid", 0, rows=2, cols=7)   # identifiable, not rigid, not unique
    with pytest.raises(identify.SearchTooLarge):
        realisations(PortGraph.of_world(grid), grid.n, simple=True, max_nodes=3)
    monkeypatch.setattr(identify, "UNIQUE_SEARCH_NODES", 3)
    f = world_facts(grid)["simple"]
    assert f["identifiable"] is True and f["unique"] is None


def test_the_found_maps_are_the_expected_graphs():
    def graph(m: PortGraph) -> nx.MultiGraph:
        out = nx.MultiGraph()
        out.add_edges_from((v, w) for v, ports in enumerate(m.target) for p, (w, s) in enumerate(ports) if (v, p) < (w, s))
        return out

    c6 = PortGraph.of_world(cycle_world(6))
    assert nx.is_isomorphic(graph(minimal_model(c6, simple=True)), nx.cycle_graph(3))
    one = minimal_model(c6, simple=False)
    assert one.degrees == (2,) and one.target == (((0, 1), (0, 0)),)  # a single vertex with a self-loop
    prism = PortGraph.of_world(generate("prism", 0, k=4))
    assert nx.is_isomorphic(graph(minimal_model(prism, simple=True)), nx.complete_graph(4))


def test_minimisation_by_hand():
    assert minimise(PortGraph.of_world(cycle_world(6))).size == 1
    q = minimise(PortGraph.of_world(path_world(3)))  # the two ends alike; the middle's two ports alike
    assert q.size == 2 and q.cls[0] == q.cls[2] and q.cls[1][0] == q.cls[1][1]
    # the 2x3 grid's half-turn pairs its 14 states up; nothing else is alike
    assert minimise(PortGraph.of_world(load_builtin_suite("ci-tiny")[3])).size == 7


def test_equivalence_tells_different_worlds_apart():
    p3, p4 = PortGraph.of_world(path_world(3)), PortGraph.of_world(path_world(4))
    assert not equivalent(p3, p4) and not walks_agree(p3, p4, 3)
    c6 = PortGraph.of_world(cycle_world(6))
    assert equivalent(c6, PortGraph.of_world(cycle_world(4)))
    # the same world from a non-equivalent start: P3 from an end vs from the middle
    assert not equivalent(p3, PortGraph(p3.degrees, p3.target, (1, 0)))


@pytest.mark.parametrize("world,steps", [(cycle_world(6), 40), (generate("ladder", 0, k=4), 40),
                                         (generate("prism", 0, k=3), 20), (path_world(4), 30)])
@pytest.mark.parametrize("multigraph", [False, True])
def test_brute_force_the_full_tree_agrees(world, steps, multigraph):
    """The engine's whole tree after a long random walk: its smallest closed maps
    have exactly minimal_vertices vertices, and each predicts every observation."""
    rng = np.random.default_rng(1)
    robot = Robot(world)
    engine = ReferenceEngine(Policy(keep=KEEP_ALL, cap=200_000, multigraph=multigraph), world.degree(0), None)
    for _ in range(steps):
        r = int(rng.integers(world.degree(robot.vertex)))
        engine.step(r, robot.move(r).degree, None)
    closed = [h for h in engine.export() if h["closed"]]
    smallest = min(h["vertices"] for h in closed)
    assert smallest == world_facts(world)["multigraph" if multigraph else "simple"]["minimal_vertices"]
    for h in closed:
        if h["vertices"] == smallest:
            assert top_equivalent(world, [h], (robot.vertex, robot.ref))


# -- shipped suites ----------------------------------------------------------------------------

UNIDENTIFIABLE_SIMPLE = {  # the measurement: 33 worlds
    "hard-cycle": {str(i): 3 for i in range(10)}, "hard-prism": {str(i): 4 for i in range(10)},
    "hard-regular": {str(i): 4 for i in range(10)}, "hard-grid": {"7": 12}, "ci-tiny": {"1": 3, "2": 4},
}
ALSO_MULTIGRAPH = {  # beyond those: C3, the 2x4 and 2x6 grids, every even ladder, paper-10-1.6 world 49
    "ci-tiny": {"0"}, "hard-grid": {"1", "6"}, "hard-ladder": {"1", "3", "5", "7", "9"}, "paper-10-1.6": {"49"},
}
PINNED = {  # content hashes before identifiability was added to the manifest: unchanged
    "ci-tiny": "478b01560e979b78", "hard-cycle": "7691fa64d13dd92b", "hard-deg24": "c0a8a6e0f698e2e6",
    "hard-grid": "a5054bf165926182", "hard-ladder": "c497a8977cfa14cb", "hard-prism": "0b1412a66a0b2ab0",
    "hard-regular": "8197f7dab1ac7bb5", "hard-tree": "4c52eefd9c20d18c", "paper-10-1.2": "6ed7e508c7f119ab",
    "paper-10-1.4": "cbe3b56de82a2cd3", "paper-10-1.6": "b02547a5192fe111", "paper-10-1.8": "a057f2fd654b22a8",
    "paper-10-2.0": "248d64d77344e2b5", "paper-20-1.2": "6fca2a6d90e12af9", "paper-30-1.2": "1fb0f0c6f7d0899b",
    "paper-30-1.4": "632a7591633c5493", "paper-30-1.6": "37e93fd6a79dfecb", "paper-40-1.2": "37eabeaa5bd72867",
    "paper-50-1.2": "76352ab3658a804f", "scale-50-1.2": "85b7ad8d7d7c7b0a", "scale-100-1.2": "d269ce69a56b4741",
}


def test_stored_identifiability_equals_a_fresh_computation_and_the_measured_numbers():
    assert set(builtin_suite_names()) == set(PINNED)
    for name in builtin_suite_names():
        suite = load_builtin_suite(name)
        assert suite.sha256[:16] == PINNED[name], name
        fresh = identifiability_entries(list(suite.worlds))
        assert suite.minimal_vertices == fresh["minimal_vertices"] and suite.not_unique == fresh["not_unique"], name
        assert suite.minimal_vertices["simple"] == UNIDENTIFIABLE_SIMPLE.get(name, {}), name
        assert set(suite.minimal_vertices["multigraph"]) == (set(UNIDENTIFIABLE_SIMPLE.get(name, {}))
                                                             | ALSO_MULTIGRAPH.get(name, set())), name
        rows = suite.identifiability()
        for i, w in enumerate(suite.worlds):
            for c in ("simple", "multigraph"):
                assert rows[i][c]["identifiable"] == (str(i) not in suite.minimal_vertices[c])
                assert rows[i][c]["minimal_vertices"] <= w.n
                assert rows[i][c]["unique"] == (rows[i][c]["identifiable"] and i not in suite.not_unique[c])
    # every hard-ladder world looks exactly like another map of its size as a simple graph
    assert load_builtin_suite("hard-ladder").not_unique["simple"] == list(range(10))


def test_a_suite_without_stored_facts_gets_them_computed():
    class Source:  # a plugin's WorldSource: no manifest behind it
        name, version, sha256 = "mine", "1", "0" * 64
        worlds = (cycle_world(5), path_world(4))

        def __len__(self):
            return len(self.worlds)

        def __getitem__(self, i):
            return self.worlds[i]

    rows = source_identifiability(Source())
    assert rows[0]["simple"] == {"identifiable": False, "minimal_vertices": 3, "unique": False}
    assert rows[1]["multigraph"] == {"identifiable": True, "minimal_vertices": 4, "unique": True}
    assert source_identifiability(load_builtin_suite("hard-grid")) == [
        {c: world_facts(w)[c] for c in ("simple", "multigraph")} for w in load_builtin_suite("hard-grid").worlds]


@pytest.mark.parametrize("ref,simple,multi", [
    ("hard-cycle:4", 3, 1), ("hard-prism:2", 4, 2), ("hard-regular:9", 4, 2), ("hard-grid:7", 12, 4),
    ("ci-tiny:1", 3, 1), ("ci-tiny:2", 4, 2), ("hard-ladder:3", 12, 6), ("paper-10-1.6:49", 10, 5),
])
def test_a_shipped_world_of_each_affected_suite(ref, simple, multi):
    name, i = ref.split(":")
    world = load_builtin_suite(name)[int(i)]
    g = PortGraph.of_world(world)
    for is_simple, size in ((True, simple), (False, multi)):
        m = minimal_model(g, simple=is_simple)
        assert m.n == size and (m.simple or not is_simple)
        assert equivalent(g, m) and walks_agree(g, m, 5)


def test_brute_force_confirms_every_affected_shipped_world():
    """Every shipped world with a smaller multigraph model (the only ones where the 0/1
    search runs): enumeration finds no map below minimal_vertices and one at it."""
    checked = 0
    for name in builtin_suite_names():
        for w in load_builtin_suite(name).worlds:
            f = world_facts(w)
            if f["multigraph"]["minimal_vertices"] == w.n:
                continue
            g = PortGraph.of_world(w)
            for c in ("simple", "multigraph"):
                size = f[c]["minimal_vertices"]
                assert realisations(g, size - 1, c == "simple") == [], (w.name, c)
                assert len(realisations(g, size, c == "simple", stop_after=1)) == 1, (w.name, c)
            checked += 1
    assert checked == 42


def test_multigraph_worlds_under_simple_hypotheses():
    """A world with a self-loop is outside the simple class: not identifiable there, and
    its smallest simple look-alike can be larger than the world."""
    loop = build_world("loop", [[0, 0]], multigraph=True)           # one vertex, one self-loop
    sun = build_world("sun", [[1, 0, 0], [0]], multigraph=True)      # a loop and a pendant edge
    for world, simple_size in ((loop, 3), (sun, 6)):
        f = world_facts(world)
        assert f["simple_graph"] is False
        assert f["simple"] == {"identifiable": False, "minimal_vertices": simple_size, "unique": False}
        assert f["multigraph"]["identifiable"] and f["multigraph"]["minimal_vertices"] == world.n
        m = minimal_model(PortGraph.of_world(world), simple=True)
        assert m.simple and m.n == simple_size and walks_agree(PortGraph.of_world(world), m, 6)


# -- top_equivalent ----------------------------------------------------------------------------

def covering_truth(world: World, seed: int = 0) -> tuple[dict, tuple[int, int]]:
    """The true map after a random walk to edge coverage, and the robot's true state."""
    rng = np.random.default_rng(seed)
    robot, lineage = Robot(world), TrueLineage(world)
    while not robot.covered:
        r = int(rng.integers(world.degree(robot.vertex)))
        robot.move(r)
        lineage.move(r)
    return lineage.export(), (robot.vertex, robot.ref)


def as_hypothesis(m: PortGraph) -> dict:
    edges = sorted([v, p, w, s] for v, ports in enumerate(m.target) for p, (w, s) in enumerate(ports) if (v, p) <= (w, s))
    return {"vertices": m.n, "pending": 0, "closed": True, "degrees": list(m.degrees), "edges": edges,
            "pending_ports": [], "position": list(m.anchor)}


def test_top_equivalent_for_the_truth_a_k4_model_of_a_prism_and_not_a_mispredicting_map():
    prism = generate("prism", 0, k=4)
    truth, pos = covering_truth(prism)
    assert truth["closed"] and top_equivalent(prism, [truth], pos)
    k4_model = as_hypothesis(minimal_model(PortGraph.of_world(prism), simple=True))
    assert k4_model["vertices"] == 4 and top_equivalent(prism, [k4_model], pos)

    world = load_builtin_suite("paper-10-1.6")[0]
    truth, pos = covering_truth(world)
    assert top_equivalent(world, [truth], pos)
    # swap the far ends of two edges whose far ends differ in degree: crossing the first
    # edge now predicts the wrong degree, and nothing else changes
    deg = truth["degrees"]
    (i, a), (j, b) = next(((i, a), (j, b)) for i, a in enumerate(truth["edges"]) for j, b in enumerate(truth["edges"])
                          if i < j and len({a[0], a[2], b[0], b[2]}) == 4 and deg[a[2]] != deg[b[2]])
    edges = [list(e) for e in truth["edges"]]
    edges[i], edges[j] = [a[0], a[1], b[2], b[3]], [b[0], b[1], a[2], a[3]]
    wrong = {**truth, "edges": sorted(edges)}
    assert not top_equivalent(world, [wrong], pos)
    assert not top_equivalent(world, [wrong, truth], pos)   # only the top map counts
    assert top_equivalent(world, [truth, wrong], pos)
    open_map = {**truth, "closed": False, "pending": 1}
    assert not top_equivalent(world, [open_map], pos) and not top_equivalent(world, [], pos)
    assert not top_equivalent(world, [{**truth, "position": [pos[0], 99]}], pos)  # malformed
    v, p, w, s = truth["edges"][0]
    assert not top_equivalent(world, [{**truth, "edges": [[v - len(deg), p, w, s]] + truth["edges"][1:]}], pos)


def test_a_trial_reports_top_equivalent_and_identifiable():
    r = run_trial(TrialSpec(world="hard-prism:3", seed=0)).result
    assert r.status == "ok" and r.identifiable is False and r.rank != 1
    r = run_trial(TrialSpec(world="ci-tiny:0", seed=0)).result   # C3: identifiable as a simple graph only
    assert r.identifiable is True and r.rank == 1 and r.top_equivalent is True
    r = run_trial(TrialSpec(world="ci-tiny:0", seed=0, manager_options={"multigraph": "true"})).result
    assert r.identifiable is False and r.rank != 1 and r.top_equivalent is True
    failed = run_trial(TrialSpec(world="hard-ladder:4", seed=0, manager_options={"n": 1})).result
    assert failed.status == "exhausted" and failed.top_equivalent is None and failed.identifiable is True


def test_on_unique_worlds_top_equivalent_is_the_truth_ranked_first():
    """Many trials.  On a unique world (no other map of its size or smaller looks the same)
    the two scores agree; on every world the truth ranked first is an equivalent top map.
    (Identifiable worlds that are not unique — the 2x3 grid, the ladders — have another map
    of their size that looks alike; the truth ranked second behind it is still top_equivalent.)"""
    seen = {"unique": 0, "identifiable, not unique": 0, "unidentifiable": 0}
    for ref in [f"ci-tiny:{i}" for i in range(8)] + [f"hard-ladder:{i}" for i in range(3)] + \
               [f"paper-10-1.6:{i}" for i in range(10)]:
        name, i = ref.split(":")
        for seed, n, mg in product(range(2), (5, 30), (False, True)):
            r = run_trial(TrialSpec(world=ref, seed=seed, manager_options={"n": n, "multigraph": mg})).result
            if r.status != "ok":
                continue
            facts = world_facts(load_builtin_suite(name)[int(i)])["multigraph" if mg else "simple"]
            assert r.identifiable == facts["identifiable"]
            if r.rank == 1:
                assert r.top_equivalent, (ref, seed, n, mg)
            if facts["unique"]:
                seen["unique"] += 1
                assert r.top_equivalent == (r.rank == 1), (ref, seed, n, mg)
            else:
                seen["identifiable, not unique" if facts["identifiable"] else "unidentifiable"] += 1
    assert seen["unique"] >= 40 and min(seen.values()) >= 5, seen


# -- the command line --------------------------------------------------------------------------

def test_world_info_cli(cli, tmp_path):
    r = cli("world", "info", "hard-cycle:0", "--json")
    assert r.code == 0, r.err
    doc = r.json()
    assert doc["simple"] == {"identifiable": False, "minimal_vertices": 3, "unique": False}
    assert doc["multigraph"] == {"identifiable": False, "minimal_vertices": 1, "unique": False}
    assert doc["vertices"] == 6 and doc["states"] == 12 and doc["classes"] == 1
    path = tmp_path / "k4.json"
    path.write_text(k4().to_spec().model_dump_json())
    r = cli("world", "info", str(path))
    assert r.code == 0, r.err
    assert "simple hypotheses: identifiable" in r.out and "multigraph hypotheses: NOT identifiable" in r.out
    r = cli("world", "info", "hard-cycle:99")
    assert r.code == 2 and r.err.startswith("topobench: error:") and len(r.err.strip().splitlines()) == 1


def test_suites_json_carries_identifiability(cli):
    r = cli("suites", "--json")
    assert r.code == 0, r.err
    rows = {row["name"]: row for row in r.json()}
    grid = rows["hard-grid"]["identifiability"]
    assert len(grid) == 10 and grid[7]["simple"] == {"identifiable": False, "minimal_vertices": 12, "unique": False}
    assert grid[0]["simple"] == {"identifiable": True, "minimal_vertices": 6, "unique": False}
    assert rows["hard-tree"]["identifiability"][0]["multigraph"]["unique"] is True
    assert all(not w["simple"]["identifiable"] for w in rows["hard-cycle"]["identifiability"])
    json.dumps(rows)  # plain JSON throughout
