"""Aggregating result records into leaderboards, and rendering them.

Per track and suite, one row per entry: trials; solved fraction with a 95%
bootstrap confidence interval (``scipy.stats.bootstrap``, percentile method,
``random_state=0``, so the interval is the same on every render; when every
trial agrees the interval is that single value); rank-1 fraction; median steps
to edge coverage (trials that reached it); the most hypotheses held and the
peak resident memory of any trial; total inference wall time; failures by
status.  Rows rank by solved fraction, then median cover time (lower first),
then name.  In the ``halting`` track (stop rule ``halt``) a trial is scored on
the map held when the strategy halts (or at the cap), so halting early on a
wrong map is unsolved; *median steps* is the cost.
"""

from __future__ import annotations

import json
import platform
import statistics
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from rich.table import Table

from . import __version__

CI_LEVEL = 0.95
N_RESAMPLES = 2000


def mean_ci(values: Sequence[float]) -> tuple[float, float]:
    """95% percentile-bootstrap CI of the mean (of booleans: the solved fraction), seeded."""
    data = np.asarray(values, dtype=float)
    if len(data) == 0:
        return (float("nan"), float("nan"))
    if data.min() == data.max():
        return (float(data[0]), float(data[0]))
    from scipy.stats import bootstrap  # imported here: trial processes re-import a caller's __main__

    res = bootstrap((data,), np.mean, confidence_level=CI_LEVEL, n_resamples=N_RESAMPLES, method="percentile",
                    random_state=0)
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def entry_row(entry: str, plugin: str, version: str, results: list[dict[str, Any]]) -> dict[str, Any]:
    solved = [bool(r["solved"]) for r in results]
    covers = [r["cover_step"] for r in results if r.get("cover_step") is not None]
    rss = [r["peak_rss"] for r in results if r.get("peak_rss")]
    lo, hi = mean_ci(solved)
    steps = [r.get("steps", 0) for r in results]
    return {
        "entry": entry, "plugin": plugin, "version": version, "trials": len(results),
        "solved": sum(solved) / len(results), "solved_ci": [lo, hi],
        "solved_count": sum(solved),
        "rank1": sum(r.get("rank") == 1 for r in results) / len(results),
        "median_cover": statistics.median(covers) if covers else None,
        "median_steps": statistics.median(steps) if steps else None,
        "max_hypotheses": max((r.get("max_hypotheses", 0) for r in results), default=0),
        "peak_rss_mb": max(rss) / 2**20 if rss else None,
        "peak_state_kb": max((r.get("peak_bytes", 0) for r in results), default=0) / 1024,
        "wall_s": sum(r.get("wall_s", 0.0) for r in results),
        "failures": dict(sorted(Counter(r["status"] for r in results if r["status"] != "ok").items())),
    }


def _order(row: dict[str, Any], track: str) -> tuple[float, float, str]:
    cost = row["median_steps"] if track == "halting" else row["median_cover"]
    return (-row["solved"], cost if cost is not None else float("inf"), row["entry"])


def build(records: Iterable[dict[str, Any]], meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The leaderboard document from result records (one competition)."""
    groups: dict[tuple[str, str], dict[tuple[str, str, str], list[dict[str, Any]]]] = defaultdict(
        lambda: defaultdict(list))
    suites: dict[str, dict[str, str]] = {}
    plugins: dict[str, str] = {}
    comps = set()
    for rec in records:
        comps.add((rec["competition"], rec["competition_version"]))
        groups[(rec["track"], rec["suite"])][(rec["entry"], rec["plugin"], rec["plugin_version"])].append(rec["result"])
        suites[rec["suite"]] = {"version": rec["suite_version"], "sha256": rec["suite_hash"]}
        plugins[rec["plugin"]] = rec["plugin_version"]
    tracks: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for (track, suite), by_entry in sorted(groups.items()):
        rows = [entry_row(e, p, v, rs) for (e, p, v), rs in by_entry.items()]
        tracks[track][suite] = sorted(rows, key=lambda r, t=track: _order(r, t))
    name, version = sorted(comps)[0] if len(comps) == 1 else ("mixed", "-")
    return {"competition": name, "version": version, "environment": dict(meta or environment()),
            "plugins": dict(sorted(plugins.items())), "suites": dict(sorted(suites.items())),
            "tracks": dict(tracks)}


def environment() -> dict[str, Any]:
    import os

    return {"topobench": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "platform": platform.platform(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


def _fmt_ci(row: dict[str, Any]) -> str:
    lo, hi = row["solved_ci"]
    return f"{row['solved']:.2f} [{lo:.2f}, {hi:.2f}]"


def _fmt(x: Any, spec: str = "") -> str:
    return "-" if x is None else format(x, spec)


COLUMNS = ("#", "entry", "plugin", "trials", "solved [95% CI]", "rank-1", "median cover", "median steps", "max hyps",
           "state KB", "peak MB", "wall s", "failures")


def _cells(i: int, r: dict[str, Any]) -> list[str]:
    fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items()) or "-"
    return [str(i), r["entry"], f"{r['plugin']} {r['version']}", str(r["trials"]), _fmt_ci(r), f"{r['rank1']:.2f}",
            _fmt(r["median_cover"], ".0f"), _fmt(r["median_steps"], ".0f"), str(r["max_hypotheses"]), f"{r['peak_state_kb']:.0f}",
            _fmt(r["peak_rss_mb"], ".0f"),
            f"{r['wall_s']:.1f}", fails]


def rich_tables(doc: dict[str, Any]) -> list[Table]:
    out = []
    for track, by_suite in doc["tracks"].items():
        for suite, rows in by_suite.items():
            t = Table(title=f"{doc['competition']} v{doc['version']} — track {track} — suite {suite}")
            for c in COLUMNS:
                t.add_column(c, justify="right" if c in ("#", "trials", "median steps", "max hyps", "state KB", "peak MB", "wall s") else "left")
            for i, r in enumerate(rows, 1):
                t.add_row(*_cells(i, r))
            out.append(t)
    return out


def markdown(doc: dict[str, Any]) -> str:
    env = doc["environment"]
    lines = [f"# Leaderboard: {doc['competition']} (version {doc['version']})", "",
             f"Generated {env.get('date')} by topobench {env.get('topobench')} on {env.get('platform')} "
             f"({env.get('machine')}, {env.get('cpus')} CPUs), Python {env.get('python')}, numpy {env.get('numpy')}.",
             "", "Solved = the true map is retained (anchored, rotation-preserving match) when the trial ends; "
             f"the interval is a {int(CI_LEVEL * 100)}% bootstrap CI. Ranked by solved fraction, then median "
             "steps to edge coverage.", "",
             "Plugins: " + ", ".join(f"{k} {v}" for k, v in doc["plugins"].items()), "", "Suites:", ""]
    lines += [f"- `{s}` v{m['version']} sha256 `{m['sha256']}`" for s, m in doc["suites"].items()]
    for track, by_suite in doc["tracks"].items():
        for suite, rows in by_suite.items():
            lines += ["", f"## Track {track}, suite `{suite}`", "", "| " + " | ".join(COLUMNS) + " |",
                      "|" + "---|" * len(COLUMNS)]
            lines += ["| " + " | ".join(_cells(i, r)) + " |" for i, r in enumerate(rows, 1)]
    return "\n".join(lines) + "\n"


def write(doc: dict[str, Any], out_dir: Path) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    j = out_dir / f"{doc['competition']}.json"
    m = out_dir / f"{doc['competition']}.md"
    j.write_text(json.dumps(doc, indent=1) + "\n")
    m.write_text(markdown(doc))
    return j, m
