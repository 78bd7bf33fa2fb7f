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

from topobench.harness.trial import record_walk, run_trial
from topobench.mapping.managers import replay
from topobench.mapping.policy import Policy
from topobench.protocols import TrialSpec


def log_of(world: str, seed: int, features=None):
    """The trial's walk to edge coverage (LBE ignores its belief, so the walk
    is the same whatever manager runs)."""
    spec = TrialSpec(world=world, strategy="lbe", strategy_options={"p": 0.99}, stop="cover", seed=seed,
                     features=features)
    return record_walk(spec)


def timed(policy: Policy, engine: str, log) -> tuple[float, object]:
    t0 = time.perf_counter()
    sizes, _, eng = replay(policy, engine, log.observations, log.actions)
    return time.perf_counter() - t0, eng


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", type=int, default=2, help="paper-50-1.2 worlds for the speed ratio")
    args = ap.parse_args()
    pol = Policy(n=1000)
    timed(pol, "fast", log_of("ci-tiny:0", 0))  # compile / load the numba cache outside the timing
    t_ref = t_fast = 0.0
    per_hyp = float("nan")
    steps = 0
    for i in range(1, 1 + args.worlds):  # world 0's walk is ~9000 steps: ~10 min in the reference engine
        log = log_of(f"paper-50-1.2:{i}", i)
        steps += len(log.actions)
        tf, ef = timed(pol, "fast", log)
        tr, er = timed(pol, "reference", log)
        assert ef.export() == er.export(), "engines disagree"
        t_fast += tf
        t_ref += tr
        top = ef.export(1)
        if top:
            per_hyp = ef.nbytes() / len(ef)
        print(f"paper-50-1.2:{i}: {len(log.actions)} steps; reference {tr:.2f} s, fast {tf:.3f} s, "
              f"ratio {tr / tf:.1f}x; {len(ef)} held at the end"
              + (f", {ef.nbytes() / len(ef):.0f} bytes/hypothesis, top model {top[0]['vertices']} vertices"
                 if top else " (the set died out)"))
    print(f"1. fast vs reference, paper-50-1.2, LBE 0.99, N=1000, {steps} steps: {t_ref / t_fast:.1f}x (goal >= 30x)")

    # Features, as trials run (LBE 0.99, HMA N = 100, omega = 2, 30-node worlds), under
    # the default reading (trace dispersion, sigma a standard deviation).  At sigma = 4
    # the set often dies out early, so its time says little; at sigma = 16 most runs
    # reach edge coverage, which is the cost the goal is about.
    for sigma in (4.0, 16.0):
        walls, covered = [], []
        for i in range(8):
            spec = TrialSpec(world=f"paper-30-1.6:{i}", strategy="lbe", strategy_options={"p": 0.99}, manager="hma",
                             manager_options={"n": 100, "use_features": True}, seed=i,
                             features={"sigma": sigma, "m": 4})
            t0 = time.perf_counter()
            r = run_trial(spec).result
            walls.append(time.perf_counter() - t0)
            if r.cover_step is not None and r.status == "ok":
                covered.append((walls[-1], r.steps))
        line = f"   sigma={sigma:g}: {len(covered)}/8 runs reached edge coverage"
        if covered:
            line += (f", {sum(w for w, _ in covered) / len(covered):.2f} s per such trial "
                     f"({sum(n for _, n in covered) / len(covered):.0f} steps)")
        print(line + f"; {sum(walls) / len(walls):.2f} s per trial as run")
    print("2. features on, 30 nodes, N=100: the per-trial times above (goal <= 2 s per trial)")
    row = lambda v, d: v * d * 2 + v + 2 * (d + 1) + 16  # noqa: E731  part int16, deg int8, tpd int16, 4 int32
    print(f"3. bytes per held hypothesis: {per_hyp:.0f} measured at the end of the last 50-vertex run (rows are as "
          f"wide as the widest model held); a row at 50 vertices of degree <= 8: {row(51, 8)} (goal <= 1024)")


if __name__ == "__main__":
    main()
