"""Shared machinery for strategies written as plans.

A *plan* is a generator that yields actions and is sent, after each action,
the degree observed at the arrival vertex.  Deterministic traversals (BFT,
BFET) read naturally this way: recursion is ``yield from``, and the only
memory a plan has is its own record of actions and degrees — never vertex
identities, which the robot cannot sense.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from ..protocols import Observation

Plan = Generator[int, int, Any]


class NoOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PlanStrategy:
    """Base class: subclasses implement :meth:`plan` starting from the first degree."""

    Options: ClassVar[type[BaseModel]] = NoOptions

    def __init__(self, options: BaseModel | None = None, **kwargs: Any) -> None:
        self.options = options if options is not None else self.Options(**kwargs)
        self._plan: Plan | None = None
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._plan = None

    def act(self, observation: Observation, belief: Any = None) -> int:
        if self._plan is None:
            self._plan = self.plan(observation.degree)
            return next(self._plan)
        return self._plan.send(observation.degree)

    def plan(self, degree: int) -> Plan:  # pragma: no cover - abstract
        raise NotImplementedError


def leave_and_return(deg: int, offset: int, port: int, child: Any) -> Plan:
    """Leave the current vertex by ``port`` (in its own frame), run ``child`` — a
    function ``(child_degree) -> plan returning the child's final offset`` — and come
    back along the same edge.  Returns the new offset at this vertex, which is
    ``port``: coming straight back, the reference is the port we left by."""
    child_deg = yield (port - offset) % deg
    child_off = yield from child(child_deg)
    yield (-child_off) % child_deg
    return port


def stay(_deg: int) -> Plan:
    """A child plan that does nothing: arrive and turn back."""
    return 0
    yield  # pragma: no cover - makes this a generator
