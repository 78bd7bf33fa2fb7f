"""Refute's failing walks beside LBE's walks on the same worlds, from failures.py's series.

    python plugins/topobench-refute/versus_lbe.py REFUTE.jsonl LBE.jsonl [...]

REFUTE.jsonl: failures.py --series for refute's failing trials; LBE.jsonl (one or more):
failures.py --entry lbe --series for LBE's trials of the same worlds (failing ones, and
with --all --worlds the others).  Both ran with the board's trial seed of each world, and
refute's opening is LBE's rule with the same seeded generator, so the two walks agree up to
the end of the opening; this prints per world whether they did (same truth rank and held
count at every opening step), refute's drop step, the truth's rank when the opening ended,
how many steps explored (left by a pending gateway of the truth) in the opening and from
its end to the drop, and the same counts for LBE's walk over the same steps and up to
step 200 (the rank series of a --trace-steps 200 replay ends there), and which rule of
refute chose its exploring steps after the opening (failures.py's branch series).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(refute_path: Path, lbe_paths: list[Path]) -> None:
    ours = [json.loads(x) for x in refute_path.read_text().splitlines()]
    lbe = {}
    for p in lbe_paths:
        for x in p.read_text().splitlines():
            d = json.loads(x)
            lbe[d["world"]] = d
    print("| world | LBE solved | same walk as LBE in the opening | refute: truth dropped at step | "
          "truth's rank (held) at the opening's end | steps that explored: opening, end to drop | "
          "LBE: truth dropped at step | LBE over the same steps after the opening: explored, worst rank (held) | "
          "LBE from the opening's end to step 200: explored, worst rank (held) | "
          "refute's exploring steps after the opening, by rule |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for d in sorted(ours, key=lambda d: d["world"]):
        w = d["world"]
        o = d["opening_series"]
        k = max((i + 1 for i, x in enumerate(o) if x), default=0)  # the step the opening ended
        if sum(o) != k:
            print(f"<!-- world {w}: the opening was not one run of steps ({sum(o)} of the first {k}) -->")
        D = d.get("drop_step")
        e = d["explores_series"]
        b = lbe.get(w)
        if b is None:
            continue
        n = min(k, len(b["rank_series"]))
        same = (d["rank_series"][:n] == b["rank_series"][:n] and d["held_series"][:n] == b["held_series"][:n]
                and e[:n] == b["explores_series"][:n])
        at_end = f"{d['rank_series'][k]} ({d['held_series'][k]})" if D is not None and D > k else "-"
        ex = f"{sum(e[:min(k, D or k)])}, {sum(e[k:D]) if D is not None and D > k else '-'}"
        bdrop = b.get("drop_step", "kept")
        if D is not None and D > k:
            br = b["rank_series"][k:D + 1]; bh = b["held_series"][k:D + 1]
            worst = max(range(len(br)), key=lambda i: (br[i] is None, br[i] or 0))
            bafter = f"{sum(b['explores_series'][k:D])}, {br[worst]} ({bh[worst]})"
            br = b["rank_series"][k:200]; bh = b["held_series"][k:200]
            worst = max(range(len(br)), key=lambda i: (br[i] is None, br[i] or 0))
            b200 = f"{sum(b['explores_series'][k:200])}, {br[worst]} ({bh[worst]})"
            br_ = d.get("branch_series")
            rules: dict[str, int] = {}
            if br_ is not None:
                for i in range(k, D):
                    if e[i]:
                        rules[br_[i]] = rules.get(br_[i], 0) + 1
            by_rule = ", ".join(f"{r} {c}" for r, c in sorted(rules.items())) if br_ is not None else "-"
        else:
            bafter = b200 = by_rule = "-"
        print(f"| {w} | {'yes' if b['recorded_solved'] else 'no'} | {'yes' if same else 'no'} (first {n} steps) | "
              f"{D} | {at_end} | {ex} | {bdrop} | {bafter} | {b200} | {by_rule} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]])
