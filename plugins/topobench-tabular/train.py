"""Find the tabular policy by random search in the Gymnasium environment; write it into the package.

    python plugins/topobench-tabular/train.py     # rewrites topobench_tabular/params.json (read at run time)

The search is deliberately cheap (seconds, no learning library): ``--candidates``
random tables (a rule per state, ``patience``, ``epsilon``; see
``topobench_tabular``), then as many mutations of the best so far (one rule
or one number changed), each scored by its mean return with the default
reward over a few episodes.  It trains on ``paper-10-1.4`` worlds under the
halt rule, so the ``halting`` track's ``paper-10-1.6`` worlds stay unseen.
Everything is seeded: the same arguments write the same ``params.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import topobench.gym as tg
from topobench_tabular import PARAMS_FILE, RULES, STATES, TabularPolicy

WORLDS = [f"paper-10-1.4:{i}" for i in range(4)]
ENV = {"manager": "hma", "manager_options": {"n": 100}, "stop": "halt:300"}


def sample(rng: np.random.Generator) -> dict[str, Any]:
    return {"table": {s: RULES[int(rng.integers(len(RULES)))] for s in STATES},
            "patience": round(float(rng.uniform(0.0, 6.0)), 2), "epsilon": round(float(rng.uniform(0.0, 0.3)), 3)}


def mutate(params: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    new = {"table": dict(params["table"]), "patience": params["patience"], "epsilon": params["epsilon"]}
    what = int(rng.integers(3))
    if what == 0:
        new["table"][STATES[int(rng.integers(len(STATES)))]] = RULES[int(rng.integers(len(RULES)))]
    elif what == 1:
        new["patience"] = round(float(np.clip(new["patience"] + rng.normal(0, 1.0), 0.0, 8.0)), 2)
    else:
        new["epsilon"] = round(float(np.clip(new["epsilon"] + rng.normal(0, 0.05), 0.0, 0.5)), 3)
    return new


def evaluate(params: dict[str, Any], env: tg.TopoMapEnv, seeds: list[int]) -> float:
    """Mean return over the environment's worlds and ``seeds`` (fixed episode seeds: common random numbers)."""
    returns = [tg.run_episode(env, TabularPolicy(params), seed=s, options={"world": w})[0]
               for w in env.worlds for s in seeds]
    return float(np.mean(returns))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=16, help="random tables, then as many mutations")
    ap.add_argument("--episodes", type=int, default=2, help="seeds per world for each evaluation")
    ap.add_argument("--worlds", type=int, default=len(WORLDS), help="train on the first this many worlds")
    ap.add_argument("--seed", type=int, default=0, help="the search's own seed")
    ap.add_argument("--out", type=Path, default=PARAMS_FILE, help="where the parameters go")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    env = tg.TopoMapEnv(world=WORLDS[: args.worlds], **ENV)
    seeds = list(range(args.episodes))
    t0 = time.perf_counter()
    best, best_score = None, -np.inf
    for i in range(2 * args.candidates):
        cand = sample(rng) if i < args.candidates or best is None else mutate(best, rng)
        score = evaluate(cand, env, seeds)
        if score > best_score:
            best, best_score = cand, score
            print(f"candidate {i}: mean return {score:.1f}", file=sys.stderr)
    assert best is not None
    out = {**best, "mean_return": round(best_score, 2),
           "trained": {"worlds": env.worlds, **ENV, "episodes": args.episodes, "candidates": args.candidates,
                       "seed": args.seed, "reward": "default"}}
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out} (mean return {best_score:.1f}) in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
