"""Paired comparison of the beyond2 board's entries against LBE, and the steps plot.

    python plugins/topobench-refute/compare.py [RESULTS ...] [--version ENTRY=V ...] [--plot OUT.png]

Several RESULTS files are read together; ``--version refute=0.2.0`` keeps only the rows of
entry ``refute`` whose plugin version is 0.2.0 (the other entries' rows are kept as they
are).  A (track, suite, entry, world) given twice is an error.

For each track and suite: the fraction solved and top-equivalent per entry with a 95%
percentile-bootstrap interval over worlds, the median steps with its bootstrap interval,
and for every entry against LBE the paired difference (entry minus LBE, one pair per world)
with a 95% bootstrap interval of the mean difference (scipy.stats.bootstrap, paired:
worlds are resampled, both entries' outcomes on a world move together; seeded).  Prints
markdown.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import bootstrap

HERE = Path(__file__).parent
BASE = "lbe"


def load(paths: Path | list[Path], versions: dict[str, str] | None = None) -> dict:
    out: dict = {}
    versions = versions or {}
    lines = [line for path in ([paths] if isinstance(paths, Path) else paths)
             for line in path.read_text().splitlines()]
    for line in lines:
        r = json.loads(line)
        if r["entry"] in versions and r.get("plugin_version") != versions[r["entry"]]:
            continue
        if r["world"] in out.get((r["track"], r["suite"]), {}).get(r["entry"], {}):
            raise SystemExit(f"{r['entry']} {r['track']} {r['suite']} world {r['world']} given twice "
                             "(keep one version with --version ENTRY=V)")
        res = r["result"]
        steps = res["steps"] if r["track"] == "halting" else (res["cover_step"] if res["cover_step"] is not None else res["steps"])
        out.setdefault((r["track"], r["suite"]), {}).setdefault(r["entry"], {})[r["world"]] = (
            bool(res["solved"]), bool(res["top_equivalent"]), steps, res["status"], bool(res["halted"]))
    return out


def ci(x: np.ndarray, stat=np.mean) -> tuple[float, float]:
    if np.all(x == x[0]):
        return float(stat(x)), float(stat(x))
    r = bootstrap((x,), stat, confidence_level=0.95, n_resamples=4000, method="percentile",
                  random_state=np.random.default_rng(18))
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    d = a.astype(float) - b.astype(float)
    if np.all(d == d[0]):
        return float(d.mean()), float(d[0]), float(d[0])
    r = bootstrap((a.astype(float), b.astype(float)), lambda x, y: np.mean(x - y), paired=True,
                  confidence_level=0.95, n_resamples=4000, method="percentile",
                  random_state=np.random.default_rng(18))
    return float(d.mean()), float(r.confidence_interval.low), float(r.confidence_interval.high)


def table(data: dict) -> str:
    lines = ["| track | suite | entry | worlds | solved [95%] | Δ solved vs LBE [95%] | top-eq [95%] | "
             "Δ top-eq vs LBE [95%] | median steps [95%] | ≤ 1/5 LBE | halted | failures |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (track, suite), by in sorted(data.items()):
        worlds = sorted(set.intersection(*(set(v) for v in by.values())))
        base = by.get(BASE)
        for entry in sorted(by, key=lambda e: (e != BASE, e)):
            rows = [by[entry][w] for w in worlds]
            s = np.array([r[0] for r in rows]); t = np.array([r[1] for r in rows])
            st = np.array([r[2] for r in rows], dtype=float)
            med = float(np.median(st)); mlo, mhi = ci(st, np.median)
            slo, shi = ci(s.astype(float)); tlo, thi = ci(t.astype(float))
            fails = {}
            for r in rows:
                if r[3] != "ok":
                    fails[r[3]] = fails.get(r[3], 0) + 1
            if base is not None and entry != BASE:
                b = [base[w] for w in worlds]
                ds = paired(s, np.array([r[0] for r in b])); dt = paired(t, np.array([r[1] for r in b]))
                bmed = float(np.median([r[2] for r in b]))
                dsol = f"{ds[0]:+.2f} [{ds[1]:+.2f}, {ds[2]:+.2f}]"
                dtop = f"{dt[0]:+.2f} [{dt[1]:+.2f}, {dt[2]:+.2f}]"
                fifth = "yes" if med <= bmed / 5 else "no"
            else:
                dsol = dtop = fifth = "-"
            lines.append(f"| {track} | {suite} | {entry} | {len(worlds)} | {s.mean():.2f} [{slo:.2f}, {shi:.2f}] | {dsol} | "
                         f"{t.mean():.2f} [{tlo:.2f}, {thi:.2f}] | {dtop} | {med:.0f} [{mlo:.0f}, {mhi:.0f}] | {fifth} | "
                         f"{np.mean([r[4] for r in rows]):.2f} | "
                         f"{', '.join(f'{k} {v}' for k, v in sorted(fails.items())) or '-'} |")
    return "\n".join(lines)


def plot(data: dict, out: Path, versions: dict[str, str] | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted(data)
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6), sharey=True)
    for ax, key in zip(np.atleast_1d(axes), keys):
        by = data[key]
        for entry in sorted(by, key=lambda e: (e != BASE, e)):
            st = np.sort([r[2] for r in by[entry].values()])
            ax.step(st, np.arange(1, len(st) + 1) / len(st), where="post", label=entry + (f" {versions[entry]}" if versions and entry in versions else ""))
        ax.set_xscale("log")
        ax.set_title(f"{key[0]}: {key[1]}", fontsize=9)
        ax.set_xlabel("steps" + (" (to HALT, cap 5000)" if key[0] == "halting" else " to edge coverage"))
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("fraction of worlds")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    args = sys.argv[1:]
    out = None
    if "--plot" in args:
        i = args.index("--plot"); out = Path(args[i + 1]); del args[i:i + 2]
    versions = {}
    while "--version" in args:
        i = args.index("--version"); k, _, v = args[i + 1].partition("="); versions[k] = v; del args[i:i + 2]
    paths = [Path(a) for a in args] or [HERE / "results" / "beyond2.results.jsonl"]
    data = load(paths, versions)
    print(table(data))
    if out is not None:
        plot(data, out, versions)
