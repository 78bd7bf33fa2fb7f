"""Hypothesis managers: ``full``, ``dst`` and ``hma`` over one shared expansion.

A manager sees only observations and the robot's actions (docs/managers.md).  It
holds the current level of the exploration tree in one of two engines —
``fast`` (default, :mod:`.fast`) or ``reference`` (:mod:`.reference`) — which
return identical ranked sets.

**Exhaustion.**  With a small ``n`` every retained hypothesis can be shown
inconsistent at once and the set dies out.  The manager then reports status
``exhausted`` with the step, never an empty answer silently.  With
``recover=true`` it re-runs the log so far with ``2n`` (doubling again while
the re-run also dies out, up to ``MAX_RECOVER_N``) and carries on; each
recovery is recorded as ``(step, new n)``.

**Planarity.**  ``planar=true`` (every manager) never keeps a candidate whose
known part has positive genus (:mod:`.genus`): a prior for worlds known to be
planar, which loses the truth of a world that is not.  ``planar_pruned[t]``
counts the candidates it dropped at level ``t``.  Both engines carry it out;
an engine without the test would be listed in ``NO_PLANAR`` and refuse the
option with a one-line error rather than ignore it.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
from pydantic import BaseModel

from ..protocols import Observation
from .fast import FastEngine
from .policy import KEEP_ALL, KEEP_DST, KEEP_TOP_N, Policy
from .options import MANAGER_OPTIONS, MAX_RECOVER_N, NO_PLANAR, DSTOptions, FullOptions, HMAOptions, check_engine
from .reference import ReferenceEngine

#: the options models are defined in :mod:`.options` (no engine imported) and re-exported here
__all__ = ["ENGINES", "MANAGER_OPTIONS", "MAX_RECOVER_N", "NO_PLANAR", "DSTOptions", "FullOptions", "HMAOptions",
           "TreeManager", "check_engine", "engine_class", "make_manager", "policy_for", "replay"]

ENGINES = {"fast": FastEngine, "reference": ReferenceEngine}


def engine_class(name: str, policy: Policy) -> Any:
    """The engine ``name``, checked against ``policy`` (:func:`check_engine`)."""
    check_engine(name, policy.planar)
    return ENGINES[name]


def policy_for(kind: str, opts: BaseModel) -> Policy:
    common = dict(w1=opts.w1, w2=opts.w2, multigraph=opts.multigraph, planar=opts.planar)  # type: ignore[attr-defined]
    if kind == "full":
        return Policy(keep=KEEP_ALL, cap=opts.cap, **common)  # type: ignore[attr-defined]
    if kind == "dst":
        return Policy(keep=KEEP_DST, gamma=opts.gamma, c=opts.c, cap=opts.cap,  # type: ignore[attr-defined]
                      dst_smallest=opts.smallest, **common)  # type: ignore[attr-defined]
    o: HMAOptions = opts  # type: ignore[assignment]
    return Policy(keep=KEEP_TOP_N, n=o.n, use_features=o.use_features, omega=o.omega, dispersion=o.dispersion,
                  **common)


class TreeManager:
    """Online inference over the exploration tree with one selection policy."""

    def __init__(self, policy: Policy, engine: str = "fast", recover: bool = False) -> None:
        check_engine(engine, policy.planar)  # refuse what the engine cannot do before the first observation
        self.policy = policy
        self.engine_name = engine
        self.recover = recover
        self.observations: list[Observation] = []
        self.actions: list[int] = []
        self.level_sizes: list[int] = []
        self.candidate_sizes: list[int] = []
        #: planar_pruned[t]: candidates of level t dropped for raising the genus (all 0 without ``planar``)
        self.planar_pruned: list[int] = []
        self.status = "ok"
        self.exhausted_step: int | None = None
        self.recoveries: list[tuple[int, int]] = []
        self.max_held = 0
        self.peak_bytes = 0
        self.wall_s = 0.0
        self._engine: Any = None

    # -- the online interface -------------------------------------------
    def start(self, obs: Observation) -> None:
        t0 = time.perf_counter()
        self.observations = [obs]
        self.actions = []
        self._engine = engine_class(self.engine_name, self.policy)(self.policy, obs.degree, self._features(obs))
        self.level_sizes = [1]
        self.candidate_sizes = [1]
        self.planar_pruned = [0]
        self._account()
        self.wall_s += time.perf_counter() - t0

    def update(self, action: int, obs: Observation) -> None:
        t0 = time.perf_counter()
        self.observations.append(obs)
        self.actions.append(int(action))
        if self.status != "exhausted":
            n_cand = self._engine.step(int(action), obs.degree, self._features(obs))
            self.candidate_sizes.append(n_cand)
            self.planar_pruned.append(self._engine.planar_pruned if self.policy.planar else 0)
            self.level_sizes.append(len(self._engine))
            if len(self._engine) == 0:
                self._die_out()
            self._account()
        else:
            self.candidate_sizes.append(0)
            self.planar_pruned.append(0)
            self.level_sizes.append(0)
        self.wall_s += time.perf_counter() - t0

    # -- offline: a whole log at once -----------------------------------
    def run_log(self, observations: list[Observation], actions: list[int]) -> None:
        """What :meth:`start` and :meth:`update` for each observation give (level
        sizes, candidate counts, status, recoveries, the ranked set), with the
        fast engine's whole-log replay: one compiled call per attempt instead of
        one per observation (``topobench infer``).  A recovery is the same as
        online — online, a die-out at step ``t`` re-runs the log so far with the
        first doubled N whose set survives step ``t`` and carries on with it,
        which is that N's run of the whole log.  ``peak_bytes`` is the largest
        the engine's store was, at any moment (online it is sampled after each
        step).  The reference engine runs step by step as online."""
        if self.engine_name != "fast":
            self.start(observations[0])
            for a, o in zip(actions, observations[1:]):
                self.update(a, o)
            return
        t0 = time.perf_counter()
        self.observations, self.actions = list(observations), [int(a) for a in actions]

        def attempt(pol: Policy) -> tuple[list[int], list[int], list[int], Any]:
            pruned: list[int] = []
            sizes, cands, eng = replay(pol, self.engine_name, self.observations, self.actions, pruned)
            self.peak_bytes = max(self.peak_bytes, eng.peak_nbytes)
            return sizes, cands, pruned, eng

        def death(sizes: list[int]) -> int | None:
            return next((t for t, k in enumerate(sizes) if k == 0), None)

        run = attempt(self.policy)
        held = max(run[0])  # online: the most held at any step, by whichever run was current
        while (t := death(run[0])) is not None and self.recover and self.policy.keep == KEEP_TOP_N:
            n, better = self.policy.n, None
            while n < MAX_RECOVER_N and better is None:
                n *= 2
                again = attempt(replace(self.policy, n=n))
                if again[0][t] > 0:
                    better = again
            if better is None:
                break
            self.policy, run = replace(self.policy, n=n), better
            self.recoveries.append((t, n))
            held = max(held, max(run[0]))
        self.level_sizes, self.candidate_sizes, self.planar_pruned, self._engine = run
        self.max_held = held
        t = death(self.level_sizes)
        if t is not None:
            self.status, self.exhausted_step = "exhausted", t
        self.wall_s += time.perf_counter() - t0

    @property
    def held(self) -> int:
        return 0 if self._engine is None else len(self._engine)

    def ranked(self, limit: int | None = None) -> list[dict[str, Any]]:
        """The held hypotheses in rank order, in the export format of docs/managers.md (``infer --json``)."""
        if self._engine is None:
            return []
        return self._engine.export(limit)

    def rank_of(self, hyp: dict[str, Any]) -> int | None:
        """1-based rank of a given map (export format) among the held ones, or None
        (the harness asks this about the true map; the manager never knows which it is)."""
        return None if self._engine is None else self._engine.rank_of(hyp)

    def has_closed(self) -> bool:
        """Whether any held hypothesis is closed (no pending gateway)."""
        return self._engine is not None and self._engine.has_closed()

    # -- internals -------------------------------------------------------
    def _features(self, obs: Observation) -> np.ndarray | None:
        if not self.policy.use_features or obs.features is None:
            return None
        return np.asarray(obs.features, dtype=float)

    def _account(self) -> None:
        self.max_held = max(self.max_held, len(self._engine))
        self.peak_bytes = max(self.peak_bytes, self._engine.nbytes())

    def _die_out(self) -> None:
        step = len(self.actions)
        if not (self.recover and self.policy.keep == KEEP_TOP_N):
            self.status = "exhausted"
            self.exhausted_step = step
            return
        n = self.policy.n
        while n < MAX_RECOVER_N:
            n *= 2
            pol = replace(self.policy, n=n)
            pruned: list[int] = []
            sizes, cands, eng = replay(pol, self.engine_name, self.observations, self.actions, pruned)
            self.peak_bytes = max(self.peak_bytes, eng.nbytes())
            if len(eng):
                self.policy = pol
                self._engine = eng
                self.level_sizes, self.candidate_sizes, self.planar_pruned = sizes, cands, pruned
                self.max_held = max(self.max_held, max(sizes))
                self.recoveries.append((step, n))
                return
        self.status = "exhausted"
        self.exhausted_step = step


def replay(policy: Policy, engine: str, observations: list[Observation], actions: list[int],
           planar_pruned: list[int] | None = None) -> tuple[list[int], list[int], Any]:
    """Run an engine over a whole log; returns (level sizes, candidate counts, engine).
    Stops early (padding with zeros) if the set dies out.  ``planar_pruned``, when
    given, receives the candidates each level dropped for raising the genus."""
    use = policy.use_features

    def feats(o: Observation) -> np.ndarray | None:
        return None if not use or o.features is None else np.asarray(o.features, dtype=float)

    eng = engine_class(engine, policy)(policy, observations[0].degree, feats(observations[0]))
    if isinstance(eng, FastEngine):  # the whole log in one compiled call
        features = None
        if use and all(o.features is not None for o in observations):
            features = np.asarray([o.features for o in observations], dtype=float)
        if not use or features is not None:
            sizes, cands, pruned = eng.replay(actions, [o.degree for o in observations], features)
            if planar_pruned is not None:
                planar_pruned[:] = pruned
            return sizes, cands, eng
    sizes, cands, pruned = [1], [1], [0]
    for a, o in zip(actions, observations[1:]):
        if len(eng) == 0:
            sizes.append(0)
            cands.append(0)
            pruned.append(0)
            continue
        cands.append(eng.step(a, o.degree, feats(o)))
        sizes.append(len(eng))
        pruned.append(eng.planar_pruned if policy.planar else 0)
    if planar_pruned is not None:
        planar_pruned[:] = pruned
    return sizes, cands, eng


def make_manager(kind: str, options: BaseModel) -> TreeManager:
    return TreeManager(policy_for(kind, options), options.engine,  # type: ignore[attr-defined]
                       recover=bool(getattr(options, "recover", False)))


