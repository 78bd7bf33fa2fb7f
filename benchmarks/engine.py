"""The fast engine against its own past: CPU-time ratios from one run (issue 15).

The baseline is a frozen copy of the 0.3.0 fast engine
(``benchmarks/baseline/fast_030.py``: 0.2.0's kernels plus the dispersion-norm
option, which costs nothing when features are off) — every row copied for every
kept child, a new store allocated each step.  Both engines replay the same
observation logs (``replay_with``), their exports must be equal, and every
figure is ``time.process_time`` (CPU) measured in this run.

Prints:

1. the 50-node log (``paper-50-1.2:3``, LBE p = 0.99 to edge coverage, 4 358
   steps) at N = 1000: baseline / new CPU (goal >= 8x);
2. N = 100 000 on that log: CPU seconds and the store's peak bytes (goal
   <= 15 s and <= 150 MB; the issue recorded 116 s and 308 MB for 0.2.0);
3. bytes per held hypothesis at the step where the store is largest, N = 1000
   and 10 000 (goal <= 1.2 KB);
4. the per-step floor: N = 1 on a 5 000-step walk round a cycle (one row all
   along), baseline and new (goal <= 3 us);
5. features on (``paper-30-1.6``, sigma = 16, m = 4, runs that reach edge
   coverage) at N = 100 and 1000: baseline / new (goal >= 3x);
6. with ``--reference``: the reference engine on 1.'s log, for the ratio to it.

Run: ``python benchmarks/engine.py [--reference] [--big-n 100000] [--only 1,4]``.

Measured on the 2 shared cores of the development machine, 2026-12-17, under
heavy load from other work (load average 7 for the first run, 10-18 for the
second): absolute CPU seconds come out 1.5-2x those of a quiet machine (the
cores' caches are shared), the ratios, measured in one run, much less so.
Before (the 2026-12-14 tree) -> after (theta in one pass, rows' own pending
masks):

1. N = 1000: 6.7x (1.850 s -> 0.278 s) -> 7.4x (2.692 s -> 0.366 s) (goal 8x;
   6.8x on 2026-12-14 at load 2-4);
2. N = 100 000: 75.3 s -> 129.2 s CPU at load 10-18 (44.0 s at load 2-4 on
   2026-12-14), 67 -> 71 MB (goals 15 s, 150 MB; the issue's 0.2.0 figure 116 s,
   308 MB);
3. 830 -> 867 bytes per held hypothesis at the peak at N = 1000, 1 041 -> 1 100
   at N = 10 000 (the row masks; baseline 2 822 and 3 108);
4. floor 3.5 us -> 4.2 us, baseline 48.4 -> 61.1 us: the load, and a kernel
   argument more (the masks, ~60 ns) (goal 3 us: not met today);
5. features 4.9x -> 5.0x at N = 100, 2.3x (57.86 s -> 24.69 s) -> 2.4x (83.63 s -> 35.45 s)
   at N = 1000 (goal 3x).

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
from pathlib import Path
from typing import Any

import numpy as np

import topobench.mapping as mapping_pkg
from topobench.harness.trial import record_walk
from topobench.mapping.fast import FastEngine
from topobench.mapping.policy import Policy
from topobench.mapping.reference import ReferenceEngine
from topobench.protocols import Observation, ObservationLog, TrialSpec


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


def ratio_line(label: str, old: type, new: type, policy: Policy, log: ObservationLog, goal: str,
               repeats: int = 3) -> float:
    replay_with(old, Policy(n=4, use_features=policy.use_features), log)  # warm: compiled or cached kernels
    to, eo, _, _ = replay_with(old, policy, log)
    tn, en, _, _ = replay_with(new, policy, log)
    assert eo.export() == en.export(), f"{label}: the engines disagree"
    to = min([to, *(replay_with(old, policy, log)[0] for _ in range(repeats - 1))])  # the least disturbed run
    tn = min([tn, *(replay_with(new, policy, log)[0] for _ in range(repeats - 1))])  # (a list: repeats may be 1)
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
        t, eng, peak, per = replay_with(FastEngine, Policy(n=args.big_n), log)
        print(f"2. N={args.big_n} on that log: {t:.1f} s CPU, store peak {peak / 2**20:.0f} MB, {len(eng)} held at the "
              "end (goal <= 15 s, <= 150 MB)")

    if 3 in only:
        for n in (1000, 10_000):
            _, _, peak, per = replay_with(FastEngine, Policy(n=n), log)
            _, _, opeak, oper = replay_with(Old, Policy(n=n), log)
            print(f"3. N={n}: {per:.0f} bytes per held hypothesis at the store's peak ({peak / 2**20:.1f} MB); "
                  f"baseline {oper:.0f} bytes ({opeak / 2**20:.1f} MB) (goal <= 1200)")

    if 4 in only:
        ring = ObservationLog(observations=[Observation(degree=2) for _ in range(5001)], actions=[1] * 5000)
        floors = []
        for cls in (Old, FastEngine):
            replay_with(cls, Policy(n=1), ring)
            t = min(replay_with(cls, Policy(n=1), ring)[0] for _ in range(3))
            floors.append(1e6 * t / 5000)
        print(f"4. per-step floor (N=1, one row): baseline {floors[0]:.1f} us, new {floors[1]:.1f} us (goal <= 3 us)")

    if 5 in only:
        for n in (100, 1000):
            covered = 0
            t_old = t_new = 0.0
            for i in range(8):
                flog = walk(f"paper-30-1.6:{i}", i, {"sigma": 16.0, "m": 4})
                pol = Policy(n=n, use_features=True, omega=2.0)
                if i == 0:
                    replay_with(Old, Policy(n=4, use_features=True), flog)
                    replay_with(FastEngine, Policy(n=4, use_features=True), flog)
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
