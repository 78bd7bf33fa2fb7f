"""networkx interop: worlds from GraphML / node-link / edge lists written by networkx
itself, back to networkx, and ``topobench world convert``."""

import json

import networkx as nx
import numpy as np
import pytest

from topobench.errors import WorldError
from topobench.suites import builtin_suite_names, load_builtin_suite
from topobench.worlds.io import load_world, save_world
from topobench.worlds.world import World, build_world

from helpers import run_cli, triangle_with_tail


def write_all_ways(g: nx.Graph, folder, stem: str = "g") -> dict[str, object]:
    """``g`` saved by networkx as GraphML, node-link JSON and an edge list (with its
    edge data), the three files a user would bring."""
    paths = {"graphml": folder / f"{stem}.graphml", "node-link": folder / f"{stem}.json",
             "edgelist": folder / f"{stem}.edgelist"}
    nx.write_graphml(g, paths["graphml"])
    paths["node-link"].write_text(json.dumps(nx.node_link_data(g, edges="links")))
    nx.write_edgelist(g, paths["edgelist"], data=True)
    return paths


def faces(world: World) -> int:
    """Faces of the rotation system, traced by hand: leave (v, p), arrive (w, q),
    go on by the next port (q + 1) at w."""
    seen, count = set(), 0
    for v in range(world.n):
        for p in range(world.degree(v)):
            if (v, p) in seen:
                continue
            count += 1
            while (v, p) not in seen:
                seen.add((v, p))
                w, q = world.target[v][p]
                v, p = w, (q + 1) % world.degree(w)
    return count


def genus(world: World) -> int:
    return (2 - world.n + world.n_edges - faces(world)) // 2


# --- no positions, no ports ---------------------------------------------------------

@pytest.mark.parametrize("fmt", ["graphml", "node-link", "edgelist"])
def test_a_non_planar_graph_without_ports_is_one_line_naming_the_attributes(tmp_path, fmt):
    path = write_all_ways(nx.petersen_graph(), tmp_path)[fmt]
    with pytest.raises(WorldError) as exc:
        load_world(path)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(str(path))
    assert "not planar" in msg and "port_u" in msg and "port_v" in msg


def test_the_cli_refuses_a_non_planar_graph_with_one_line_and_status_2(tmp_path):
    path = write_all_ways(nx.complete_graph(5), tmp_path)["graphml"]
    r = run_cli("run", "--world", str(path), "--stop", "steps:5")
    assert r.code == 2 and r.out == ""
    assert r.err.count("\n") == 1 and r.err.startswith("topobench: error: ") and "port_u" in r.err


@pytest.mark.parametrize("fmt", ["graphml", "node-link", "edgelist"])
def test_a_planar_graph_without_positions_takes_check_planaritys_embedding(tmp_path, fmt):
    g = nx.octahedral_graph()                      # planar, 4-regular, no drawing
    world = load_world(write_all_ways(g, tmp_path)[fmt])
    ok, emb = nx.check_planarity(g)
    assert ok and world.positions is None and world.n == 6 and world.n_edges == 12
    cw = emb.get_data()
    for v in range(world.n):
        rot = world.rotation[v]
        assert rot[0] == cw[v][0]                  # port 0: the embedding's first neighbour
        for p in range(4):                         # ports run counter-clockwise in the embedding
            assert emb[v][rot[p]]["ccw"] == rot[(p + 1) % 4]
    assert genus(world) == 0 and faces(world) == 8  # the octahedron's eight triangles


def test_a_planar_embedding_round_trips_through_a_world():
    ok, emb = nx.check_planarity(nx.cubical_graph())
    world = World.from_networkx(emb)
    back = world.planar_embedding()
    assert back is not None and back.get_data() == {v: emb.get_data()[v] for v in range(8)}
    assert World.from_networkx(back).rotation == world.rotation


# --- ports ----------------------------------------------------------------------------

