"""Competition wall time: ``compete standard`` under 0.2.0 and under this tree
(issue 15), and, with ``--executors``, the local pool vs Dask with 1 and 2
workers on the same trials (issue 5).

Each configuration runs the whole standard competition into a fresh results
file (nothing skipped).  The 0.2.0 side is that version's own CLI, from a
detached worktree of the commit that made it (with its own venv, built on
first use in ``--baseline``, by default under the temporary folder); the two
trees alternate for ``--rounds`` rounds and the best of each is compared.
Run: ``python benchmarks/compete.py [--baseline DIR] [--rounds R] [--executors
[--limit K]]``.

Issue 15, measured on the 2 shared cores of the development machine (bwrap
sandbox, default 2 workers, 454 trials), each line one run of this script:

* before (``main`` at 0f5d07f, quiet machine): 0.2.0 33.8 s, this tree 32.1 s,
  0.95x.  Per trial: fork and greeting 14 ms, end 5 ms, the final blob 7 ms;
  per step, a socket round trip between two idle CPUs (167 us against 4.5 us
  on one CPU), so most of the time was neither side working.
* batches of 16 and each worker thread pinned with its contestants to a CPU
  (quiet): 0.2.0 31.3 s, this tree 22.8 s, 0.73x (a batch's next trial 1 ms
  instead of 20).  Two referee threads then took turns on the GIL: 136 us per
  step each against 57 us for one alone.
* referees in processes of their own, zygotes that warm only the kernels
  (1.35 -> 0.9 s to start), plugin-set affinity, cheaper steps (one
  Observation per degree, check_action without the ABC check: 67 -> 38 us per
  step) and the forkserver started during discovery, 3 rounds on a quiet
  machine: 0.2.0 31.3 / 31.1 / 30.5 s, this tree 14.1 / 13.9 / 14.5 s —
  0.45x (goal <= 0.5).  The same competition with ``--batch 1`` gives all 454
  records identical (wall time and peak RSS aside; per-trial peak RSS within
  3.5 MB).  With one CPU busy with other work, 0.2.0 suffers more (53.7 against
  18.5 s, 0.35x): its two trial processes share the remaining CPU.

Issue 13 (the referee/contestant boundary), one sitting under load average
10-18 from other work: ``compete standard --workers 2`` from a cold start
397.8 s before (trials forked from one forkserver with every plugin
preloaded), 281.4 s after (refereed, each entry's contestant forked from its
own zygote in a bubblewrap sandbox), 0.71x, all 454 results identical.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tomllib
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
BASELINE_VERSION = "0.2.0"
BASELINE_COMMIT = "48fdd316dda2fc717aa616304f8ca48c3c7e73f9"  #: the commit that made the version 0.2.0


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


def git_root() -> Path:
    return Path(subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=Path(__file__).parent, check=True,
                               capture_output=True, text=True).stdout.strip())


def baseline_tree(folder: Path) -> Path:
    """The ``topobench`` executable of the 0.2.0 tree in ``folder``, built there the
    first time (a detached git worktree at :data:`BASELINE_COMMIT` with its own
    venv, topobench and the two shipped plugins installed editable)."""
    exe = folder / ".venv" / "bin" / "topobench"
    if exe.exists():
        return exe
    root = git_root()
    if not folder.exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(folder), BASELINE_COMMIT], cwd=root, check=True)
    version = tomllib.loads((folder / "pyproject.toml").read_text())["project"]["version"]
    if version != BASELINE_VERSION:
        raise SystemExit(f"{folder} holds topobench {version}, not {BASELINE_VERSION}")
    subprocess.run([sys.executable, "-m", "venv", str(folder / ".venv")], check=True)
    pip = [str(folder / ".venv" / "bin" / "python"), "-m", "pip", "install", "-q"]
    subprocess.run([*pip, "-e", str(folder)], check=True)
    subprocess.run([*pip, "-e", str(folder / "plugins" / "topobench-randomwalk"),
                    "-e", str(folder / "plugins" / "topobench-infogain")], check=True)
    return exe


def timed_compete(cli: list[str], label: str, competition: str = "standard") -> tuple[float, int]:
    """Wall time and trial count of ``cli compete COMPETITION`` into a fresh results file
    (run in an empty folder, so nothing is skipped and no committed file changes).

    A one-step ``run`` first, not timed: it compiles or loads that tree's numba kernels,
    which a competition on a machine that has run topobench before never pays."""
    with tempfile.TemporaryDirectory(prefix=f"bench-{label}-") as d:
        env = {**os.environ, "COLUMNS": "200"}
        subprocess.run([*cli, "run", "--world", "ci-tiny:0", "--strategy", "lbe", "--manager", "hma",
                        "--stop", "steps:5"], cwd=d, env=env, check=True, capture_output=True)
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        subprocess.run([*cli, "compete", competition, "--results", "r.jsonl", "--out", "lb"], cwd=d, env=env,
                       check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        trials = len(ResultsStore(Path(d) / "r.jsonl"))
    print(f"  {label:>8}: compete standard {wall:6.1f} s, {trials} trials, {trials / wall:5.2f} trials/s "
          f"(load average {load:.1f} at the start)", flush=True)
    return wall, trials


def versus_baseline(folder: Path, rounds: int) -> None:
    """``compete standard`` wall time under 0.2.0 and under this tree, and their ratio (issue 15).

    The two alternate for ``rounds`` rounds and the best time of each is compared:
    on a shared machine the least disturbed run is the closest to the tree's own cost.
    Both run 0.2.0's ``standard`` competition file (454 trials), so the work is the
    same: this tree's own ``standard`` has since grown (refute, 531 trials)."""
    old = baseline_tree(folder)
    same = str(folder / "topobench" / "competitions" / "standard.json")
    print(f"compete standard, each tree's own CLI, fresh results, default workers ({os.cpu_count()} CPUs), "
          f"{rounds} round(s):")
    times: dict[str, list[float]] = {BASELINE_VERSION: [], "this": []}
    for _ in range(rounds):
        old_s, old_n = timed_compete([str(old)], BASELINE_VERSION, same)
        new_s, new_n = timed_compete([sys.executable, "-m", "topobench"], "this", same)
        if old_n != new_n:
            raise SystemExit(f"the two trees ran different trial counts ({old_n} vs {new_n}): not comparable")
        times[BASELINE_VERSION].append(old_s)
        times["this"].append(new_s)
    best_old, best_new = min(times[BASELINE_VERSION]), min(times["this"])
    print(f"best: {BASELINE_VERSION} {best_old:.1f} s, this tree {best_new:.1f} s; "
          f"this tree vs {BASELINE_VERSION}: {best_new / best_old:.2f}x the wall time (goal <= 0.5)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=int, default=None, help="executors: only the first K trials of the plan")
    ap.add_argument("--baseline", type=Path, default=Path(tempfile.gettempdir()) / f"topobench-{BASELINE_VERSION}",
                    help=f"the {BASELINE_VERSION} tree (built there with its venv when missing)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating runs of each tree (the best counts)")
    ap.add_argument("--executors", action="store_true",
                    help="also time the local pool and Dask with 1 and 2 workers on the same trials")
    args = ap.parse_args()
    versus_baseline(args.baseline, args.rounds)
    if args.executors:
        executors(args.limit)


def executors(limit: int | None) -> None:
    global REG
    comp = load_competition("standard")
    cat = discover(validation_requests(comp))
    REG = referee_registry(cat)
    tasks = plan(comp, cat)[: limit]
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
