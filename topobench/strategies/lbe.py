"""Loop-based exploration (paper §III-C).

At a vertex of degree >= 3 take ``r = 1`` with probability ``p``, else
``r = 2``; at degree 2 take the edge that is not the reference (``r = 1``); at
degree 1 back out (``r = 0``).  At the start the reference is port 0 and the
same rule applies.  High ``p`` walks ears one at a time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..protocols import Observation


class LBEOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    p: float = Field(0.99, ge=0.0, le=1.0, description="probability of r=1 at degree >= 3")


class LBE:
    Options = LBEOptions

    def __init__(self, options: LBEOptions | None = None, **kwargs: Any) -> None:
        self.options = options if options is not None else LBEOptions(**kwargs)
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, observation: Observation, belief: Any = None) -> int:
        d = observation.degree
        if d >= 3:
            return 1 if self.rng.random() < self.options.p else 2
        return 1 if d == 2 else 0
