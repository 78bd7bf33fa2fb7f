"""Worlds to and from networkx graphs (and so GraphML, node-link JSON, edge lists).

A graph alone is not a world: the robot's actions count ports, so every vertex
needs its edges in a cyclic order (the rotation system).  :func:`from_networkx`
takes that order from the first of these the graph has:

1. a :class:`networkx.PlanarEmbedding` (the graph *is* an embedding): ports run
   in its counter-clockwise (``ccw``) direction, port 0 being the first
   neighbour of ``embedding.get_data()[v]``;
2. ``port_u`` and ``port_v`` on every edge: the edge's port at its two ends,
   ``port_u`` at the end that comes first in the graph's node order (for a
   self-loop both are ports of its one vertex).  That is the end networkx
   reports first (``for u, v, data in g.edges(data=True)``) and writes as the
   ``source`` of GraphML and node-link, whose readers do not keep the direction
   a hand-written undirected edge was written in; in an edge list, which does,
   ``port_u`` is the port at the line's first node;
3. ``x`` and ``y`` on every node: counter-clockwise by angle, as for every
   geometric world (:func:`~topobench.worlds.world.rotation_from_positions`);
4. a planar graph: the embedding :func:`networkx.check_planarity` finds, read
   as in 1.

Otherwise the graph is refused with one line naming the attributes to add.
Explicit ports win over a drawing because they are the rotation itself; the
drawing still gives the positions.

:func:`to_networkx` writes everything a world holds — ``port_u``/``port_v`` on
every edge, ``x``/``y`` when the world has positions, ``feature_0`` ..
``feature_{M-1}`` when it has feature means, and the graph attributes ``name``
and ``multigraph`` — so GraphML and node-link files written from it load back
as exactly the same world.  Vertex ``i`` (vertex 0 is where the robot starts)
is the ``i``-th node in node order: the order of the file's node list, or for
an edge list the order in which nodes first appear.
"""

from __future__ import annotations

import json
import re
from collections.abc import Hashable, Iterable
from pathlib import Path
from typing import Any

import networkx as nx

from ..errors import OptionError, WorldError
from .world import World, build_world, rotation_from_positions

PORT_U = "port_u"
PORT_V = "port_v"
FEATURE = re.compile(r"feature_(\d+)$")

#: the file formats a world can be written in, by name
FORMATS = ("json", "node-link", "graphml")
#: file formats read but not written (they cannot hold positions or features)
READ_ONLY = ("edgelist",)
EDGELIST_SUFFIXES = (".edgelist", ".edges")
_SUFFIXES = {".graphml": "graphml", ".json": "json", **{s: "edgelist" for s in EDGELIST_SUFFIXES}}
NO_ROTATION_HINT = (f"give every edge {PORT_U} and {PORT_V} attributes (its port at the end that comes first in "
                    "the node order, and at the other end), or every node x and y (see docs/worlds.md)")


# --- graph -> world -----------------------------------------------------------------

def from_networkx(g: nx.Graph, name: str | None = None, source: str = "graph") -> World:
    """The world a networkx graph describes (see the module docstring for where the
    rotation comes from); ``source`` names the graph in error messages."""
    name = str(g.graph.get("name") or name or "graph")
    if isinstance(g, nx.PlanarEmbedding):
        return _from_embedding(g, name, source)
    if g.is_directed():
        g = g.to_undirected()
    nodes = list(g.nodes)
    if not nodes:
        raise WorldError(f"{source}: the graph has no nodes")
    index = {u: i for i, u in enumerate(nodes)}
    positions = _node_positions(g, nodes, source)
    features = _node_features(g, nodes, source)
    multigraph = g.is_multigraph() or _flag(g.graph.get("multigraph", False))
    edges = list(g.edges(data=True))
    with_ports = [e for e in edges if PORT_U in e[2] or PORT_V in e[2]]
    if with_ports:
        rotation = _rotation_from_ports(edges, index, source)
    elif positions is not None:
        if multigraph or any(a == b for a, b, _ in edges):
            raise WorldError(f"{source}: a drawing cannot order parallel edges or self-loops; give every edge "
                             f"{PORT_U} and {PORT_V} attributes (see docs/worlds.md)")
        rotation = rotation_from_positions(positions, [(index[a], index[b]) for a, b, _ in edges])
    else:
        rotation = _rotation_from_planarity(g, index, source)
    world = build_world(name, rotation, positions=positions, features=features, multigraph=multigraph)
    if with_ports:
        _check_pairing(world, edges, index, source)
    return world


