"""Trial kinds for the experiments whose unit is not one manager on one walk.

Each function takes a :class:`~topobench.protocols.TrialSpec` (world, strategy
and its options, manager options, stop rule, seed) and returns a
:class:`~topobench.protocols.TrialResult` whose ``measures`` hold what the
experiment reports.  They run like plain trials — in an isolated process,
under the executor's limits, into the resumable store — because a task names
them as its ``kind`` (``"topobench.reproduce.kinds:table1"``).

Like the harness, these read the ground truth: the walk is recorded once with
no manager (:func:`~topobench.harness.trial.walk_alone`), the true map is
followed along it (:class:`~topobench.harness.lineage.TrueLineage`), and the
managers replay the same log, so every manager or N compared within one trial
saw exactly the same observations.

* :func:`table1` — Table I: DST(gamma, C) on the walk, its memory (the most
  hypotheses held at any level, the paper's definition), then HMA with N set to
  that memory on the same walk; is the truth retained by each.
* :func:`fig13` — Fig. 13: HMA with N = the spec's ``n`` (1), doubled until the
  true map is held at the end of the walk (at most :data:`FIG13_N_MAX`); the N
  needed and the wall time of all runs together.
* :func:`table3` — Table III: the unpruned tree followed until a level holds
  :data:`FIRST` hypotheses; the robot's vertex coverage then and the mean size
  of the first :data:`FIRST` hypotheses generated on that level (parents in
  rank order, each parent's children in candidate order), divided by that
  coverage.  "Grew to 1000 models" is read as a level of 1000, the paper's
  own sense of memory in Table I; counting tree nodes over all levels instead
  gives clearly lower normalised sizes than the paper's (BFT 1.07, BFET 1.30
  on 20 trials, against 1.22 and 1.67).
* :func:`planar` — the planarity prior (issue 16): HMA with the spec's options
  on the walk with ``planar`` false and true; per run the truth held, ranked
  first, the top map predicting every observation, exhaustion and wall time,
  and the candidates the prior pruned per step.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

from typing import Any

from ..harness.lineage import TrueLineage
from ..harness.trial import walk_alone
from ..identify import top_equivalent
from ..mapping.managers import ENGINES, DSTOptions, FullOptions, HMAOptions, policy_for, replay
from ..protocols import ObservationLog, TrialResult, TrialSpec
from ..scoring import true_rank

#: Fig. 13's largest N: a trial whose truth is not held at this N counts as unsolved
FIG13_N_MAX = 1 << 15
#: Table III's count of hypotheses
FIRST = 1000


@dataclass
class TruthWalk:
    """A recorded walk, the true map at its end, its edge-cover step and the
    vertices seen after each step (``coverage[0] = 1``, the start)."""

    log: ObservationLog
    truth: dict
    cover_step: int | None
    coverage: list[int]

    @property
    def steps(self) -> int:
        return len(self.log.actions)


def truth_walk(spec: TrialSpec) -> TruthWalk:
    log, robot = walk_alone(spec)
    lineage = TrueLineage(robot.world)
    coverage = [1]
    for a in log.actions:
        lineage.move(a)
        coverage.append(len(lineage.ids))
    return TruthWalk(log, lineage.export(), robot.edge_cover_step, coverage)


def _held(policy_kind: str, options: object, walk: TruthWalk) -> tuple[int | None, int]:
    """(rank of the truth at the end or None, most hypotheses held at any level)."""
    sizes, _, eng = replay(policy_for(policy_kind, options), "fast", walk.log.observations, walk.log.actions)
    return (eng.rank_of(walk.truth) if len(eng) else None), max(sizes)


def table1(spec: TrialSpec) -> TrialResult:
    t0 = time.perf_counter()
    walk = truth_walk(spec)
    dst = DSTOptions.model_validate(spec.manager_options)
    dst_rank, memory = _held("dst", dst, walk)
    hma_rank, _ = _held("hma", HMAOptions(n=memory, w1=dst.w1, w2=dst.w2, multigraph=dst.multigraph), walk)
    return TrialResult(
        status="ok", solved=hma_rank is not None, rank=hma_rank, cover_step=walk.cover_step, steps=walk.steps,
        max_hypotheses=memory, wall_s=time.perf_counter() - t0,
        measures={"dst_memory": memory, "dst_solved": dst_rank is not None, "dst_rank": dst_rank,
                  "hma_solved": hma_rank is not None, "hma_rank": hma_rank})


def fig13(spec: TrialSpec) -> TrialResult:
    walk = truth_walk(spec)
    opts = HMAOptions.model_validate(spec.manager_options)
    n, rank, wall, last = opts.n, None, 0.0, 0.0
    while True:
        t0 = time.perf_counter()
        rank, _ = _held("hma", opts.model_copy(update={"n": n}), walk)
        last = time.perf_counter() - t0
        wall += last
        if rank is not None or n * 2 > FIG13_N_MAX:
            break
        n *= 2
    found = rank is not None
    return TrialResult(
        status="ok", solved=found, rank=rank, cover_step=walk.cover_step, steps=walk.steps, max_hypotheses=n,
        wall_s=wall, measures={"n_needed": n if found else None, "wall_total_s": wall if found else None,
                               "wall_final_s": last, "n_tried": n})


def table3(spec: TrialSpec) -> TrialResult:
    t0 = time.perf_counter()
    walk = truth_walk(spec)
    log = walk.log
    opts = FullOptions.model_validate(spec.manager_options)
    eng = ENGINES["reference"](policy_for("full", opts), log.observations[0].degree, None)
    for step, (a, obs) in enumerate(zip(log.actions, log.observations[1:]), 1):
        parents = eng.hyps
        eng.step(a, obs.degree, None)
        if len(eng) >= FIRST:
            coverage = walk.coverage[step]
            first = eng.candidates(parents, a, obs.degree, None)[:FIRST]
            size = statistics.fmean(len(h.degrees) for h in first)
            return TrialResult(
                status="ok", steps=step, max_hypotheses=len(eng), wall_s=time.perf_counter() - t0,
                measures={"coverage": coverage, "normalized_size": size / coverage, "mean_size": size,
                          "level": step})
    return TrialResult(status="ok", capped=True, steps=walk.steps, wall_s=time.perf_counter() - t0,
                       reason=f"the unpruned tree never held {FIRST} hypotheses in {walk.steps} steps")


def planar(spec: TrialSpec) -> TrialResult:
    """HMA (the spec's options) on one recorded walk without and with ``planar``:
    measures prefixed ``plain_`` and ``planar_``; the result's own scores are the
    planar run's."""
    log, robot = walk_alone(spec)
    world, at = robot.world, (robot.vertex, robot.ref)
    measures: dict[str, Any] = {}
    scores: dict[str, tuple[int | None, bool, int, float]] = {}
    for tag in ("plain", "planar"):
        opts = HMAOptions.model_validate({**spec.manager_options, "planar": tag == "planar"})
        pruned: list[int] = []
        t0 = time.perf_counter()
        sizes, _, eng = replay(policy_for("hma", opts), opts.engine, log.observations, log.actions, pruned)
        wall = time.perf_counter() - t0
        ranked = eng.export() if len(eng) else []
        rank = true_rank(world, ranked, at)
        top_eq = top_equivalent(world, ranked, at)
        scores[tag] = (rank, top_eq, max(sizes), wall)
        measures.update({f"{tag}_solved": rank is not None, f"{tag}_top_eq": top_eq,
                         f"{tag}_rank1_of_solved": None if rank is None else rank == 1,
                         f"{tag}_exhausted": not ranked, f"{tag}_wall_s": wall})
        if tag == "planar":
            steps = max(len(log.actions), 1)
            measures.update(pruned_per_step=sum(pruned) / steps, pruned_total=sum(pruned))
    rank, top_eq, held, _ = scores["planar"]
    return TrialResult(status="ok", solved=rank is not None, rank=rank, top_equivalent=top_eq,
                       cover_step=robot.edge_cover_step, vertex_cover_step=robot.vertex_cover_step,
                       steps=len(log.actions), max_hypotheses=held, wall_s=sum(s[3] for s in scores.values()),
                       measures=measures)
