"""Named, seeded world generators.

Every generator takes a ``numpy.random.Generator`` (drawn by the caller from an
explicit seed) plus its own parameters and returns a :class:`World`.  Given the
same seed and parameters the result is byte-identical on every machine: points
are rounded to 6 decimals before triangulation and Delaunay edges are sorted
before they are shuffled, so nothing depends on qhull's output order.

Families:

* ``delaunay`` — the paper's worlds (§V): ``n`` uniform points in the unit
  square, their Delaunay triangulation, then random edges removed (each put
  back if removing it disconnects the graph) until ``|E| = round(ratio * n)``.
  If a triangulation has fewer edges than that (possible for small ``n`` and
  high ratios), fresh points are drawn from the same generator.
* hard families where degrees alias: ``cycle``, ``prism`` (circular ladder,
  3-regular), ``ladder``, ``grid``, ``deg24`` (an antiprism with some edges
  subdivided: degrees 2 and 4 only, as in the paper's Fig. 10a), ``tree`` and
  the non-planar ``regular`` (random d-regular graphs with random rotations).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import networkx as nx
import numpy as np
from scipy.spatial import Delaunay

from ..errors import WorldError
from .world import World, build_world, rotation_from_positions, world_from_positions


def _round_points(pts: np.ndarray) -> np.ndarray:
    return np.round(pts, 6)


def _circle(n: int, radius: float = 1.0, phase: float = 0.0) -> np.ndarray:
    ang = phase + 2 * math.pi * np.arange(n) / n
    return _round_points(np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1))


def delaunay(rng: np.random.Generator, n: int, ratio: float, name: str = "delaunay") -> World:
    target = round(ratio * n)
    if target < n - 1:
        raise WorldError(f"delaunay: ratio {ratio} gives {target} edges, fewer than a connected graph on {n} vertices needs")
    for _attempt in range(1000):
        pts = _round_points(rng.random((n, 2)))
        tri = Delaunay(pts)
        edges = set()
        for simplex in tri.simplices:
            a, b, c = sorted(int(x) for x in simplex)
            edges.update({(a, b), (a, c), (b, c)})
        if len(edges) < target:
            continue
        g = nx.Graph()
        g.add_nodes_from(range(n))
        ordered = sorted(edges)
        g.add_edges_from(ordered)
        for idx in rng.permutation(len(ordered)):
            if g.number_of_edges() <= target:
                break
            a, b = ordered[int(idx)]
            g.remove_edge(a, b)
            if not nx.is_connected(g):
                g.add_edge(a, b)
        if g.number_of_edges() != target:
            continue
        return world_from_positions(name, pts.tolist(), sorted(g.edges()))
    raise WorldError(f"delaunay: could not reach {target} edges on {n} points")


def cycle(rng: np.random.Generator, n: int, name: str = "cycle") -> World:
    return world_from_positions(name, _circle(n).tolist(), [(i, (i + 1) % n) for i in range(n)])


def prism(rng: np.random.Generator, k: int, name: str = "prism") -> World:
    """Circular ladder: two concentric k-cycles joined by rungs (3-regular)."""
    pts = np.concatenate([_circle(k, 1.0), _circle(k, 0.5)])
    edges = [(i, (i + 1) % k) for i in range(k)]
    edges += [(k + i, k + (i + 1) % k) for i in range(k)]
    edges += [(i, k + i) for i in range(k)]
    return world_from_positions(name, pts.tolist(), edges)


def ladder(rng: np.random.Generator, k: int, name: str = "ladder") -> World:
    """A k-rung ladder: two paths joined by rungs (degrees 2 and 3)."""
    pts = [(float(i), float(j)) for j in (0, 1) for i in range(k)]
    edges = [(i, i + 1) for i in range(k - 1)] + [(k + i, k + i + 1) for i in range(k - 1)]
    edges += [(i, k + i) for i in range(k)]
    return world_from_positions(name, pts, edges)


def grid(rng: np.random.Generator, rows: int, cols: int, name: str = "grid") -> World:
    pts = [(float(c), float(r)) for r in range(rows) for c in range(cols)]
    edges = []
    for r in range(rows):
        for c in range(cols):
            v = r * cols + c
            if c + 1 < cols:
                edges.append((v, v + 1))
            if r + 1 < rows:
                edges.append((v, v + cols))
    return world_from_positions(name, pts, edges)


def deg24(rng: np.random.Generator, k: int, subdivide: int, name: str = "deg24") -> World:
    """An antiprism on 2k vertices (4-regular, planar) with ``subdivide`` random
    edges split by a degree-2 vertex at their midpoint: degrees 2 and 4 only."""
    outer = _circle(k, 1.0)
    inner = _circle(k, 0.6, phase=math.pi / k)
    pts = [tuple(p) for p in np.concatenate([outer, inner]).tolist()]
    edges = [(i, (i + 1) % k) for i in range(k)]
    edges += [(k + i, k + (i + 1) % k) for i in range(k)]
    edges += [(i, k + i) for i in range(k)] + [((i + 1) % k, k + i) for i in range(k)]
    edges = sorted((min(a, b), max(a, b)) for a, b in edges)
    if subdivide > len(edges):
        raise WorldError(f"deg24: cannot subdivide {subdivide} of {len(edges)} edges")
    chosen = set(int(i) for i in rng.choice(len(edges), size=subdivide, replace=False))
    out = []
    for i, (a, b) in enumerate(edges):
        if i in chosen:
            m = len(pts)
            pts.append(tuple(np.round((np.array(pts[a]) + np.array(pts[b])) / 2, 6).tolist()))
            out += [(a, m), (m, b)]
        else:
            out.append((a, b))
    return world_from_positions(name, pts, out)


def _random_rotation_world(name: str, g: nx.Graph, rng: np.random.Generator) -> World:
    rot = []
    for v in range(g.number_of_nodes()):
        nbrs = sorted(g.neighbors(v))
        rot.append([nbrs[int(i)] for i in rng.permutation(len(nbrs))])
    return build_world(name, rot)


def tree(rng: np.random.Generator, n: int, name: str = "tree") -> World:
    """A uniform random labelled tree (Prüfer code) with random rotations."""
    if n < 2:
        raise WorldError("tree: needs at least 2 vertices")
    if n == 2:
        return build_world(name, [[1], [0]])
    prufer = [int(x) for x in rng.integers(0, n, size=n - 2)]
    g = nx.from_prufer_sequence(prufer)
    return _random_rotation_world(name, g, rng)


def regular(rng: np.random.Generator, n: int, d: int = 3, name: str = "regular") -> World:
    """A connected random d-regular graph with random (non-planar) rotations."""
    for _ in range(1000):
        g = nx.random_regular_graph(d, n, seed=int(rng.integers(2**31)))
        if nx.is_connected(g):
            return _random_rotation_world(name, g, rng)
    raise WorldError(f"regular: no connected {d}-regular graph on {n} vertices found")


GENERATORS: dict[str, Callable[..., World]] = {
    "delaunay": delaunay,
    "cycle": cycle,
    "prism": prism,
    "ladder": ladder,
    "grid": grid,
    "deg24": deg24,
    "tree": tree,
    "regular": regular,
}


def generate(family: str, seed: int | list[int], **params: Any) -> World:
    """Build one world of ``family`` from an explicit seed."""
    try:
        fn = GENERATORS[family]
    except KeyError:
        raise WorldError(f"unknown world generator {family!r}; known: {', '.join(sorted(GENERATORS))}") from None
    return fn(np.random.default_rng(seed), **params)


__all__ = ["GENERATORS", "generate", "rotation_from_positions"]
