"""Competition throughput (issue 5): wall time of ``compete standard``, and the
local pool vs Dask with 1 and 2 workers on the same trials.

Each configuration runs the whole standard competition into a fresh results
file (nothing skipped).

The referee/contestant boundary (issue 13), measured in one sitting on the
2 shared cores of the development machine (load average 10-18 from other
work, so absolute times are inflated; the ratio is the figure):
``topobench compete standard --workers 2`` from a cold start took 397.8 s
before (trials forked from one forkserver with every plugin preloaded) and
281.4 s after (refereed, each entry's contestant forked from its own zygote
in a bubblewrap sandbox) — 0.71x, with all 454 results identical.  Prints trials per second and ratios measured in this
one run.  Run: ``python benchmarks/compete.py [--limit K]`` (K: only the first
K trials of the plan, for a quicker look).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from topobench.competitions import load_competition
from topobench.harness.executors import run_tasks
from topobench.harness.isolation import Limits
from topobench.harness.catalog import discover, referee_registry
from topobench.harness.plan import plan, validation_requests
from topobench.harness.store import ResultsStore
from topobench.harness.compete import record_of


REG = None
BEFORE_S, AFTER_S = 397.8, 281.4  #: the one-sitting measurement in the docstring


def run(executor: str, workers: int, tasks, limits: Limits, scheduler: str | None = None) -> float:
    with tempfile.TemporaryDirectory() as d:
        store = ResultsStore(Path(d) / "r.jsonl")
        t0 = time.perf_counter()
        for task, result in run_tasks(executor, tasks, limits, workers, scheduler, reg=REG):
            store.append(record_of(task, result))
        return time.perf_counter() - t0


def dask_run(workers: int, tasks, limits: Limits) -> tuple[float, float]:
    """(startup incl. warming each worker's trial server, throughput run) in seconds."""
    from distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        run("dask", workers, tasks[: 4 * workers], limits, cluster.scheduler_address)
        startup = time.perf_counter() - t0
        return startup, run("dask", workers, tasks, limits, cluster.scheduler_address)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args()
    global REG
    comp = load_competition("standard")
    cat = discover(validation_requests(comp))
    REG = referee_registry(cat)
    tasks = plan(comp, cat)[: args.limit]
    limits = Limits(comp.time_limit_s, comp.memory_mb)
    print(f"standard competition: {len(tasks)} trials")
    times = {}
    cold = run("local", 2, tasks, limits)  # includes starting and warming the trial server once
    print(f"  local 2 worker(s), cold start: {cold:6.1f} s", flush=True)
    for executor, workers in [("local", 2), ("local", 1), ("dask", 1), ("dask", 2)]:
        if executor == "local":
            t = run(executor, workers, tasks, limits)
            extra = ""
        else:
            startup, t = dask_run(workers, tasks, limits)
            extra = f" (cluster start and warm-up {startup:.1f} s, not counted)"
        times[(executor, workers)] = t
        print(f"  {executor:5} {workers} worker(s): {t:6.1f} s, {len(tasks) / t:5.2f} trials/s{extra}", flush=True)
    base = times[("local", 2)]
    print(f"compete standard wall time, local pool, 2 workers: {cold:.1f} s from a cold start (goal <= 180 s)")
    print(f"local 2 vs 1 worker: {times[('local', 1)] / base:.2f}x; dask 2 vs 1: "
          f"{times[('dask', 1)] / times[('dask', 2)]:.2f}x")
    print(f"dask 2 workers vs local 2 workers: {times[('dask', 2)] / base:.2f}x the time (goal within 1.10)")
    print(f"referee/contestant boundary, measured once (see the docstring): compete standard {BEFORE_S:.1f} s "
          f"before, {AFTER_S:.1f} s after, {AFTER_S / BEFORE_S:.2f}x (goal <= 1.3x)")


if __name__ == "__main__":
    main()
