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

    # Features.  With omega = 2 (and even with no pruning) a 30-node feature run
    # usually dies out long before coverage, so "seconds per trial as run" flatters
    # the engine.  Measured instead: the cost of a step while the full N = 100 is
    # held, projected over the median walk to edge coverage.
    from topobench.mapping.managers import TreeManager

    feat = {"sigma": 8.0, "m": 4}
    full_steps = 0
    full_time = 0.0
    lengths = []
    as_run = []
    def replay_timed(log) -> tuple[float, int, float, TreeManager]:
        """(seconds in steps that began with 100 held, such steps, seconds as run, manager)."""
        mgr = TreeManager(Policy(n=100, use_features=True, omega=2.0))
        t0 = time.perf_counter()
        spent, count = 0.0, 0
        mgr.start(log.observations[0])
        for a, o in zip(log.actions, log.observations[1:]):
            held = mgr.held
            t1 = time.perf_counter()
            mgr.update(a, o)
            if held == 100:
                spent += time.perf_counter() - t1
                count += 1
            if mgr.status == "exhausted":
                break
        return spent, count, time.perf_counter() - t0, mgr

    for i in range(5):
        log = log_of(f"paper-30-1.6:{i}", i, feat)
        lengths.append(len(log.actions))
        spent, count, wall, mgr = replay_timed(log)
        full_time += spent
        full_steps += count
        as_run.append(wall)
        print(f"   paper-30-1.6:{i} features sigma=8 omega=2: walk to coverage {len(log.actions)} steps; the set "
              f"{'died out at step ' + str(mgr.exhausted_step) if mgr.exhausted_step else 'survived'}; "
              f"{wall:.2f} s as run")
    # where the set survives: 10-node worlds (the paper's Fig. 17 setting), N = 100
    for i in range(5):
        spent, count, _, _ = replay_timed(log_of(f"paper-10-1.6:{i}", i, feat))
        full_time += spent
        full_steps += count
    per_step = full_time / max(1, full_steps)
    med = sorted(lengths)[len(lengths) // 2]
    print(f"2. features on, 30 nodes, sigma 8, N=100: {1e3 * per_step:.3f} ms per step with 100 held "
          f"({full_steps} such steps, mostly on paper-10-1.6); projected over the median walk to coverage ({med} steps): "
          f"{per_step * med:.2f} s per trial (goal <= 2 s); {sum(as_run) / len(as_run):.2f} s per trial as run")
    row = lambda v, d: v * d * 2 + v + 2 * (d + 1) + 16  # noqa: E731  part int16, deg int8, tpd int16, 4 int32
    print(f"3. bytes per held hypothesis: {per_hyp:.0f} measured at the end of the last 50-vertex run (rows are as "
          f"wide as the widest model held); a row at 50 vertices of degree <= 8: {row(51, 8)} (goal <= 1024)")


if __name__ == "__main__":
    main()
