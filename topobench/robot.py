"""The robot simulator: the transition function psi of paper §II.

The robot's state is ``(vertex, reference port)``; the reference is the port
it arrived by, port 0 at the start.  Action ``r`` leaves by port
``(reference + r) mod degree``; ``r = 0`` goes back the way it came.  The
simulator also keeps the ground-truth bookkeeping the harness scores with
(edges and vertices covered, and the step each coverage was reached); none of
it is ever handed to a strategy.
"""

from __future__ import annotations

import numbers

import numpy as np

from .errors import InvalidActionError
from .protocols import Observation
from .worlds.features import observe_features
from .worlds.world import World


def check_action(action: object, degree: int) -> int:
    """Return ``action`` as an int, or raise naming the action and the degree."""
    if type(action) is int and 0 <= action < degree:  # the common case, without the ABC check (twice a step)
        return action
    if isinstance(action, bool) or not isinstance(action, numbers.Integral):
        raise InvalidActionError(f"invalid action {action!r}: not an int (degree {degree}, valid 0..{degree - 1})")
    r = int(action)
    if not 0 <= r < degree:
        raise InvalidActionError(f"invalid action {r} at a vertex of degree {degree} (valid 0..{degree - 1})")
    return r


class Robot:
    """A robot walking a :class:`World`.

    ``feature_rng`` draws the observation noise; it is required exactly when the
    world has feature means.
    """

    def __init__(self, world: World, start: int = 0, feature_rng: np.random.Generator | None = None) -> None:
        if world.feature_means is not None and feature_rng is None:
            raise ValueError("a world with features needs a feature_rng for observation noise")
        self.world = world
        self.vertex = start
        self.ref = 0
        self.steps = 0
        self._rng = feature_rng
        self._edges_seen = np.zeros(world.n_edges, dtype=bool)
        self._vertices_seen = np.zeros(world.n, dtype=bool)
        self._vertices_seen[start] = True
        self._n_edges_seen = 0
        self._n_vertices_seen = 1
        self.edge_cover_step: int | None = None
        self.vertex_cover_step: int | None = 0 if world.n == 1 else None
        self.trail: list[int] = [start]
        self.edge_trail: list[int] = []
        #: without features a vertex is always observed alike: one immutable Observation per degree
        self._plain: dict[int, Observation] = {}

    @property
    def edges_covered(self) -> int:
        return self._n_edges_seen

    @property
    def vertices_covered(self) -> int:
        return self._n_vertices_seen

    @property
    def covered(self) -> bool:
        return self.edge_cover_step is not None

    def observe(self) -> Observation:
        degree = self.world.degree(self.vertex)
        if self.world.feature_means is None:
            obs = self._plain.get(degree)
            if obs is None:
                obs = self._plain[degree] = Observation.model_construct(degree=degree, features=None)
            return obs
        assert self._rng is not None
        feats = tuple(float(x) for x in observe_features(self.world.feature_means[self.vertex], self._rng))
        return Observation.model_construct(degree=degree, features=feats)

    def move(self, action: object) -> Observation:
        """Take action ``r`` and return the observation at the arrival vertex."""
        v = self.vertex
        d = self.world.degree(v)
        r = check_action(action, d)
        p = (self.ref + r) % d
        w, q = self.world.target[v][p]
        e = self.world.edge_id[v][p]
        self.steps += 1
        if not self._edges_seen[e]:
            self._edges_seen[e] = True
            self._n_edges_seen += 1
            if self._n_edges_seen == self.world.n_edges:
                self.edge_cover_step = self.steps
        if not self._vertices_seen[w]:
            self._vertices_seen[w] = True
            self._n_vertices_seen += 1
            if self._n_vertices_seen == self.world.n:
                self.vertex_cover_step = self.steps
        self.vertex, self.ref = w, q
        self.trail.append(w)
        self.edge_trail.append(e)
        return self.observe()