def k5_with_ports() -> tuple[nx.Graph, list[list[int]]]:
    """K5 (not planar) with an explicit rotation: vertex v lists v+1, v+2, v+3, v+4 (mod 5).
    Node order 0..4, but every edge is *added* from its higher end, so networkx's
    reported orientation is not the one it was written in."""
    rotation = [[(v + k) % 5 for k in (1, 2, 3, 4)] for v in range(5)]
    g = nx.Graph()
    g.add_nodes_from(range(5))
    for u in range(5):
        for v in range(u + 1, 5):
            g.add_edge(v, u, port_u=rotation[u].index(v), port_v=rotation[v].index(u))
    return g, rotation


@pytest.mark.parametrize("fmt", ["graphml", "node-link", "edgelist"])
def test_port_attributes_give_the_rotation_exactly(tmp_path, fmt):
    g, rotation = k5_with_ports()
    world = load_world(write_all_ways(g, tmp_path)[fmt])
    assert [list(r) for r in world.rotation] == rotation
    assert world.target[0][0] == (1, 3)           # 0 -> 1 arrives at 1's port for 0 (1 lists 2, 3, 4, 0)
    assert world.target[3][1] == (0, 2)
    assert genus(world) > 0 and world.planar_embedding() is None


def test_an_edge_list_with_port_columns(tmp_path):
    p = tmp_path / "tri.edges"
    # helpers.triangle_with_tail: 0 lists 1, 2, 3; 1 lists 2, 0; 2 lists 0, 1; 3 lists 0.  The line
    # "2 1 1 0" is written from its later end: port_u is at the line's first node, 2.
    p.write_text("0 1 0 1\n2 1 1 0\n0 2 1 0\n0 3 2 0\n")
    assert load_world(p).rotation == triangle_with_tail().rotation


def test_ports_win_over_a_drawing_and_the_drawing_is_kept(tmp_path):
    g, rotation = k5_with_ports()
    for v in g:
        g.nodes[v].update(x=float(np.cos(v)), y=float(np.sin(v)))
    world = load_world(write_all_ways(g, tmp_path)["graphml"])
    assert [list(r) for r in world.rotation] == rotation
    assert world.positions[2].tolist() == [np.cos(2), np.sin(2)]


@pytest.mark.parametrize("change, fault", [
    (lambda g: g.edges[0, 1].pop("port_v"), "edge 0-1 has no port_v"),
    (lambda g: g.edges[0, 1].update(port_u=7), "port_u = 7 but node 0 has degree 4"),
    (lambda g: g.edges[0, 1].update(port_u=g.edges[0, 2]["port_u"]), "node 0 has two edges at port"),
    (lambda g: g.edges[0, 1].update(port_u="left"), "port_u = 'left' is not a whole number"),
])
def test_bad_ports_are_one_line_errors(tmp_path, change, fault):
    g, _ = k5_with_ports()
    change(g)
    path = tmp_path / "g.json"
    path.write_text(json.dumps(nx.node_link_data(g, edges="links")))
    with pytest.raises(WorldError) as exc:
        load_world(path)
    assert "\n" not in str(exc.value) and fault in str(exc.value)


def test_multigraph_ports_must_pair_in_order_as_the_world_json_does():
    g = nx.MultiGraph()
    g.add_edge(0, 1, port_u=0, port_v=1)
    g.add_edge(0, 1, port_u=1, port_v=0)           # crossed: not the occurrence pairing
    with pytest.raises(WorldError, match="pair their ports in order"):
        World.from_networkx(g)
    g = nx.MultiGraph()
    g.add_edge(0, 1, port_u=0, port_v=0)
    g.add_edge(0, 1, port_u=1, port_v=1)
    g.add_edge(1, 1, port_u=2, port_v=3)           # a self-loop takes two ports of vertex 1
    w = World.from_networkx(g)
    assert w.multigraph and w.rotation == ((1, 1), (0, 0, 1, 1)) and w.target[1][2] == (1, 3)


def test_partial_positions_and_features_are_refused(tmp_path):
    g = nx.path_graph(3)
    g.nodes[0].update(x=0.0, y=0.0)
    with pytest.raises(WorldError, match="node 1 has no x/y attributes but other nodes have them"):
        World.from_networkx(g)
    g = nx.path_graph(3)
    for v in g:
        g.nodes[v]["feature_0"] = 1.0
    g.nodes[2]["feature_1"] = 2.0
    with pytest.raises(WorldError, match="node 2 has feature attributes"):
        World.from_networkx(g)


