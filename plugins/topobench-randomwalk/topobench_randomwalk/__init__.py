"""topobench-randomwalk: the uniform random walk over non-reference edges."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from topobench.hookspecs import hookimpl
from topobench.protocols import Observation


class RandomWalkOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    back: float = Field(0.0, ge=0.0, lt=1.0, description="probability of going back the way the robot came")


class RandomWalk:
    """Uniform over the edges other than the arrival edge; backs out of dead ends.

    Memoryless, so it needs no belief; every draw comes from the ``reset`` seed.
    """

    def __init__(self, options: RandomWalkOptions) -> None:
        self.options = options
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observation: Observation, belief: Any) -> int:
        d = observation.degree
        if d == 1 or (self.options.back > 0 and self.rng.random() < self.options.back):
            return 0
        return int(self.rng.integers(1, d))


@hookimpl
def register_strategies(register: Any) -> None:
    register("random-walk", RandomWalk, options=RandomWalkOptions,
             description="uniform random walk over the non-reference edges (baseline)")
