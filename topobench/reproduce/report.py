"""Running reproduction experiments and writing their report (``results/paper-reproduction.md``)."""

from __future__ import annotations

import statistics
from collections import defaultdict
from pathlib import Path
from typing import Any

from rich.console import Console

from .. import __version__
from ..harness.compete import run_with_progress
from ..harness.isolation import Limits
from ..harness.store import ResultsStore
from .. import intervals
from ..leaderboard import environment
from . import EXPERIMENTS, Experiment, tasks_of

LIMITS = Limits(time_limit_s=900, memory_mb=3072)


def run_experiment(exp: Experiment, quick: bool, results_dir: Path, console: Console, executor: str = "local",
                   workers: int | None = None, scheduler: str | None = None,
                   worlds: int | None = None) -> list[dict[str, Any]]:
    """Run what the store lacks; return this experiment's records (resumable); ``worlds``
    caps the worlds per row (:func:`~topobench.reproduce.capped`)."""
    tasks = tasks_of(exp, quick, worlds)
    with ResultsStore(results_dir / f"{exp.name}{'-quick' if quick else ''}.jsonl", lock=True) as store:
        if (torn := store.drop_torn_line()) is not None:
            console.print(f"note: dropped the torn last line {torn} of {store.path} (an interrupted write)")
        todo = [t for t in tasks if t.key not in store]
        console.print(f"{exp.name}: {len(tasks)} trials, {len(tasks) - len(todo)} already done, running {len(todo)}")
        if todo:
            run_with_progress(todo, store, LIMITS, console, executor, workers, scheduler, {})
        return [rec for t in tasks if (rec := store.get(t.key)) is not None]


def _aggregate(name: str, results: list[dict[str, Any]], worlds: list[Any] | None = None) -> dict[str, Any]:
    """Columns for one measure over a group: a boolean's fraction (``name``, with
    ``name_ci``) over every trial that measured it; a number's mean (with ``name_ci``),
    sd, median and max over the trials where it is not None (e.g. N needed, when
    found).  Intervals as :mod:`topobench.intervals`, over ``worlds`` (one label per
    result) when trials share them."""
    labels = list(range(len(results))) if worlds is None else worlds
    pairs = [(w, (r.get("measures") or {}).get(name)) for w, r in zip(labels, results)]
    values = [v for _, v in pairs]
    if any(isinstance(v, bool) for v in values):
        kept = [(w, bool(v)) for w, v in pairs if v is not None]
        if not kept:
            return {}
        iv = intervals.proportion([v for _, v in kept], [w for w, _ in kept])
        return {name: sum(v for _, v in kept) / len(kept), f"{name}_ci": iv.known(), "_methods": {iv.method}}
    kept_n = [(w, float(v)) for w, v in pairs if v is not None]
    if not kept_n:
        return {}
    nums = [v for _, v in kept_n]
    iv = intervals.mean(nums, [w for w, _ in kept_n])
    return {name: statistics.fmean(nums), f"{name}_ci": iv.known(), "_methods": {iv.method},
            f"{name}_sd": statistics.stdev(nums) if len(nums) > 1 else 0.0,
            f"{name}_median": statistics.median(nums), f"{name}_max": max(nums)}


