"""Reading and writing world files.

Accepted inputs (DESIGN.md §3):

* the topobench world JSON (:class:`~topobench.worlds.world.WorldSpec`);
* networkx node-link JSON (a JSON object with ``nodes`` and ``links`` or
  ``edges``) whose nodes carry ``x`` and ``y``;
* GraphML whose nodes carry ``x`` and ``y``.

For the two networkx formats the rotation comes from the drawing
(counter-clockwise by angle) and vertices are numbered in the file's node order.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import networkx as nx

from ..errors import WorldError
from ..jsonio import read_json
from .world import World, WorldSpec, spec_from_json_obj, world_from_positions


def _from_networkx(g: nx.Graph, name: str, source: str) -> World:
    if g.is_directed():
        g = g.to_undirected()
    nodes = list(g.nodes)
    if not nodes:
        raise WorldError(f"{source}: the graph has no nodes")
    index = {u: i for i, u in enumerate(nodes)}
    positions = []
    for u in nodes:
        attrs = g.nodes[u]
        if "x" not in attrs or "y" not in attrs:
            raise WorldError(f"{source}: node {u!r} has no x/y attributes (needed to order its edges by angle)")
        try:
            positions.append((float(attrs["x"]), float(attrs["y"])))
        except (TypeError, ValueError):
            raise WorldError(f"{source}: node {u!r} has non-numeric x/y") from None
    if g.is_multigraph():
        raise WorldError(f"{source}: multigraphs cannot be imported from drawings; use the topobench world JSON")
    edges = []
    for a, b in g.edges():
        if a == b:
            raise WorldError(f"{source}: self-loop at node {a!r}")
        edges.append((index[a], index[b]))
    return world_from_positions(name, positions, edges)


def load_world(path: str | Path) -> World:
    """Load a world from any accepted file; errors name the file and the fault."""
    p = Path(path)
    try:
        return _load(p)
    except WorldError as exc:
        msg = str(exc)
        raise WorldError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None


def _load(p: Path) -> World:
    if not p.exists():
        raise WorldError(f"{p}: no such world file")
    name = p.stem
    if p.suffix.lower() == ".graphml":
        try:
            g = nx.read_graphml(p)
        except Exception as exc:  # networkx raises several parser types
            raise WorldError(f"{p}: not valid GraphML ({exc})") from None
        return _from_networkx(g, name, str(p))
    obj: Any = read_json(p, WorldError)
    if isinstance(obj, dict) and "nodes" in obj and ("links" in obj or "edges" in obj):
        try:
            g = nx.node_link_graph(obj, edges="links" if "links" in obj else "edges")
        except Exception as exc:
            raise WorldError(f"{p}: not valid node-link JSON ({exc})") from None
        graph = obj.get("graph")
        return _from_networkx(g, str((graph.get("name") if isinstance(graph, dict) else None) or name), str(p))
    spec = spec_from_json_obj(obj, str(p))
    return World.from_spec(spec)


def save_world(world: World, path: str | Path) -> None:
    Path(path).write_text(json.dumps(world.to_spec().model_dump(mode="json"), indent=1) + "\n")


def world_json_schema() -> dict[str, Any]:
    """The JSON Schema of the world file, for tools and editors."""
    return WorldSpec.model_json_schema()