# --- world -> networkx ----------------------------------------------------------------

def test_to_networkx_keeps_ports_positions_and_features():
    w = load_builtin_suite("ci-tiny")[2]                       # the triangular prism, drawn
    w = w.with_features(np.arange(w.n * 3, dtype=float).reshape(w.n, 3) / 7)
    g = w.to_networkx()
    for v, p, u, q in w.edges():
        lo, hi = (p, q) if v < u else (q, p)
        assert g.edges[v, u] == {"port_u": lo, "port_v": hi}
    assert g.nodes[4]["x"] == w.positions[4][0] and g.nodes[4]["feature_2"] == 14 / 7
    assert World.from_networkx(g).to_spec() == w.to_spec()
    emb = w.planar_embedding()                                  # a drawing's rotation is planar
    assert emb is not None and list(emb.neighbors_cw_order(0)) == [w.rotation[0][0], *w.rotation[0][:0:-1]]
    assert emb.nodes[4]["feature_2"] == 14 / 7


@pytest.mark.parametrize("fmt, name", [("json", "w.json"), ("node-link", "w.node-link.json"), ("graphml", "w.graphml")])
def test_features_and_multigraphs_round_trip(tmp_path, fmt, name):
    feat = triangle_with_tail().with_features(np.array([[0.1, -2.5], [1 / 3, 2.0], [1e-300, 5.0], [-0.0, 7.25]]))
    multi = build_world("multi", [[1, 1, 2], [0, 0], [0, 2, 2]], multigraph=True)  # parallel edges; a loop at 2
    for w in (feat, multi):
        save_world(w, tmp_path / name)
        back = load_world(tmp_path / name)
        assert back.to_spec() == w.to_spec() and back.target == w.target


@pytest.mark.parametrize("suite", builtin_suite_names())
def test_every_shipped_world_round_trips_exactly_through_every_format(tmp_path, suite):
    for w in load_builtin_suite(suite).worlds:
        for fmt, name in (("json", "w.json"), ("node-link", "w.json"), ("graphml", "w.graphml")):
            save_world(w, tmp_path / name, fmt)
            back = load_world(tmp_path / name)
            assert back.to_spec() == w.to_spec(), (w.name, fmt)  # name, rotation, positions, features, flag


# --- the CLI ------------------------------------------------------------------------

def test_world_convert_writes_each_format_and_refuses_bad_targets(tmp_path):
    src = tmp_path / "oct.graphml"
    nx.write_graphml(nx.octahedral_graph(), src)               # planar, no positions
    expected = load_world(src)
    for args, fmt in (((str(tmp_path / "a.json"),), "json"), ((str(tmp_path / "b.json"), "--format", "node-link"),
                      "node-link"), ((str(tmp_path / "c.graphml"),), "graphml")):
        r = run_cli("world", "convert", str(src), *args)
        assert r.code == 0, r.err
        assert f"({fmt}: 6 vertices, 12 edges)" in r.out
        assert load_world(args[0]).to_spec() == expected.to_spec()
    assert "nodes" in json.loads((tmp_path / "b.json").read_text())  # node-link, not the world JSON
    assert "rotation" in json.loads((tmp_path / "a.json").read_text())
    r = run_cli("world", "convert", "ci-tiny:2", str(tmp_path / "prism.node-link.json"))
    assert r.code == 0 and load_world(tmp_path / "prism.node-link.json").to_spec() == \
        load_builtin_suite("ci-tiny")[2].to_spec()
    bad = run_cli("world", "convert", str(src), str(tmp_path / "d.txt"))
    assert bad.code == 2 and bad.err.count("\n") == 1 and "--format" in bad.err
    assert not (tmp_path / "d.txt").exists()
    bad = run_cli("world", "convert", str(src), str(tmp_path / "e.graphml"), "--format", "edgelist")
    assert bad.code == 2 and "cannot write" in bad.err and not (tmp_path / "e.graphml").exists()
