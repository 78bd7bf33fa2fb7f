"""The true hypothesis at every step: the harness's ground-truth reference.

Along any walk, exactly one branch of the exploration tree is the truth: the
map whose vertices are the world's vertices numbered in order of first visit,
each with its ports in its own frame (port 0 = the port of first arrival; the
start vertex's port 0 is the world's port 0), and whose joined edges are the
edges traversed so far.  :class:`TrueLineage` follows the walk and exports that
map in the managers' export format, so "is the truth still held, and at which
rank" is a plain comparison at every step (rank series in recordings, tests
of the engines).  Only the harness builds it: it reads the world.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..worlds.world import World


class TrueLineage:
    def __init__(self, world: World, start: int = 0) -> None:
        self.world = world
        self.ids: dict[int, int] = {start: 0}
        self.offset: dict[int, int] = {start: 0}
        self.edges: set[tuple[int, int, int, int]] = set()
        self.position = (0, 0)
        self._at = (start, 0)

    def move(self, r: int) -> None:
        v, q = self._at
        d = self.world.degree(v)
        p = (q + r) % d
        w, s = self.world.target[v][p]
        if w not in self.ids:
            self.ids[w] = len(self.ids)
            self.offset[w] = s
        a = (self.ids[v], (p - self.offset[v]) % d)
        b = (self.ids[w], (s - self.offset[w]) % self.world.degree(w))
        self.edges.add((*min(a, b), *max(a, b)))
        self._at = (w, s)
        self.position = b

    def export(self) -> dict[str, Any]:
        order = sorted(self.ids, key=self.ids.__getitem__)
        degrees = [self.world.degree(u) for u in order]
        joined = {(v, p) for v, p, _, _ in self.edges} | {(w, s) for _, _, w, s in self.edges}
        pending = [[v, p] for v in range(len(order)) for p in range(degrees[v]) if (v, p) not in joined]
        return {"vertices": len(order), "pending": len(pending), "closed": not pending, "degrees": degrees,
                "edges": sorted([list(e) for e in self.edges]), "pending_ports": pending,
                "position": list(self.position)}


_KEYS = ("vertices", "pending", "degrees", "edges", "pending_ports", "position")


def same_map(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(a[k] == b[k] for k in _KEYS)


def lineage_rank(truth: dict[str, Any], ranked: Sequence[dict[str, Any]]) -> int | None:
    """1-based rank of the true partial map among ``ranked``, or None if dropped."""
    for i, h in enumerate(ranked):
        if same_map(truth, h):
            return i + 1
    return None