def summarise(exp: Experiment, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per group; ``methods`` names the interval methods its CIs used."""
    groups: dict[tuple, list[tuple[Any, dict[str, Any]]]] = defaultdict(list)
    for i, rec in enumerate(records):
        labels = rec["labels"]
        world = (rec.get("spec") or {}).get("world", i)  # records without a spec: each trial its own world
        groups[tuple((k, labels[k]) for k in exp.group_by if k in labels)].append((world, rec["result"]))
    rows = []
    for key, trials in groups.items():
        results = [r for _, r in trials]
        worlds = [w for w, _ in trials]
        solved = [bool(r["solved"]) for r in results]
        covers = [r["cover_step"] for r in results if r.get("cover_step") is not None]
        iv = intervals.proportion(solved, worlds)
        n_solved = sum(solved)
        measured = [_aggregate(m, results, worlds) for m in exp.measures]
        rows.append({
            **dict(key), "trials": len(results), "solved": n_solved / len(results), "ci": iv.known(),
            "solved_count": n_solved,
            "rank1_of_solved": (sum(r.get("rank") == 1 for r in results) / n_solved) if n_solved else None,
            "median_cover": statistics.median(covers) if covers else None,
            "mean_cover": statistics.mean(covers) if covers else None,
            "wall_s": statistics.mean(r.get("wall_s", 0.0) for r in results),
            "failures": {s: sum(r["status"] == s for r in results) for s in sorted({r["status"] for r in results})
                         if s != "ok"},
            **{k: v for m in measured for k, v in m.items() if k != "_methods"},
            "methods": sorted({iv.method}.union(*(m.get("_methods", set()) for m in measured))),
        })
    return rows


_FORMATS = {"solved": ".2f", "rank1_of_solved": ".3f", "median_cover": ".0f", "mean_cover": ".0f", "wall_s": ".3f",
            "dst_solved": ".2f", "hma_solved": ".2f", "dst_memory": ".1f", "coverage": ".2f", "coverage_sd": ".2f",
            "normalized_size": ".2f", "normalized_size_sd": ".2f", "n_needed": ".1f", "wall_total_s": ".2f",
            "wall_total_s_max": ".2f"}


def _cell(v: Any, col: str = "") -> str:
    if v is None:
        return "-"
    if col.endswith("ci") and isinstance(v, list):
        return f"[{v[0]:.2f}, {v[1]:.2f}]"
    if isinstance(v, float):
        return format(v, _FORMATS.get(col, ".0f" if v.is_integer() else ".3g"))
    if isinstance(v, dict):
        return ", ".join(f"{k} {c}" for k, c in v.items()) or "-"
    return str(v)


def plot(exp: Experiment, rows: list[dict[str, Any]], out: Path) -> Path | None:
    """A panel per ``exp.y`` and per x label (``exp.x``, one or several: each panel
    plots the rows that carry its label), one line per ``exp.series``: the solved
    fraction with its CI bars, or a number on a log scale; None without matplotlib."""
    if exp.x is None:
        return None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    x_keys = (exp.x,) if isinstance(exp.x, str) else exp.x
    panels = [(xk, y) for xk in x_keys for y in exp.y]
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 3.6), squeeze=False)
    for ax, (xk, y) in zip(axes[0], panels):
        lines: dict[Any, list[dict[str, Any]]] = defaultdict(list)
        for r in rows:
            if r.get(xk) is not None:
                lines[r.get(exp.series) if exp.series else ""].append(r)
        xs_all = sorted({r[xk] for rs in lines.values() for r in rs}, key=lambda v: (isinstance(v, str), v))
        for name, rs in sorted(lines.items(), key=lambda kv: str(kv[0])):
            rs = sorted(rs, key=lambda r: xs_all.index(r[xk]))
            xs = [xs_all.index(r[xk]) for r in rs]
            if y == "solved":
                err = [[r["solved"] - r["ci"][0] for r in rs], [r["ci"][1] - r["solved"] for r in rs]]
                ax.errorbar(xs, [r["solved"] for r in rs], yerr=err, marker="o", capsize=3, label=str(name))
            else:
                ax.plot(xs, [r[y] if r.get(y) is not None else float("nan") for r in rs], marker="o",
                        label=str(name))
        ax.set_xticks(range(len(xs_all)), [str(x) for x in xs_all], rotation=30)
        ax.set_xlabel(xk)
        if y == "solved":
            ax.set_ylabel("fraction solved")
            ax.set_ylim(-0.02, 1.02)
        else:
            ax.set_ylabel(f"mean {y.replace('_', ' ')}" if y in exp.measures else y.replace("_", " "))
            ax.set_yscale("log")
        if exp.series:
            ax.legend(fontsize=7)
        ax.set_title(exp.name if len(x_keys) == 1 else f"{exp.name}: {xk}")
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
    "table1": "The paper does not say which smallest model sets DST's threshold gamma*s + C, and one vertex of "
              "slack matters: with s the smallest model held before the observation (held, our default) DST solves "
              "0.84 / 0.81 / 0.79 with mean memory 27 / 206 / 1681, matching the paper's 0.81 / 0.77 / 0.82 and "
              "30.4 / 157.9 / 1564.5; with s the smallest candidate after it (level) DST solves 0.93-0.95 with "
              "memory 41 / 288 / 3502, beyond the paper's CIs.  HMA at DST's memory agrees at ratios 1.2 and 1.4 "
              "but solves 0.77 against 0.87 at 1.6 (held): the shortfall of HMA on BFT's walks at density 1.6 that "
              "Fig. 8 shows and explains (the truth stays in the full tree but is ranked beyond N by h_w).",
    "table3": "Coverage agrees within the CIs except LBE p = 0.95 (5.13 against 5.57: 1.3 standard errors of the "
              "two samples together, the paper's own s.e. being 2.46 / sqrt(100) = 0.25); the normalised sizes agree "
              "for BFET and both LBEs, while BFT's is 0.07 lower.  Checked: the statistic depends on which of the "
              "crossing level's models count.  Averaged over that whole level instead of its first 1000 generated, "
              "20 trials give BFT 1.23 but BFET 1.79, LBE 0.95 2.24 and 0.99 2.59, so neither reading fits all four "
              "rows; our BFT enumerates non-backtracking traces (see Fig. 8), which the paper does not specify.",
    "fig17": "Panel (b): the paper says omega must exceed 1 to function properly.  Under the default reading "
             "omega = 1 still solves 0.90 (0.99 at omega = 2, 1.00 from 3): at a standard deviation of 8 the "
             "vertices are so well separated that the truth's theta seldom exceeds 1.  Only the variance readings "
             "collapse at omega = 1 (trace 0.05, spectral 0.00, frobenius 0.02), and they are the readings Table IV "
             "rules out (p <= 0.001); the other std readings keep 0.67 (spectral) and 0.70 (frobenius).  So this "
             "remark is the one claim of the paper's feature experiments the default reading does not reproduce.  "
             "Larger omega costs more time per trial under every reading (trace/std: 0.11 s at omega = 1, about "
             "0.3 s from omega = 3, on a loaded machine), as panel (c) says.",
    "table2": "The true graph is ranked first in 95.8% of solved trials against the paper's 99.5%.  Checked on "
              "the first 12 solved trials with rank 2: in 9 the model ranked above it is another closed 10-vertex "
              "model, an exact tie in h_w that our tie rule (parent rank, then candidate order) puts first, and in "
              "3 a 9-vertex open model, which the heuristic prefers by design.  The paper does not say how it "
              "breaks ties.  The solved fraction (0.74 against 0.70) would be outside an interval that "
              "counted the trials as independent, but our 10 000 trials are 100 worlds x 100 seeds and per-world "
              "solved fractions range from 0.32 (10th percentile) to 1.0 (90th), so the interval, which resamples "
              "worlds, is about [0.68, 0.79] and holds the paper's 0.70.",
    "fig14": "The paper's own graph is not published; paper-50-1.2:0 stands in for it, and LBE p = 0.99 covers it "
             "in 10 152 steps against the paper's 3918 (the same walk and result as at 0.2.0: no features).  With "
             "features the paper solved its graph with N = 8; under the default reading 1 of the 30 walks here "
             "keeps the truth to edge coverage (ranked first, covered at step 2507), the other 29 lose it before "
             "coverage (the set dies out a median 190 steps in), so N = 8 is at the edge of enough on this world.",
}


#: How an experiment's numbers were measured, where the table alone does not say.
NOTES: dict[str, str] = {
    "fig13": "N needed is the first power of two (from 1, doubling, up to 32 768) at which the true map is held "
             "when the walk reaches edge coverage, on the same walk each time; wall time is that of all runs "
             "together.  Means are over solved trials: a trial still unsolved at 32 768 counts as unsolved, so for "
             "BFT at 30 and 40 nodes the mean N is a lower bound.  The paper gives this figure as a plot only.",
    "table1": "Memory is the most hypotheses DST held at any level (the paper's definition); HMA then ran with N "
              "equal to it on the same recorded walk.  dst_s is the reading of DST's s (DSTOptions.smallest): "
              "held = the smallest model before the observation, level = the smallest candidate after it; both "
              "run on the same 100 walks per ratio.",
    "fig17": "reading is the feature metric's reading the paper leaves open: the norm of each vertex's "
             "sample covariance in theta (HMAOptions.dispersion: trace, spectral or frobenius) / whether sigma is "
             "the standard deviation or the variance of the vertices' feature means (FeatureSettings.sigma_is).  "
             "trace/std is the default since 0.3.0 (Table IV and Fig. 14 decide it); spectral/variance was 0.2.0's "
             "reading and reproduces 0.2.0's rows exactly.  Every reading runs the same walks and seeds, so a "
             "variance row at sigma equals the std row at sqrt(sigma) of the same norm (trace/variance at 4, 16, "
             "64 = trace/std at 2, 4, 8).  The paper gives Fig. 17 as plots only.  (a) Under every reading the "
             "solved fraction rises from about 0 to about 1 with sigma; trace/std rises first (0.38 / 0.89 at "
             "sigma 2 / 4, spectral/std 0.00 / 0.50, frobenius/std 0.05 / 0.63).",
    "table4": "Ten trials per row, as the paper.  reading is the feature metric's reading (see Fig. 17); the "
              "default, trace/std, gives 0.1 / 0.3 / 0.8 against the paper's 0.2 / 0.5 / 1.0, each row within "
              "Fisher's exact test of the paper's own 10 trials (p = 1.0 / 0.65 / 0.47; 12 of 30 solved in all "
              "against 17, p = 0.30).  Every other reading falls short where the paper solved every graph: at "
              "sigma = 16 frobenius/std solves 4, spectral/std 2, trace/variance 1 and the other two none (p <= "
              "0.011 each), 0 to 4 of 30 in all (p <= 0.001).  That is why trace/std is the default.",
    "fig14": "The feature run is repeated over 30 walks (trial seeds: walk, feature means and noise) per reading, "
             "since one walk would decide a reading by chance; the run without features is the paper's single "
             "walk.  Under the other readings none of the 30 walks keeps the truth: their sets die out a median "
             "10-64 steps in (trace/std: 190).",
    "planar": "Each trial records one walk (LBE p = 0.99 or BFT, to edge coverage) and replays it through HMA "
              "twice, planar=false then planar=true (the fast engine; the reference one gives the same sets), so "
              "both runs saw the same "
              "observations.  solved: the truth held at the end; top_eq: the top map predicts every observation; "
              "rank1_of_solved: the truth ranked first, over the trials that held it; exhausted: the set died out; "
              "pruned_per_step: candidates the prior dropped, per step of the walk; wall_s: seconds per run.",
    "table3": "The unpruned tree is followed until a level holds 1000 models (the paper's 'grew to 1000 models', "
              "read in the sense of Table I's memory); the first 1000 generated on that level (parents in rank "
              "order, each parent's children in candidate order) are averaged, sizes divided by the vertices the "
              "robot had seen.  sd is across trials.",
}


def run_label(quick: bool, worlds: int | None) -> str:
    """What a section says about its run; only the paper's whole grid is ``full``
    (:data:`FULL_RUN`), which a reduced run never replaces."""
    if worlds is None:
        return "quick (reduced trial counts)" if quick else "full (the paper’s counts)"
    return f"capped: at most {worlds} world{'s' * (worlds != 1)} per row of the {'quick' if quick else 'paper’s'} grid"


def section(exp: Experiment, quick: bool, rows: list[dict[str, Any]], image: Path | None, report_dir: Path,
            worlds: int | None = None) -> str:
    shown = exp.columns or ("trials", "solved", "ci", "rank1_of_solved", "median_cover", "mean_cover", "wall_s")
    cols = [*exp.group_by, *(("paper",) if exp.paper_values else ()), *shown, "failures"]
    rows = [{**r, "paper": exp.paper_value(r)} for r in rows]
    cols = [c for c in cols if any(r.get(c) is not None for r in rows)]
    lines = [f"## {exp.title}", "", f"*Run:* {run_label(quick, worlds)}, "
             f"{sum(r['trials'] for r in rows)} trials, topobench {__version__}.", "", f"*Paper:* {exp.paper}", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    def order(r: dict[str, Any]) -> tuple:
        return tuple((0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v)) for v in
                     (r.get(k) for k in exp.group_by))

    for r in sorted(rows, key=order):
        lines.append("| " + " | ".join(_cell(r.get(c), c) for c in cols) + " |")
    if image is not None:
        lines += ["", f"![{exp.name}]({image.relative_to(report_dir).as_posix()})"]
    methods = sorted({m for r in rows for m in r.get("methods", ())})
    if methods:
        lines += ["", "*Intervals* (95%, the `ci` columns): " + "; ".join(intervals.METHODS[m] for m in methods) + "."]
    if exp.name in NOTES:
        lines += ["", f"*How measured:* {NOTES[exp.name]}"]
    if exp.name in DIFFERENCES:
        lines += ["", f"*Where ours differs:* {DIFFERENCES[exp.name]}"]
    return "\n".join(lines) + "\n"


def existing_sections(path: Path) -> dict[str, str]:
    """The sections of a report written before, by experiment name (matched on their
    titles); empty when there is none."""
    if not path.exists():
        return {}
    by_title = {"## " + part.split("\n", 1)[0]: "## " + part for part in path.read_text().split("\n## ")[1:]}
    return {e.name: by_title[f"## {e.title}"] for e in EXPERIMENTS.values() if f"## {e.title}" in by_title}


def write_report(sections: dict[str, str], path: Path) -> Path:
    """Write the report: the sections just made, and for the experiments not run this
    time the sections of the report already at ``path`` (so ``reproduce fig17`` rewrites
    Fig. 17 and keeps the rest), in the experiments' order."""
    env = environment()
    head = ["# The paper's experiments, reproduced", "",
            f"Generated {env['date']} by topobench {env['topobench']} (Python {env['python']}, numpy {env['numpy']}, "
            f"{env['platform']}, {env['cpus']} CPUs) with `topobench reproduce`; each section's *Run* line names the "
            "version its trials ran under (running some experiments rewrites only their sections).  Solved = the "
            "true map retained at the end (anchored, rotation-preserving match).  Intervals are 95%: a fraction's "
            "exact binomial (Clopper-Pearson) interval, or, where trials share worlds (several seeds per world), "
            "Clopper-Pearson on the effective sample size from a bootstrap over worlds (Korn-Graubard); a mean's "
            "seeded percentile bootstrap, over worlds where trials share them.  Each table names the methods it "
            "used.", ""]
    merged = {**existing_sections(path), **sections}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(head) + "\n" + "\n".join(merged[n] for n in EXPERIMENTS if n in merged))
    return path


