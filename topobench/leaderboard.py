"""Aggregating result records into leaderboards, and rendering them.

**Scores.** *solved*: the true map is still held when the trial ends (anchored,
rotation-preserving match; the paper's measure).  *top-eq*
(``result.top_equivalent``): the top-ranked map predicts every observation the
world can produce from the anchored start.  *rank-1*: the true map is ranked
first.  On an *unidentifiable* world (``result.identifiable`` false: a smaller
map produces exactly the same observations) the truth can only be held or
ranked first by luck of N and tie order, while a top map that predicts every
observation is what a map is for; on identifiable worlds top-eq is rank-1.

**Ranking.** A competition's ``rank_by`` picks the measure a track ranks by
(``solved`` by default, as the paper; the standard competition ranks by
``top_equivalent``).  A track whose records predate ``top_equivalent`` (any
record without the field) falls back to ``solved``, so old results files still
render.  In the ``halting`` track (stop rule ``halt``) a trial scores only when
the strategy halted before the step cap: a capped trial did not halt, whatever
map it held, so an entry that never halts scores 0 there.  Within a suite rows
rank by the score fraction, then the median cost (steps to edge coverage; in
the halting track steps until the stop), lower first, then name.

**Overall standing.** Per track, the mean over its suites of each suite's score
fraction — each suite weighs the same, so a 100-world suite does not drown a
6-world one — with a Korn-Graubard interval from a bootstrap over worlds within
each suite (:mod:`topobench.intervals`).  Entries missing a suite (a partial
run) rank below the complete ones; ties break on the mean position across
suites, then name.

**Intervals** are 95% (:mod:`topobench.intervals`): proportions exact
(Clopper-Pearson), or on an effective sample size when trials share worlds;
medians a seeded percentile bootstrap, over worlds when trials share them.  The
method is stated under every table.

**Public knowledge.**  When a competition declares a suite planar, managers
with a ``planar`` option run with ``planar=true`` there (they prune hypotheses
of positive genus; :mod:`topobench.competitions`).  The board then has a
*planar* column saying, per entry, whether its trials ran with that prior
(read from each record's manager options), so a score that used it is never
mistaken for one that did not.

**Rendering.** The terminal board shows the columns a reader needs (``wide`` adds
plugin, trials and resource columns); names are never cut and every table has a
legend of its columns, the ranking rule and the interval method as its caption.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
from rich.table import Table

from . import __version__, intervals
from .competitions import entry_name
from .intervals import CONFIDENCE, METHODS

RANK_BY = ("solved", "top_equivalent")
TRACK_ORDER = ("strategies", "managers", "halting")  #: as the competitions list them
_LABEL = {"solved": "solved", "top_equivalent": "top-eq"}


@dataclass(frozen=True)
class Rule:
    """How one track scores and ranks its trials."""

    track: str
    measure: str  #: "solved" or "top_equivalent"
    halting: bool

    @property
    def label(self) -> str:
        return ("halt+" if self.halting else "") + _LABEL[self.measure]

    @property
    def cost(self) -> str:
        return "median_steps" if self.halting else "median_cover"

    def score(self, result: Mapping[str, Any]) -> bool:
        held = bool(result.get(self.measure))
        return held and bool(result.get("halted")) if self.halting else held

    def text(self) -> str:
        what = {"solved": "the true map held", "top_equivalent": "a top map that predicts every observation"}
        parts = []
        if self.halting:
            parts.append(f"A trial scores ({self.label}) when the strategy halts before the step cap with "
                         f"{what[self.measure]}: a capped trial did not halt, so it scores 0 whatever map it held.")
        if self.measure == "top_equivalent":
            parts.append("Ranked by top-eq, not solved: on an unidentifiable world holding or ranking the truth "
                         "first is luck of N and tie order, while predicting every observation is what a map is for.")
        elif self.halting:
            parts.append(f"Ranked by {self.label}.")
        else:
            parts.append("Ranked by solved (the true map held: the paper's measure).")
        cost = "steps until the stop" if self.halting else "steps to edge coverage"
        parts.append(f"Ties: median {cost} (lower first), then name.")
        return " ".join(parts)


def _failures(results: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    return dict(sorted(Counter(r["status"] for r in results if r["status"] != "ok").items()))


def failures_text(failures: Mapping[str, int]) -> str:
    """``{"exhausted": 3, "timeout": 1}`` as ``3 exhausted, 1 timeout`` (most first)."""
    return ", ".join(f"{n} {s}" for s, n in sorted(failures.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"


def _fraction(flags: list[bool], worlds: list[Any]) -> tuple[float, intervals.Interval]:
    return sum(flags) / len(flags), intervals.proportion(flags, worlds)


def used_planar(rec: Mapping[str, Any]) -> bool:
    """Whether a record's manager ran with the planar prior (``planar=true``)."""
    return (rec.get("manager_options") or {}).get("planar") is True


