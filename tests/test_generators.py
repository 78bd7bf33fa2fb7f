import networkx as nx
import numpy as np
import pytest

from topobench.suites import RECIPES, build_suite, builtin_suite_names, load_builtin_suite, suite_hash
from topobench.worlds.features import draw_feature_means, observe_features
from topobench.worlds.generators import generate


@pytest.mark.parametrize("n, ratio", [(10, 1.2), (10, 1.6), (30, 1.4), (50, 1.2)])
def test_delaunay_worlds_have_the_asked_edge_count_and_are_planar(n, ratio):
    w = generate("delaunay", 7, n=n, ratio=ratio)
    g = w.to_networkx()
    assert w.n == n and w.n_edges == round(ratio * n) and nx.is_connected(g)
    # the rotation system is the planar embedding given by the positions
    emb = nx.PlanarEmbedding()
    for v in range(w.n):
        nbrs = [w.target[v][p][0] for p in range(w.degree(v))]
        prev = None
        for u in nbrs:
            emb.add_half_edge(v, u, ccw=prev) if prev is not None else emb.add_half_edge(v, u)
            prev = u
    emb.check_structure()


def test_generators_are_seeded():
    a, b, c = (generate("delaunay", s, n=10, ratio=1.6) for s in (1, 1, 2))
    assert a.to_spec() == b.to_spec() and a.to_spec() != c.to_spec()


def test_hard_families_alias_degrees():
    assert set(generate("cycle", 0, n=7).degrees) == {2}
    assert set(generate("prism", 0, k=5).degrees) == {3}
    assert set(generate("deg24", 0, k=4, subdivide=3).degrees) == {2, 4}
    reg = generate("regular", 3, n=10, d=3)
    assert set(reg.degrees) == {3} and nx.is_connected(reg.to_networkx())
    t = generate("tree", 5, n=9)
    assert t.n_edges == 8 and nx.is_tree(t.to_networkx())
    gr = generate("grid", 0, rows=3, cols=4)
    assert gr.n == 12 and gr.n_edges == 17


def test_feature_means_and_noise():
    rng = np.random.default_rng(0)
    mu = draw_feature_means(20000, 8.0, rng)
    assert mu.shape == (20000, 4)
    assert abs(mu.var() - 64.0) < 2.0         # by default sigma is the means' standard deviation
    as_variance = draw_feature_means(20000, 8.0, np.random.default_rng(0), sigma_is="variance")
    assert abs(as_variance.var() - 8.0) < 0.3
    assert np.allclose(as_variance * np.sqrt(8.0), mu)   # the same draws, scaled
    with pytest.raises(ValueError, match="sigma_is"):
        draw_feature_means(3, 8.0, rng, sigma_is="range")
    obs = np.array([observe_features(mu[0], rng) for _ in range(5000)])
    assert np.allclose(obs.mean(0), mu[0], atol=0.1) and np.allclose(obs.var(0), 1.0, atol=0.1)


def test_every_suite_rebuilds_to_its_manifest_hash():
    assert set(builtin_suite_names()) == set(RECIPES)
    for name in RECIPES:
        rebuilt = suite_hash([w.to_spec() for w in build_suite(name)])
        assert rebuilt == load_builtin_suite(name).sha256, name


def test_suite_sizes():
    sizes = {n: len(load_builtin_suite(n)) for n in builtin_suite_names()}
    assert sizes["paper-10-1.6"] == 100 and sizes["paper-30-1.2"] == 100 and sizes["paper-50-1.2"] == 10
    assert all(sizes[f"hard-{f}"] == 10 for f in ("cycle", "prism", "ladder", "grid", "deg24", "tree", "regular"))
    tiny = load_builtin_suite("ci-tiny")
    assert 3 <= len(tiny) <= 10 and max(w.n for w in tiny.worlds) <= 8


def test_suites_cli_lists_hashes(cli):
    r = cli("suites", "--json")
    assert r.code == 0, r.err
    rows = {row["name"]: row for row in r.json()}
    assert rows["paper-10-1.6"]["sha256"] == load_builtin_suite("paper-10-1.6").sha256
    assert rows["paper-10-1.6"]["worlds"] == 100 and rows["paper-10-1.6"]["vertices"] == [10, 10]