def _flag(value: Any) -> bool:
    """A boolean graph attribute as networkx reads it back (GraphML may give strings)."""
    return value.strip().lower() == "true" if isinstance(value, str) else bool(value)


def _node_positions(g: nx.Graph, nodes: list[Hashable], source: str) -> list[tuple[float, float]] | None:
    has = [("x" in g.nodes[u]) and ("y" in g.nodes[u]) for u in nodes]
    if not any(has):
        return None
    if not all(has):
        u = nodes[has.index(False)]
        raise WorldError(f"{source}: node {u!r} has no x/y attributes but other nodes have them "
                         "(give every node x and y, or none)")
    try:
        return [(float(g.nodes[u]["x"]), float(g.nodes[u]["y"])) for u in nodes]
    except (TypeError, ValueError):
        bad = next(u for u in nodes if not _is_number(g.nodes[u]["x"]) or not _is_number(g.nodes[u]["y"]))
        raise WorldError(f"{source}: node {bad!r} has non-numeric x/y") from None


def _is_number(x: Any) -> bool:
    try:
        float(x)
        return True
    except (TypeError, ValueError):
        return False


def _node_features(g: nx.Graph, nodes: list[Hashable], source: str) -> list[list[float]] | None:
    keys = [sorted(int(m.group(1)) for k in g.nodes[u] if (m := FEATURE.match(str(k)))) for u in nodes]
    if not any(keys):
        return None
    m = len(keys[0])
    for u, k in zip(nodes, keys):
        if k != list(range(m)):
            raise WorldError(f"{source}: node {u!r} has feature attributes {['feature_%d' % i for i in k]}; every "
                             f"node needs feature_0 .. feature_{m - 1} (the same M on every node)")
    try:
        return [[float(g.nodes[u][f"feature_{i}"]) for i in range(m)] for u in nodes]
    except (TypeError, ValueError):
        raise WorldError(f"{source}: a feature_* attribute is not a number") from None


def _rotation_from_ports(edges: list[tuple[Any, Any, dict[str, Any]]], index: dict[Hashable, int],
                         source: str) -> list[list[int]]:
    slots: list[dict[int, int]] = [{} for _ in index]
    degree = [0] * len(index)
    for a, b, _ in edges:
        degree[index[a]] += 1
        degree[index[b]] += 1
    for a, b, data in edges:
        if PORT_U not in data or PORT_V not in data:
            raise WorldError(f"{source}: edge {a!r}-{b!r} has no {PORT_V if PORT_U in data else PORT_U} attribute; "
                             f"with ports, every edge needs both {PORT_U} and {PORT_V}")
        u, v = (a, b) if index[a] <= index[b] else (b, a)
        for end, other, key in ((u, v, PORT_U), (v, u, PORT_V)):
            port = data[key]
            if isinstance(port, bool) or not _is_whole(port):
                raise WorldError(f"{source}: edge {a!r}-{b!r}: {key} = {port!r} is not a whole number")
            port, i = int(port), index[end]
            if not 0 <= port < degree[i]:
                raise WorldError(f"{source}: edge {a!r}-{b!r}: {key} = {port} but node {end!r} has degree "
                                 f"{degree[i]} (ports 0..{degree[i] - 1}; {PORT_U} is the port at the end that "
                                 "comes first in the node order)")
            if port in slots[i]:
                raise WorldError(f"{source}: node {end!r} has two edges at port {port} ({PORT_U} is the port at "
                                 "the end that comes first in the node order)")
            slots[i][port] = index[other]
    return [[s[p] for p in range(len(s))] for s in slots]


def _is_whole(x: Any) -> bool:
    try:
        return float(x) == int(float(x))
    except (TypeError, ValueError, OverflowError):
        return False


