"""One trial: a strategy walks a world, a manager infers the map, the harness scores.

Data flows one way (docs/conventions.md).  The harness alone holds the world and the
:class:`~topobench.robot.Robot`; the strategy gets each
:class:`~topobench.protocols.Observation` and a lazy
:class:`~topobench.belief.Belief`; the manager gets observations and actions.
Scoring happens once, at the end.

Decisions the issues leave open:

* Seeds: ``SeedSequence(seed).spawn(3)`` gives the strategy's seed, the
  feature means' generator and the observation noise's generator.
* A world file that carries its own feature means keeps them when the trial
  asks for no features; ``features=`` replaces them.
* HALT ends the trial under every stop rule (``halted`` in the result); under
  ``halt`` it is the goal, under ``cover``/``steps`` an early stop.
* A strategy that raises gets status ``error``, an invalid action ``invalid``,
  a manager that raises (e.g. ``full`` past its cap) ``error``; the reason is
  one line and the walk so far is kept in the log.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from ..belief import EMPTY_BELIEF, Belief
from ..errors import InvalidActionError, TopobenchError, TrialFault, one_line
from ..identify import multigraph_option, predictive_scores
from ..plugins import Registry, registry
from ..protocols import HALT, Observation, ObservationLog, TrialResult, TrialSpec
from ..robot import Robot, check_action
from ..scoring import any_isomorphic, true_rank
from ..stop import StopRule, parse_stop
from ..worlds.features import draw_feature_means
from ..worlds.world import World
from .worlds import resolve_world


class TrialObserver(Protocol):
    """Harness-side hooks (recording): they may read the truth; nothing flows back."""

    def on_start(self, world: World, robot: Robot, manager: Any) -> None: ...

    def on_step(self, step: int, action: int, obs: Observation, robot: Robot, manager: Any) -> None: ...

    def on_end(self, result: TrialResult, robot: Robot, manager: Any) -> None: ...


@dataclass
class TrialOutcome:
    result: TrialResult
    log: ObservationLog
    ranked: list[dict[str, Any]] = field(default_factory=list, repr=False)
    traceback: str | None = None  #: the full traceback when a plugin raised


def _fail(exc: BaseException, who: str) -> tuple[str, str, str]:
    """(status, one-line reason, full traceback) for an exception a plugin raised."""
    tb = "".join(traceback.format_exception(exc))
    if isinstance(exc, MemoryError):
        return "oom", f"{who} ran out of memory (MemoryError)", tb
    if isinstance(exc, TrialFault):
        return exc.status, str(exc), tb
    if isinstance(exc, TopobenchError):
        return "error", str(exc), tb
    return "error", f"{who} raised {one_line(exc)}", tb


def trial_seeds(seed: int) -> tuple[int, np.random.Generator, np.random.Generator]:
    s_strategy, s_means, s_noise = np.random.SeedSequence(seed).spawn(3)
    return int(s_strategy.generate_state(1)[0]), np.random.default_rng(s_means), np.random.default_rng(s_noise)


def _stage(spec: TrialSpec, reg: Registry, world: World | None) -> tuple[World, Robot, int]:
    """The world (with the trial's feature means), the robot at its start and
    the strategy's seed — the same for a trial and a bare walk."""
    if world is None:
        world = resolve_world(spec.world, reg)
    strategy_seed, means_rng, noise_rng = trial_seeds(spec.seed)
    if spec.features is not None:
        fs = spec.features
        world = world.with_features(draw_feature_means(world.n, fs.sigma, means_rng, fs.m, fs.sigma_is))
    return world, Robot(world, 0, feature_rng=noise_rng), strategy_seed


#: builds a trial's (strategy, manager) given its stop rule and robot: the referee's
#: stand-ins for a contestant in another process (:mod:`.referee`)
Agents = Callable[[StopRule, Robot], tuple[Any, Any]]


def continues(stop: StopRule, robot: Robot) -> bool:
    """Whether the walk goes on (before HALT, failures and exhaustion are asked)."""
    return robot.steps < stop.limit and not (stop.kind == "cover" and robot.covered)


def prepare(spec: TrialSpec, reg: Registry | None = None, world: World | None = None, agents: Agents | None = None
            ) -> tuple[StopRule, World, Robot, int, Any, Any]:
    """Resolve and validate everything a trial needs before it starts (so bad
    names and options fail fast, as one-line errors)."""
    reg = reg or registry()
    stop = parse_stop(spec.stop)
    if agents is not None:
        world, robot, strategy_seed = _stage(spec, reg, world)
        return stop, world, robot, strategy_seed, *agents(stop, robot)
    s_entry = reg.get("strategy", spec.strategy)
    m_entry = reg.get("manager", spec.manager)
    s_opts = s_entry.make_options(spec.strategy_options)
    m_opts = m_entry.make_options(spec.manager_options)
    world, robot, strategy_seed = _stage(spec, reg, world)
    return stop, world, robot, strategy_seed, s_entry.create(s_opts), m_entry.create(m_opts)


def score_trial(spec: TrialSpec, stop: StopRule, world: World, robot: Robot, manager: Any, status: str,
                halted: bool, reason: str | None, t0: float) -> tuple[TrialResult, list[dict[str, Any]]]:
    """Score a walk that has ended: the trial's result and the manager's final ranked set.

    The one scorer of a walk, shared by :func:`run_trial` and the Gymnasium
    environment (:mod:`topobench.gym`), so an episode is scored exactly as a
    trial: ``solved``/``rank`` against the truth anchored at the robot's true
    state, ``top_equivalent`` on the product automaton.  ``status`` is the
    walk's (anything but ``"ok"`` scores nothing); ``t0`` the walk's start on
    ``time.perf_counter``, for a manager that reports no ``wall_s``.
    """
    goal_met = {"cover": robot.covered, "halt": halted, "steps": True}[stop.kind]
    ranked: list[dict[str, Any]] = []
    rank = None
    iso = False
    if status == "ok":
        ranked = manager.ranked()
        rank = true_rank(world, ranked, (robot.vertex, robot.ref))
        iso = any_isomorphic(world, ranked)
    top_eq, identifiable = predictive_scores(world, ranked if status == "ok" else None, (robot.vertex, robot.ref),
                                             multigraph_option(spec.manager_options))
    result = TrialResult(
        status=status, solved=rank is not None, isomorphic=iso, rank=rank,
        top_equivalent=top_eq, identifiable=identifiable,
        cover_step=robot.edge_cover_step, vertex_cover_step=robot.vertex_cover_step, steps=robot.steps,
        halted=halted, capped=status == "ok" and not goal_met and not halted,
        max_hypotheses=int(getattr(manager, "max_held", 0)), peak_bytes=int(getattr(manager, "peak_bytes", 0)),
        wall_s=float(getattr(manager, "wall_s", time.perf_counter() - t0)), reason=reason,
    )
    return result, ranked


def run_trial(spec: TrialSpec, reg: Registry | None = None, world: World | None = None,
              observer: TrialObserver | None = None, agents: Agents | None = None) -> TrialOutcome:
    stop, world, robot, strategy_seed, strategy, manager = prepare(spec, reg, world, agents)
    obs = robot.observe()
    observations, actions = [obs], []
    status, reason, tb, halted = "ok", None, None, False
    t0 = time.perf_counter()
    try:
        strategy.reset(strategy_seed)
    except Exception as exc:  # noqa: BLE001 - a plugin's failure is the trial's result
        status, reason, tb = _fail(exc, f"strategy {spec.strategy!r}")
    try:
        manager.start(obs)
    except Exception as exc:  # noqa: BLE001
        status, reason, tb = _fail(exc, f"manager {spec.manager!r}")
    belief = Belief(manager.ranked, lambda: manager.held)
    if observer is not None:
        try:  # the observer asks the manager too: a refereed one can fail (time) in its answers
            observer.on_start(world, robot, manager)
        except TrialFault as exc:
            if status == "ok":
                status, reason, tb = _fail(exc, f"manager {spec.manager!r}")
    while status == "ok" and continues(stop, robot):
        try:
            raw = strategy.act(obs, belief)
        except Exception as exc:  # noqa: BLE001
            status, reason, tb = _fail(exc, f"strategy {spec.strategy!r}")
            break
        if raw is HALT:
            halted = True
            break
        try:
            action = check_action(raw, obs.degree)
        except InvalidActionError as exc:
            status, reason = "invalid", f"strategy {spec.strategy!r}: {exc} at step {robot.steps}"
            break
        obs = robot.move(action)
        actions.append(action)
        observations.append(obs)
        try:
            manager.update(action, obs)
        except Exception as exc:  # noqa: BLE001
            status, reason, tb = _fail(exc, f"manager {spec.manager!r}")
            break
        belief.invalidate()
        if observer is not None:
            try:
                observer.on_step(robot.steps, action, obs, robot, manager)
            except TrialFault as exc:  # as above: the manager's failure, met while recording
                status, reason, tb = _fail(exc, f"manager {spec.manager!r}")
                break
        if manager.status == "exhausted":
            status, reason = "exhausted", f"the hypothesis set died out at step {robot.steps}"
    result, ranked = score_trial(spec, stop, world, robot, manager, status, halted, reason, t0)
    if observer is not None:
        observer.on_end(result, robot, manager)
    log = ObservationLog.model_construct(observations=observations, actions=actions)
    return TrialOutcome(result, log, ranked, tb)


def walk_alone(spec: TrialSpec, reg: Registry | None = None) -> tuple[ObservationLog, Robot]:
    """The trial's walk with no manager running (the strategy sees an empty
    belief): its observation log, and the robot at the end, whose coverage
    (``edge_cover_step``, ``vertices_covered``) the harness may read."""
    reg = reg or registry()
    strategy = reg.get("strategy", spec.strategy).create(spec.strategy_options)
    stop = parse_stop(spec.stop)
    _, robot, strategy_seed = _stage(spec, reg, None)
    strategy.reset(strategy_seed)
    obs = robot.observe()
    observations, actions = [obs], []
    while robot.steps < stop.limit and not (stop.kind == "cover" and robot.covered):
        raw = strategy.act(obs, EMPTY_BELIEF)
        if raw is HALT:
            break
        a = check_action(raw, obs.degree)
        obs = robot.move(a)
        actions.append(a)
        observations.append(obs)
    return ObservationLog.model_construct(observations=observations, actions=actions), robot


def record_walk(spec: TrialSpec, reg: Registry | None = None) -> ObservationLog:
    """The observation log of :func:`walk_alone`.  Benchmarks and experiments use it
    to replay one walk through several managers or engines."""
    return walk_alone(spec, reg)[0]