def entry_row(entry: str, plugin: str, version: str, trials: list[tuple[Any, dict[str, Any]]],
              rule: Rule, planar: int = 0) -> dict[str, Any]:
    """One board row from ``(world label, result)`` pairs of one entry on one suite;
    ``planar``: how many of those trials' managers ran with ``planar=true``."""
    worlds = [w for w, _ in trials]
    results = [r for _, r in trials]
    n = len(results)
    score = [rule.score(r) for r in results]
    solved = [bool(r["solved"]) for r in results]
    s, s_ci = _fraction(score, worlds)
    solved_frac, solved_ci = _fraction(solved, worlds)
    top_eq = ([bool(r.get("top_equivalent")) for r in results]
              if all("top_equivalent" in r for r in results) else None)
    cost_key = "steps" if rule.halting else "cover_step"
    costs = [(w, r[cost_key]) for w, r in trials if r.get(cost_key) is not None]
    cost_ci = intervals.median([c for _, c in costs], [w for w, _ in costs])
    covers = [r["cover_step"] for r in results if r.get("cover_step") is not None]
    steps = [r.get("steps", 0) for r in results]
    rss = [r["peak_rss"] for r in results if r.get("peak_rss")]
    known = all(r.get("identifiable") is not None for r in results)
    return {
        "entry": entry, "plugin": plugin, "version": version, "trials": n, "worlds": len(set(worlds)),
        "unidentifiable": len({w for w, r in trials if r.get("identifiable") is False}) if known else None,
        "score": s, "score_ci": s_ci.pair(), "score_count": sum(score),
        "solved": solved_frac, "solved_ci": solved_ci.pair(), "solved_count": sum(solved),
        "top_equivalent": None if top_eq is None else sum(top_eq) / n,
        "halted": sum(bool(r.get("halted")) for r in results) / n if rule.halting else None,
        "rank1": sum(r.get("rank") == 1 for r in results) / n,
        "median_cover": statistics.median(covers) if covers else None,
        "median_steps": statistics.median(steps) if steps else None,
        "cost_ci": cost_ci.known(),
        "max_hypotheses": max((r.get("max_hypotheses", 0) for r in results), default=0),
        "peak_rss_mb": max(rss) / 2**20 if rss else None,
        "peak_state_kb": max((r.get("peak_bytes", 0) for r in results), default=0) / 1024,
        "wall_s": sum(r.get("wall_s", 0.0) for r in results),
        "failures": _failures(results),
        "planar": planar,
        "methods": {"score": s_ci.method, "cost": cost_ci.method},
    }


def _order(row: dict[str, Any], rule: Rule) -> tuple[float, float, str]:
    cost = row[rule.cost]
    return (-row["score"], cost if cost is not None else float("inf"), row["entry"])


def _shipped_rank_by(name: str, version: str) -> str:
    """The ``rank_by`` of the shipped competition the records came from (``solved`` otherwise)."""
    from .competitions import load_competition, shipped_names

    if name in shipped_names():
        comp = load_competition(name)
        if comp.version == version:
            return comp.rank_by
    return "solved"


