import json

import networkx as nx
import numpy as np
import pytest

from topobench.errors import WorldError
from topobench.worlds.io import load_world, save_world, world_json_schema
from topobench.worlds.world import WorldSpec, build_world, rotation_from_positions, world_from_positions

from helpers import cycle_world, triangle_with_tail


def test_port_pairing_follows_rotation():
    w = triangle_with_tail()
    assert w.degrees == (3, 2, 2, 1)
    assert w.target[0][0] == (1, 1)   # 0 -> 1 arrives at port 1 of vertex 1 (1 lists [2, 0])
    assert w.target[0][2] == (3, 0)
    assert w.target[3][0] == (0, 2)
    assert w.n_edges == 4


@pytest.mark.parametrize("rotation, multigraph, fault", [
    ([], False, "has no vertices"),
    ([[1], []], False, "vertex 1 has no edges"),
    ([[5], [0]], False, "lists neighbour 5"),
    ([[0, 0, 1], [0]], False, "self-loop at vertex 0"),
    ([[1, 1], [0, 0]], False, "parallel edges between 0 and 1"),
    ([[1, 2], [0], [1]], False, "vertex 0 lists 2"),
    ([[1], [0], [3], [2]], False, "is not connected"),
])
def test_invalid_worlds_name_the_fault(rotation, multigraph, fault):
    with pytest.raises(WorldError) as exc:
        build_world("bad", rotation, multigraph=multigraph)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("world 'bad'")
    assert fault.split()[0] in msg


def test_multigraph_allows_parallel_edges_when_declared():
    w = build_world("multi", [[1, 1], [0, 0]], multigraph=True)
    assert w.n_edges == 2 and w.target[0][0] == (1, 0) and w.target[0][1] == (1, 1)


def test_rotation_from_positions_is_counter_clockwise_by_angle():
    pos = np.array([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], dtype=float)
    rot = rotation_from_positions(pos, [(0, 1), (0, 2), (0, 3), (0, 4)])
    # angles: 4 -> -pi/2, 1 -> 0, 2 -> pi/2, 3 -> pi ; port 0 is the smallest angle in [-pi, pi)
    assert rot[0] == [3, 4, 1, 2] or rot[0] == [4, 1, 2, 3]
    # (-1, 0) has angle pi (atan2 gives +pi), which is the largest: so 4 comes first
    assert rot[0] == [4, 1, 2, 3]


def test_world_json_round_trip(tmp_path):
    w = world_from_positions("sq", [[0, 0], [1, 0], [1, 1], [0, 1]], [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)])
    path = tmp_path / "w.json"
    save_world(w, path)
    back = load_world(path)
    assert back.to_spec() == w.to_spec()
    assert back.target == w.target


def test_node_link_and_graphml_import(tmp_path):
    g = nx.Graph()
    coords = {0: (0, 0), 1: (1, 0), 2: (0, 1), 3: (1, 1)}
    for v, (x, y) in coords.items():
        g.add_node(v, x=float(x), y=float(y))
    g.add_edges_from([(0, 1), (0, 2), (1, 3), (2, 3), (0, 3)])
    nl = tmp_path / "g.json"
    nl.write_text(json.dumps(nx.node_link_data(g, edges="links")))
    gm = tmp_path / "g.graphml"
    nx.write_graphml(g, gm)
    a, b = load_world(nl), load_world(gm)
    expected = world_from_positions("x", [coords[i] for i in range(4)], list(g.edges()))
    assert a.target == expected.target and b.target == expected.target
    assert nx.is_isomorphic(a.to_networkx(), g)


@pytest.mark.parametrize("content, fault", [
    ("{not json", "not valid JSON: Expecting property name enclosed in double quotes (line 1"),
    ('{"name": "x", "rotation": [[1], [0]], "colour": 3}', "colour"),
    ('{"name": "x", "rotation": "abc"}', "rotation"),
    ('{"name": "x", "rotation": [[1], [2], [1]]}', "vertex 0"),
    ('{"name": "x", "rotation": [[1], [0]], "positions": [[0, 0]]}', "positions"),
])
def test_malformed_world_files_give_one_line_errors(tmp_path, content, fault):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(WorldError) as exc:
        load_world(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert fault in msg
    assert "bad.json" in msg


def test_json_schema_export_describes_the_world_file():
    schema = world_json_schema()
    assert set(schema["required"]) == {"name", "rotation"}
    assert schema["additionalProperties"] is False


def test_networkx_export_and_spec_hash_are_stable():
    w = cycle_world(5)
    g = w.to_networkx()
    assert g.number_of_nodes() == 5 and g.number_of_edges() == 5
    assert w.to_spec().sha256() == cycle_world(5).to_spec().sha256()
    assert isinstance(WorldSpec.model_validate(w.to_spec().model_dump()), WorldSpec)
