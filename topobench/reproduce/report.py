"""Running reproduction experiments and writing ``leaderboards/paper-reproduction.md``."""

from __future__ import annotations

import statistics
from collections import defaultdict
from pathlib import Path
from typing import Any

from rich.console import Console

from ..harness.compete import run_with_progress
from ..harness.isolation import Limits
from ..harness.store import ResultsStore
from ..leaderboard import environment, solved_ci
from . import EXPERIMENTS, Experiment, tasks_of

LIMITS = Limits(time_limit_s=900, memory_mb=3072)


def run_experiment(exp: Experiment, quick: bool, results_dir: Path, console: Console, executor: str = "local",
                   workers: int | None = None, scheduler: str | None = None) -> list[dict[str, Any]]:
    """Run what the store lacks; return this experiment's records (resumable)."""
    tasks = tasks_of(exp, quick)
    store = ResultsStore(results_dir / f"{exp.name}{'-quick' if quick else ''}.jsonl")
    todo = [t for t in tasks if t.key not in store]
    console.print(f"{exp.name}: {len(tasks)} trials, {len(tasks) - len(todo)} already done, running {len(todo)}")
    if todo:
        run_with_progress(todo, store, LIMITS, console, executor, workers, scheduler, {})
    return [store.get(t.key) for t in tasks if store.get(t.key) is not None]  # type: ignore[misc]


