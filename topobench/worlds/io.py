"""Reading and writing world files.

Accepted inputs (the formats are described in ``docs/worlds.md``):

* the topobench world JSON (:class:`~topobench.worlds.world.WorldSpec`);
* networkx node-link JSON (a JSON object with ``nodes`` and ``links`` or
  ``edges``), GraphML (``.graphml``) and edge lists (``.edgelist``, ``.edges``),
  whose rotation system comes from port attributes, a drawing or planarity as
  :mod:`topobench.worlds.interop` describes.

Worlds are written as the world JSON, node-link JSON or GraphML
(:func:`save_world`), each of which loads back as the same world.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import WorldError
from ..jsonio import read_json
from . import interop
from .world import World, spec_from_json_obj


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
    suffix = p.suffix.lower()
    if suffix == ".graphml":
        return interop.read_graphml(p)
    if suffix in interop.EDGELIST_SUFFIXES:
        return interop.read_edgelist(p)
    obj: Any = read_json(p, WorldError)
    if isinstance(obj, dict) and "nodes" in obj and ("links" in obj or "edges" in obj):
        return interop.node_link_world(obj, p)
    spec = spec_from_json_obj(obj, str(p))
    return World.from_spec(spec)


def save_world(world: World, path: str | Path, fmt: str | None = None) -> None:
    """Write ``world`` as ``fmt`` (``json``, ``node-link`` or ``graphml``; by
    default from the file name, see :func:`topobench.worlds.interop.format_of`)."""
    p = Path(path)
    fmt = interop.format_of(p, fmt)
    if fmt == "json":
        p.write_text(json.dumps(world.to_spec().model_dump(mode="json"), indent=1) + "\n")
    else:
        interop.write_graph(world, p, fmt)


def world_json_schema() -> dict[str, Any]:
    """The JSON Schema of the world file, for tools and editors."""
    from ..schemas import schema

    return schema("world")
