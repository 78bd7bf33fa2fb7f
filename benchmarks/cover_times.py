"""Steps to edge coverage of each built-in strategy on ``paper-10-1.6`` (issue 2).

Prints mean and median cover steps (no manager: coverage depends only on the
walk) beside the paper's Fig. 16 trend.  Run: ``python benchmarks/cover_times.py``.
"""

from __future__ import annotations

import statistics

from topobench.belief import EMPTY_BELIEF
from topobench.robot import Robot
from topobench.strategies import BFET, BFT, LBE
from topobench.suites import load_builtin_suite

CAP = 200_000


def cover_steps(world, strategy, seed: int) -> int:
    robot = Robot(world)
    strategy.reset(seed)
    obs = robot.observe()
    while not robot.covered and robot.steps < CAP:
        obs = robot.move(strategy.act(obs, EMPTY_BELIEF))
    return robot.edge_cover_step or CAP


def main() -> None:
    suite = load_builtin_suite("paper-10-1.6")
    rows = [("bft", BFT), ("bfet", BFET), ("lbe p=0.9", lambda: LBE(p=0.9)), ("lbe p=0.95", lambda: LBE(p=0.95)),
            ("lbe p=0.99", lambda: LBE(p=0.99))]
    print(f"steps to edge coverage on paper-10-1.6 ({len(suite)} worlds, seed = world index)")
    print(f"{'strategy':<12} {'mean':>9} {'median':>8} {'max':>8}")
    for name, make in rows:
        steps = [cover_steps(w, make(), i) for i, w in enumerate(suite.worlds)]
        print(f"{name:<12} {statistics.mean(steps):9.1f} {statistics.median(steps):8.0f} {max(steps):8d}")
    print("paper Fig. 16 trend: LBE's cover time grows steeply as p -> 1; BFET is the costliest deterministic one")


if __name__ == "__main__":
    main()
