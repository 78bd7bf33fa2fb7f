"""Scoring a trial against the ground truth (the harness's job alone).

*solved* (docs/conventions.md): some retained hypothesis is the true map — closed,
and its ports map onto the world's by a rotation-preserving, vertex-injective
map anchored at the robot's true position: the hypothesis's robot vertex goes
to the robot's true vertex and its reference port to the port the robot truly
arrived by.  Rotation preservation means each vertex's ports map by a cyclic
shift, which the anchor and the edges then force, so one breadth-first pass
decides it.

*isomorphic*: some retained closed hypothesis is isomorphic to the world as a
plain graph (networkx VF2++), the looser test the paper reports.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import networkx as nx

from .worlds.world import World


def anchored_match(world: World, hyp: dict[str, Any], true_pos: tuple[int, int]) -> bool:
    if not hyp["closed"] or hyp["vertices"] != world.n or len(hyp["edges"]) != world.n_edges:
        return False
    degrees = hyp["degrees"]
    partner: dict[tuple[int, int], tuple[int, int]] = {}
    for v, p, w, s in hyp["edges"]:
        partner[(v, p)] = (w, s)
        partner[(w, s)] = (v, p)
    hv, href = hyp["position"]
    tv, tref = true_pos
    if degrees[hv] != world.degree(tv):
        return False
    # offset[v]: world port = (hyp port + offset) mod degree
    image: dict[int, tuple[int, int]] = {hv: (tv, (tref - href) % degrees[hv])}
    used = {tv}
    queue = deque([hv])
    while queue:
        v = queue.popleft()
        u, off = image[v]
        d = degrees[v]
        for p in range(d):
            w, s = partner[(v, p)]
            x, q = world.target[u][(p + off) % d]
            if degrees[w] != world.degree(x):
                return False
            want = (x, (q - s) % degrees[w])
            if w in image:
                if image[w] != want:
                    return False
            else:
                if x in used:
                    return False
                image[w] = want
                used.add(x)
                queue.append(w)
    return len(image) == world.n


def true_rank(world: World, hyps: Sequence[dict[str, Any]], true_pos: tuple[int, int]) -> int | None:
    """1-based position of the first hypothesis that is the true map, or None."""
    for i, h in enumerate(hyps):
        if anchored_match(world, h, true_pos):
            return i + 1
    return None


def hypothesis_graph(hyp: dict[str, Any], multigraph: bool = False) -> nx.Graph:
    g: nx.Graph = nx.MultiGraph() if multigraph else nx.Graph()
    g.add_nodes_from(range(hyp["vertices"]))
    g.add_edges_from((v, w) for v, _p, w, _s in hyp["edges"])
    return g


def any_isomorphic(world: World, hyps: Sequence[dict[str, Any]]) -> bool:
    target = world.to_networkx()
    degseq = sorted(world.degrees)
    for h in hyps:
        if not h["closed"] or h["vertices"] != world.n or len(h["edges"]) != world.n_edges:
            continue
        if sorted(h["degrees"]) != degseq:
            continue
        g = hypothesis_graph(h, world.multigraph)
        if world.multigraph:
            if nx.is_isomorphic(g, target):
                return True
        elif nx.vf2pp_is_isomorphic(g, target):
            return True
    return False