def _settings(recs: list[dict[str, Any]], track: str) -> str:
    """What a track holds fixed, read from its records (e.g. ``manager hma n=100, stop cover:20000``):
    the options every record shares (``planar``, added per suite, is the board's own column)."""
    r = recs[0]
    kind = "strategy" if track == "managers" else "manager"
    common = [(k, v) for k, v in sorted((r.get(f"{kind}_options") or {}).items())
              if all((x.get(f"{kind}_options") or {}).get(k, object()) == v for x in recs)]
    opts = " ".join(f"{k}={v}" for k, v in common)
    feats = r.get("features")
    text = f"{kind} {r.get(kind, '?')}{' ' + opts if opts else ''}, stop {r.get('stop', '?')}"
    return text + (f", features {' '.join(f'{k}={v}' for k, v in feats.items())}" if feats else "")


def _standing(rule: Rule, by_suite: dict[str, dict[tuple[str, str, str], list[tuple[Any, dict[str, Any]]]]],
              rows: dict[str, list[dict[str, Any]]], descriptions: Mapping[str, str]) -> list[dict[str, Any]]:
    entries = sorted({key for by_entry in by_suite.values() for key in by_entry})
    out = []
    for key in entries:
        present = [s for s in by_suite if key in by_suite[s]]
        strata = [([rule.score(r) for _, r in by_suite[s][key]], [w for w, _ in by_suite[s][key]]) for s in present]
        score, ci = intervals.mean_of_proportions(strata)
        mine = {s: next(r for r in rows[s] if (r["entry"], r["plugin"], r["version"]) == key) for s in present}
        top = [m["top_equivalent"] for m in mine.values()]
        out.append({
            "entry": key[0], "plugin": key[1], "version": key[2], "description": _description(descriptions, key[0]),
            "suites": len(present), "trials": sum(m["trials"] for m in mine.values()),
            "score": score, "score_ci": ci.pair(), "methods": {"score": ci.method},
            "solved": statistics.fmean(m["solved"] for m in mine.values()),
            "top_equivalent": None if None in top else statistics.fmean(top),
            "halted": statistics.fmean(m["halted"] for m in mine.values()) if rule.halting else None,
            "rank1": statistics.fmean(m["rank1"] for m in mine.values()),
            "per_suite": {s: m["score"] for s, m in mine.items()},
            "mean_position": statistics.fmean(rows[s].index(m) + 1 for s, m in mine.items()),
            "failures": dict(sorted(sum((Counter(m["failures"]) for m in mine.values()), Counter()).items())),
            "planar": sum(m.get("planar", 0) for m in mine.values()),
        })
    out.sort(key=lambda r: (r["suites"] < len(by_suite), -r["score"], r["mean_position"], r["entry"]))
    return out


def _canonical(rec: Mapping[str, Any]) -> tuple[Any, ...]:
    """A record's place in the canonical order: the world bootstraps resample worlds
    in the order they are grouped, so that order is fixed here, not by completion."""
    world = rec.get("world", rec["key"])
    return (rec["track"], rec["suite"], rec["entry"], isinstance(world, str), world, rec["key"])


def _description(descriptions: Mapping[str, str], label: str) -> str | None:
    """A row's description: its own, else its entry's (a grid variant ``lbe[p=0.9]`` is ``lbe``'s)."""
    return descriptions.get(label) or descriptions.get(entry_name(label))


