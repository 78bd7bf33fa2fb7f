"""What a policy sees: the observation vector and ``info``, built from a strategy's own inputs.

One function, :func:`observe`, turns exactly what a strategy receives — the
:class:`~topobench.protocols.Observation` and the lazy
:class:`~topobench.belief.Belief` — plus the number of actions taken so far
into the ``(obs, info)`` pair of the Gymnasium environment.  The environment
(:mod:`topobench.gym.env`) and the adapter (:mod:`topobench.gym.policy`) both
call it, so a policy trained in the environment sees byte-for-byte the same
inputs when it competes as a strategy.  Nothing here can reach the world: its
arguments are a strategy's arguments.

This module needs numpy only (not gymnasium), so the adapter's inner loop
stays light; docs/gym.md documents the layout.

Observation (a dict):

* ``"degree"``: the degree of the current vertex, an integer in
  ``1..max_degree`` (the adapter clips a larger degree to ``max_degree``; the
  environment refuses such worlds).
* ``"belief"``: ``float32`` of length ``SCALARS + 2 * max_degree``, every
  entry in ``[0, 1]``, from the ``top_k`` best hypotheses (``k`` = however
  many of them the manager holds, at most ``top_k``), all zeros when the
  belief is empty:

  ==========================  ====================================================
  index                       meaning
  ==========================  ====================================================
  0  ``HELD``                 ``log1p(held) / log1p(2**20)``, clipped to 1
  1  ``TOP_CLOSED``           1 when the best hypothesis is closed (a full map)
  2  ``TOP_PENDING``          the best hypothesis's pending ports over all its ports
  3  ``CLOSED_FRACTION``      fraction of the ``k`` that are closed
  4  ``SAME_SIZE``            fraction of the ``k`` with the best one's vertex count
  5 + r  (``PENDING``)        fraction of the ``k`` in which action ``r`` leaves by
                              a pending gateway (a port not yet joined)
  5 + D + r  (``ROUTE``)      fraction of the ``k`` in which action ``r`` starts a
                              shortest path (over joined edges) to a pending
                              gateway; at a vertex with one it equals ``PENDING``
  ==========================  ====================================================

  ``D`` is ``max_degree``; entries for ``r >= degree`` are 0.

``info`` (a fresh dict every call): ``"action_mask"`` (``int8``, length
``max_degree + 1``: 1 for ports ``r < degree`` and for HALT, the last
action), ``"step"`` (actions taken so far), ``"held"`` (how many hypotheses
the manager holds), ``"top"`` (the ``top_k`` best
:class:`~topobench.protocols.HypothesisView` s, immutable) and ``"features"``
(the observation's feature vector, or None).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from ..protocols import HypothesisView, Observation

#: the degree of every shipped world is at most this; the default action space covers it
DEFAULT_MAX_DEGREE = 8
#: how many of the best hypotheses the belief summary reads
DEFAULT_TOP_K = 8
#: the scalar entries at the head of the belief vector
HELD, TOP_CLOSED, TOP_PENDING, CLOSED_FRACTION, SAME_SIZE = range(5)
SCALARS = 5
#: ``held`` is scaled by log1p of this (HMA's largest N), so a full HMA set reads about 1
HELD_SCALE = 2**20


def belief_size(max_degree: int) -> int:
    """Length of the ``"belief"`` vector for actions ``0..max_degree-1``."""
    return SCALARS + 2 * max_degree


def pending_slice(max_degree: int) -> slice:
    """Where the per-action ``PENDING`` fractions sit in the belief vector."""
    return slice(SCALARS, SCALARS + max_degree)


def route_slice(max_degree: int) -> slice:
    """Where the per-action ``ROUTE`` fractions sit in the belief vector."""
    return slice(SCALARS + max_degree, SCALARS + 2 * max_degree)


def action_mask(degree: int, max_degree: int) -> np.ndarray:
    """1 for the ports ``r < degree`` (those below ``max_degree``) and for HALT (index ``max_degree``)."""
    mask = np.zeros(max_degree + 1, dtype=np.int8)
    mask[: min(degree, max_degree)] = 1
    mask[max_degree] = 1
    return mask


def _ports(h: HypothesisView, max_degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Per action ``r``: does it leave by a pending gateway in ``h``; does it start a
    shortest path to one.  Computed in ``h``'s own frames (docs/strategies.md):
    action ``r`` leaves ``h.position[0]`` by port ``(ref + r) % degree``."""
    v, ref = h.position
    d = h.degrees[v]
    n = min(d, max_degree)
    pending = np.zeros(max_degree, dtype=np.float32)
    route = np.zeros(max_degree, dtype=np.float32)
    if h.closed:
        return pending, route
    gateways = {p for u, p in h.pending_ports if u == v}
    if gateways:
        for r in range(n):
            if (ref + r) % d in gateways:
                pending[r] = 1.0
        return pending, pending.copy()
    # multi-source BFS from every vertex with a pending gateway, over joined edges
    adj: list[list[int]] = [[] for _ in range(h.vertices)]
    here: dict[int, int] = {}  # port of v -> the vertex it is joined to
    for a, p, b, s in h.edges:
        adj[a].append(b)
        adj[b].append(a)
        if a == v:
            here[p] = b
        if b == v:
            here[s] = a
    dist = [-1] * h.vertices
    queue = deque()
    for u in {u for u, _ in h.pending_ports}:
        dist[u] = 0
        queue.append(u)
    while queue:
        u = queue.popleft()
        for w in adj[u]:
            if dist[w] < 0:
                dist[w] = dist[u] + 1
                queue.append(w)
    if dist[v] > 0:
        for r in range(n):
            w = here.get((ref + r) % d)
            if w is not None and dist[w] == dist[v] - 1:
                route[r] = 1.0
    return pending, route


def summarize(top: tuple[HypothesisView, ...], held: int, max_degree: int) -> np.ndarray:
    """The ``"belief"`` vector (module docstring) of the best hypotheses ``top``."""
    out = np.zeros(belief_size(max_degree), dtype=np.float32)
    if not top:
        return out
    best = top[0]
    k = len(top)
    out[HELD] = min(1.0, math.log1p(held) / math.log1p(HELD_SCALE))
    out[TOP_CLOSED] = float(best.closed)
    out[TOP_PENDING] = best.pending / max(1, sum(best.degrees))
    out[CLOSED_FRACTION] = sum(h.closed for h in top) / k
    out[SAME_SIZE] = sum(h.vertices == best.vertices for h in top) / k
    pend, route = pending_slice(max_degree), route_slice(max_degree)
    for h in top:
        p, r = _ports(h, max_degree)
        out[pend] += p
        out[route] += r
    out[SCALARS:] /= k
    return out


def observe(observation: Observation, belief: Any, step: int, max_degree: int = DEFAULT_MAX_DEGREE,
            top_k: int = DEFAULT_TOP_K) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(obs, info)`` from a strategy's inputs (module docstring); every array is new."""
    if belief is not None and len(belief):
        top = belief.top(top_k)
        held = len(belief)
    else:  # no manager runs (an empty belief), or called directly with None
        top, held = (), 0
    degree = min(observation.degree, max_degree)
    obs = {"degree": np.int64(degree), "belief": summarize(top, held, max_degree)}
    info = {"action_mask": action_mask(observation.degree, max_degree), "step": step, "held": held, "top": top,
            "features": observation.features}
    return obs, info
