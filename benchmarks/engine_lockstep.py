"""Two versions of the fast engine stepped in lock-step on one log, each step timed (CPU time).

``engine_ab.py`` replays the whole log with one version, then with the other:
on a shared machine whose memory bandwidth other tenants take, a replay of
N = 100 000 moved by 40% between two runs minutes apart, more than most
changes are worth.  Here observation ``t`` is given to A, then to B, then
``t + 1`` to B, then to A (the order alternates, so neither always runs on
the caches the other left), so a burst of load meets both alike; the sums
of their steps' CPU times are compared, split into the steps that kept the
set's size and copied no row (follows, mostly) and the others.  Their exports must be equal at the end.

Run: ``python benchmarks/engine_lockstep.py REV [--n 100000]``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from topobench.mapping.policy import Policy

from engine import lockstep, walk
from engine_ab import ROOT, load, source_at


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rev", help="the commit whose topobench/mapping/fast.py is A (B is the working tree's)")
    ap.add_argument("--n", type=int, default=100_000)
    args = ap.parse_args()
    old = source_at(args.rev, "engine_lockstep")
    log = walk("paper-50-1.2:3", 3)
    with tempfile.TemporaryDirectory() as tmp:
        mods = [load("fast_a", old, Path(tmp)),
                load("fast_b", (ROOT / "topobench" / "mapping" / "fast.py").read_text(), Path(tmp))]
        engines = [m.FastEngine(Policy(n=args.n), log.observations[0].degree, None) for m in mods]
        totals = [[0.0, 0.0], [0.0, 0.0]]  # per engine: steps that kept the size and copied nothing, the others
        held = len(engines[0])
        for dts in lockstep(engines, log):
            follows = len(engines[0]) == held and engines[0].copies == 0  # (the two hold the same set)
            for k in (0, 1):
                totals[k][0 if follows else 1] += dts[k]
            held = len(engines[0])
        assert engines[0].export() == engines[1].export(), "the two engines disagree"
    (fa, oa), (fb, ob) = totals
    print(f"N={args.n} lock-step: {args.rev} {fa + oa:.3f} s (steps that kept the size and copied nothing "
          f"{fa:.3f}, others {oa:.3f}), working tree {fb + ob:.3f} s ({fb:.3f}, {ob:.3f}): "
          f"{(fa + oa) / (fb + ob):.3f}x")


if __name__ == "__main__":
    main()