def build(records: Iterable[dict[str, Any]], meta: dict[str, Any] | None = None,
          descriptions: Mapping[str, str] | None = None, rank_by: str | None = None) -> dict[str, Any]:
    """The leaderboard document from result records (one competition).

    ``descriptions`` maps entry names to one-line descriptions (the registry's, or a
    discovery step's); ``rank_by`` overrides the competition's measure (default: the
    shipped competition's ``rank_by``, else ``solved``).
    """
    records = sorted(records, key=_canonical)  # the order the trials finished in must not move an interval
    groups: dict[tuple[str, str], dict[tuple[str, str, str], list[tuple[Any, dict[str, Any]]]]] = defaultdict(
        lambda: defaultdict(list))
    planar: Counter[tuple[str, str, tuple[str, str, str]]] = Counter()  #: trials run with planar=true
    track_recs: dict[str, list[dict[str, Any]]] = defaultdict(list)
    suites: dict[str, dict[str, Any]] = {}
    worlds: dict[str, dict[Any, bool | None]] = defaultdict(dict)
    plugins: dict[str, str] = {}
    comps = set()
    for rec in records:
        comps.add((rec["competition"], rec["competition_version"]))
        world = rec.get("world", rec["key"])  # hand-made records without a world: each trial its own
        who = (rec["entry"], rec["plugin"], rec["plugin_version"])
        groups[(rec["track"], rec["suite"])][who].append((world, rec["result"]))
        planar[(rec["track"], rec["suite"], who)] += used_planar(rec)
        track_recs[rec["track"]].append(rec)
        suites[rec["suite"]] = {"version": rec["suite_version"], "sha256": rec["suite_hash"]}
        ident = rec["result"].get("identifiable")
        if worlds[rec["suite"]].get(world) is None:
            worlds[rec["suite"]][world] = ident
        plugins[rec["plugin"]] = rec["plugin_version"]
    name, version = sorted(comps)[0] if len(comps) == 1 else ("mixed", "-")
    wanted = rank_by or _shipped_rank_by(name, version)
    if wanted not in RANK_BY:
        from .errors import OptionError

        raise OptionError(f"rank_by {wanted!r}: use one of {', '.join(RANK_BY)}")
    for s, flags in worlds.items():
        known = [v for v in flags.values() if v is not None]
        suites[s]["worlds"] = len(flags)
        suites[s]["unidentifiable"] = sum(not v for v in known) if len(known) == len(flags) else None
    rules: dict[str, dict[str, Any]] = {}
    tracks: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    standings: dict[str, list[dict[str, Any]]] = {}
    for track in sorted(track_recs, key=lambda t: (TRACK_ORDER.index(t) if t in TRACK_ORDER else len(TRACK_ORDER), t)):
        recs = track_recs[track]
        has_top = all("top_equivalent" in r["result"] for r in recs)
        halting = track == "halting" or all(str(r.get("stop", "")).startswith("halt") for r in recs)
        rule = Rule(track, wanted if has_top else "solved", halting)
        by_suite = {s: by_entry for (t, s), by_entry in sorted(groups.items()) if t == track}
        for suite, by_entry in by_suite.items():
            rows = [entry_row(*who, rs, rule, planar[(track, suite, who)]) for who, rs in by_entry.items()]
            tracks[track][suite] = sorted(rows, key=lambda r, ru=rule: _order(r, ru))
        standings[track] = _standing(rule, by_suite, tracks[track], descriptions or {})
        rules[track] = {"measure": rule.measure, "halting": rule.halting, "label": rule.label, "cost": rule.cost,
                        "text": rule.text(),
                        "settings": _settings(recs, track),
                        "note": None if has_top or wanted == "solved" else
                        "these results predate top_equivalent, so the track ranks by solved"}
    return {"competition": name, "version": version, "rank_by": wanted, "environment": dict(meta or environment()),
            "plugins": dict(sorted(plugins.items())), "suites": dict(sorted(suites.items())),
            "descriptions": {e: descriptions[e] for e in sorted(descriptions or {})
                             if any(entry_name(r["entry"]) == e for r in records)},
            "rules": rules, "standings": standings, "tracks": dict(tracks)}


