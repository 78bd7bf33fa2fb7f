"""The read-only, lazy view of a manager's ranked hypotheses handed to strategies.

A strategy's ``act(observation, belief)`` may read ``len(belief)``, iterate it,
index it or call ``belief.top(k)``; each item is an immutable
:class:`~topobench.protocols.HypothesisView`.  Nothing is exported from the
manager until a strategy asks, and at most the hypotheses asked for, so a
strategy that never reads its belief costs the engine nothing.  The view holds
only a callable into the manager (which itself holds nothing but observations
and actions), so no path from a strategy's arguments leads to the world.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from .protocols import HypothesisView


def to_view(h: dict[str, Any]) -> HypothesisView:
    return HypothesisView(
        vertices=h["vertices"], pending=h["pending"], closed=h["closed"], degrees=tuple(h["degrees"]),
        edges=tuple(tuple(e) for e in h["edges"]), pending_ports=tuple(tuple(p) for p in h["pending_ports"]),
        position=tuple(h["position"]), theta=h["theta"],
    )


class Belief:
    """Ranked hypotheses, best first; refreshed by the harness after each update."""

    __slots__ = ("_export", "_count", "_cache", "_step")

    def __init__(self, export: Callable[[int | None], list[dict[str, Any]]], count: Callable[[], int]) -> None:
        self._export = export
        self._count = count
        self._cache: list[HypothesisView] = []
        self._step = 0

    def invalidate(self) -> None:
        """Called by the harness when the manager has moved on a level."""
        self._cache = []
        self._step += 1

    @property
    def step(self) -> int:
        """How many updates the manager has seen."""
        return self._step

    def __len__(self) -> int:
        return self._count()

    def top(self, k: int) -> tuple[HypothesisView, ...]:
        """The ``k`` best hypotheses (fewer if fewer are held)."""
        k = max(0, min(int(k), len(self)))
        if len(self._cache) < k:
            self._cache = [to_view(h) for h in self._export(k)]
        return tuple(self._cache[:k])

    def __getitem__(self, i: int) -> HypothesisView:
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"belief holds {n} hypotheses")
        return self.top(i + 1)[i]

    def __iter__(self) -> Iterator[HypothesisView]:
        return iter(self.top(len(self)))

    def __repr__(self) -> str:
        return f"<Belief: {len(self)} hypotheses at step {self._step}>"


EMPTY_BELIEF = Belief(lambda k: [], lambda: 0)
