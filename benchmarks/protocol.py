"""Referee-contestant round trip per step (issue 13: mean <= 30 us).

Two measurements:

1. *wire*: the referee's UPDATE frame (an action and an observation with 4
   features) to a forked peer that decodes it, builds the observation, and
   answers with an ACTION frame — exactly the contestant's per-step path minus
   the strategy and manager.  Wall and CPU time (both processes) per round trip.
2. *trial*: one LBE + HMA N=4 walk of 2000 steps on a ci-tiny world, in-process
   vs refereed (a contestant zygote, ``--sandbox`` mode), the difference per
   step being what the trust boundary costs a real trial.

Run: ``python benchmarks/protocol.py [--steps 20000] [--sandbox auto]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

from topobench import wire


def _cpu(who: int) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def wire_round_trip(steps: int) -> tuple[float, float]:
    """(wall us, cpu us of both sides) per round trip."""
    from topobench.protocols import Observation

    mine, theirs = wire.socketpair()
    pid = os.fork()
    if pid == 0:
        mine.close()
        while True:
            frame = theirs.recv(wire.MAX_FRAME)
            if not frame:
                os._exit(0)
            mode, a, (degree, features) = wire.unpack_update(frame)
            Observation.model_construct(degree=degree, features=features)
            theirs.sendall(wire.action((a + 1) % degree))
    theirs.close()
    obs = wire.pack_obs(3, (0.1, 0.2, 0.3, 0.4))
    for _ in range(1000):  # warm-up
        mine.sendall(wire.update(wire.ACT, 1, obs))
        wire.unpack_action(mine.recv(wire.MAX_FRAME))
    c0 = _cpu(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    for _ in range(steps):
        mine.sendall(wire.update(wire.ACT, 1, obs))
        wire.unpack_action(mine.recv(wire.MAX_FRAME))
    wall = time.perf_counter() - t0
    cpu_self = _cpu(resource.RUSAGE_SELF) - c0
    mine.close()
    os.waitpid(pid, 0)
    cpu_child = _cpu(resource.RUSAGE_CHILDREN)  # the peer did only this loop (and its warm-up)
    return 1e6 * wall / steps, 1e6 * (cpu_self + cpu_child * steps / (steps + 1000)) / steps


def trial_overhead(sandbox: str, steps: int) -> tuple[float, float, float]:
    """(in-process us/step, refereed us/step, difference)."""
    from topobench.harness.isolation import Limits
    from topobench.harness.referee import ContestantPool, referee_trial
    from topobench.harness.trial import run_trial
    from topobench.plugins import builtin_registry
    from topobench.protocols import TrialSpec

    spec = TrialSpec(world="ci-tiny:6", strategy="lbe", manager="hma", manager_options={"n": 4},
                     stop=f"steps:{steps}", seed=3)
    reg = builtin_registry()
    run_trial(spec, reg)
    t0 = time.perf_counter()
    local = run_trial(spec, reg)
    t_local = time.perf_counter() - t0
    with ContestantPool(sandbox) as pool:
        referee_trial(spec, Limits(sandbox=sandbox), (), pool)
        t0 = time.perf_counter()
        remote = referee_trial(spec, Limits(sandbox=sandbox), (), pool)
        t_remote = time.perf_counter() - t0
    assert local.log.actions == remote.outcome.log.actions, "the refereed walk differs from the in-process one"
    n = len(local.log.actions)
    return 1e6 * t_local / n, 1e6 * t_remote / n, 1e6 * (t_remote - t_local) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--sandbox", default="auto")
    args = ap.parse_args()
    wall, cpu = wire_round_trip(args.steps)
    print(f"wire round trip: {wall:.1f} us wall, {cpu:.1f} us CPU (both processes) per step, mean of "
          f"{args.steps} (goal: mean <= 30 us)")
    local, remote, diff = trial_overhead(args.sandbox, 2000)
    print(f"LBE + HMA N=4 on ci-tiny:6, 2000 steps: in-process {local:.1f} us/step, refereed {remote:.1f} us/step "
          f"({args.sandbox} sandbox): the boundary costs {diff:.1f} us per step")


if __name__ == "__main__":
    main()
