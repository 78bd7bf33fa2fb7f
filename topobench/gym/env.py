"""``TopoMapEnv``: a topobench trial as a Gymnasium environment.

The agent is the strategy.  Everything else is staged by the harness exactly
as :func:`topobench.harness.trial.run_trial` stages a trial — the world and its
feature means, the robot, the manager, the seeds (:func:`~topobench.harness.trial.prepare`
with a :class:`~topobench.protocols.TrialSpec`), when the walk goes on
(:func:`~topobench.harness.trial.continues`) and the final score
(:func:`~topobench.harness.trial.score_trial`) — so an episode *is* a trial
whose strategy is the agent: with the same seed and the same actions it
reports the same :class:`~topobench.protocols.TrialResult` (``info["result"]``
at the end, ``wall_s`` zeroed).

Only this (harness-side) object touches the truth: the robot and the world
live here, the observation is built by :func:`topobench.gym.summary.observe`
from the observation and belief a strategy would get, and the truth enters
only the reward and ``info["result"]`` at the episode's end.

Decisions (docs/gym.md has them for users):

* **Actions** ``0..max_degree-1`` are port offsets (``r``: leave by the port
  ``r`` places round from the arrival port; 0 goes back), ``max_degree`` is
  HALT.  ``info["action_mask"]`` marks the valid ones.
* **A masked-out port** (``r >= degree``) ends the episode as the trial would:
  status ``invalid``, ``terminated``, the reward scheme's penalty — so random
  sampling (``check_env``) stays legal.  ``invalid="raise"`` raises
  :class:`~topobench.errors.InvalidActionError` instead.  An action outside
  the action space always raises ``ValueError``.
* **Ends.** ``terminated`` at HALT, at edge coverage under ``stop="cover"``,
  when the manager's hypothesis set dies out (``exhausted``) or at an invalid
  action; ``truncated`` at the stop rule's step cap (``cover:CAP``,
  ``halt:CAP``) and at ``steps:T`` (a horizon, not a goal).
* **Seeds.** ``reset(seed=s)`` runs the trial with seed ``s`` — the same walk
  as ``topobench run --seed s`` for the same actions; ``reset()`` without a
  seed draws the trial seed from the environment's ``np_random``
  (a ``SeedSequence``-seeded generator), as does the choice among several
  worlds.  ``info["strategy_seed"]`` at reset is the seed a strategy's
  ``reset`` would get in that trial (give it to a stochastic policy).
* A manager that raises is a bug here, not a score: its exception propagates.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..belief import Belief
from ..errors import InvalidActionError, OptionError
from ..plugins import Registry, registry
from ..protocols import FeatureSettings, Observation, TrialResult, TrialSpec
from ..harness.trial import continues, prepare, score_trial
from ..harness.worlds import resolve_world
from ..robot import Robot, check_action
from ..stop import StopRule
from ..worlds.world import World
from .summary import DEFAULT_MAX_DEGREE, DEFAULT_TOP_K, belief_size, observe

#: what counts as a correct map at the end: the trial's scores
Correct = Literal["top_equivalent", "top_is_truth", "solved"]
#: why an episode ended (``RewardEvent.end``)
End = Literal["halt", "cover", "exhausted", "invalid", "truncated"]


@dataclass(frozen=True)
class RewardEvent:
    """One transition as a reward function sees it (harness side: it may use the truth).

    ``moved``: the robot took a port (not HALT, not an invalid action);
    ``new_edges``: world edges traversed for the first time by this step (0 or 1);
    ``end``: why the episode ended at this step, or None; ``correct``: at the
    end, whether the map counts as correct (the environment's ``correct``
    setting), else None; ``result``: the scored trial at the end, else None.
    """

    moved: bool
    new_edges: int
    end: End | None
    correct: bool | None
    result: TrialResult | None


RewardFn = Callable[[RewardEvent], float]


@dataclass(frozen=True)
class DefaultReward:
    """The default reward: ``-step_cost`` per move; at HALT ``+correct_reward`` when the
    map is correct, else ``-wrong_penalty``; at edge coverage ``+correct_reward``
    when correct, else nothing; ``-wrong_penalty`` when the hypothesis set dies out
    or the action was invalid; nothing extra at truncation (the walk was cut, not
    finished).  The bonus outweighs a long walk on the shipped 10-node worlds, so
    halting on a right map pays and guessing does not."""

    step_cost: float = 1.0
    correct_reward: float = 100.0
    wrong_penalty: float = 100.0

    def __call__(self, e: RewardEvent) -> float:
        r = -self.step_cost if e.moved else 0.0
        if e.end in ("halt", "cover"):
            r += self.correct_reward if e.correct else (-self.wrong_penalty if e.end == "halt" else 0.0)
        elif e.end in ("exhausted", "invalid"):
            r -= self.wrong_penalty
        return r


def sparse_reward(e: RewardEvent) -> float:
    """1 when the episode ends (HALT or coverage) on a correct map, else 0: no step cost."""
    return 1.0 if e.end in ("halt", "cover") and e.correct else 0.0


def coverage_reward(e: RewardEvent) -> float:
    """1 per world edge traversed for the first time (a shaping signal from the truth; nothing else)."""
    return float(e.new_edges)


REWARDS: dict[str, RewardFn] = {"default": DefaultReward(), "sparse": sparse_reward, "coverage": coverage_reward}


def _correct(result: TrialResult, how: Correct) -> bool:
    if how == "top_equivalent":
        return bool(result.top_equivalent)
    if how == "top_is_truth":
        return result.rank == 1
    return result.solved


class TopoMapEnv(gym.Env[dict[str, Any], np.int64]):
    """A robot on an unknown world; the agent picks ports (or HALT), the manager infers the map.

    ``world``: ``SUITE:INDEX`` or a world file, or a sequence of them (each
    ``reset`` picks one with ``np_random``, or ``options={"world": REF}``).
    ``manager``/``manager_options``/``stop``/``features``: as in a trial
    (``TrialSpec``); ``stop`` is ``cover[:CAP]`` (default), ``halt[:CAP]`` or
    ``steps:T``.  ``max_degree`` fixes the action space ``Discrete(max_degree + 1)``
    (a world with a larger degree is refused); ``top_k`` the hypotheses the
    belief summary reads.  ``reward``: ``"default"``, ``"sparse"``,
    ``"coverage"`` or any ``RewardFn``; ``correct``: which score makes a map
    correct (``top_equivalent`` — the top map predicts every observation, the
    standard competition's ranking — ``top_is_truth``: rank 1, or ``solved``:
    the truth held at any rank).
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, world: str | Sequence[str] = "ci-tiny:0", manager: str = "hma",
                 manager_options: dict[str, Any] | None = None, stop: str = "cover",
                 features: FeatureSettings | dict[str, Any] | None = None, max_degree: int = DEFAULT_MAX_DEGREE,
                 top_k: int = DEFAULT_TOP_K, reward: str | RewardFn = "default", correct: Correct = "top_equivalent",
                 invalid: Literal["terminate", "raise"] = "terminate", render_mode: str | None = None,
                 reg: Registry | None = None) -> None:
        self.worlds = [world] if isinstance(world, str) else list(world)
        if not self.worlds:
            raise OptionError("TopoMapEnv needs at least one world")
        if max_degree < 1 or top_k < 1:
            raise OptionError(f"max_degree and top_k must be >= 1 (got {max_degree}, {top_k})")
        if isinstance(reward, str) and reward not in REWARDS:
            raise OptionError(f"unknown reward {reward!r}; choose from {', '.join(REWARDS)} or pass a function")
        if correct not in ("top_equivalent", "top_is_truth", "solved") or invalid not in ("terminate", "raise"):
            raise OptionError(f"correct={correct!r} or invalid={invalid!r} is not a choice")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise OptionError(f"render_mode {render_mode!r}; choose from {self.metadata['render_modes']}")
        self.reg = reg or registry()
        self._m_entry = self.reg.get("manager", manager)
        self._m_opts = self._m_entry.make_options(manager_options)  # bad names and options fail here, once
        fs = FeatureSettings.model_validate(features) if isinstance(features, dict) else features
        # the template of each episode's trial; reset fills in the world and the seed
        self.spec_template = TrialSpec(world=self.worlds[0], strategy="gym-agent", manager=manager,
                                       manager_options=dict(manager_options or {}), stop=stop, features=fs)
        stop_rule = prepare(self.spec_template, self.reg, agents=lambda s, r: (None, None))[0]  # stop, features
        if stop_rule.limit < 1:  # a trial of no step is no episode: reset cannot end one
            raise OptionError(f"stop rule {stop}: an episode needs a step limit of at least 1")
        self.max_degree, self.top_k = max_degree, top_k
        for ref in self.worlds:
            self._load(ref)
        self.reward_fn: RewardFn = REWARDS[reward] if isinstance(reward, str) else reward
        self.correct, self.invalid, self.render_mode = correct, invalid, render_mode
        self.action_space = spaces.Discrete(max_degree + 1)
        self.observation_space = spaces.Dict({
            "degree": spaces.Discrete(max_degree, start=1),
            "belief": spaces.Box(0.0, 1.0, shape=(belief_size(max_degree),), dtype=np.float32),
        })
        self.HALT = max_degree  #: the HALT action
        self.trial: TrialSpec | None = None  #: the current episode's trial
        self.result: TrialResult | None = None  #: the scored trial once the episode has ended
        self._done = True
        self._belief: Belief | None = None

    # -- the episode ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start a trial (see the module docstring for how ``seed`` is used)."""
        super().reset(seed=seed)
        options = options or {}
        ref = options.get("world")
        if ref is None:  # one world draws nothing, so a single-world episode is the trial of its seed alone
            ref = self.worlds[0] if len(self.worlds) == 1 else \
                self.worlds[int(self.np_random.integers(len(self.worlds)))]
        trial_seed = seed if seed is not None else int(self.np_random.integers(2**63))
        self.trial = self.spec_template.model_copy(update={"world": ref, "seed": trial_seed})
        world = self._load(ref)
        manager = self._m_entry.create(self._m_opts)
        stop, world, robot, strategy_seed, _, manager = prepare(self.trial, self.reg, world,
                                                                agents=lambda s, r: (None, manager))
        self._stop: StopRule = stop
        self._world, self._robot, self._manager = world, robot, manager
        self._t0 = time.perf_counter()
        self._obs: Observation = robot.observe()
        manager.start(self._obs)
        self._belief = Belief(manager.ranked, lambda: manager.held)
        self.result, self._done = None, False
        obs, info = self._observation()
        info["strategy_seed"] = strategy_seed
        return obs, info

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Take a port (or HALT); returns ``obs, reward, terminated, truncated, info``."""
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        try:
            a = int(action)
        except (TypeError, ValueError):
            a = -1
        if a != action or not 0 <= a <= self.max_degree:
            raise ValueError(f"action {action!r} is not in the action space Discrete({self.max_degree + 1})")
        robot = self._robot
        status, reason, end, moved, halted, new_edges = "ok", None, None, False, False, 0
        if a == self.HALT:
            halted, end = True, "halt"
        elif a >= self._obs.degree:
            try:
                check_action(a, self._obs.degree)  # the trial's check and message
            except InvalidActionError as exc:
                if self.invalid == "raise":
                    raise
                status, reason, end = "invalid", f"strategy {self.trial.strategy!r}: {exc} at step {robot.steps}", \
                    "invalid"
        else:
            before = robot.edges_covered
            self._obs = robot.move(a)
            self._manager.update(a, self._obs)
            self._belief.invalidate()
            moved, new_edges = True, robot.edges_covered - before
            if self._manager.status == "exhausted":
                status, reason, end = "exhausted", f"the hypothesis set died out at step {robot.steps}", "exhausted"
            elif not continues(self._stop, robot):
                end = "cover" if self._stop.kind == "cover" and robot.covered else "truncated"
        correct = None
        if end is not None:
            result, _ = score_trial(self.trial, self._stop, self._world, robot, self._manager, status, halted,
                                    reason, self._t0)
            self.result = result.model_copy(update={"wall_s": 0.0})  # time is no part of an episode
            correct = _correct(self.result, self.correct)
            self._done = True
        reward = float(self.reward_fn(RewardEvent(moved, new_edges, end, correct, self.result)))
        obs, info = self._observation()
        if end is not None:
            info["result"], info["end"] = self.result, end
        return obs, reward, end not in (None, "truncated"), end == "truncated", info

    def _load(self, ref: str) -> World:
        """The world ``ref`` names, refused (one line) when a degree is beyond the action space."""
        world = resolve_world(ref, self.reg)
        if max(world.degrees) > self.max_degree:
            raise OptionError(f"world {ref} has a vertex of degree {max(world.degrees)}, over max_degree "
                              f"{self.max_degree}: make the environment with a larger max_degree")
        return world

    def _observation(self) -> tuple[dict[str, Any], dict[str, Any]]:
        return observe(self._obs, self._belief, self._robot.steps, self.max_degree, self.top_k)

    def render(self) -> str | None:
        """``ansi``: one line of what the agent knows (no truth)."""
        if self.render_mode != "ansi" or self._belief is None:
            return None
        top = self._belief.top(1)
        best = f"best map {top[0].vertices} vertices, {top[0].pending} pending" if top else "no map"
        return f"step {self._robot.steps}: degree {self._obs.degree}, {len(self._belief)} held, {best}"

    # -- harness side -----------------------------------------------------------------

    @property
    def robot(self) -> Robot:
        """The harness's robot (ground truth: for tests and reward functions, never for a policy)."""
        return self._robot


def run_episode(env: gym.Env, policy: Callable[[dict[str, Any], dict[str, Any]], int], seed: int | None = None,
                options: dict[str, Any] | None = None) -> tuple[float, list[int], TrialResult | None]:
    """Run ``policy`` for one episode: total reward, actions taken and the scored trial.

    A policy with a ``reset(seed)`` method gets ``info["strategy_seed"]`` first,
    exactly as :class:`~topobench.gym.PolicyStrategy` gives it the trial's
    strategy seed, so the episode is the trial the adapter would run.
    """
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset(info["strategy_seed"])
    total, actions = 0.0, []
    while True:
        a = int(policy(obs, info))
        actions.append(a)
        obs, r, terminated, truncated, info = env.step(a)
        total += r
        if terminated or truncated:
            return total, actions, info.get("result")
