"""Where refute's failing trials lose the truth: its rank over time, from a replay.

    python plugins/topobench-refute/failures.py [RESULTS] [--entry refute] [--track T]

Each failing trial of the entry in RESULTS is run again in this process with the same
world, options and seed (``topobench.run`` gives the refereed result again), with the
harness's :class:`~topobench.harness.lineage.TrueLineage` following the walk beside it
(the strategy never sees it).  For each failure it prints the step at which the true map
left the held set, how many models were held then and how many of them had fewer
vertices than the truth, the truth's rank over the last steps before, and whether the
step that dropped it left by a pending gateway of the truth (an exploring step).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import topobench
from topobench.harness.lineage import TrueLineage, lineage_rank
from topobench.plugins import load_registry
from topobench.protocols import HALT

from topobench_refute import Refute, RefuteOptions

HERE = Path(__file__).parent


class Traced:
    def __init__(self, world, options: dict) -> None:
        self.s = Refute(RefuteOptions(**options))
        self.lin = TrueLineage(world)
        self.rows: list[tuple] = []

    def reset(self, seed: int) -> None:
        self.s.reset(seed)

    def act(self, obs, belief):
        hyps = [json.loads(json.dumps(h.model_dump())) for h in belief] if belief is not None else []
        truth = self.lin.export()
        rank = lineage_rank(truth, hyps)
        smaller = sum(1 for h in hyps if h["vertices"] < truth["vertices"])
        a = self.s.act(obs, belief)
        explores = False
        if a is not HALT:
            v, ref = truth["position"]
            port = (ref + a) % truth["degrees"][v]
            explores = [v, port] in truth["pending_ports"]
            self.lin.move(a)
        self.rows.append((len(self.rows), len(hyps), rank, smaller, truth["vertices"], explores))
        return a


def trace(rec: dict) -> dict:
    suite = load_registry().get("suite", rec["suite"]).create()
    world = suite[rec["world"]]
    t = Traced(world, rec["strategy_options"])
    r = topobench.run(world, t, rec["manager"], manager_options=rec["manager_options"], stop=rec["stop"],
                      seed=rec["seed"])
    drop = next((i for i, row in enumerate(t.rows) if row[2] is None), None)
    out = {"track": rec["track"], "suite": rec["suite"], "world": rec["world"], "status": r.status,
           "steps": r.steps, "replayed_solved": r.solved, "recorded_solved": rec["result"]["solved"]}
    if drop is not None:
        before = t.rows[max(0, drop - 6):drop]
        out.update(drop_step=drop, held_at_drop=t.rows[drop][1], smaller_at_drop=t.rows[drop][3],
                   truth_vertices=t.rows[drop][4], ranks_before=[(row[2], row[1]) for row in before],
                   dropped_by_exploring=before[-1][5] if before else None,
                   explored_before=sum(row[5] for row in t.rows[:drop]))
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    entry, track = "refute", None
    if "--entry" in args:
        i = args.index("--entry"); entry = args[i + 1]; del args[i:i + 2]
    if "--track" in args:
        i = args.index("--track"); track = args[i + 1]; del args[i:i + 2]
    path = Path(args[0]) if args else HERE / "results" / "beyond2.results.jsonl"
    recs = [json.loads(x) for x in path.read_text().splitlines()]
    for rec in recs:
        if rec["entry"] == entry and not rec["result"]["solved"] and (track is None or rec["track"] == track):
            if rec["result"]["status"] == "timeout":  # replaying it would take as long again
                print(json.dumps({"track": rec["track"], "suite": rec["suite"], "world": rec["world"],
                                  "status": "timeout", "steps": rec["result"]["steps"], "replayed": False}))
                continue
            print(json.dumps(trace(rec)), flush=True)
