"""Rotation-system worlds: the ground truth a robot explores.

A world is a connected undirected graph whose vertices each list their
incident edges in a fixed cyclic order (a *rotation system*).  The position of
an edge in that list is its *port*.  For geometric worlds the ports run
counter-clockwise by angle, port 0 being the neighbour with the smallest
``atan2`` angle in ``[-pi, pi)``; otherwise the order is whatever the file says.

Parallel edges and self-loops (only in worlds that declare ``multigraph``) are
paired up by occurrence: the k-th ``w`` in ``rotation[v]`` is the same edge as
the k-th ``v`` in ``rotation[w]``; a self-loop appears twice in its own
vertex's list and consecutive occurrences pair up.

Only the harness holds a :class:`World`.  Strategies and managers see
observations, never this object.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, StrictStr, ValidationError

from ..errors import WorldError
from ..jsonio import FiniteFloat, first_error
from ..protocols import MAX_FEATURE_ABS, MAX_FEATURES, FeatureValue

if TYPE_CHECKING:  # networkx is imported by the conversions (.interop) that use it
    import networkx as nx

#: most vertices a world may have (the loader's checks are linear; this bounds memory)
MAX_VERTICES = 1_000_000
#: most ports (sum of degrees, twice the edges) a world may have
MAX_PORTS = 4_000_000


class WorldSpec(BaseModel):
    """The world file (JSON; docs/worlds.md, ``topobench schema world``).

    ``features`` holds per-vertex feature *means* (length M each) or null; the
    suites ship without them because feature means are drawn per trial from
    the trial's seed (see :mod:`topobench.worlds.features`).
    """

    model_config = ConfigDict(extra="forbid")

    # Strict scalars: a world file's "false" is not a boolean, 1.0 is not a neighbour.
    name: StrictStr
    positions: list[tuple[FiniteFloat, FiniteFloat]] | None = None
    rotation: list[list[StrictInt]] = Field(max_length=MAX_VERTICES)
    features: list[list[FeatureValue]] | None = None
    multigraph: StrictBool = False

    def canonical_json(self) -> str:
        """A byte-stable serialisation, used for content hashes."""
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))

    def sha256(self) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()


@dataclass(frozen=True)
class World:
    """A validated rotation system with port pairing precomputed.

    ``target[v][p] = (w, q)``: leaving ``v`` by port ``p`` arrives at ``w``
    through ``w``'s port ``q``.  ``edge_id[v][p]`` numbers the undirected edges
    ``0..m-1``.
    """

    name: str
    rotation: tuple[tuple[int, ...], ...]
    target: tuple[tuple[tuple[int, int], ...], ...]
    edge_id: tuple[tuple[int, ...], ...]
    n_edges: int
    positions: np.ndarray | None = None
    feature_means: np.ndarray | None = None
    multigraph: bool = False
    _degrees: tuple[int, ...] = field(default=(), repr=False)

    # -- construction -----------------------------------------------------
    @classmethod
    def from_spec(cls, spec: WorldSpec) -> "World":
        return build_world(
            spec.name,
            spec.rotation,
            positions=spec.positions,
            features=spec.features,
            multigraph=spec.multigraph,
        )

    def to_spec(self) -> WorldSpec:
        return WorldSpec(
            name=self.name,
            positions=None if self.positions is None else [tuple(map(float, p)) for p in self.positions],
            rotation=[list(r) for r in self.rotation],
            features=None if self.feature_means is None else self.feature_means.tolist(),
            multigraph=self.multigraph,
        )

    def with_features(self, means: np.ndarray | None) -> "World":
        """The same world with other feature means (or none)."""
        return World(
            self.name, self.rotation, self.target, self.edge_id, self.n_edges,
            self.positions, means, self.multigraph, self._degrees,
        )

    # -- queries ----------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.rotation)

    @property
    def degrees(self) -> tuple[int, ...]:
        return self._degrees

    def degree(self, v: int) -> int:
        return self._degrees[v]

    def edges(self) -> list[tuple[int, int, int, int]]:
        """Each undirected edge once as ``(v, p, w, q)`` with ``(v, p) < (w, q)``."""
        out = []
        for v, ports in enumerate(self.target):
            for p, (w, q) in enumerate(ports):
                if (v, p) < (w, q):
                    out.append((v, p, w, q))
        return out

    def to_networkx(self) -> nx.Graph | nx.MultiGraph:
        """A networkx graph holding the whole world: ``port_u``/``port_v`` on every
        edge (the rotation system), ``x``/``y`` and ``feature_*`` when known; a
        MultiGraph for multigraph worlds (see :mod:`topobench.worlds.interop`)."""
        from .interop import to_networkx

        return to_networkx(self)

    def planar_embedding(self) -> nx.PlanarEmbedding | None:
        """The rotation system as a :class:`networkx.PlanarEmbedding`, or None when
        it is not planar (see :func:`topobench.worlds.interop.planar_embedding`)."""
        from .interop import planar_embedding

        return planar_embedding(self)

    @classmethod
    def from_networkx(cls, g: nx.Graph, name: str | None = None) -> "World":
        """The world a networkx graph describes: its rotation from a planar
        embedding, ``port_u``/``port_v`` edge attributes, ``x``/``y`` node positions
        or planarity, in that order (see :mod:`topobench.worlds.interop`)."""
        from .interop import from_networkx

        return from_networkx(g, name)

    def sha256(self) -> str:
        return self.to_spec().sha256()


def _fail(name: str, msg: str) -> WorldError:
    return WorldError(f"world {name!r}: {msg}")


def build_world(
    name: str,
    rotation: list[list[int]] | tuple[tuple[int, ...], ...],
    *,
    positions: Any = None,
    features: Any = None,
    multigraph: bool = False,
) -> World:
    """Validate a rotation system and pair up its ports.

    Raises :class:`WorldError` naming the first fault found: an empty world, a
    vertex without edges, a neighbour out of range, a self-loop or parallel edge
    in a simple world, an edge listed at one end only, a disconnected graph, or
    positions/features of the wrong shape.
    """
    n = len(rotation)
    if n == 0:
        raise _fail(name, "has no vertices")
    if n > MAX_VERTICES:
        raise _fail(name, f"has {n} vertices, over the limit of {MAX_VERTICES} (MAX_VERTICES)")
    ports = sum(len(r) for r in rotation)
    if ports > MAX_PORTS:
        raise _fail(name, f"has {ports} ports (sum of degrees), over the limit of {MAX_PORTS} (MAX_PORTS)")
    rot = tuple(tuple(int(w) for w in r) for r in rotation)
    # One count of every (v, w) listing, so the checks below are linear in the
    # ports (recounting rotation[w] per neighbour was quadratic in the degree).
    listed = Counter((v, w) for v, r in enumerate(rot) for w in r)
    for v, r in enumerate(rot):
        if len(r) == 0:
            raise _fail(name, f"vertex {v} has no edges")
    for (v, w), c in listed.items():
        if not 0 <= w < n:
            raise _fail(name, f"vertex {v} lists neighbour {w}, but vertices are 0..{n - 1}")
        if v == w:
            if not multigraph:
                raise _fail(name, f"self-loop at vertex {v} (set multigraph=true to allow it)")
            if c % 2:
                raise _fail(name, f"vertex {v} lists itself an odd number of times (a self-loop takes two ports)")
        elif c > 1 and not multigraph:
            raise _fail(name, f"parallel edges between {v} and {w} (set multigraph=true to allow them)")
        elif listed[(w, v)] != c:
            raise _fail(name, f"edge {v}-{w} is listed {c} time(s) at vertex {v} but {listed[(w, v)]} time(s) "
                              f"at vertex {w}")
    # Pair ports by occurrence.
    target: list[list[tuple[int, int]]] = [[(-1, -1)] * len(r) for r in rot]
    occurrences: dict[tuple[int, int], list[int]] = {}
    for v, r in enumerate(rot):
        for p, w in enumerate(r):
            occurrences.setdefault((v, w), []).append(p)
    for (v, w), ports in occurrences.items():
        if v == w:
            for a, b in zip(ports[0::2], ports[1::2]):
                target[v][a] = (v, b)
                target[v][b] = (v, a)
        elif v < w:
            for a, b in zip(ports, occurrences[(w, v)]):
                target[v][a] = (w, b)
                target[w][b] = (v, a)
    edge_id = [[-1] * len(r) for r in rot]
    m = 0
    for v in range(n):
        for p, (w, q) in enumerate(target[v]):
            if edge_id[v][p] < 0:
                edge_id[v][p] = m
                edge_id[w][q] = m
                m += 1
    # Connectivity.
    seen = {0}
    queue = deque([0])
    while queue:
        v = queue.popleft()
        for w in rot[v]:
            if w not in seen:
                seen.add(w)
                queue.append(w)
    if len(seen) != n:
        missing = min(set(range(n)) - seen)
        raise _fail(name, f"is not connected (vertex {missing} cannot be reached from vertex 0)")
    pos_arr = None
    if positions is not None:
        pos_arr = np.asarray(positions, dtype=float)
        if pos_arr.shape != (n, 2):
            raise _fail(name, f"positions must be {n} pairs [x, y], got shape {list(pos_arr.shape)}")
        if not np.isfinite(pos_arr).all():
            raise _fail(name, "positions must be finite numbers (no NaN or infinity)")
    feat_arr = None
    if features is not None:
        try:
            feat_arr = np.asarray(features, dtype=float)
        except ValueError:
            raise _fail(name, "features rows have different lengths") from None
        if feat_arr.ndim != 2 or feat_arr.shape[0] != n or feat_arr.shape[1] == 0:
            raise _fail(name, f"features must be {n} rows of equal length >= 1, got shape {list(feat_arr.shape)}")
        if feat_arr.shape[1] > MAX_FEATURES:
            raise _fail(name, f"feature vectors of length {feat_arr.shape[1]}, over the limit of {MAX_FEATURES} "
                              "(MAX_FEATURES)")
        if not (np.abs(feat_arr) <= MAX_FEATURE_ABS).all():  # also false for NaN
            raise _fail(name, f"feature means must be finite numbers within +-{MAX_FEATURE_ABS:g} (MAX_FEATURE_ABS)")
    return World(
        name=name,
        rotation=rot,
        target=tuple(tuple(t) for t in target),
        edge_id=tuple(tuple(e) for e in edge_id),
        n_edges=m,
        positions=pos_arr,
        feature_means=feat_arr,
        multigraph=multigraph,
        _degrees=tuple(len(r) for r in rot),
    )


def rotation_from_positions(positions: np.ndarray, edges: list[tuple[int, int]]) -> list[list[int]]:
    """Counter-clockwise rotation system of a straight-line drawing.

    Port 0 is the neighbour at the smallest ``atan2`` angle in ``[-pi, pi)``;
    ports then increase counter-clockwise.  Ties (coincident directions, only
    possible in degenerate drawings) fall back to the neighbour index.
    """
    n = len(positions)
    nbrs: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges:
        nbrs[a].append(b)
        nbrs[b].append(a)
    out = []
    for v in range(n):
        xv, yv = positions[v]
        out.append(sorted(nbrs[v], key=lambda w: (math.atan2(positions[w][1] - yv, positions[w][0] - xv), w)))
    return out


def world_from_positions(name: str, positions: Any, edges: list[tuple[int, int]]) -> World:
    pos = np.asarray(positions, dtype=float)
    return build_world(name, rotation_from_positions(pos, edges), positions=pos.tolist())


def spec_from_json_obj(obj: Any, source: str) -> WorldSpec:
    if not isinstance(obj, dict):
        raise WorldError(f"{source}: a world file must be a JSON object, got {type(obj).__name__}")
    try:
        return WorldSpec.model_validate(obj)
    except ValidationError as exc:
        raise WorldError(f"{source}: {first_error(exc)}") from None
