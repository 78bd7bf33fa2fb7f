"""Start-up cost of a sandbox: ``python -c pass`` launched and waited for.

Prints, per way of starting it (a plain ``subprocess``, the ``process``
sandbox, the ``bwrap`` sandbox when available), the mean wall time and the mean
CPU time (launcher plus children, user + system) of one start, and each
sandbox's ratios to the plain start.  The numba cache is primed first, so the
one-off compile is not counted.  bwrap's outer process exits without reaping
the namespace's pid 1 (which did the mount set-up and reaped the command), so
this script makes itself a child subreaper (Linux) and reaps it: without that
the CPU of everything inside the namespace would be missing.

Run: ``python benchmarks/sandbox.py [--repeats N]`` (default 20).
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

from topobench.harness import sandbox

ARGV = [sys.executable, "-c", "pass"]


def cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def become_subreaper() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    PR_SET_CHILD_SUBREAPER = 36
    return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0


def reap_orphans() -> None:
    """Wait for every child left (orphans handed to this subreaper), so their CPU counts."""
    while True:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


def measure(start: Callable[[], None], repeats: int) -> tuple[float, float]:
    start()  # warm the page cache and any lazy set-up
    wall0, cpu0 = time.perf_counter(), cpu_s()
    for _ in range(repeats):
        start()
    return (time.perf_counter() - wall0) / repeats, (cpu_s() - cpu0) / repeats


def plain() -> None:
    subprocess.run(ARGV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, check=True)


def sandboxed(mode: str, out: str) -> Callable[[], None]:
    spec = sandbox.SandboxSpec(mode, memory_mb=512)

    def start() -> None:
        box = sandbox.launch(ARGV, spec, env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")}, output_path=out)
        if box.wait(60) != 0:
            raise SystemExit(f"{mode}: python -c pass failed: {open(out).read()}")
        reap_orphans()

    return start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    modes = [m for m in ("process", "bwrap") if m in sandbox.available()]
    if not become_subreaper() and "bwrap" in modes:
        print("(cannot become a subreaper: bwrap's CPU inside the namespace is not counted)")
    if "bwrap" in modes:
        sandbox.prime_numba_cache(sys.executable)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out")
        rows = [("plain subprocess", *measure(plain, args.repeats))]
        rows += [(f"sandbox {m}", *measure(sandboxed(m, out), args.repeats)) for m in modes]
    base_wall, base_cpu = rows[0][1], rows[0][2]
    print(f"launch + wait of `python -c pass`, mean of {args.repeats}")
    print(f"{'':18} {'wall ms':>8} {'cpu ms':>8} {'wall x':>7} {'cpu x':>7}")
    for name, wall, cpu in rows:
        print(f"{name:18} {wall * 1e3:8.1f} {cpu * 1e3:8.1f} {wall / base_wall:7.2f} {cpu / base_cpu:7.2f}")
    if "bwrap" not in modes:
        print(f"(bwrap not measured: {sandbox._bwrap_problem()})")


if __name__ == "__main__":
    main()
