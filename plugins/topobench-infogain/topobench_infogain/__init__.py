"""topobench-infogain: choose moves from the hypotheses held, and know when to stop.

The paper's §VII names both as future work.  At every step the strategy reads
the top ``top_k`` hypotheses of its read-only belief and, for each action
``r``, what each one predicts the robot will observe next: the degree of the
vertex the move leads to, or "unknown" when it leaves by a pending gateway.

1. **Split the hypotheses.**  The move whose predictions split the held set
   most — the largest entropy of the predicted outcome, hypotheses weighted
   ``1/rank`` — is taken when that entropy is positive: it is the move that
   is expected to refute the most belief (expected information gain over the
   ranked set, with each model a point mass).
2. **Head for pending gateways.**  When no move separates the models and the
   top model has at most ``seek_pending`` pending gateways (it is nearly
   closed), the robot walks, along the top model's known edges, the shortest
   way to a vertex with one of them and leaves by it.  Earlier, while the top
   model is still wide open, heading out greedily floods the held set with
   small wrong models (measured), so it loops instead (3.).
3. **Stochastic fallback.**  With probability ``epsilon``, and whenever
   neither rule applies, it takes an LBE move (``r = 1`` with probability ``p``, else ``r = 2``; other edge at
   degree 2; back out at degree 1), so it never stalls.

**Halting.**  It returns HALT when the top model is closed, has been first
(same edges) for ``halt_after`` consecutive steps, and no retained model
among the top ``top_k`` predicts a different observation for any move from
the current position.  It never halts while the top model has a pending
gateway.  ``halt=false`` turns the rule off.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from topobench.hookspecs import hookimpl
from topobench.protocols import HALT, HypothesisView, Observation

UNKNOWN = -1


class InfoGainOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    top_k: int = Field(20, ge=1, le=1000, description="hypotheses read from the belief each step")
    epsilon: float = Field(0.05, ge=0.0, le=1.0, description="probability of an LBE move regardless")
    p: float = Field(0.99, ge=0.0, le=1.0, description="the LBE fallback's probability of r=1")
    halt: bool = Field(True, description="return HALT when the map is judged done")
    halt_after: int = Field(40, ge=1, description="steps the closed top model must stay first before halting")
    seek_pending: int = Field(4, ge=0, description="head for gateways only when the top model has at most this many")


def predict(h: HypothesisView, r: int) -> int:
    """The degree hypothesis ``h`` predicts after action ``r`` (UNKNOWN for a pending gateway)."""
    v, ref = h.position
    d = h.degrees[v]
    p = (ref + r) % d
    for a, pa, b, pb in h.edges:
        if (a, pa) == (v, p):
            return h.degrees[b]
        if (b, pb) == (v, p):
            return h.degrees[a]
    return UNKNOWN


def split_entropy(hyps: tuple[HypothesisView, ...], r: int) -> float:
    """Entropy (bits) of the outcome of action ``r`` over ``hyps`` weighted 1/rank."""
    mass: Counter[int] = Counter()
    for i, h in enumerate(hyps):
        mass[predict(h, r)] += 1.0 / (i + 1)
    total = sum(mass.values())
    return -sum(m / total * math.log2(m / total) for m in mass.values() if m > 0)


def path_to_gateway(h: HypothesisView) -> int | None:
    """First action of a shortest walk, along ``h``'s joined edges, to a pending gateway of ``h``."""
    nbr: dict[tuple[int, int], tuple[int, int]] = {}
    for a, pa, b, pb in h.edges:
        nbr[(a, pa)] = (b, pb)
        nbr[(b, pb)] = (a, pa)
    pending = {(v, p) for v, p in h.pending_ports}
    if not pending:
        return None
    start, ref = h.position
    first: dict[int, int | None] = {start: None}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        ports = range(h.degrees[v])
        hit = next((p for p in ports if (v, p) in pending), None)
        if hit is not None:
            if v == start:
                return (hit - ref) % h.degrees[v]
            return first[v]
        for p in ports:
            w, _ = nbr[(v, p)]
            if w not in first:
                first[w] = first[v] if v != start else (p - ref) % h.degrees[v]
                queue.append(w)
    return None


class InfoGain:
    def __init__(self, options: InfoGainOptions) -> None:
        self.options = options
        self.rng = np.random.default_rng(0)
        self._top_edges: tuple | None = None
        self._stable = 0

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._top_edges = None
        self._stable = 0

    def _lbe(self, d: int) -> int:
        if d >= 3:
            return 1 if self.rng.random() < self.options.p else 2
        return 1 if d == 2 else 0

    def act(self, observation: Observation, belief: Any) -> Any:
        d = observation.degree
        explore = self.rng.random() < self.options.epsilon  # drawn every step: the stream stays aligned
        hyps = belief.top(self.options.top_k) if belief is not None and len(belief) else ()
        if not hyps:
            return self._lbe(d)
        top = hyps[0]
        self._stable = self._stable + 1 if top.edges == self._top_edges else 0
        self._top_edges = top.edges
        gains = [split_entropy(hyps, r) for r in range(d)]
        best = max(gains)
        if (self.options.halt and top.closed and best == 0.0 and self._stable >= self.options.halt_after):
            return HALT
        if explore:
            return self._lbe(d)
        if best > 0.0:
            return int(np.argmax(gains))  # the first action with the largest split
        gateway = path_to_gateway(top) if top.pending <= self.options.seek_pending else None
        if gateway is not None:
            return gateway
        return self._lbe(d)


@hookimpl
def register_strategies(register: Any) -> None:
    register("infogain", InfoGain, options=InfoGainOptions,
             description="moves that split the held hypotheses, then pending gateways; halts when done")
