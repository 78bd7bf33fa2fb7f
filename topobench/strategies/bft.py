"""Breadth-first traversal (paper §III-A, after Dudek et al.).

Level ``L`` explores, from the start vertex, every *non-backtracking* trace of
length ``L``: at the start vertex every port ``0..deg-1`` in order; at every
other vertex the ports other than the arrival port (``r = 1..deg-1``), since
going straight back only repeats a shorter trace.  Each trace is walked out
and then retraced using only the action record (leaving by ``r`` and coming
straight back, the old reference is ``r`` ports round).  Levels ``1, 2, 3, ...``
follow one another without end; every vertex within distance ``L`` of the
start is reached during level ``L``, so all vertices by the level equal to the
diameter.
"""

from __future__ import annotations

from functools import partial

from .base import Plan, PlanStrategy, leave_and_return, stay


class BFT(PlanStrategy):
    level: int = 0  #: the level being explored (read by tests and recordings)

    def plan(self, degree: int) -> Plan:
        offset = 0
        level = 1
        while True:
            self.level = level
            offset = yield from self.explore(level, degree, offset, root=True)
            level += 1

    def explore(self, level: int, deg: int, offset: int, root: bool) -> Plan:
        """All non-backtracking traces of length ``level`` from here; returns the
        final reference offset at this vertex."""
        for port in range(0 if root else 1, deg):
            offset = yield from self.visit(level, deg, offset, port)
        return offset

    def visit(self, level: int, deg: int, offset: int, port: int) -> Plan:
        child = stay if level == 1 else partial(self._child, level - 1)
        return (yield from leave_and_return(deg, offset, port, child))

    def _child(self, level: int, child_deg: int) -> Plan:
        return (yield from self.explore(level, child_deg, 0, root=False))