def environment() -> dict[str, Any]:
    return {"topobench": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "platform": platform.platform(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}


# --- rendering -------------------------------------------------------------------------------------------------

def _fmt(x: Any, spec: str = "") -> str:
    return "-" if x is None else format(x, spec)


def _with_ci(value: float | None, ci: Sequence[float] | None, spec: str) -> str:
    if value is None:
        return "-"
    return f"{value:{spec}}" + (f" [{ci[0]:{spec}}, {ci[1]:{spec}}]" if ci else "")


@dataclass(frozen=True)
class Column:
    """A board column: header, legend phrase, how to fill a cell, and when it is shown."""

    header: str
    legend: str
    cell: Callable[[int, dict[str, Any]], str]
    wide: bool = False
    right: bool = True
    note: str = ""  #: what the header does not say, e.g. "[95% interval], ranked by"
    drop: int = 0  #: dropped (highest first) when the table is wider than the terminal; 0: never


_MEASURES = {"solved": "the true map held at the end",
             "top_equivalent": "the top map predicts every observation from the anchored start"}
_FAILURES = ("trials that did not end normally (exhausted: the hypotheses died out; error: raised; invalid: an "
             "invalid action; timeout, oom: over the time or memory limit)")


def _columns(rule: dict[str, Any], rows: list[dict[str, Any]], standing: bool,
             suite_names: Sequence[str] = ()) -> list[Column]:
    """The columns of a standing (``standing``) or suite table; ``wide`` ones only with ``--wide``."""
    label, measure, halting = rule["label"], rule["measure"], rule["halting"]
    what = f"halted before the step cap with {_MEASURES[measure]}" if halting else _MEASURES[measure]
    what += " (the paper's measure)" if measure == "solved" and not halting else ""
    cols = [
        Column("#", "position", lambda i, r: str(i)),
        Column("entry", "the strategy or manager", lambda i, r: r["entry"], right=False),
        Column("plugin", "its plugin and version", lambda i, r: f"{r['plugin']} {r['version']}", wide=True,
               right=False),
        Column(label, what, lambda i, r: _with_ci(r["score"], r["score_ci"], ".2f"), right=False,
               note="[95% interval], ranked by"),
    ]
    if measure != "solved" or halting:
        cols.append(Column("solved", _MEASURES["solved"] + " (the paper's measure)", lambda i, r: f"{r['solved']:.2f}",
                           drop=4))
    if measure != "top_equivalent" and any(r["top_equivalent"] is not None for r in rows):
        cols.append(Column("top-eq", _MEASURES["top_equivalent"], lambda i, r: _fmt(r["top_equivalent"], ".2f"),
                           drop=4))
    if halting:
        cols.append(Column("halted", "halted before the step cap", lambda i, r: f"{r['halted']:.2f}", drop=3))
    cols.append(Column("rank-1", "the true map ranked first", lambda i, r: f"{r['rank1']:.2f}", drop=5))
    if standing:
        cols.append(Column("trials", "over all suites", lambda i, r: str(r["trials"]), drop=2))
        cols += [Column(s, f"the {label} fraction on that suite", lambda i, r, s=s: _fmt(r["per_suite"].get(s), ".2f"),
                        wide=True) for s in suite_names]
    else:
        cols.append(Column("trials", "worlds x seeds per world", lambda i, r: str(r["trials"]), wide=True))
        cost = rule["cost"]
        spent = "steps until the stop" if halting else "steps to edge coverage (trials that reached it)"
        cols.append(Column(cost.replace("_", " "), f"median {spent}",
                           lambda i, r: _with_ci(r[cost], r["cost_ci"], ".0f"), right=False, note="[95% interval]",
                           drop=1))
        if halting:
            cols.append(Column("median cover", "median steps to edge coverage (trials that reached it)",
                               lambda i, r: _fmt(r["median_cover"], ".0f"), wide=True))
        cols += [
            Column("max hyps", "most hypotheses held at once", lambda i, r: str(r["max_hypotheses"]), wide=True),
            Column("state KB", "largest manager state, KiB", lambda i, r: f"{r['peak_state_kb']:.0f}", wide=True),
            Column("peak MB", "largest resident memory of a trial's process, MiB",
                   lambda i, r: _fmt(r["peak_rss_mb"], ".0f"), wide=True),
            Column("wall s", "total inference wall time", lambda i, r: f"{r['wall_s']:.1f}", wide=True),
        ]
    if any(r.get("planar") for r in rows):
        cols.append(Column("planar", _PLANAR, lambda i, r: _planar_cell(r), right=False))
    cols.append(Column("failures", _FAILURES, lambda i, r: failures_text(r["failures"]), right=False))
    return cols


_PLANAR = ("whether the manager ran with planar=true, pruning every hypothesis of positive genus: the competition "
           "declares the suite's worlds planar (public knowledge), so the score used that prior")


def _planar_cell(row: dict[str, Any]) -> str:
    """``yes`` (every trial used the planar prior), ``no``, or ``k/n``."""
    k, n = row.get("planar", 0), row["trials"]
    return "yes" if k == n else "no" if k == 0 else f"{k}/{n}"


def _worlds_of(rows: list[dict[str, Any]]) -> tuple[int, int]:
    """(worlds, unidentifiable worlds) a suite table covers (rows of one suite share its worlds)."""
    return (max((r["worlds"] for r in rows), default=0),
            max((r["unidentifiable"] or 0 for r in rows), default=0))


def _unidentifiable(doc: dict[str, Any], track: str, suites: Iterable[str]) -> list[str]:
    """``suite: k of n`` for each suite whose worlds in this track include unidentifiable ones."""
    counts = {s: _worlds_of(doc["tracks"][track][s]) for s in suites}
    return [f"{s}: {bad} of {n}" for s, (n, bad) in counts.items() if bad]


_UNIDENT = ("a smaller map produces exactly the same observations from the anchored start, so there the truth "
            "is held or ranked first only by luck of N and tie order, and top-eq counts that smaller map as right")


def _legend(cols: list[Column]) -> list[str]:
    """One phrase per column, consecutive columns that mean the same (the per-suite ones) as one."""
    from itertools import groupby

    out = []
    for (note, legend), group in groupby(cols, key=lambda c: (c.note, c.legend)):
        heads = [c.header for c in group]
        out.append(f"{', '.join(heads)}{' ' + note if note else ''}: {legend}")
    return out


def captions(doc: dict[str, Any], track: str, suite: str | None, cols: list[Column],
             rows: list[dict[str, Any]], hidden: Sequence[Column] = ()) -> list[str]:
    """The sentences under a table: ranking rule (in full under a track's first table),
    interval methods, unidentifiable worlds, and a legend of every column."""
    rule = doc["rules"][track]
    first = suite is None or len(doc["tracks"][track]) == 1
    out = []
    if suite is None:
        out.append(f"Overall: the mean over the track's {len(doc['tracks'][track])} suites of each suite's "
                   f"{rule['label']} fraction (each suite weighs the same); entries missing a suite rank last; "
                   "ties: mean position across suites, then name.")
    if first:
        out.append(rule["text"] + (f" ({rule['note'][0].upper()}{rule['note'][1:]}.)" if rule.get("note") else ""))
    else:
        out.append(f"Ranked by {rule['label']}, then {rule['cost'].replace('_', ' ')}, then name.")
    methods = {part: sorted({r["methods"][part] for r in rows if r["methods"].get(part)}) for part in
               ("score", "cost")}
    text = "; ".join(f"{what}: " + ", ".join(METHODS[m] for m in methods[part])
                     for part, what in (("score", "fractions"), ("cost", "medians")) if methods[part])
    out.append(f"{int(CONFIDENCE * 100)}% intervals in brackets — {text}.")
    bad = _unidentifiable(doc, track, doc["tracks"][track] if suite is None else [suite])
    if bad:
        out.append(f"Unidentifiable worlds ({', '.join(bad)}): {_UNIDENT}.")
    out.append("Columns (fractions of trials): " + "; ".join(_legend(cols)) + "."
               + (f" Hidden at this width: {', '.join(c.header for c in hidden)} (--wide shows every column)."
                  if hidden else ""))
    return out


def _detail(doc: dict[str, Any], track: str, suite: str | None) -> str:
    """What a table covers: the track's fixed settings, or a suite's worlds (seeds, unidentifiable)."""
    settings = doc["rules"][track]["settings"]
    if suite is None:
        return settings
    rows = doc["tracks"][track][suite]
    trials = max((r["trials"] for r in rows), default=0)
    worlds, bad = _worlds_of(rows)
    extra = f", {trials // worlds} seeds each" if worlds and trials > worlds else ""
    unid = f", {bad} unidentifiable" if bad else ""
    return f"{worlds} worlds{extra}{unid}" + (f"; {settings}" if len(doc["tracks"][track]) == 1 else "")


def _title(doc: dict[str, Any], track: str, suite: str | None) -> str:
    where = "overall standing" if suite is None else f"suite {suite}"
    return f"{doc['competition']} v{doc['version']} — track {track} — {where} ({_detail(doc, track, suite)})"


def _tables(doc: dict[str, Any], wide: bool) -> Iterable[tuple[str, str | None, list[Column], list[dict]]]:
    """(track, suite or None for the standing, columns, rows) in board order: per track
    its standing, then each suite.  A one-suite track shows only that suite's table: its
    standing would repeat it."""
    for track, by_suite in doc["tracks"].items():
        rule = doc["rules"][track]
        if len(by_suite) > 1:
            rows = doc["standings"][track]
            yield track, None, [c for c in _columns(rule, rows, True, list(by_suite)) if wide or not c.wide], rows
        for suite, rows in by_suite.items():
            yield track, suite, [c for c in _columns(rule, rows, False) if wide or not c.wide], rows


def _descriptions(doc: dict[str, Any], track: str) -> list[tuple[str, str]]:
    names = sorted({entry_name(r["entry"]) for rows in doc["tracks"][track].values() for r in rows})
    return [(n, d) for n in names if (d := _description(doc.get("descriptions", {}), n))]


def _rich_table(cols: list[Column], rows: list[dict[str, Any]]) -> Table:
    from rich import box
    from rich.text import Text

    t = Table(box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, collapse_padding=True)
    for c in cols:
        t.add_column(c.header, justify="right" if c.right else "left", overflow="fold")
    for i, r in enumerate(rows, 1):  # Text: a cell is data, never rich markup (lbe[p=0.9], a plugin's text)
        t.add_row(*(Text(c.cell(i, r)) for c in cols))
    return t


def _fitted(cols: list[Column], rows: list[dict[str, Any]], width: int | None) -> tuple[Table, list[Column]]:
    """The table, dropping columns (highest ``drop`` first) until it fits ``width`` without
    wrapping a row; returns it and the dropped columns."""
    from rich.console import Console

    hidden: list[Column] = []
    t = _rich_table(cols, rows)
    if width is None:
        return t, hidden
    measure = Console(width=10_000)
    for c in sorted((c for c in cols if c.drop), key=lambda c: -c.drop):
        if measure.measure(t).maximum <= width:
            break
        hidden.append(c)
        t = _rich_table([k for k in cols if k not in hidden], rows)
    return t, hidden


def rich_tables(doc: dict[str, Any], wide: bool = False, width: int | None = None) -> list[Any]:
    """The board as rich renderables: per track its standing and the entries'
    descriptions, then per-suite tables, each followed by its rule, intervals and
    legend.  With ``width`` (the terminal's) and not ``wide``, columns the table cannot
    fit are left out and named.  Print with ``soft_wrap=False`` so text wraps at the width."""
    from rich.text import Text

    fit = None if wide else width
    # a track's suite tables share their columns, so they hide the same ones: fit all their rows at once
    pooled: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for track, suite, cols, rows in _tables(doc, wide):
        if suite is not None:
            pooled[track] += rows
    hide = {track: [c.header for c in _fitted(cols, pooled[track], fit)[1]]
            for track, suite, cols, rows in _tables(doc, wide) if suite is not None}
    out: list[Any] = []
    for track, suite, cols, rows in _tables(doc, wide):
        out.append(Text(_title(doc, track, suite), style="bold"))
        if suite is None:
            t, hidden = _fitted(cols, rows, fit)
        else:
            hidden = [c for c in cols if c.header in hide[track]]
            t = _rich_table([c for c in cols if c not in hidden], rows)
        shown = [c for c in cols if c not in hidden]
        out += [t, *(Text(c) for c in captions(doc, track, suite, shown, rows, hidden))]
        described = _descriptions(doc, track)
        if (suite is None or len(doc["tracks"][track]) == 1) and described:
            g = Table.grid(padding=(0, 2))
            g.add_column(no_wrap=True)
            g.add_column()
            for n, d in described:
                g.add_row(Text(n), Text(d))
            out += ["", g]
        out.append("")
    return out


def _md_table(cols: list[Column], rows: list[dict[str, Any]]) -> list[str]:
    return (["| " + " | ".join(c.header for c in cols) + " |", "|" + "---|" * len(cols)]
            + ["| " + " | ".join(c.cell(i, r) for c in cols) + " |" for i, r in enumerate(rows, 1)])


def sandbox_line(box: dict[str, Any]) -> str:
    """The provenance sentence for the sandbox the contestants ran in (a board's
    reader must see when a weaker one ran, not only the JSON)."""
    mode = box.get("mode", "?")
    tool = f" ({box['tool']})" if box.get("tool") else ""
    parts = [f"Sandbox: {mode}{tool}"]
    if box.get("isolation"):
        parts.append(str(box["isolation"]))
    if box.get("memory_mb") is not None:
        budget = f"one budget of {box['memory_mb']} MB and {box.get('max_procs', '?')} processes per contestant"
        parts.append(budget + (f", enforced by {box['budget']}" if box.get("budget") else ""))
    if box.get("network") is False:
        parts.append("no network")
    return "; ".join(parts) + "."


#: what a board's reader needs first (the Markdown board and the web site open with it)
INTRO = ("Solved = the true map is retained (anchored, rotation-preserving match) when the trial ends; "
         "top-eq = the top-ranked map predicts every observation the world can produce from the anchored "
         "start; rank-1 = the true map is ranked first.  Each track opens with its overall standing, then "
         "the per-suite detail; under each table, its ranking rule, interval method and columns.")


def markdown(doc: dict[str, Any]) -> str:
    """The board as Markdown, every column shown (a document has room)."""
    env = doc["environment"]
    lines = [f"# Leaderboard: {doc['competition']} (version {doc['version']})", "",
             f"Generated {env.get('date')} by topobench {env.get('topobench')} on {env.get('platform')} "
             f"({env.get('machine')}, {env.get('cpus')} CPUs), Python {env.get('python')}, numpy {env.get('numpy')}.",
             "", INTRO, "",
             "Plugins: " + ", ".join(f"{k} {v}" for k, v in doc["plugins"].items()), ""]
    if env.get("sandbox"):
        lines += [sandbox_line(env["sandbox"]), ""]
    lines += ["Suites:", ""]
    for s, m in doc["suites"].items():
        unid = f", {m['unidentifiable']} of {m['worlds']} worlds unidentifiable" if m.get("unidentifiable") else ""
        lines.append(f"- `{s}` v{m['version']} sha256 `{m['sha256']}`{unid}")
    for track, suite, cols, rows in _tables(doc, wide=True):
        where = "overall standing" if suite is None else f"suite `{suite}`"
        lines += ["", f"## Track {track}, {where}", "", f"*{_detail(doc, track, suite)}*", ""]
        lines += _md_table(cols, rows)
        for sentence in captions(doc, track, suite, cols, rows):
            lines += ["", sentence]
        described = _descriptions(doc, track)
        if (suite is None or len(doc["tracks"][track]) == 1) and described:
            lines += ["", "Entries:", ""] + [f"- `{n}`: {d}" for n, d in described]
    return "\n".join(lines) + "\n"


def board_paths(competition: str, out_dir: Path) -> tuple[Path, Path]:
    """The leaderboard's ``.json`` and ``.md`` files (the name is an identifier, never a path)."""
    return out_dir / f"{competition}.json", out_dir / f"{competition}.md"


def write(doc: dict[str, Any], out_dir: Path) -> tuple[Path, Path]:
    """Write both files, each replaced whole (a temporary file renamed over it), so
    a failure never leaves a half-written board; OSError becomes a one-line error."""
    from .errors import TopobenchError
    from .paths import write_whole

    j, m = board_paths(doc["competition"], out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        for path, text in ((j, json.dumps(doc, indent=1) + "\n"), (m, markdown(doc))):
            write_whole(path, text)
    except OSError as exc:
        raise TopobenchError(f"cannot write the leaderboard into {out_dir}: {exc.strerror or exc}") from None
    return j, m
