"""``PolicyStrategy``: any ``policy(obs, info) -> action`` as a topobench strategy.

A policy trained in :class:`~topobench.gym.TopoMapEnv` enters ``compete`` like
any plugin: register ``PolicyStrategy`` (with the policy, ``max_degree`` and
``top_k`` it was trained with) from a plugin's ``register_strategies`` hook.
Each ``act(observation, belief)`` builds the environment's ``(obs, info)``
with the same function the environment uses
(:func:`topobench.gym.summary.observe`), so the policy cannot tell a trial from
an episode; its answer ``max_degree`` becomes :data:`~topobench.protocols.HALT`
and any other answer goes to the harness as the port offset it is (an
invalid one makes the trial ``invalid``, as the environment's default does).

Determinism: a policy with a ``reset(seed)`` method is reset with the trial's
strategy seed — the seed the environment reports as ``info["strategy_seed"]``
(:func:`topobench.gym.run_episode` passes it on) — so one seed gives one walk
in both.  A degree above ``max_degree`` (a world the policy was not trained
for) is shown as ``max_degree`` and its ports beyond are masked out.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..protocols import HALT, Observation, _Halt
from .summary import DEFAULT_MAX_DEGREE, DEFAULT_TOP_K, observe

Policy = Callable[[dict[str, Any], dict[str, Any]], Any]


class PolicyStrategy:
    """A :class:`~topobench.protocols.Strategy` that asks ``policy(obs, info)`` at every step."""

    def __init__(self, policy: Policy, max_degree: int = DEFAULT_MAX_DEGREE, top_k: int = DEFAULT_TOP_K) -> None:
        if max_degree < 1 or top_k < 1:
            raise ValueError(f"max_degree and top_k must be >= 1 (got {max_degree}, {top_k})")
        self.policy, self.max_degree, self.top_k = policy, max_degree, top_k
        self._step = 0

    def reset(self, seed: int) -> None:
        """Forget the last walk; reset the policy with ``seed`` when it has a ``reset``."""
        self._step = 0
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset(seed)

    def act(self, observation: Observation, belief: Any) -> int | _Halt:
        obs, info = observe(observation, belief, self._step, self.max_degree, self.top_k)
        action = self.policy(obs, info)
        self._step += 1
        if action == self.max_degree:
            return HALT
        return action  # the harness checks it: a bad one ends the trial as invalid, as the env does
