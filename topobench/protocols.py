"""The data that crosses boundaries, and the interfaces plugins implement.

Data flows one way (DESIGN.md §2): world -> :class:`Observation` -> strategy ->
action -> world; observations and actions also go to the hypothesis manager;
only the harness holds the world and scores the result.  Nothing reachable
from a strategy's arguments leads back to the world.
"""

from __future__ import annotations

from typing import Any, Final, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field


class Observation(BaseModel):
    """What the robot senses on arriving at a vertex: its degree and, when the
    world has features, one noisy feature vector."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    degree: int = Field(ge=1)
    features: tuple[float, ...] | None = None


class _Halt:
    """The action a strategy returns to declare its exploration finished."""

    _instance: "_Halt | None" = None

    def __new__(cls) -> "_Halt":
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "HALT"

    def __reduce__(self) -> str:
        return "HALT"


HALT: Final = _Halt()

Action = int


@runtime_checkable
class Strategy(Protocol):
    """An exploration strategy.

    ``reset(seed)`` starts a fresh walk; every random choice must flow from that
    seed.  ``act`` receives the latest observation and a read-only, lazily built
    view of the manager's ranked hypotheses (``belief``; may be ``None`` when no
    manager runs) and returns a port offset ``r`` in ``0..degree-1`` relative to
    the arrival port, or :data:`HALT`.
    """

    def reset(self, seed: int) -> None: ...

    def act(self, observation: Observation, belief: Any) -> "Action | _Halt": ...
