"""The fast engine at a past commit against the working tree's, in one process (CPU time).

``benchmarks/engine.py`` measures against a frozen baseline; this compares two
versions of ``topobench/mapping/fast.py`` close together, to tell whether one
change helped.  Both are loaded as modules of the mapping package (their
relative imports resolve to this tree's ``policy`` and ``theta``), replay the
same log in turns (``engine.replay_with``), and the least CPU time of each is kept, so a burst of load
on the shared cores meets both; their exports must be equal.  On the
development machine the same command moved 20-40% within minutes while the
ratio of one interleaved run moved a few percent.

Run: ``python benchmarks/engine_ab.py REV [--n 1000] [--repeats 5] [--features WORLDS]``
(``--n 1`` replays a 5 000-step walk round a cycle: the per-step floor;
``--features 0,1`` the features log of ``paper-30-1.6`` worlds 0 and 1, as
figure 5 of ``engine.py``).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import topobench.mapping as mapping_pkg
from topobench.mapping.policy import Policy

from engine import replay_with, ring_log, walk

ROOT = Path(__file__).resolve().parent.parent


def load(name: str, source: str, folder: Path) -> ModuleType:
    """``source`` as the module ``topobench.mapping.NAME`` (its kernels compiled anew: no cache)."""
    path = folder / f"{name}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(f"{mapping_pkg.__name__}.{name}", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def source_at(rev: str, tool: str) -> str:
    """``topobench/mapping/fast.py`` as it was at commit ``rev`` (exits naming ``tool`` if git cannot say)."""
    old = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:topobench/mapping/fast.py"],
                         capture_output=True, text=True)
    if old.returncode != 0:
        sys.exit(f"{tool}: cannot read fast.py at {rev}: {old.stderr.strip()}")
    return old.stdout


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rev", help="the commit whose topobench/mapping/fast.py is A (B is the working tree's)")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--features", default="", help="paper-30-1.6 worlds, e.g. 0,1: features on (sigma 16, m 4)")
    args = ap.parse_args()
    old = source_at(args.rev, "engine_ab")
    with tempfile.TemporaryDirectory() as tmp:
        a = load("fast_a", old, Path(tmp))
        b = load("fast_b", (ROOT / "topobench" / "mapping" / "fast.py").read_text(), Path(tmp))
        if args.features:
            logs = [walk(f"paper-30-1.6:{i}", int(i), {"sigma": 16.0, "m": 4}) for i in args.features.split(",")]
            policy = Policy(n=args.n, use_features=True, omega=2.0)
        elif args.n == 1:
            logs = [ring_log()]
            policy = Policy(n=1)
        else:
            logs = [walk("paper-50-1.2:3", 3)]
            policy = Policy(n=args.n)
        warm = Policy(n=4, use_features=policy.use_features, omega=policy.omega)
        for mod in (a, b):
            replay_with(mod.FastEngine, warm, logs[0])  # compiled before anything is timed
        ta = tb = 0.0
        for log in logs:
            best_a = best_b = float("inf")
            for _ in range(args.repeats):
                t, ea, _, _ = replay_with(a.FastEngine, policy, log)
                best_a = min(best_a, t)
                t, eb, _, _ = replay_with(b.FastEngine, policy, log)
                best_b = min(best_b, t)
            assert ea.export() == eb.export(), "the two engines disagree"
            ta += best_a
            tb += best_b
    print(f"N={args.n}{' features ' + args.features if args.features else ''}: {args.rev} {ta:.3f} s, "
          f"working tree {tb:.3f} s CPU, least of {args.repeats} each: {ta / tb:.2f}x")


if __name__ == "__main__":
    main()
