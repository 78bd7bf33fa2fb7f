"""World loading is linear in the ports (issue 13): a star's load time per leaf.

The loader's port check used to recount a neighbour's rotation for every edge,
quadratic in the degree (21.8 s for a 20 000-leaf star).  This prints the CPU
time to load stars of growing size from a world file and the ratio of time per
leaf against the smallest: a quadratic check grows it with the leaves (25x from
4 000 to 100 000); the linear one stays within a small factor (allocation and
the garbage collector; about 2x on the machine of 0.2.0).

Run: ``python benchmarks/world_loading.py [--leaves 4000 20000 100000]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from topobench.worlds.io import load_world


def cpu_seconds_to_load(leaves: int, folder: Path) -> float:
    p = folder / f"star-{leaves}.json"
    p.write_text(json.dumps({"name": "star", "rotation": [list(range(1, leaves + 1))] + [[0]] * leaves}))
    t0 = time.process_time()
    world = load_world(p)
    elapsed = time.process_time() - t0
    assert world.degree(0) == leaves
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--leaves", type=int, nargs="+", default=[4000, 20000, 100000])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        rows = [(n, cpu_seconds_to_load(n, Path(d))) for n in args.leaves]
    base = rows[0][1] / rows[0][0]
    print(f"{'leaves':>8} {'CPU s':>8} {'per-leaf ratio':>15}")
    for n, s in rows:
        print(f"{n:>8} {s:>8.3f} {s / n / base:>15.2f}")


if __name__ == "__main__":
    main()
