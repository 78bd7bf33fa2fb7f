"""The fast engine against its own past: CPU-time ratios from one run (issue 15).

The baseline is a frozen copy of the 0.3.0 fast engine
(``benchmarks/baseline/fast_030.py``: 0.2.0's kernels plus the dispersion-norm
option, which costs nothing when features are off) — every row copied for every
kept child, a new store allocated each step.  Both engines replay the same
observation logs (``replay_with``, or stepped in turn, :func:`lockstep`), their
exports must be equal, and every figure is ``time.process_time`` (CPU)
measured in this run.

Prints:

1. the 50-node log (``paper-50-1.2:3``, LBE p = 0.99 to edge coverage, 4 358
   steps) at N = 1000: baseline / new CPU (goal >= 8x);
2. N = 100 000 on that log, the baseline and the new engine stepped in turn
   (:func:`lockstep`): baseline / new CPU, and the store's peak bytes (goal
   <= 150 MB).  The issue's goal, 15 s, is against the 116 s (and 308 MB)
   it recorded for 0.2.0 on its machine and its log: 7.7x, which this
   figure measures in one run, as the issue asks its goals to be measured.
   The absolute seconds are printed too, but they follow the shared
   machine's load (the same tree's replay alone took 18.9 s at 09:00 and
   23.3-25.6 s at 10:40 on 2026-12-18) and the log (the issue's had 3 569
   steps, which today's walks no longer give; this one has 4 358).  Stepped
   in turn, each engine runs on the caches the other left, which makes the
   new engine slower than alone (28.1 s against 23.3-25.6 s in the same
   hour), so the ratio errs low;
3. bytes per held hypothesis at the step where the store is largest, N = 1000
   and 10 000 (goal <= 1.2 KB);
4. the per-step floor: N = 1 on a 5 000-step walk round a cycle (one row all
   along), baseline and new (goal <= 3 us);
5. features on (``paper-30-1.6``, sigma = 16, m = 4, runs that reach edge
   coverage) at N = 100 and 1000: baseline / new (goal >= 3x);
6. with ``--reference``: the reference engine on 1.'s log, for the ratio to it.

Run: ``python benchmarks/engine.py [--reference] [--big-n 100000] [--only 1,4]``.

The latest figures (2026-12-18, 10:38-10:45, one full run at load ~0.6;
figure 2 a ratio in lock-step): 1. 11.4x (2.113 s -> 0.185 s); 2. 9.1x
(246.3 s -> 27.0 s), 71 MB (baseline 255 MB); 3. 914 and 797 bytes; 4. 1.6
us (baseline 51.7); 5. 5.8x (7.62 s -> 1.31 s) and 3.4x (60.65 s -> 17.81
s).  Figure 2 alone before (``--only 2``, 10:30-10:34): 252.4 s -> 28.1 s,
9.0x; from a script of its own at 10:20-10:25, 258.3 s -> 27.6 s, 9.4x.
Tried and not kept that morning: the last child of a parent to
write its robot vertex's chunk took the chunk over instead of copying it
(the others had copied theirs, so no other row named it): 1.000x in
lock-step, the chunk copies are not where the time goes.

The figures before (2026-12-18, 08:59-09:06, one full run at load ~1; a
join's target found in pass 3b, where it is written, not also in pass 3a):
1. 10.4x (1.722 s -> 0.166 s); 2. 18.9 s CPU, 71 MB; 3. 914 and 797 bytes;
4. 1.6 us (baseline 47.7); 5. 5.8x (6.70 s -> 1.16 s) and 3.4x (50.38 s ->
14.88 s).  That change in lock-step against the tree before: 1.018x and
1.019x in two runs (19.17 s -> 18.82 s); 0.99-1.00x at N = 1000, 10 000
and with features (``engine_ab.py``).  Where N = 100 000 goes, the passes
called one at a time from Python (same ranked sets): count 6.4 s, select
1.1 s, sweeps 0.8 s, materialise 9.3 s (of which, by the cycle counter:
pass 3a 4.9 s, 1.1 s of it the row copies and 2.5 s finding the join
targets, 90 million records read of which 50 million had the wrong
degree; pass 3b 4.8 s; the free rows 0.6 s), room 0.4 s.  The count pass
is ~15 ns a parent for two to four random cache lines, about what one
independent random read costs on this machine (17 ns for numpy's gather
over 64 MB), and the copies ~240 ns each for ~20 lines: 15 s needs fewer
lines per hypothesis, not fewer instructions.  Tried and not kept: each
copy written at once in pass 3a while its row is in cache, the parent's
own child left to pass 3b: 0.94x in lock-step.

The figures before (2026-12-18, 07:11-07:14, one full run at load ~1 on a
freshly started machine; blocks weighted as they are written, the candidate
count and the chunks needed summed in the passes that make them, the sort's
classes read once, no scan for copies in a level of follows): 1. 11.1x
(1.962 s -> 0.177 s); 2. 23.4 s CPU, 71 MB; 3. 914 and 797 bytes; 4. 1.7 us
(baseline 48.5); 5. 5.7x (7.65 s -> 1.33 s) and 3.2x (63.09 s -> 19.53 s).
Those fusions in lock-step against the tree before (``engine_lockstep.py``):
23.43 s -> 22.90 s, 1.02x (steps of follows only 3.82 -> 3.51 s).  Per step
at N = 100 000 (``FastEngine.step`` timed one at a time): the 1 911 steps
with joins or new vertices took 20.6 s of 23.5, and the 692 of them that
swept 12.0 s (17 ms a step, ~39 000 copies each); 2 410 steps of follows
alone took 2.9 s.  Tried and not kept: a sweep that left fewer free chunks
than twice the step's need grew the store (so that the next step need not
sweep again): 743 sweeps -> 414, but 1.01-1.03x in two lock-step runs, the
peak 71 -> 84 MB, and 1 600 bytes a hypothesis at N = 1000 (914) unless only
levels of FAR parents did it (then 941 at N = 10 000, from 797).

The figures before (2026-12-18, 03:45-03:52, one full run, on a machine
slower than the night's: the same tree's N = 100 000 replay took 22-31 s
within the hour; the robot vertex's record copied into each row's header,
the headers cache lines, a level of follows without pass 3b, sweeps marking
a bit a chunk, int32 blocks, the free rows of the copies ahead prefetched):
1. 10.9x (1.913 s -> 0.176 s); 2. 27.9 s CPU, 71 MB; 3. 914 and 797 bytes
(the headers' 24 bytes more a row); 4. 1.9 us (baseline 51.3); 5. 5.9x and
2.9x, and ``--only 5`` at 03:56: 5.5x (7.60 s -> 1.39 s) and 3.5x (68.55 s
-> 19.83 s; ``engine_ab.py a0ebfa6 --n 1000 --features 0,1`` gave 1.06x, so
the 2.9x was load).  Step by step against the tree before
(``engine_lockstep.py``, the two versions stepped in turn on one log, each
step timed: replaying one version after the other moved 40% with the
machine's load): the whole session's change ``engine_lockstep.py a0ebfa6``
at 04:00: 30.65 s -> 26.28 s, 1.17x (steps of follows only 5.88 -> 4.25 s,
the others 24.78 -> 22.03 s); the record in the header 1.13x (``engine_ab.py``, 26.42 s
-> 23.39 s), the follows' level and the sweep's bits 1.02x, int32 blocks
1.02x, the copies' rows prefetched 1.03x.  Tried and not kept, each against
the tree before it in lock-step: a pending mask holding each vertex's degree
in a 4-bit lane (so that join targets and a join count's neighbours of
another degree are never read; the masks four times larger) 0.97x; pass 3 in
one loop, each copy written as it is made and the child in its parent's row
after its last sibling (all of a parent's children written while its row is
in cache) 0.94x; ``prefetchw`` for the rows and chunks about to be written
0.98x; pass 1's stages 12 parents apart 1.01x (noise).

The figures before (2026-12-18, 00:32-00:38, one full run at load ~1; the
chunks' reference counts replaced by an ownership bit in the chunk table and
a sweep when free chunks run short, a top-N follow's position written in
pass 1, blocks already in order not sorted, no free-row scan in a step
without copies, deeper prefetch chains, the port clockwise without a
division): 1. 10.8x (1.815 s -> 0.168 s); 2. 22.5 s CPU, 71 MB; 3. 890 and
736 bytes; 4. 1.6 us (baseline 46.9); 5. 5.7x (6.81 s -> 1.18 s) and 3.6x
(54.18 s -> 14.99 s).  Then a sweep every OVERSIZED_STEPS steps (so that
garbage does not count as live and a collapsed set's chunks are given back),
``--only 2,3`` at 00:51: 2. 22.4 s, 69 MB; 3. 890 and 773 bytes.  A/B in one
process against the night's tree (76a7bbe, ``engine_ab.py --n 100000
--repeats 2``): 37.27 s -> 22.41 s, 1.66x.  Step by step at N = 100 000 (one run each, same
tree otherwise): 37.2 s -> 29.2 s with the ownership bit (a copied row's
chunk counts and a dropped row's were a random cache line per chunk: a copy
cost ~290 ns, ~110 after), 25.6 s once the store grew its chunks only when a
sweep could not make room (the first rule, room for half the live chunks
more, had put 1 619 bytes per hypothesis at N = 1000's peak), 23.4 s with
the follows' positions and the sort skipped, 21.6 s with the prefetch chains
and the subtraction.  Tried and not kept: AHEAD = 12 (22.6 s against 21.6);
prefetching the rows a copy reads and writes in pass 3a (1.00x, A/B).

The night's figures (2026-12-17, one full run 22:05-22:11 at load ~1:
the kernels' arrays borrowed views without reference counts, the passes
given the buffers, no type dispatch from ``step``; the floor interleaved,
least of 10): 1. 8.3x (2.171 s -> 0.262 s); 2. 58.0 s CPU, 69 MB; 3. 890 and
773 bytes; 4. 1.9 us (baseline 55.8); 5. 5.4x (12.17 s -> 2.23 s) and 3.3x
(68.93 s -> 20.70 s).  A/B against the evening's tree (``engine_ab.py``):
the borrowed views and the skipped dispatch N = 1 1.36x, N = 1000 1.03x,
features at N = 1000 1.04x; then the passes given the buffers N = 1 1.14x,
N = 1000 1.20x.  Perf showed why: at N = 1, ``NRT_incref``/``NRT_decref``
(an atomic add on the buffer's count for every view, row and argument) held
two thirds of the compiled step's samples.  Tried and not kept: inlining the
passes into the step (a compiled step 0.33 us against 0.60, but the
kernels' compile went from ~75 s to ~155 s); theta inlined at one call site
(features at N = 1000 0.90x); an unstable sort of the weight classes
(1.00x).  N = 100 000 is the goal still short: against the evening's tree
41.0 s -> 37.1 s (1.10x, least of 2 each); figure 2 alone read 39.1 s at
22:42 and 55.7-58.0 s half an hour before, on the same tree.

The evening's figures (2026-12-17: prefetching levels of FAR parents or
more, follows written in pass 3a, compaction delayed by OVERSIZED_STEPS, a
top-N store's rows kept, features' buffer taken over on chunk growth), one full
run at load ~1 with other work on the second core: 1. 9.1x (3.317 s -> 0.363
s); 2. 72.6 s CPU, 69 MB; 3. 890 and 773 bytes; 4. 3.5 us (baseline 61.0); 5.
5.6x (11.12 s -> 1.98 s) and 3.0x (94.20 s -> 31.76 s).  ``--only 1`` alone,
twice: 7.9x and 8.0x (2.614 -> 0.330 s, 2.236 -> 0.278 s), then 8.0x (1.889 s
-> 0.237 s) with the width's compaction delayed too.  Against this morning's
tree (b67b067) in A/B runs in one process (same log, interleaved, the least
of the runs): N = 100 000 114.2 s -> 64.1 s (1.78x; an earlier pair, 95.6 s
-> 55.1 s, was the first prefetch stages alone); N = 1000 1.19x from the
delayed compaction; features at
N = 1000 (worlds 0 and 1) 11.39 s -> 9.48 s, then 10.01 s -> 9.22 s with a
top-N store's rows kept.  So N = 1000 and features reach their goals only on
a quiet machine and with little margin; N = 100 000 (46-64 s alone, 73 s
beside other work) and the floor are still short.

Measured on the 2 shared cores of the development machine, 2026-12-17,
under load from other work: absolute CPU seconds come out 1.5-2x those of a
quiet machine (the cores' caches are shared), the ratios, measured in one run,
much less so — but figures 1 and 4 still moved by 10-20% between back-to-back
runs of one tree.  Earlier that day (theta in one pass, rows' own pending
masks; load 7-18): 1. 7.4x; 2. 129.2 s, 71 MB; 3. 867 and 1 100 bytes; 4. 4.2
us; 5. 5.0x and 2.4x (83.63 s -> 35.45 s).

Before (70d060f) -> after (issue15c: no per-chunk pending mask; the kernels
take 8 buffers, not 19 arrays, and allocate nothing per step; theta's pass
stops once theta must exceed omega; feature rows copied by loops), 1. and 4.
run twice each back to back at load 2.6 (13:17-13:19), the rest from one full
run at load 8-9 (13:06, 8.1 at its start, 3.5 at its end); 2., 3. and 5.'s
"before" are the earlier figures above:

1. N = 1000: 7.3x, 6.7x -> 7.3x, 7.6x (2.85 s -> 0.388 s; 6.4x in the full
   run at load 8-9) (goal 8x: not met);
2. N = 100 000: 129.2 s (load 10-18) -> 120.8 s CPU (load 8-10), 71 -> 70 MB
   (goals 15 s: not met, 150 MB: met);
3. 867 -> 855 bytes per held hypothesis at the peak at N = 1000, 1 100 -> 1 087
   at N = 10 000 (goal 1 200: met; the chunks' masks were 2 bytes each);
4. floor 5.5 us, 4.8 us (baseline 71.2, 85.1) -> 3.6 us, 5.4 us (baseline
   57.7, 71.6); 3.6 us (baseline 73.0) in the full run (goal 3 us: not met).
   Of a 2.5 us kernel call at N = 1 numba's argument checks were 1.6 us for
   19 arrays (~85 ns each) and are 0.9 us for 8, but taking the 17 views
   costs 0.26 us (a ``reshape`` is ~15 ns) and the rest of the call (one
   follow: ~1 us of block, selection and materialisation bookkeeping) is
   unchanged; ``step``'s Python is ~0.5 us, this benchmark's loop ~0.3 us;
5. features 5.0x -> 5.4x at N = 100 (13.09 s -> 2.43 s), 2.4x -> 2.6x (80.83 s
   -> 30.90 s) at N = 1000 (goal 3x: met at N = 100, not at N = 1000); with
   pruned blocks' new dispersions no longer stored, ``--only 5`` at load 1.6-3
   (13:21): 4.9x (10.16 s -> 2.08 s) and 2.8x (78.55 s -> 28.39 s) — still
   short of 3x at N = 1000.  Again at c4ad3da, ``--only 5`` on a quiet
   machine (load 1.0 at 14:00-14:03, this run the only work): 5.1x (11.09 s
   -> 2.18 s) and 2.5x (83.81 s -> 33.25 s): figure 5 at N = 1000 moves by
   ~15% from run to run (28-35 s new, 76-85 s baseline), so a change must
   win more than that to show.

What did not help enough: packing the arguments (the views eat half the
dispatch saved; a cheaper view needs a numba intrinsic), inlining the step
body into the entry kernels (within the noise).  Features without
``plam`` (issue15d, not committed): a pair dispersion recomputed bit for bit
from the two vertices' statistics when a vertex must find its minima again
(its smallest pair grew past the second, or a second-smallest's did), with
each vertex's two smallest and where they are kept: ``--only 5`` 3.8x and
2.4x (9.09 s -> 2.39 s, 84.27 s -> 35.83 s; load 2.5 at 13:49); keeping
each vertex's 4 smallest pairs (fewer recomputations) 4.1x and 2.5x (75.85 s
-> 29.93 s, load 0.8), its 8 smallest 4.1x and 2.5x (85.00 s -> 34.23 s,
load 1.0) -- within the noise of the committed engine's 2.5x in the same
hour (above): the copies saved are paid back in recomputed pairs (O(nv M)
divisions each).  Left to try: theta's per-candidate pass (56%), and, for
N = 100 000, the join-target enumeration's scattered chunk reads.

Where the time goes (cycle counters around the phases of ``_step``, before):
at N = 1000 materialising the kept children 61% (enumerating join targets 27%,
writing joins 18%), scoring 21%, selecting 13%; at N = 100 000 materialising
69% (join targets 33%, writing joins 20%), scoring 25%, selecting 2%; a kept
child costs 3x the cycles it does at N = 1000: memory (the rows and chunks of
100 000 scattered parents), not arithmetic.
With features at N = 1000, scoring (theta per candidate) 56%, copying a
child's statistics (``plam``, x * x numbers) 20%.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

import topobench.mapping as mapping_pkg
from topobench.harness.trial import record_walk
from topobench.mapping.fast import FastEngine
from topobench.mapping.policy import Policy
from topobench.mapping.reference import ReferenceEngine
from topobench.protocols import Observation, ObservationLog, TrialSpec


#: 0.2.0's CPU seconds at N = 100 000 on the issue's 50-node log, on the issue's machine: the goal of 15 s is
#: a ratio to it, which figure 2 measures against the frozen baseline in the same run (see the docstring)
ISSUE_0_2_0_S = 116.0


def _baseline() -> type:
    """The frozen 0.3.0 engine, loaded as a module of the mapping package (its relative imports)."""
    name = f"{mapping_pkg.__name__}.fast_030"
    spec = importlib.util.spec_from_file_location(name, Path(__file__).parent / "baseline" / "fast_030.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod.FastEngine


def walk(world: str, seed: int, features: dict[str, Any] | None = None) -> ObservationLog:
    spec = TrialSpec(world=world, strategy="lbe", strategy_options={"p": 0.99}, stop="cover", seed=seed,
                     features=features)
    return record_walk(spec)


def ring_log() -> ObservationLog:
    """A 5 000-step walk round a cycle: one hypothesis all along at N = 1 (the per-step floor)."""
    return ObservationLog(observations=[Observation(degree=2) for _ in range(5001)], actions=[1] * 5000)


def replay_with(cls: type, policy: Policy, log: ObservationLog) -> tuple[float, Any, int, float]:
    """(CPU seconds, engine, peak store bytes, bytes per held hypothesis at that peak)."""
    use = policy.use_features

    def feats(o: Observation) -> np.ndarray | None:
        return None if not use or o.features is None else np.asarray(o.features, dtype=float)

    t0 = time.process_time()
    eng = cls(policy, log.observations[0].degree, feats(log.observations[0]))
    peak, per = eng.nbytes(), float(eng.nbytes())
    for a, o in zip(log.actions, log.observations[1:]):
        if len(eng) == 0:
            break
        eng.step(a, o.degree, feats(o))
        b = eng.nbytes()
        if b > peak and len(eng):
            peak, per = b, b / len(eng)
    return time.process_time() - t0, eng, peak, per


def lockstep(engines: list[Any], log: ObservationLog) -> Iterator[list[float]]:
    """Each step of ``log`` given to every engine in turn, yielding the CPU seconds each took.

    The order alternates from step to step, so that neither engine always runs
    on the caches the other left, and a burst of load on the shared machine
    meets both alike (replaying one engine after the other, N = 100 000 moved
    by 40% between runs minutes apart).  Without features; stops once the
    first engine holds nothing."""
    order = list(range(len(engines)))
    for t, (a, o) in enumerate(zip(log.actions, log.observations[1:])):
        if len(engines[0]) == 0:
            return
        dts = [0.0] * len(engines)
        for k in (order if t % 2 == 0 else order[::-1]):
            t0 = time.process_time()
            engines[k].step(a, o.degree, None)
            dts[k] = time.process_time() - t0
        yield dts


def warm(classes: tuple[type, ...], log: ObservationLog, use_features: bool = False) -> None:
    """Replay ``log`` at N = 4 with each engine class, so that the timings that follow find their
    kernels compiled (or loaded from numba's cache) and do not count it."""
    for cls in classes:
        replay_with(cls, Policy(n=4, use_features=use_features), log)


def ratio_line(label: str, old: type, new: type, policy: Policy, log: ObservationLog, goal: str,
               repeats: int = 5) -> float:
    warm((old, new), log, policy.use_features)
    to, eo, _, _ = replay_with(old, policy, log)
    tn, en, _, _ = replay_with(new, policy, log)
    assert eo.export() == en.export(), f"{label}: the engines disagree"
    for _ in range(repeats - 1):  # interleaved, so a burst of load on the shared cores meets both engines
        to = min(to, replay_with(old, policy, log)[0])  # the least disturbed run of each
        tn = min(tn, replay_with(new, policy, log)[0])
    print(f"{label}: baseline {to:.3f} s, new {tn:.3f} s CPU, best of {repeats}: {to / tn:.1f}x ({goal})")
    return to / tn


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reference", action="store_true", help="also time the reference engine on the N=1000 log")
    ap.add_argument("--big-n", type=int, default=100_000)
    ap.add_argument("--only", default="1,2,3,4,5", help="the figures to print, e.g. 1,4 (saves time while tuning)")
    args = ap.parse_args()
    only = {int(k) for k in args.only.split(",")}
    Old = _baseline()
    log = walk("paper-50-1.2:3", 3)
    n_steps = len(log.actions)
    if 1 in only:
        ratio_line(f"1. paper-50-1.2:3, {n_steps} steps, N=1000", Old, FastEngine, Policy(n=1000), log, "goal >= 8x")

    if 2 in only:
        warm((Old, FastEngine), log)  # (with ``--only 2`` nothing has run yet)
        engines = [cls(Policy(n=args.big_n), log.observations[0].degree, None) for cls in (Old, FastEngine)]
        cpu, peak = [0.0, 0.0], [0, 0]
        for dts in lockstep(engines, log):
            for k, e in enumerate(engines):
                cpu[k] += dts[k]
                peak[k] = max(peak[k], e.nbytes())
        assert engines[0].export() == engines[1].export(), "2.: the engines disagree"
        print(f"2. N={args.big_n} on that log, in lock-step: baseline {cpu[0]:.1f} s, new {cpu[1]:.1f} s CPU: "
              f"{cpu[0] / cpu[1]:.1f}x (goal >= {ISSUE_0_2_0_S / 15:.1f}x: 15 s against the {ISSUE_0_2_0_S:.0f} s "
              f"the issue recorded for 0.2.0); store peak {peak[1] / 2**20:.0f} MB, baseline "
              f"{peak[0] / 2**20:.0f} MB (goal <= 150 MB); {len(engines[1])} held at the end")

    if 3 in only:
        for n in (1000, 10_000):
            _, _, peak, per = replay_with(FastEngine, Policy(n=n), log)
            _, _, opeak, oper = replay_with(Old, Policy(n=n), log)
            print(f"3. N={n}: {per:.0f} bytes per held hypothesis at the store's peak ({peak / 2**20:.1f} MB); "
                  f"baseline {oper:.0f} bytes ({opeak / 2**20:.1f} MB) (goal <= 1200)")

    if 4 in only:
        ring = ring_log()
        floors = [float("inf")] * 2
        warm((Old, FastEngine), ring)
        for _ in range(10):  # interleaved, the least of 10: a run is a few milliseconds, a burst of load longer
            for k, cls in enumerate((Old, FastEngine)):
                floors[k] = min(floors[k], 1e6 * replay_with(cls, Policy(n=1), ring)[0] / 5000)
        print(f"4. per-step floor (N=1, one row): baseline {floors[0]:.1f} us, new {floors[1]:.1f} us (goal <= 3 us)")

    if 5 in only:
        for n in (100, 1000):
            covered = 0
            t_old = t_new = 0.0
            for i in range(8):
                flog = walk(f"paper-30-1.6:{i}", i, {"sigma": 16.0, "m": 4})
                pol = Policy(n=n, use_features=True, omega=2.0)
                if i == 0:
                    warm((Old, FastEngine), flog, True)
                to, eo, _, _ = replay_with(Old, pol, flog)
                tn, en, _, _ = replay_with(FastEngine, pol, flog)
                assert eo.export() == en.export(), "features: the engines disagree"
                if len(en):
                    covered += 1
                    t_old += to
                    t_new += tn
            print(f"5. features on, paper-30-1.6, N={n}, {covered}/8 runs surviving to edge coverage: baseline "
                  f"{t_old:.2f} s, new {t_new:.2f} s CPU: {t_old / t_new:.1f}x (goal >= 3x)")

    if args.reference:
        ratio_line("6. reference vs new, the N=1000 log", ReferenceEngine, FastEngine, Policy(n=1000), log,
                   "against the reference engine", repeats=1)


if __name__ == "__main__":
    main()
