"""The README's failure table and counts, from failures.py's output.

    python plugins/topobench-refute/failures_table.py FAILURES.jsonl [...]

One markdown row per replayed trial (in file order), then a summary: how many replays
reproduced the recorded result, how many lost the truth (during the opening, after it, or
never), the range of drop steps, and how many were dropped by an exploring step.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def row(d: dict) -> str:
    ok = "yes" if (d["replayed_solved"], d["status"], d["steps"]) == \
        (d["recorded_solved"], d["recorded_status"], d["recorded_steps"]) else "**no**"
    head = f"| {d['track']} | {d['suite']} | {d['world']} | {d['status']}, {d['steps']} | {ok} |"
    if d.get("replayed") is False:
        return head + " (not replayed) | | | | | | |"
    if "drop_step" not in d:
        opening = d.get("opening_moves", "-")
        return head + (f" kept (rank {d['final_rank']} of {d['final_held']} at the end) | {opening} | - | - | - | - | - |")
    ranks = ", ".join(f"{r} ({h})" for r, h in d["ranks_before"])
    opening = d.get("opening_moves_before_drop", "-")
    when = "-" if "drop_in_opening" not in d else ("yes" if d["drop_in_opening"] else
                                                   "no" if d["opening_moves_before_drop"] else "no opening")
    explored = "yes" if d["dropped_by_exploring"] else "no"
    return head + (f" {d['drop_step']} | {opening} ({when}) | {d['held_at_drop']} | {d['smaller_at_drop']} | "
                   f"{ranks} | {explored} | {d['explored_before']} |")


HEADER = ("| track | suite | world | status, steps | replay = record | truth dropped at step | "
          "opening moves before (was the dropping move one) | held | held with fewer vertices | "
          "truth's rank over the 6 steps before (held) | dropping step explored | steps that explored before |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def summary(ds: list[dict]) -> str:
    rep = [d for d in ds if d.get("replayed") is not False]
    same = sum((d["replayed_solved"], d["status"], d["steps"]) == (d["recorded_solved"], d["recorded_status"],
                                                                   d["recorded_steps"]) for d in rep)
    dropped = [d for d in rep if "drop_step" in d]
    inside = [d for d in dropped if d.get("drop_in_opening")]
    after = [d for d in dropped if d.get("drop_in_opening") is False and d.get("opening_moves_before_drop", 0) > 0]
    none = [d for d in dropped if d.get("opening_moves_before_drop", None) == 0]
    steps = sorted(d["drop_step"] for d in dropped)
    return (f"replayed {len(rep)} of {len(ds)}, reproduced {same}; truth dropped in {len(dropped)} "
            f"(by an opening move {len(inside)}, by another move after opening moves {len(after)}, "
            f"with no opening move {len(none)}), "
            f"kept {len(rep) - len(dropped)}; drop steps {steps}; "
            f"dropped by an exploring step {sum(bool(d['dropped_by_exploring']) for d in dropped)}; "
            f"held at drop {sorted(d['held_at_drop'] for d in dropped)}")


if __name__ == "__main__":
    ds = [json.loads(x) for p in sys.argv[1:] for x in Path(p).read_text().splitlines()]
    print(HEADER)
    for d in ds:
        print(row(d))
    print()
    print(summary(ds))
