"""Fast engine vs reference engine, feature cost and memory per hypothesis (issue 3).

Prints, from one run on this machine:

1. the speed ratio reference/fast on the same observation logs: ``paper-50-1.2``,
   LBE p = 0.99, HMA N = 1000, walked to edge coverage (goal >= 30x);
2. seconds per trial with features on: ``paper-30-1.6``, sigma = 8, N = 100,
   LBE p = 0.99 to edge coverage (goal <= 2 s);
3. bytes per held hypothesis at 50 vertices (goal <= 1 KB).

Run: ``python benchmarks/engine.py [--worlds K]`` (default 2 worlds for 1.).
"""

from __future__ import annotations

import argparse
import time

from topobench.harness.trial import run_trial
from topobench.mapping.managers import replay
from topobench.mapping.policy import Policy
from topobench.protocols import TrialSpec


def log_of(world: str, seed: int, features=None):
    """The walk to edge coverage, recorded with a manager that never dies out
    (the walk does not depend on the manager: LBE ignores its belief)."""
    spec = TrialSpec(world=world, strategy="lbe", strategy_options={"p": 0.99}, manager="hma",
                     manager_options={"n": 1, "recover": True, "engine": "fast"}, stop="cover", seed=seed,
                     features=features)
    return run_trial(spec).log


def timed(policy: Policy, engine: str, log) -> tuple[float, object]:
    t0 = time.perf_counter()
    sizes, _, eng = replay(policy, engine, log.observations, log.actions)
    return time.perf_counter() - t0, eng


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", type=int, default=2)
    args = ap.parse_args()
    pol = Policy(n=1000)
    timed(pol, "fast", log_of("ci-tiny:0", 0))  # compile / load the numba cache outside the timing
    t_ref = t_fast = 0.0
    steps = 0
    for i in range(args.worlds):
        log = log_of(f"paper-50-1.2:{i}", i)
        steps += len(log.actions)
        tf, ef = timed(pol, "fast", log)
        tr, er = timed(pol, "reference", log)
        assert ef.export() == er.export(), "engines disagree"
        t_fast += tf
        t_ref += tr
        per_hyp = ef.nbytes() / max(1, len(ef))
        print(f"paper-50-1.2:{i}: {len(log.actions)} steps; reference {tr:.2f} s, fast {tf:.3f} s, "
              f"ratio {tr / tf:.1f}x; {len(ef)} held, {per_hyp:.0f} bytes/hypothesis at "
              f"{ef.export(1)[0]['vertices']} vertices")
    print(f"1. fast vs reference, paper-50-1.2, LBE 0.99, N=1000, {steps} steps: {t_ref / t_fast:.1f}x (goal >= 30x)")

    # With omega = 2 most 30-node feature runs die out long before coverage (see the
    # closing note of issue 3), which would flatter the timing; omega is raised so
    # that every level holds the full N = 100 and the walk runs to edge coverage.
    feat = {"sigma": 8.0, "m": 4}
    fpol = Policy(n=100, use_features=True, omega=1e9)
    walls = []
    for i in range(5):
        log = log_of(f"paper-30-1.6:{i}", i, feat)
        t, eng = timed(fpol, "fast", log)
        walls.append(t)
        print(f"   paper-30-1.6:{i} features sigma=8: {len(log.actions)} steps to coverage, {len(eng)} held at the "
              f"end, {t:.2f} s")
    print(f"2. features on, 30 nodes, sigma 8, N=100, to edge coverage: {sum(walls) / len(walls):.2f} s per trial "
          "(goal <= 2 s)")
    print(f"3. bytes per held hypothesis at 50 vertices: {per_hyp:.0f} (goal <= 1024)")


if __name__ == "__main__":
    main()
