"""Where refute's failing trials lose the truth: its rank over time, from a replay.

    python plugins/topobench-refute/failures.py [RESULTS] [--entry refute] [--version V]
        [--track T] [--suite S] [--worlds 0,2,...] [--all] [--trace-steps K] [--series]

Each failing trial of the entry in RESULTS (optionally only its rows of plugin version V,
of track T, of suite S) is run again in this process with the same world, options and
seed (``topobench.run`` gives the refereed result again), with the harness's
:class:`~topobench.harness.lineage.TrueLineage` following the walk beside it (the strategy
never sees it).  For each failure it prints one JSON line: the step at which the true map
left the held set, how many models were held then and how many of them had fewer
vertices than the truth, the truth's rank over the last steps before, and whether the
step that dropped it left by a pending gateway of the truth (an exploring step); if the
truth was never dropped, its rank and the held count at the last step instead.  For a
``refute`` entry it also says how many of the steps before the drop were LBE moves of the
opening (``opening_moves_before_drop``), whether the drop came during the opening, and
the mean degree observed by then (the ``dense`` gate).  ``--series`` adds, at every step,
the truth's rank (null once dropped), the held count, whether the step explored (left by a
pending gateway of the truth) and, for refute, whether it was an opening move and which
rule of ``Refute.decide`` chose it (the strategy's own ``rule``).  Any
strategy of the registry can be replayed (``--entry lbe``).  ``--worlds`` keeps only
those worlds; ``--all`` replays solved trials too (to compare a walk that kept the truth);
``--trace-steps K`` ranks the truth only over the first K steps (the rest of the replay
still runs, so the result is still checked; later ranks are null, so a drop after K is
not seen).
"""

from __future__ import annotations

import json
import sys
from importlib.metadata import version as _version
from pathlib import Path

import topobench
from topobench.harness.lineage import TrueLineage, lineage_rank
from topobench.plugins import load_registry
from topobench.protocols import HALT

from topobench_refute import Refute, RefuteOptions

HERE = Path(__file__).parent


REFUTE_VERSION = _version("topobench-refute")


class Traced:
    def __init__(self, world, strategy: str, options: dict, trace_steps: int | None = None) -> None:
        self.s = Refute(RefuteOptions(**options)) if strategy == "refute" else \
            load_registry().get("strategy", strategy).create(options)
        self.lin = TrueLineage(world)
        self.rows: list[tuple] = []
        self.dropped = False
        self.trace_steps = trace_steps
        self.opening: list[bool] = []  # refute only: was this step an LBE move of the opening
        self.degree: list[float] = []  # refute only: mean degree observed up to this step
        self.branch: list[str] = []  # refute only: the rule that chose the move (Refute.rule)

    def reset(self, seed: int) -> None:
        self.s.reset(seed)

    def act(self, obs, belief):
        truth = self.lin.export()
        if self.trace_steps is not None and len(self.rows) >= self.trace_steps:
            hyps, rank, smaller = range(len(belief) if belief is not None else 0), None, None
        elif self.dropped:  # the truth's lineage never comes back once pruned: count only
            views = list(belief) if belief is not None else []
            hyps, rank = views, None
            smaller = sum(1 for h in views if h.vertices < truth["vertices"])
        else:
            hyps = [json.loads(json.dumps(h.model_dump())) for h in belief] if belief is not None else []
            rank = lineage_rank(truth, hyps)
            smaller = sum(1 for h in hyps if h["vertices"] < truth["vertices"])
            self.dropped = rank is None and bool(self.rows)
        a = self.s.act(obs, belief)
        if isinstance(self.s, Refute):
            self.branch.append(self.s.rule)  # the rule of Refute.decide that chose the move
            self.opening.append(self.s.rule == "opening")
            self.degree.append(self.s._mean_degree())
        explores = False
        if a is not HALT:
            v, ref = truth["position"]
            port = (ref + a) % truth["degrees"][v]
            explores = [v, port] in truth["pending_ports"]
            self.lin.move(a)
        self.rows.append((len(self.rows), len(hyps), rank, smaller, truth["vertices"], explores))
        return a