def _check_pairing(world: World, edges: Iterable[tuple[Any, Any, dict[str, Any]]], index: dict[Hashable, int],
                   source: str) -> None:
    """Ports of parallel edges and self-loops pair up by occurrence in a world
    (:mod:`topobench.worlds.world`); refuse ports that pair them otherwise
    rather than silently joining other ports than the file says."""
    for a, b, data in edges:
        u, v = (a, b) if index[a] <= index[b] else (b, a)
        pu, pv = int(float(data[PORT_U])), int(float(data[PORT_V]))
        if world.target[index[u]][pu] != (index[v], pv):
            raise WorldError(f"{source}: edge {a!r}-{b!r}: parallel edges (and self-loops) must pair their ports in "
                             "order, the k-th port of one end with the k-th of the other, as the world JSON does")


def _rotation_from_planarity(g: nx.Graph, index: dict[Hashable, int], source: str) -> list[list[int]]:
    if g.is_multigraph() or nx.number_of_selfloops(g):
        raise WorldError(f"{source}: a graph with parallel edges or self-loops has no planar embedding to order "
                         f"its ports; {NO_ROTATION_HINT}")
    planar, embedding = nx.check_planarity(g)
    if not planar:
        raise WorldError(f"{source}: the graph is not planar and has no positions, so the cyclic order of its "
                         f"edges is unknown; {NO_ROTATION_HINT}")
    return _embedding_rotation(embedding, index)


def _embedding_rotation(embedding: nx.PlanarEmbedding, index: dict[Hashable, int]) -> list[list[int]]:
    """Ports counter-clockwise, port 0 = the first neighbour of ``get_data()``
    (whose lists are clockwise)."""
    cw = embedding.get_data()
    rotation: list[list[int]] = [[] for _ in index]
    for u, i in index.items():
        order = cw.get(u, [])
        rotation[i] = [index[w] for w in order[:1] + order[1:][::-1]]
    return rotation


def _from_embedding(emb: nx.PlanarEmbedding, name: str, source: str) -> World:
    try:
        emb.check_structure()
    except nx.NetworkXException as exc:
        raise WorldError(f"{source}: not a valid planar embedding ({exc})") from None
    nodes = list(emb.nodes)
    if not nodes:
        raise WorldError(f"{source}: the graph has no nodes")
    index = {u: i for i, u in enumerate(nodes)}
    return build_world(name, _embedding_rotation(emb, index), positions=_node_positions(emb, nodes, source),
                       features=_node_features(emb, nodes, source))


# --- world -> graph -----------------------------------------------------------------

def to_networkx(world: World) -> nx.Graph | nx.MultiGraph:
    """A networkx graph holding the whole world (see the module docstring); a
    MultiGraph for a multigraph world.  Nodes are ``0..n-1``."""
    g: nx.Graph | nx.MultiGraph = nx.MultiGraph() if world.multigraph else nx.Graph()
    g.graph["name"] = world.name
    g.graph["multigraph"] = world.multigraph
    for v in range(world.n):
        g.add_node(v, **_node_attrs(world, v))
    for v, p, w, q in world.edges():
        g.add_edge(v, w, **{PORT_U: p, PORT_V: q})
    return g


def _node_attrs(world: World, v: int) -> dict[str, Any]:
    attrs: dict[str, Any] = {}
    if world.positions is not None:
        attrs = {"x": float(world.positions[v][0]), "y": float(world.positions[v][1])}
    if world.feature_means is not None:
        attrs.update({f"feature_{i}": float(x) for i, x in enumerate(world.feature_means[v])})
    return attrs


def planar_embedding(world: World) -> nx.PlanarEmbedding | None:
    """The world's rotation system as a :class:`networkx.PlanarEmbedding` (ports
    counter-clockwise, port 0 first in ``get_data()``), or None when the rotation
    system is not planar (its genus is above 0) or the world is a multigraph.
    Nodes carry the same attributes as in :func:`to_networkx`."""
    if world.multigraph:
        return None
    emb = nx.PlanarEmbedding()
    emb.add_nodes_from(range(world.n))  # set_data alone would number nodes in order of first mention
    emb.set_data({v: list(r[:1]) + list(r[1:][::-1]) for v, r in enumerate(world.rotation)})
    try:
        emb.check_structure()
    except nx.NetworkXException:
        return None
    emb.graph["name"] = world.name
    for v in range(world.n):
        emb.nodes[v].update(_node_attrs(world, v))
    return emb


