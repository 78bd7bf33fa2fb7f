"""Referee-contestant round trip per step (issue 13: mean <= 30 us).

Two measurements:

1. *wire*: the referee's UPDATE frame (an action and an observation with 4
   features) to a forked peer that decodes it, builds the observation, and
   answers with an ACTION frame — exactly the contestant's per-step path minus
   the strategy and manager.  Wall and CPU time (both processes) per round trip.
2. *trial*: LBE + HMA N=4 walks of 500 and 4000 steps on a ci-tiny world,
   in-process vs refereed (a contestant zygote, ``--sandbox`` mode).  The
   slope of wall time against walk length is the per-step cost, the intercept
   the per-trial one (forking the trial child, loading the world, the final
   blob); their differences are what the trust boundary costs a real trial.

Both sides wait for each other with :class:`topobench.wire.Spinner` (poll
briefly before sleeping): on this project's VMs a wake-up from an idle CPU
costs ~30 us each way, and without it the round trip is ~80 us.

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
        peer = wire.Spinner(theirs)
        while True:
            frame = peer.recv()
            if not frame:
                os._exit(0)
            mode, a, (degree, features) = wire.unpack_update(frame)
            Observation.model_construct(degree=degree, features=features)
            theirs.sendall(wire.action((a + 1) % degree))
    theirs.close()
    obs = wire.pack_obs(3, (0.1, 0.2, 0.3, 0.4))
    me = wire.Spinner(mine)
    for _ in range(1000):  # warm-up
        mine.sendall(wire.update(wire.ACT, 1, obs))
        wire.unpack_action(me.recv())
    c0 = _cpu(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    for _ in range(steps):
        mine.sendall(wire.update(wire.ACT, 1, obs))
        wire.unpack_action(me.recv())
    wall = time.perf_counter() - t0
    cpu_self = _cpu(resource.RUSAGE_SELF) - c0
    mine.close()
    os.waitpid(pid, 0)
    cpu_child = _cpu(resource.RUSAGE_CHILDREN)  # the peer did only this loop (and its warm-up)
    return 1e6 * wall / steps, 1e6 * (cpu_self + cpu_child * steps / (steps + 1000)) / steps


def _trial_wall(spec, run) -> float:
    """Median wall seconds of five runs of one trial."""
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        run(spec)
        times.append(time.perf_counter() - t0)
    return sorted(times)[2]


def trial_overhead(sandbox: str, short: int, long: int) -> dict[str, float]:
    """What the trust boundary costs a real trial, split into a per-step and a
    per-trial part: the slope and intercept of wall time against walk length
    (``short`` and ``long`` steps), in-process and refereed."""
    from topobench.harness.isolation import Limits
    from topobench.harness.referee import ContestantPool, referee_trial
    from topobench.harness.trial import run_trial
    from topobench.plugins import builtin_registry
    from topobench.protocols import TrialSpec

    def spec(steps: int) -> TrialSpec:
        return TrialSpec(world="ci-tiny:6", strategy="lbe", manager="hma", manager_options={"n": 4},
                         stop=f"steps:{steps}", seed=3)

    reg = builtin_registry()
    local = {n: _trial_wall(spec(n), lambda s: run_trial(s, reg)) for n in (short, long)}
    with ContestantPool(sandbox) as pool:
        limits = Limits(sandbox=sandbox)
        a = run_trial(spec(long), reg).log.actions
        b = referee_trial(spec(long), limits, (), pool).outcome.log.actions
        assert a == b, "the refereed walk differs from the in-process one"
        remote = {n: _trial_wall(spec(n), lambda s: referee_trial(s, limits, (), pool)) for n in (short, long)}
    span = long - short
    step_local = (local[long] - local[short]) / span
    step_remote = (remote[long] - remote[short]) / span
    return {"local_step_us": 1e6 * step_local, "remote_step_us": 1e6 * step_remote,
            "boundary_step_us": 1e6 * (step_remote - step_local),
            "boundary_trial_ms": 1e3 * ((remote[short] - short * step_remote) - (local[short] - short * step_local))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--sandbox", default="auto")
    args = ap.parse_args()
    wall, cpu = wire_round_trip(args.steps)
    print(f"wire round trip: {wall:.1f} us wall, {cpu:.1f} us CPU (both processes) per step, mean of "
          f"{args.steps} (goal: mean <= 30 us)")
    t = trial_overhead(args.sandbox, 500, 4000)
    print(f"LBE + HMA N=4 on ci-tiny:6, slope of wall time from 500 to 4000 steps (median of 5 each): in-process "
          f"{t['local_step_us']:.1f} us/step, refereed {t['remote_step_us']:.1f} us/step ({args.sandbox} sandbox): "
          f"the boundary costs {t['boundary_step_us']:.1f} us per step and {t['boundary_trial_ms']:.1f} ms per trial")


if __name__ == "__main__":
    main()
