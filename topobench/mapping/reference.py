"""The reference engine: one plain Python object per hypothesis.

Short and obvious on purpose: it is the oracle the fast engine
(:mod:`topobench.mapping.fast`) is tested against, candidate for candidate.
The expansion is docs/conventions.md's word for word.  Under the ``planar``
option each join child is tested with :func:`~.genus.join_keeps_planar` on its
parent (held parents have genus 0, so the test is exact; the tests check it
against a full retrace of every candidate).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from ..errors import TreeTooLargeError
from .genus import encode, join_keeps_planar
from .policy import KEEP_ALL, KEEP_DST, Policy, topo_weight
from .theta import theta_from_stats

Port = tuple[int, int]  # (vertex, port in that vertex's own frame)


@dataclass
class Hyp:
    degrees: list[int]
    #: partner[v][p]: the joined port, or None (pending).  A copy shares the rows with its
    #: parent; a row is replaced, never edited, where a child changes it (:meth:`join`)
    partner: list[list[Port | None]]
    position: Port                    # (vertex, reference port)
    counts: list[int] = field(default_factory=list)       # feature statistics per vertex
    sums: list[np.ndarray] = field(default_factory=list)
    outers: list[np.ndarray] = field(default_factory=list)
    theta: float | None = None
    #: the join that made this child raised the known part's genus (set by ``children`` under ``planar``)
    genus_raised: bool = False

    @property
    def pending(self) -> int:
        return sum(ports.count(None) for ports in self.partner)

    def copy(self) -> "Hyp":
        """A child to edit: its own lists, sharing the parent's rows of ``partner``
        (copying every row of every child was most of this engine's time)."""
        return Hyp(list(self.degrees), list(self.partner), self.position,
                   list(self.counts), list(self.sums), list(self.outers), self.theta)

    def join(self, a: Port, b: Port) -> None:
        """Join port ``a`` to port ``b``, each row it changes first replaced by its own copy."""
        (v, p), (w, s) = a, b
        self.partner[v] = list(self.partner[v])
        self.partner[v][p] = b
        self.partner[w] = list(self.partner[w])
        self.partner[w][s] = a

    def observe(self, v: int, f: np.ndarray | None, norm: int) -> None:
        """Add feature vector ``f`` to vertex ``v`` (a new vertex when ``v`` is the
        next number) and recompute theta with dispersion ``norm``."""
        if f is None:
            return
        if v == len(self.counts):
            self.counts.append(1)
            self.sums.append(f.copy())
            self.outers.append(np.outer(f, f))
        else:
            self.counts[v] += 1
            self.sums[v] = self.sums[v] + f
            self.outers[v] = self.outers[v] + np.outer(f, f)
        self.theta = theta_from_stats(self.counts, self.sums, self.outers, norm)


def root(degree: int, f: np.ndarray | None, norm: int) -> Hyp:
    h = Hyp([degree], [[None] * degree], (0, 0))
    h.observe(0, f, norm)
    return h


def children(h: Hyp, r: int, d: int, f: np.ndarray | None, multigraph: bool, norm: int,
             planar: bool = False) -> list[Hyp]:
    """Every consistent child after action ``r`` and observed degree ``d``, in candidate order.
    With ``planar`` (``h`` of genus 0), a join child that raises the genus is marked ``genus_raised``;
    it is still a candidate (counted like one theta prunes)."""
    v, ref = h.position
    p = (ref + r) % h.degrees[v]
    joined = h.partner[v][p]
    out = []
    if joined is not None:
        w, s = joined
        if h.degrees[w] == d:
            c = h.copy()
            c.position = (w, s)
            c.observe(w, f, norm)
            out.append(c)
        return out
    neighbours = {q[0] for q in h.partner[v] if q is not None}
    code, stride = encode(h.degrees, h.partner) if planar else ([], 0)
    for w in range(len(h.degrees)):
        if h.degrees[w] != d or (not multigraph and (w == v or w in neighbours)):
            continue
        for s in range(d):
            if h.partner[w][s] is None and (w, s) != (v, p):
                c = h.copy()
                c.join((v, p), (w, s))
                c.position = (w, s)
                c.observe(w, f, norm)
                c.genus_raised = planar and not join_keeps_planar(code, h.degrees, stride, v, p, w, s)
                out.append(c)
    c = h.copy()
    new = len(c.degrees)
    c.degrees.append(d)
    c.partner.append([None] * d)
    c.join((v, p), (new, 0))
    c.position = (new, 0)
    c.observe(new, f, norm)
    out.append(c)
    return out


def weight(h: Hyp, policy: Policy) -> float:
    w = topo_weight(len(h.degrees), h.pending, policy.w1, policy.w2)
    if policy.use_features and h.theta is not None:
        w = w / h.theta
    return w


class ReferenceEngine:
    """Holds the ranked list of hypotheses; ``step`` expands and prunes one level."""

    def __init__(self, policy: Policy, degree: int, features: np.ndarray | None) -> None:
        self.policy = policy
        self.hyps = [root(degree, features, policy.norm)]
        self.planar_pruned = 0  #: candidates the last step dropped for raising the genus (``planar``)

    def candidates(self, parents: list[Hyp], r: int, d: int, f: np.ndarray | None) -> list[Hyp]:
        """The children of ``parents`` (a level, in rank order) in generation order:
        parent by parent, each parent's in candidate order — the order ranking ties keep,
        and the order Table III's "first hypotheses generated" are counted in."""
        pol = self.policy
        return [c for h in parents for c in children(h, r, d, f, pol.multigraph, pol.norm, pol.planar)]

    def step(self, r: int, d: int, f: np.ndarray | None) -> int:
        """Expand every hypothesis; keep what the policy keeps.  Returns the number of candidates."""
        pol = self.policy
        cands = self.candidates(self.hyps, r, d, f)
        n_cand = len(cands)
        if pol.planar:
            cands = [c for c in cands if not c.genus_raised]
            self.planar_pruned = n_cand - len(cands)
        if pol.use_features:
            cands = [c for c in cands if c.theta is None or c.theta <= pol.omega]
        if pol.keep == KEEP_DST and cands:
            held = pol.dst_smallest == "held"
            smallest = min(len(h.degrees) for h in (self.hyps if held else cands))
            cands = [c for c in cands if len(c.degrees) <= pol.gamma * smallest + pol.c]
        ranked = sorted(cands, key=lambda c: -weight(c, pol))  # stable: ties keep candidate order
        if pol.keep == KEEP_ALL or pol.keep == KEEP_DST:
            if len(ranked) > pol.cap:
                raise TreeTooLargeError(
                    f"the tree level holds {len(ranked)} hypotheses, over the cap of {pol.cap}; "
                    "raise cap or use the hma manager with a bounded n"
                )
            self.hyps = ranked
        else:
            self.hyps = ranked[: pol.n]
        return n_cand

    def __len__(self) -> int:
        return len(self.hyps)

    def has_closed(self) -> bool:
        return any(h.pending == 0 for h in self.hyps)

    def rank_of(self, hyp: dict) -> int | None:
        from ..harness.lineage import lineage_rank

        return lineage_rank(hyp, self.export())

    def export(self, limit: int | None = None) -> list[dict]:
        return [export_hyp(h) for h in self.hyps[:limit]]

    def nbytes(self) -> int:
        """A deep size estimate of the held state (for the memory column)."""
        total = 0
        for h in self.hyps:
            total += sys.getsizeof(h) + sys.getsizeof(h.degrees) + sys.getsizeof(h.partner)
            total += sum(sys.getsizeof(p) + 72 * len(p) for p in h.partner)
            total += sum(a.nbytes for a in h.sums) + sum(a.nbytes for a in h.outers)
        return total


def export_hyp(h: Hyp) -> dict:
    edges = sorted(
        [v, p, w, s] for v, ports in enumerate(h.partner) for p, q in enumerate(ports)
        if q is not None for (w, s) in [q] if (v, p) <= (w, s)
    )
    pending = [[v, p] for v, ports in enumerate(h.partner) for p, q in enumerate(ports) if q is None]
    return {
        "vertices": len(h.degrees), "pending": len(pending), "closed": not pending,
        "degrees": list(h.degrees), "edges": edges, "pending_ports": pending,
        "position": list(h.position), "theta": h.theta,
    }