# --- files ------------------------------------------------------------------------

def format_of(path: Path, fmt: str | None = None) -> str:
    """The format named by ``fmt``, else by the file name: ``.graphml``; ``.json``
    (the world JSON, or ``*.node-link.json``); ``.edgelist`` / ``.edges``."""
    if fmt is not None:
        if fmt not in FORMATS + READ_ONLY:
            raise OptionError(f"unknown world format {fmt!r}; use {', '.join(FORMATS)}")
        return fmt
    if path.name.lower().endswith(".node-link.json"):
        return "node-link"
    found = _SUFFIXES.get(path.suffix.lower())
    if found is None:
        raise OptionError(f"cannot tell the format of {path} from its suffix; name it .json, .node-link.json or "
                          f".graphml, or pass --format {'|'.join(FORMATS)}")
    return found


def write_graph(world: World, path: Path, fmt: str) -> None:
    """Write ``world`` as GraphML or node-link JSON (see :func:`to_networkx`)."""
    if fmt == "graphml":
        nx.write_graphml(to_networkx(world), path)
    elif fmt == "node-link":
        path.write_text(json.dumps(nx.node_link_data(to_networkx(world), edges="links"), indent=1) + "\n")
    else:
        raise OptionError(f"cannot write a world as {fmt!r} (an {fmt} holds no positions or features); "
                          f"use {', '.join(FORMATS)}")


def read_graphml(path: Path) -> World:
    try:
        g = nx.read_graphml(path)
    except Exception as exc:  # networkx raises several parser types
        raise WorldError(f"{path}: not valid GraphML ({exc})") from None
    return from_networkx(g, path.stem, str(path))


def node_link_world(obj: dict[str, Any], path: Path) -> World:
    try:
        g = nx.node_link_graph(obj, edges="links" if "links" in obj else "edges")
    except Exception as exc:
        raise WorldError(f"{path}: not valid node-link JSON ({exc})") from None
    return from_networkx(g, path.stem, str(path))


def read_edgelist(path: Path) -> World:
    """An edge list: ``u v`` per line, optionally with edge data as networkx writes
    it (``{'port_u': P, 'port_v': Q}``) or two more columns ``P Q``.  Nodes are
    numbered in order of first appearance, and ``port_u`` is the port at the
    line's first node: an edge list, unlike a graph, keeps which end came first."""
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise WorldError(f"{path}: not a text file") from None
    try:
        arcs = nx.parse_edgelist(lines, data=True, create_using=nx.MultiDiGraph)
    except TypeError:
        try:
            arcs = nx.parse_edgelist(lines, data=((PORT_U, int), (PORT_V, int)), create_using=nx.MultiDiGraph)
        except (TypeError, IndexError) as exc:
            raise WorldError(f"{path}: not an edge list: each line is 'u v', 'u v {{dict}}' or 'u v port_u "
                             f"port_v' ({exc})") from None
    index = {u: i for i, u in enumerate(arcs.nodes)}
    pairs = [frozenset((a, b)) for a, b in arcs.edges()]
    multi = len(set(pairs)) < len(pairs) or any(len(p) == 1 for p in pairs)  # parallel edges or a self-loop
    g: nx.Graph = nx.MultiGraph() if multi else nx.Graph()
    g.add_nodes_from(arcs.nodes)
    for a, b, data in arcs.edges(data=True):
        if index[a] > index[b] and (PORT_U in data or PORT_V in data):
            data = {**data, PORT_U: data.get(PORT_V), PORT_V: data.get(PORT_U)}
            data = {k: v for k, v in data.items() if v is not None}
        g.add_edge(a, b, **data)
    return from_networkx(g, path.stem, str(path))