FULL_RUN = "*Run:* full"


def default_report(quick: bool) -> Path:
    """Where a report goes without ``--out``: under the git-ignored ``results/``, a reduced
    (quick or capped) run beside (never over) a full one."""
    return Path("results") / ("paper-reproduction-quick.md" if quick else "paper-reproduction.md")


def reproduce(names: list[str], quick: bool, out: Path | None, results_dir: Path, console: Console,
              executor: str = "local", workers: int | None = None, worlds: int | None = None) -> Path:
    """Run the experiments and write the report to ``out`` (default :func:`default_report`);
    its plots go into the folder named after the report beside it.  A reduced run
    (``quick``, or ``worlds``: at most that many worlds per row) refuses to replace a
    report of a full one."""
    from ..errors import OptionError

    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise OptionError(f"unknown experiment {unknown[0]!r}; known: {', '.join(EXPERIMENTS)}")
    if worlds is not None and worlds < 1:
        raise OptionError(f"--worlds must be at least 1, not {worlds}")
    reduced = quick or worlds is not None
    out = out or default_report(reduced)
    if reduced and out.is_file() and FULL_RUN in out.read_text():
        flag = "--quick" if quick else "--worlds"
        raise OptionError(f"{flag} would replace {out}, the report of a full run; give --out another file")
    from ..harness.executors import check_executor
    from ..paths import check_output_dir, check_output_file

    check_executor(executor)
    check_output_dir(results_dir, "--results")  # before hours of trials, not after
    check_output_file(out, "--out")
    check_output_dir(out.parent / out.stem, "--out (its figures folder)")
    sections = {}
    for name in names or list(EXPERIMENTS):
        exp = EXPERIMENTS[name]
        records = run_experiment(exp, quick, results_dir, console, executor, workers, worlds=worlds)
        rows = summarise(exp, records)
        image = plot(exp, rows, out.parent / out.stem / f"{exp.name}.png")
        sections[name] = section(exp, quick, rows, image, out.parent, worlds)
    return write_report(sections, out)

