"""Breadth-first ears traversal (paper §III-B).

BFET is :class:`~topobench.strategies.bft.BFT` with an *ear* sub-exploration
before each frontier edge is taken.  Choices the paper leaves open, fixed here:

* **Where ears run.**  During level ``L``, at every vertex at depth ``L-1`` of
  the trace (the vertices whose edges lead to the new frontier), before leaving
  by port ``c`` the robot explores the ear through ``c``.
* **The ear.**  Path ``p1`` leaves by ``c`` and then always takes ``r = +1``;
  path ``p2`` leaves by ``c - 1`` (the port the ``p1`` ear comes home by) and
  always takes ``r = -1``, tracing the same cycle the other way.  Both are
  ``k`` moves long and each is retraced from the action record.
* **When it stops.**  ``k = 1, 2, 3, ...`` until the degree trace of ``p1``
  (start vertex included) equals the reverse of ``p2``'s, which happens at the
  latest when ``k`` is the length of the ear; ``max_ear`` (default 32) caps
  ``k`` for robustness in worlds with very long ears.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from .base import Plan
from .bft import BFT


class BFETOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    max_ear: int = Field(32, ge=1, description="longest ear half-path tried, in moves")


class BFET(BFT):
    Options = BFETOptions

    def visit(self, level: int, deg: int, offset: int, port: int) -> Plan:
        if level == 1:
            offset = yield from self.ear(deg, offset, port)
        return (yield from super().visit(level, deg, offset, port))

    def ear(self, deg: int, offset: int, port: int) -> Plan:
        k = 1
        while True:
            t1 = yield from self.path(deg, offset, port, +1, k)
            t2 = yield from self.path(deg, port, (port - 1) % deg, -1, k)
            offset = (port - 1) % deg
            if t1 == t2[::-1] or k >= self.options.max_ear:  # type: ignore[attr-defined]
                return offset
            k += 1

    @staticmethod
    def path(deg: int, offset: int, first: int, direction: int, k: int) -> Plan:
        """Walk ``k`` moves (first by port ``first``, then ``r = direction``) and
        retrace them.  Returns the degree trace; the robot ends at the start,
        arrived through ``first``."""
        trace = [deg]
        d = yield (first - offset) % deg
        trace.append(d)
        taken: list[tuple[int, int]] = []
        for _ in range(k - 1):
            a = direction % d
            taken.append((a, d))
            d = yield a
            trace.append(d)
        yield 0
        for a, dd in reversed(taken):
            yield (-a) % dd
        return trace
