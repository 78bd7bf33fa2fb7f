"""In-process development runs of refute (or any registered strategy), outside the board.

    python plugins/topobench-refute/dev_runs.py SUITE FIRST END SEED_BASE [OPTIONS] [STOP] [STRATEGY]

Runs worlds FIRST..END-1 of SUITE, world ``w`` with trial seed ``SEED_BASE + w``, HMA N = 100,
to STOP (default ``cover:20000``), on two processes, and prints one JSON line: how many were
solved and top-equivalent, the median steps, and which worlds failed.  OPTIONS is
``key=value,key=value`` (e.g. ``rivals=0``).  Development seeds are kept apart from the
board's (the board's trial seeds come from its competition seed), so a rule tuned here is
measured on the board afresh.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import statistics
import sys
from typing import Any

import topobench
from topobench.plugins import load_registry

from topobench_refute import Refute, RefuteOptions


def parse(text: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kv in filter(None, text.split(",")):
        k, v = kv.split("=", 1)
        for cast in (int, float):
            try:
                out[k] = cast(v)
                break
            except ValueError:
                continue
        else:
            out[k] = {"true": True, "false": False}.get(v, v)
    return out


def one(job: tuple[str, int, int, dict[str, Any], str, str]) -> dict[str, Any]:
    suite, w, seed, opts, stop, strategy = job
    world = load_registry().get("suite", suite).create()[w]
    s = Refute(RefuteOptions(**opts)) if strategy == "refute" else load_registry().get("strategy", strategy).create(opts)
    r = topobench.run(world, s, "hma", manager_options={"n": 100}, stop=stop, seed=seed)
    return {"w": w, "solved": r.solved, "top": bool(r.top_equivalent), "steps": r.steps}


if __name__ == "__main__":
    suite, first, end, base = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    opts = parse(sys.argv[5] if len(sys.argv) > 5 else "")
    stop = sys.argv[6] if len(sys.argv) > 6 else "cover:20000"
    strategy = sys.argv[7] if len(sys.argv) > 7 else "refute"
    jobs = [(suite, w, base + w, opts, stop, strategy) for w in range(first, end)]
    with mp.Pool(2) as pool:
        res = pool.map(one, jobs, chunksize=1)
    print(json.dumps({"suite": suite, "worlds": [first, end], "seed_base": base, "strategy": strategy,
                      "options": opts, "n": len(res), "solved": sum(r["solved"] for r in res),
                      "top_equivalent": sum(r["top"] for r in res),
                      "median_steps": statistics.median(r["steps"] for r in res),
                      "not_top_equivalent": [r["w"] for r in res if not r["top"]],
                      "not_solved": [r["w"] for r in res if not r["solved"]]}))