def summarise(exp: Experiment, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for rec in records:
        labels = rec["labels"]
        groups[tuple((k, labels[k]) for k in exp.group_by if k in labels)].append(rec["result"])
    rows = []
    for key, results in groups.items():
        solved = [bool(r["solved"]) for r in results]
        covers = [r["cover_step"] for r in results if r.get("cover_step") is not None]
        lo, hi = solved_ci(solved)
        n_solved = sum(solved)
        rows.append({
            **dict(key), "trials": len(results), "solved": n_solved / len(results), "ci": [lo, hi],
            "solved_count": n_solved,
            "rank1_of_solved": (sum(r.get("rank") == 1 for r in results) / n_solved) if n_solved else None,
            "median_cover": statistics.median(covers) if covers else None,
            "mean_cover": statistics.mean(covers) if covers else None,
            "wall_s": statistics.mean(r.get("wall_s", 0.0) for r in results),
            "failures": {s: sum(r["status"] == s for r in results) for s in sorted({r["status"] for r in results})
                         if s != "ok"},
        })
    return rows


_FORMATS = {"solved": ".2f", "rank1_of_solved": ".3f", "median_cover": ".0f", "mean_cover": ".0f", "wall_s": ".3f"}


def _cell(v: Any, col: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, _FORMATS.get(col, ".3g"))
    if isinstance(v, dict):
        return ", ".join(f"{k} {c}" for k, c in v.items()) or "-"
    return str(v)


def plot(exp: Experiment, rows: list[dict[str, Any]], out: Path) -> Path | None:
    """solved fraction (with CI bars) vs ``exp.x``, one line per ``exp.series``; None without matplotlib."""
    if exp.x is None:
        return None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6, 3.6))
    lines: dict[Any, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        lines[r.get(exp.series) if exp.series else ""].append(r)
    xs_all = sorted({r[exp.x] for r in rows}, key=lambda v: (isinstance(v, str), v))
    for name, rs in sorted(lines.items(), key=lambda kv: str(kv[0])):
        rs = sorted(rs, key=lambda r: xs_all.index(r[exp.x]))
        xs = [xs_all.index(r[exp.x]) for r in rs]
        if exp.y == "solved":
            err = [[r["solved"] - r["ci"][0] for r in rs], [r["ci"][1] - r["solved"] for r in rs]]
            ax.errorbar(xs, [r["solved"] for r in rs], yerr=err, marker="o", capsize=3, label=str(name))
        else:
            ax.plot(xs, [r[exp.y] if r[exp.y] is not None else float("nan") for r in rs], marker="o",
                    label=str(name))
    ax.set_xticks(range(len(xs_all)), [str(x) for x in xs_all], rotation=30)
    ax.set_xlabel(exp.x)
    if exp.y == "solved":
        ax.set_ylabel("fraction solved")
        ax.set_ylim(-0.02, 1.02)
    else:
        ax.set_ylabel(exp.y.replace("_", " "))
        ax.set_yscale("log")
    ax.legend(fontsize=7)
    ax.set_title(exp.name)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


#: Written reasons for differences beyond the CI, each checked by a measurement (closing notes of issues 2, 3, 7).
DIFFERENCES: dict[str, str] = {
    "fig8": "BFT keeps the true map less often than the paper's > 92% from ratio 1.4 up.  Checked: on such a "
            "walk the true map is in the unpruned tree at every step, and is ranked about 100th-200th by h_w when "
            "HMA with N = 100 drops it, so the loss is the ranking heuristic on BFT's walk, not the engine.  Our BFT "
            "enumerates non-backtracking traces (the paper does not say which); Table I's HMA column (N = DST's "
            "memory: 30 / 158 / 1565 at ratios 1.2 / 1.4 / 1.6, solving 96 / 90 / 87) is consistent with ours at "
            "N = 100 at 1.2 and 1.4.",
    "fig17": "The solved fraction rises with sigma as in the paper, but at about the square of the paper's sigma.  "
             "Checked: theta of the true assignment recomputed by hand from the raw observations (numpy cov, "
             "2-norm) equals the engine's; with sigma as a variance (DESIGN.md, and the paper's text: 'each "
             "diagonal element of the covariance matrix ... is set to sigma') a pair of singleton vertices closer "
             "than 2 in feature space already gives theta > omega = 2.  The paper's curves fit sigma being a "
             "standard deviation.",
    "table2": "The true graph is ranked first in 95.8% of solved trials against the paper's 99.5%.  Checked on "
              "the first 12 solved trials with rank 2: in 9 the model ranked above it is another closed 10-vertex "
              "model, an exact tie in h_w that our tie rule (parent rank, then candidate order) puts first, and in "
              "3 a 9-vertex open model, which the heuristic prefers by design.  The paper does not say how it "
              "breaks ties.  The solved fraction (0.74 against 0.70) is a little above the paper's; not explained.",
    "table4": "Fewer 30-node graphs solved than the paper at every sigma, for the reason given under Fig. 17 (the "
              "feature sets of 30 vertices contain close singleton pairs far more often at a variance of sigma "
              "than at a standard deviation of sigma); at sigma = 256 (standard deviation 16) 3 of 8 runs survive "
              "to coverage with the true map first.",
}


def section(exp: Experiment, quick: bool, rows: list[dict[str, Any]], image: Path | None, report_dir: Path) -> str:
    cols = [*exp.group_by, "trials", "solved", "ci", "rank1_of_solved", "median_cover", "mean_cover", "wall_s",
            "failures"]
    cols = [c for c in cols if any(c in r for r in rows)]
    lines = [f"## {exp.title}", "", f"*Run:* {'quick (reduced trial counts)' if quick else 'full (the paper’s counts)'}, "
             f"{sum(r['trials'] for r in rows)} trials.", "", f"*Paper:* {exp.paper}", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    def order(r: dict[str, Any]) -> tuple:
        return tuple((0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v)) for v in
                     (r.get(k) for k in exp.group_by))

    for r in sorted(rows, key=order):
        cells = []
        for c in cols:
            v = r.get(c)
            cells.append(f"[{v[0]:.2f}, {v[1]:.2f}]" if c == "ci" else _cell(v, c))
        lines.append("| " + " | ".join(cells) + " |")
    if image is not None:
        lines += ["", f"![{exp.name}]({image.relative_to(report_dir).as_posix()})"]
    if exp.name in DIFFERENCES:
        lines += ["", f"*Where ours differs:* {DIFFERENCES[exp.name]}"]
    return "\n".join(lines) + "\n"


def write_report(sections: list[str], path: Path) -> Path:
    env = environment()
    head = ["# The paper's experiments, reproduced", "",
            f"Generated {env['date']} by topobench {env['topobench']} (Python {env['python']}, numpy {env['numpy']}, "
            f"{env['platform']}, {env['cpus']} CPUs) with `topobench reproduce`.  Solved = the true map retained at "
            "the end (anchored, rotation-preserving match); intervals are 95% bootstrap CIs.", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(head) + "\n" + "\n".join(sections))
    return path


def reproduce(names: list[str], quick: bool, out: Path, results_dir: Path, console: Console,
              executor: str = "local", workers: int | None = None) -> Path:
    from ..errors import OptionError

    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise OptionError(f"unknown experiment {unknown[0]!r}; known: {', '.join(EXPERIMENTS)}")
    sections = []
    for name in names or list(EXPERIMENTS):
        exp = EXPERIMENTS[name]
        records = run_experiment(exp, quick, results_dir, console, executor, workers)
        rows = summarise(exp, records)
        image = plot(exp, rows, out.parent / "paper-reproduction" / f"{exp.name}.png")
        sections.append(section(exp, quick, rows, image, out.parent))
    return write_report(sections, out)

