"""The data that crosses boundaries, and the interfaces plugins implement.

Data flows one way (docs/conventions.md): world -> :class:`Observation` -> strategy ->
action -> world; observations and actions also go to the hypothesis manager;
only the harness holds the world and scores the result.  Nothing reachable
from a strategy's arguments leads back to the world.
"""

from __future__ import annotations

from typing import Annotated, Any, Final, Literal, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, Field, StrictInt

#: longest feature vector (FeatureSettings ``m``, world files, logs)
MAX_FEATURES = 64
#: largest feature value accepted from a file: squares and outer products of
#: values this size stay far from float overflow (1e300 made theta divide by zero)
MAX_FEATURE_ABS = 1e6
#: largest variance ``sigma`` of the feature means
MAX_SIGMA = 1e6
#: largest degree an observation (a log's) may report; worlds are bounded by ports
MAX_OBSERVED_DEGREE = 1 << 20
#: seeds are 64-bit
MAX_SEED = 2**64 - 1

#: a count or step number in a result: what a 64-bit signed integer holds
Count = Annotated[int, Field(ge=0, le=2**63 - 1)]
#: a feature value: finite, bounded, a JSON number (not a string)
FeatureValue = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_FEATURE_ABS, le=MAX_FEATURE_ABS)]


class Observation(BaseModel):
    """What the robot senses on arriving at a vertex: its degree and, when the
    world has features, one noisy feature vector."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    degree: StrictInt = Field(ge=1, le=MAX_OBSERVED_DEGREE)
    features: tuple[FeatureValue, ...] | None = Field(None, min_length=1, max_length=MAX_FEATURES)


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
    the arrival port, or :data:`HALT`.  docs/strategies.md is the full
    contract (what the belief holds, what a strategy may keep between steps).
    """

    def reset(self, seed: int) -> None: ...

    def act(self, observation: Observation, belief: Any) -> "Action | _Halt": ...


class ObservationLog(BaseModel):
    """An observation log (docs/formats.md, ``topobench schema log``): one more observation than actions.

    A robot that recorded its walk hands this to ``topobench infer``; ``run
    --save-log`` writes one.
    """

    model_config = ConfigDict(extra="forbid")

    observations: list[Observation] = Field(min_length=1)
    actions: list[StrictInt]  # strict: an action ``true`` is not 1


class HypothesisView(BaseModel):
    """One ranked hypothesis as a strategy may read it (immutable).

    Ports are in each vertex's own frame (port 0 = first arrival); ``edges`` are
    ``(v, p, w, s)`` joins; ``pending_ports`` the gateways not yet joined;
    ``position`` the robot's ``(vertex, reference port)`` in this model.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    vertices: int
    pending: int
    closed: bool
    degrees: tuple[int, ...]
    edges: tuple[tuple[int, int, int, int], ...]
    pending_ports: tuple[tuple[int, int], ...]
    position: tuple[int, int]
    theta: float | None = None


@runtime_checkable
class HypothesisManager(Protocol):
    """Online map inference from observations and actions only.

    ``start`` takes the first observation; ``update`` each action and the
    observation it led to.  ``ranked(limit)`` returns the held hypotheses best
    first as dicts of the ``infer --json`` format; ``held`` is how many there
    are.  ``status`` is ``"ok"`` or ``"exhausted"``; ``max_held``,
    ``peak_bytes``, ``wall_s`` and ``level_sizes`` are what the harness
    reports.
    """

    status: str
    max_held: int
    peak_bytes: int
    wall_s: float
    level_sizes: list[int]

    def start(self, obs: Observation) -> None: ...

    def update(self, action: int, obs: Observation) -> None: ...

    def ranked(self, limit: int | None = None) -> list[dict[str, Any]]: ...

    @property
    def held(self) -> int: ...


@runtime_checkable
class WorldSource(Protocol):
    """Something that yields named, hashed worlds: a suite (shipped or a plugin's)."""

    name: str
    version: str
    sha256: str

    def __len__(self) -> int: ...

    def __getitem__(self, i: int) -> Any: ...


#: how a feature setting's sigma is read: a standard deviation or a variance of the vertices' means
SigmaIs = Literal["std", "variance"]


class FeatureSettings(BaseModel):
    """Feature vectors for a trial (paper §V-B): means ~ N(0, s^2 I_m), where s is
    sigma when ``sigma_is == "std"`` (the default: the paper's numbers fit it)
    and sqrt(sigma) when ``"variance"`` (the paper's wording)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    sigma: float = Field(ge=0, le=MAX_SIGMA, allow_inf_nan=False)
    m: int = Field(4, ge=1, le=MAX_FEATURES)
    sigma_is: SigmaIs = "std"


class TrialSpec(BaseModel):
    """Everything that determines one trial; the same spec gives the same result.

    ``world`` is ``SUITE:INDEX`` or a world file path.  ``seed`` is split with
    ``numpy.random.SeedSequence(seed).spawn(3)`` into the strategy's seed, the
    feature means and the observation noise, so changing one stream never
    shifts another.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str
    strategy: str = "lbe"
    strategy_options: dict[str, Any] = Field(default_factory=dict)
    manager: str = "hma"
    manager_options: dict[str, Any] = Field(default_factory=dict)
    stop: str = "cover"
    features: FeatureSettings | None = None
    seed: int = Field(0, ge=0, le=MAX_SEED)


class TrialResult(BaseModel):
    """What the harness reports for one trial (``run --json`` prints these fields).

    ``status``: ``ok``; ``exhausted`` (the manager's set died out);
    ``error`` (the strategy or manager raised); ``invalid`` (an invalid
    action); ``timeout`` and ``oom`` (set by the competition's worker limits).
    ``capped`` is true when the stop rule's step cap ended the trial before
    its goal (edge coverage, or HALT).
    """

    model_config = ConfigDict(extra="forbid")

    status: str
    solved: bool = False
    isomorphic: bool = False
    # Bounded, finite numbers: a result is written to a results file that the
    # bounded reader must read back (a manager reporting wall_s = NaN or
    # max_held = 10**5000 makes the trial an error, not an unreadable line).
    rank: Count | None = None
    #: the top-ranked map is closed and predicts every observation (degrees) the world can
    #: produce from the robot's true state (:mod:`topobench.identify`); None when the trial failed
    top_equivalent: bool | None = None
    #: no smaller map of the manager's hypothesis class (simple, or multigraph with the
    #: manager's ``multigraph`` option) predicts the same observations as the world
    identifiable: bool | None = None
    cover_step: Count | None = None
    vertex_cover_step: Count | None = None
    steps: Count = 0
    halted: bool = False
    capped: bool = False
    max_hypotheses: Count = 0
    peak_bytes: Count = 0
    wall_s: float = Field(0.0, ge=0, allow_inf_nan=False)
    reason: str | None = None
    stderr_tail: str | None = None
    #: what a trial *kind* other than a plain trial measured (``topobench reproduce``'s
    #: Table I, Fig. 13, Table III), keyed by measure name; None for plain trials
    measures: dict[str, Any] | None = None