def trace(rec: dict, series: bool = False, trace_steps: int | None = None) -> dict:
    suite = load_registry().get("suite", rec["suite"]).create()
    world = suite[rec["world"]]
    t = Traced(world, rec["strategy"], rec["strategy_options"], trace_steps)
    r = topobench.run(world, t, rec["manager"], manager_options=rec["manager_options"], stop=rec["stop"],
                      seed=rec["seed"])
    traced = t.rows[:trace_steps] if trace_steps is not None else t.rows
    drop = next((i for i, row in enumerate(traced) if row[2] is None), None)
    out = {"entry": rec["entry"], "version": rec.get("plugin_version"), "track": rec["track"],
           "suite": rec["suite"], "world": rec["world"], "status": r.status, "steps": r.steps,
           "recorded_status": rec["result"]["status"], "recorded_steps": rec["result"]["steps"],
           "replayed_solved": r.solved, "recorded_solved": rec["result"]["solved"],
           "replayed_top_equivalent": r.top_equivalent, "recorded_top_equivalent": rec["result"]["top_equivalent"]}
    if drop is not None:
        before = t.rows[max(0, drop - 6):drop]
        out.update(drop_step=drop, held_at_drop=t.rows[drop][1], smaller_at_drop=t.rows[drop][3],
                   truth_vertices=t.rows[drop][4], ranks_before=[(row[2], row[1]) for row in before],
                   dropped_by_exploring=before[-1][5] if before else None,
                   explored_before=sum(row[5] for row in t.rows[:drop]))
        if t.opening:
            out.update(opening_moves_before_drop=sum(t.opening[:drop]), drop_in_opening=t.opening[drop - 1] if drop else False,
                       mean_degree_at_drop=round(t.degree[drop - 1], 3) if drop else None)
    elif traced:
        last = traced[-1]
        out.update(final_rank=last[2], final_held=last[1], final_smaller=last[3], truth_vertices=last[4])
        if t.opening:
            out.update(opening_moves=sum(t.opening))
    if series:
        out.update(rank_series=[row[2] for row in t.rows], held_series=[row[1] for row in t.rows],
                   explores_series=[int(row[5]) for row in t.rows])
        if t.opening:
            out.update(opening_series=[int(x) for x in t.opening], branch_series=t.branch)
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    entry, track, suite, version = "refute", None, None, None
    series, every = "--series" in args, "--all" in args
    for flag in ("--series", "--all"):
        if flag in args:
            args.remove(flag)
    worlds = trace_steps = None
    if "--worlds" in args:
        i = args.index("--worlds"); worlds = {int(w) for w in args[i + 1].split(",")}; del args[i:i + 2]
    if "--trace-steps" in args:
        i = args.index("--trace-steps"); trace_steps = int(args[i + 1]); del args[i:i + 2]
    if "--entry" in args:
        i = args.index("--entry"); entry = args[i + 1]; del args[i:i + 2]
    if "--track" in args:
        i = args.index("--track"); track = args[i + 1]; del args[i:i + 2]
    if "--suite" in args:
        i = args.index("--suite"); suite = args[i + 1]; del args[i:i + 2]
    if "--version" in args:
        i = args.index("--version"); version = args[i + 1]; del args[i:i + 2]
    path = Path(args[0]) if args else HERE / "results" / "beyond2.results.jsonl"
    recs = [json.loads(x) for x in path.read_text().splitlines()]
    for rec in recs:
        if (rec["entry"] == entry and (every or not rec["result"]["solved"])
                and (track is None or rec["track"] == track) and (worlds is None or rec["world"] in worlds)
                and (suite is None or rec["suite"] == suite)
                and (version is None or rec.get("plugin_version") == version)):
            if rec["strategy"] == "refute" and rec.get("plugin_version") != REFUTE_VERSION:
                # another version's walk: the installed strategy would not reproduce it
                print(json.dumps({"track": rec["track"], "suite": rec["suite"], "world": rec["world"],
                                  "status": rec["result"]["status"], "steps": rec["result"]["steps"], "replayed": False,
                                  "reason": f"recorded with refute {rec.get('plugin_version')}, installed {REFUTE_VERSION}"}))
                continue
            if rec["result"]["status"] == "timeout":  # replaying it would take as long again
                print(json.dumps({"track": rec["track"], "suite": rec["suite"], "world": rec["world"],
                                  "status": "timeout", "steps": rec["result"]["steps"], "replayed": False}))
                continue
            print(json.dumps(trace(rec, series, trace_steps)), flush=True)
