"""The leaderboard as a static web site: ``topobench leaderboard RESULTS... --html DIR``.

Layout: ``DIR/index.html`` lists the competitions; ``DIR/<competition>/index.html``
is a board (per track its overall standing, then per suite a table and a
trade-off plot, then provenance); ``DIR/<competition>/entry/<entry>.html`` is an
entry's page (its place in every table, its failed trials with their reasons,
links to any recordings).

Why it is built the way it is:

* **One scoring path.**  Pages render the document :func:`topobench.leaderboard.build`
  returns, with the board's own columns, titles and captions
  (:mod:`topobench.leaderboard`'s ``_tables``, ``captions``), so the site, the
  terminal and the Markdown board cannot disagree.  The records are read only for
  what a board summarises away: each failed trial, recordings, code hashes.
* **Self-contained.**  The stylesheet and the sorting script are package files
  inlined into every page; plots are SVG drawn here.  Nothing is fetched: a page
  opens from ``file://`` with no server and no network, and keeps working when
  the folder is copied or committed.
* **Untrusted text.**  Entry names, plugin names, descriptions, failure reasons
  and stderr tails come from plugins.  Every element is made by :func:`el`, which
  escapes every string child and attribute value; only :class:`Html` (markup this
  module made) goes in unescaped, so a ``<script>`` in a reason is text.  As a
  second wall each page's Content-Security-Policy allows only its own inline
  script and stylesheet, by hash.
* **Deterministic.**  The same results give byte-identical files: no clock is
  read, the only dates are the provenance stored beside the results, the
  results file is named by its base name and hash (never its path), and every
  collection is written in a fixed order.
"""

from __future__ import annotations

import base64
import hashlib
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from html import escape
from importlib.resources import files
from pathlib import Path
from typing import Any, Union
from urllib.parse import quote

from .. import leaderboard as lb
from ..names import is_name

__all__ = ["Html", "Source", "el", "render", "source", "write"]


class Html(str):
    """Markup made by this module, inserted as it is; any other ``str`` is escaped."""


Child = Union[str, int, float, None, Iterable["Child"]]
_VOID = {"meta", "br", "hr", "img", "link", "input"}


def _join(children: Iterable[Child]) -> Html:
    parts: list[str] = []
    for c in children:
        if c is None:
            continue
        if isinstance(c, Html):
            parts.append(c)
        elif isinstance(c, str):
            parts.append(escape(c, quote=True))
        elif isinstance(c, (int, float)):
            parts.append(escape(str(c)))
        else:
            parts.append(_join(c))
    return Html("".join(parts))


def el(tag: str, attrs: Mapping[str, Any] | None = None, *children: Child) -> Html:
    """An element; attribute values and string children are escaped (``None`` and
    ``False`` attributes are left out, ``True`` ones written bare)."""
    a = "".join(f" {k}" if v is True else f' {k}="{escape(str(v), quote=True)}"'
                for k, v in (attrs or {}).items() if v is not None and v is not False)
    return Html(f"<{tag}{a}>") if tag in _VOID else Html(f"<{tag}{a}>{_join(children)}</{tag}>")


# --- inputs ------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Source:
    """One competition's input: its board, the records it was built from, and where
    those came from (a name and hash, not a path: the site must not depend on where
    it was built)."""

    doc: dict[str, Any]  #: :func:`topobench.leaderboard.build`'s document
    records: Sequence[dict[str, Any]]
    results_name: str
    results_sha256: str
    recordings: Mapping[str, Path] = field(default_factory=dict)  #: trial key -> its recording (absolute)
    provenance: bool = True  #: whether ``doc["environment"]`` was stored with the results (not made up now)


def source(results: Path, doc: dict[str, Any], records: Sequence[dict[str, Any]],
           recordings: Path | None = None, provenance: bool = True) -> Source:
    """A :class:`Source` for a results file; with ``recordings`` (a ``compete --record``
    folder) each trial whose recording is there gets a link (found by the name
    ``compete`` gives it)."""
    from ..recording import recording_name

    found: dict[str, Path] = {}
    if recordings is not None:
        if not recordings.is_dir():
            from ..errors import OptionError

            raise OptionError(f"--recordings {recordings}: not a folder")
        for r in records:
            path = recordings / recording_name(r, r["key"])
            if path.is_file():
                found[r["key"]] = path.resolve()
    return Source(doc, list(records), results.name, hashlib.sha256(results.read_bytes()).hexdigest(), found,
                  provenance)


# --- naming ------------------------------------------------------------------------------------------------------

def _file_stem(name: str) -> str:
    """A file name for a competition or entry: itself when it is an identifier (the
    results store checks that), else a hash of it, so a hostile name is never a path."""
    return name if is_name(name) else "x-" + hashlib.sha256(name.encode()).hexdigest()[:16]


def entry_page(entry: str) -> str:
    """An entry page's path relative to its competition's folder."""
    return f"entry/{_file_stem(entry)}.html"


def competition_dir(competition: str) -> str:
    return _file_stem(competition)


# --- page frame --------------------------------------------------------------------------------------------------

def _asset(name: str) -> str:
    return files(__package__).joinpath(name).read_text(encoding="utf-8")


def _csp_hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def _page(title: str, crumbs: Sequence[tuple[str, str | None]], body: Iterable[Child]) -> str:
    """A whole page: the stylesheet and script inline and allowed by hash, nothing else."""
    css, js = _asset("site.css"), _asset("sort.js")
    csp = f"default-src 'none'; style-src {_csp_hash(css)}; script-src {_csp_hash(js)}; img-src data:"
    nav = el("nav", {"class": "crumbs"},
             [[(el("a", {"href": href}, text) if href else el("span", None, text)), " / " if i < len(crumbs) - 1
               else None] for i, (text, href) in enumerate(crumbs)])
    head = el("head", None, Html('<meta charset="utf-8">'),
              el("meta", {"http-equiv": "Content-Security-Policy", "content": csp}),
              el("meta", {"name": "viewport", "content": "width=device-width, initial-scale=1"}),
              el("title", None, title), el("style", None, Html(css)))
    return ("<!DOCTYPE html>\n" + el("html", {"lang": "en"}, head,
                                     el("body", None, nav, body, el("script", None, Html(js)))) + "\n")


# --- tables ------------------------------------------------------------------------------------------------------

_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?=\s|$)")


def _sort_value(header: str, text: str, row: Mapping[str, Any]) -> str | None:
    """A cell's ``data-value`` for the sorting script: its number, ``""`` for a
    missing value, ``None`` to sort as text."""
    if header in ("entry", "plugin"):
        return None
    if header == "failures":
        return str(sum(row["failures"].values()))  # the total, not the first status's count
    if text == "-":
        return ""
    m = _NUMBER.match(text)
    return m.group() if m else None


def _table(heads: Sequence[tuple[str, str, str | None]],
           rows: Iterable[tuple[Mapping[str, Any], Sequence[Child], Sequence[str | None]]],
           table_id: str | None = None, cls: str = "sortable") -> Html:
    """A sortable table: ``heads`` are (header, legend, the column's cell class:
    ``num``, ``wrap`` or None); each row is (``tr`` attributes, cells, the cells' sort values)."""
    thead = el("thead", None, el("tr", None, [el("th", {"scope": "col", "title": legend or None,
                                                        "class": "num" if kind == "num" else None}, h)
                                              for h, legend, kind in heads]))
    body = []
    for attrs, cells, values in rows:
        body.append(el("tr", attrs, [el("td", {"class": kind, "data-value": v}, c)
                                     for (_, _, kind), c, v in zip(heads, cells, values)]))
    return el("div", {"class": "scroll"}, el("table", {"class": cls, "id": table_id}, thead, el("tbody", None, body)))


def _board_table(cols: Sequence[lb.Column], rows: Sequence[dict[str, Any]], table_id: str) -> Html:
    """A board table with the board's own columns; each entry links to its page."""
    out = []
    for i, r in enumerate(rows, 1):
        cells: list[Child] = []
        values = []
        for c in cols:
            text = c.cell(i, r)
            cells.append(el("a", {"href": entry_page(r["entry"])}, text) if c.header == "entry" else text)
            values.append(_sort_value(c.header, text, r))
        out.append(({"data-pos": i, "data-entry": r["entry"]}, cells, values))
    return _table([(c.header, c.legend, "num" if c.right else None) for c in cols], out, table_id,
                  "sortable board")


# --- plots -------------------------------------------------------------------------------------------------------

#: one colour per entry (Tableau 10), the same entry the same colour on every plot of a page
PALETTE = ("#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f",
           "#bab0ac")


_COST = {"median_cover": "median steps to edge coverage", "median_steps": "median steps until the stop"}


def _f(x: float) -> str:
    return f"{x:.1f}"


def _ticks(lo: float, hi: float, log: bool) -> list[float]:
    """Axis ticks in [lo, hi]: 1-2-5 per decade on a log axis, a 1-2-5 step on a linear one."""
    if log:
        out = [m * 10.0 ** k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
               for m in (1, 2, 5)]
        return [t for t in out if lo <= t <= hi]
    raw = (hi - lo) / 5 or 1.0
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    return [k * step for k in range(math.ceil(lo / step), math.floor(hi / step) + 1)]


def _tick_text(t: float) -> str:
    return f"{t:,.0f}" if t >= 1 else f"{t:g}"


def plot(rows: Sequence[dict[str, Any]], rule: Mapping[str, Any], colours: Mapping[str, str], title: str) -> Html:
    """The trade-off of one suite: the board's score (y) against its median cost (x),
    one marker per entry (``g.point``), 95% intervals as error bars on both axes.
    Entries none of whose trials reached the cost sit in a strip on the right.  The
    x axis is logarithmic when the costs span a factor of ten (a random walk and
    a systematic strategy differ by that much)."""
    w, h, left, right, top, bottom, strip = 720, 340, 56, 170, 14, 44, 46
    cost = rule["cost"]
    xs = [v for r in rows if r[cost] is not None for v in (r[cost], *(r["cost_ci"] or ()))]
    missing = any(r[cost] is None for r in rows)
    x1 = w - right - (strip if missing else 0)
    lo, hi = (min(xs), max(xs)) if xs else (1.0, 10.0)
    log = bool(xs) and lo > 0 and hi / lo >= 10
    if log:
        lo, hi = lo / 1.2, hi * 1.2
    else:
        pad = (hi - lo) * 0.08 or max(abs(hi) * 0.1, 1.0)
        lo, hi = max(0.0, lo - pad), hi + pad

    def px(v: float) -> float:
        t = (math.log10(v) - math.log10(lo)) / (math.log10(hi) - math.log10(lo)) if log else (v - lo) / (hi - lo)
        return left + t * (x1 - left)

    def py(v: float) -> float:
        return top + (1 - v) * (h - top - bottom)

    parts: list[Child] = [el("title", None, title)]
    for t in (0, 0.25, 0.5, 0.75, 1):
        parts += [el("line", {"class": "grid", "x1": left, "x2": x1, "y1": _f(py(t)), "y2": _f(py(t))}),
                  el("text", {"class": "tick", "x": left - 6, "y": _f(py(t) + 4), "text-anchor": "end"}, f"{t:.2f}")]
    for t in (_ticks(lo, hi, log) if xs else []):
        parts += [el("line", {"class": "grid", "x1": _f(px(t)), "x2": _f(px(t)), "y1": top, "y2": h - bottom}),
                  el("text", {"class": "tick", "x": _f(px(t)), "y": h - bottom + 15, "text-anchor": "middle"},
                     _tick_text(t))]
    parts += [el("line", {"class": "axis", "x1": left, "x2": x1, "y1": h - bottom, "y2": h - bottom}),
              el("line", {"class": "axis", "x1": left, "x2": left, "y1": top, "y2": h - bottom}),
              el("text", {"x": _f((left + x1) / 2), "y": h - 8, "text-anchor": "middle"},
                 _COST[cost] + (" (log scale)" if log else "")),
              el("text", {"x": 14, "y": _f((top + h - bottom) / 2), "text-anchor": "middle",
                          "transform": f"rotate(-90 14 {_f((top + h - bottom) / 2)})"}, f"{rule['label']} fraction")]
    if missing:
        sx = x1 + strip / 2
        parts += [el("line", {"class": "grid", "x1": _f(x1 + 8), "x2": _f(x1 + 8), "y1": top, "y2": h - bottom}),
                  el("text", {"class": "tick", "x": _f(sx), "y": h - bottom + 15, "text-anchor": "middle"},
                     "not reached")]
    for i, r in enumerate(rows, 1):
        colour = colours.get(r["entry"], PALETTE[0])
        y = py(r["score"])
        reached = r[cost] is not None
        x = px(r[cost]) if reached else x1 + strip / 2
        ci, cci = r["score_ci"], r["cost_ci"] if reached else None
        tip = (f"{i}. {r['entry']}: {rule['label']} {lb._with_ci(r['score'], ci, '.2f')}; "
               f"{cost.replace('_', ' ')} {lb._with_ci(r[cost], cci, '.0f')}")
        bars: list[Child] = []
        if ci:
            a, b = py(ci[0]), py(ci[1])
            bars += [el("line", {"class": "bar", "stroke": colour, "x1": _f(x), "x2": _f(x), "y1": _f(a), "y2": _f(b)}),
                     *(el("line", {"class": "bar", "stroke": colour, "x1": _f(x - 4), "x2": _f(x + 4),
                                   "y1": _f(e), "y2": _f(e)}) for e in (a, b))]
        if cci:
            a, b = px(max(cci[0], lo)), px(min(cci[1], hi))
            bars += [el("line", {"class": "bar", "stroke": colour, "x1": _f(a), "x2": _f(b), "y1": _f(y), "y2": _f(y)}),
                     *(el("line", {"class": "bar", "stroke": colour, "x1": _f(e), "x2": _f(e),
                                   "y1": _f(y - 4), "y2": _f(y + 4)}) for e in (a, b))]
        marker = el("circle", {"class": "marker", "cx": _f(x), "cy": _f(y), "r": 5, "stroke": colour,
                               "fill": colour if reached else "#fff", "stroke-width": 1.6})
        ly = top + 6 + (i - 1) * 17
        legend = [el("rect", {"x": w - right + 12, "y": ly - 9, "width": 10, "height": 10, "fill": colour}),
                  el("text", {"x": w - right + 28, "y": ly}, f"{i}. {r['entry']}")]
        parts.append(el("g", {"class": "point", "data-entry": r["entry"]}, el("title", None, tip), bars, marker,
                        legend))
    return el("svg", {"class": "plot", "xmlns": "http://www.w3.org/2000/svg", "role": "img",
                      "viewBox": f"0 0 {w} {max(h, top + 17 * len(rows) + 8)}", "width": w,
                      "height": max(h, top + 17 * len(rows) + 8)}, parts)


def _plot_caption(doc: dict[str, Any], track: str, rows: Sequence[dict[str, Any]]) -> str:
    rule = doc["rules"][track]
    methods = sorted({m for r in rows for m in r["methods"].values() if m})
    return (f"Trade-off: the {rule['label']} fraction (ranked by) against the "
            f"{_COST[rule['cost']]}, one marker per entry, numbered by position; bars are 95% intervals "
            f"({', '.join(lb.METHODS[m] for m in methods)}). Hover a marker for its values.")


# --- pages -------------------------------------------------------------------------------------------------------

def _colours(doc: dict[str, Any]) -> dict[str, str]:
    names = sorted({r["entry"] for by_suite in doc["tracks"].values() for rows in by_suite.values() for r in rows})
    return {n: PALETTE[i % len(PALETTE)] for i, n in enumerate(names)}


def _anchor(track: str, suite: str | None) -> str:
    return f"{track}--{suite}" if suite else f"{track}--overall"


def _facts(pairs: Iterable[tuple[str, Child]]) -> Html:
    return el("dl", {"class": "facts"}, [[el("dt", None, k), el("dd", None, v)] for k, v in pairs if v is not None])


def _provenance(src: Source) -> list[Child]:
    """Versions, machine, sandbox, suites and their hashes, the code that ran and the results file."""
    doc, env = src.doc, src.doc["environment"] if src.provenance else {}
    out: list[Child] = [el("h2", {"id": "provenance"}, "Provenance")]
    out.append(_facts([("results file", el("code", None, src.results_name)),
                       ("its sha256", el("code", None, src.results_sha256)),
                       ("trials", str(len(src.records)))]))
    if env:
        out.append(el("h3", None, "Run"))
        out.append(_facts([(k, str(env[k])) for k in ("date", "topobench", "python", "numpy", "platform", "machine",
                                                      "cpus") if k in env]))
        if env.get("sandbox"):
            out.append(el("p", {"class": "caption"}, lb.sandbox_line(env["sandbox"])))
    else:
        out.append(el("p", {"class": "caption"}, "No provenance was stored beside the results (no "
                      f"{src.results_name}.meta.json): the machine and versions of the run are unknown."))
    out.append(el("h3", None, "Plugins"))
    out.append(_table([("plugin", "", None), ("version", "", None)],
                      [({"data-pos": i}, [k, v], [None, None]) for i, (k, v) in enumerate(doc["plugins"].items(), 1)]))
    code = sorted({(d, h) for r in src.records for d, h in (r.get("code") or {}).items()})
    if code:
        out.append(el("h3", None, "Code"))
        out.append(el("p", {"class": "caption"}, "The content hash of each distribution's installed files that "
                      "the trials ran (part of every trial's key, so edited code never reuses a result)."))
        out.append(_table([("distribution", "", None), ("content sha256", "", None)],
                          [({"data-pos": i}, [d, el("code", None, h)], [None, None])
                           for i, (d, h) in enumerate(code, 1)]))
    out.append(el("h3", None, "Suites"))
    rows = []
    for i, (s, m) in enumerate(doc["suites"].items(), 1):
        unid = m.get("unidentifiable")
        rows.append(({"data-pos": i}, [s, m["version"], str(m.get("worlds", "-")), _fmt(unid),
                                       el("code", None, m["sha256"])],
                     [None, None, str(m.get("worlds", "")), "" if unid is None else str(unid), None]))
    out.append(_table([("suite", "", None), ("version", "", None), ("worlds", "", "num"),
                       ("unidentifiable", lb._UNIDENT, "num"), ("sha256", "", None)], rows))
    return out


def _fmt(x: Any) -> str:
    return "-" if x is None else str(x)


def competition_page(src: Source, index: bool) -> str:
    """A competition's board: per track its tables (the board's columns, sortable),
    a trade-off plot under each suite table, captions and descriptions; then provenance."""
    doc = src.doc
    colours = _colours(doc)
    name = f"{doc['competition']} (version {doc['version']})"
    body: list[Child] = [el("h1", None, f"Leaderboard: {name}"), el("p", {"class": "caption"}, lb.INTRO)]
    toc = []
    for track, suite, _, _ in lb._tables(doc, wide=True):
        toc.append(el("li", None, el("a", {"href": "#" + _anchor(track, suite)},
                                     f"{track}: {'overall standing' if suite is None else suite}")))
    toc.append(el("li", None, el("a", {"href": "#provenance"}, "provenance")))
    body.append(el("ul", {"class": "caption"}, toc))
    seen: set[str] = set()
    for track, suite, cols, rows in lb._tables(doc, wide=True):
        if track not in seen:
            seen.add(track)
            body.append(el("h2", {"id": "track-" + track}, f"Track {track}"))
        body.append(el("h3", {"id": _anchor(track, suite)}, lb._title(doc, track, suite)))
        body.append(_board_table(cols, rows, "table-" + _anchor(track, suite)))
        if suite is not None:
            body.append(el("figure", {"class": "plot"},
                           plot(rows, doc["rules"][track], colours, f"{track}, suite {suite}"),
                           el("figcaption", None, _plot_caption(doc, track, rows))))
        body += [el("p", {"class": "caption"}, s) for s in lb.captions(doc, track, suite, cols, rows)]
        described = lb._descriptions(doc, track)
        if (suite is None or len(doc["tracks"][track]) == 1) and described:
            body.append(_facts([(el("a", {"href": entry_page(n)}, n), d) for n, d in described]))
    body += _provenance(src)
    crumbs = ([("all competitions", "../index.html")] if index else []) + [(name, None)]
    return _page(f"topobench leaderboard: {name}", crumbs, body)


def _entry_rows(doc: dict[str, Any], entry: str) -> list[tuple[str, str | None, int, int, dict[str, Any]]]:
    """(track, suite or None, position, of, row) for each board table the entry is in."""
    out = []
    for track, suite, _, rows in lb._tables(doc, wide=True):
        for i, r in enumerate(rows, 1):
            if r["entry"] == entry:
                out.append((track, suite, i, len(rows), r))
    return out


def _world(rec: Mapping[str, Any]) -> str:
    return str(rec.get("world", "-"))


def entry_page_html(src: Source, entry: str, out_dir: Path) -> str:
    """An entry's page: where it placed in every table, its failed trials (status,
    reason, the tail of its output) and links to any recordings of its trials."""
    doc = src.doc
    comp = f"{doc['competition']} (version {doc['version']})"
    mine = [r for r in sorted(src.records, key=lb._canonical) if r["entry"] == entry]
    versions = sorted({(r["plugin"], r["plugin_version"]) for r in mine})
    dists = sorted({(r.get("distribution"), r.get("content_hash")) for r in mine if r.get("content_hash")})
    body: list[Child] = [el("h1", None, entry)]
    if doc.get("descriptions", {}).get(entry):
        body.append(el("p", None, doc["descriptions"][entry]))
    body.append(_facts([("plugin", ", ".join(f"{p} {v}" for p, v in versions)),
                        ("installed files", [[el("code", None, f"{d} {h}"), el("br")] for d, h in dists] or None),
                        ("trials", str(len(mine)))]))

    body.append(el("h2", None, "Placings"))
    heads = [("track", "", None), ("table", "", None), ("position", "its place in that table", "num"),
             ("score", "the fraction the track ranks by [95% interval]", None),
             ("measure", "what the score counts", None), ("solved", "the true map held at the end", "num"),
             ("median cost", "median steps (to edge coverage; in the halting track until the stop) [95% interval]",
              None),
             ("trials", "", "num"), ("failures", lb._FAILURES, None)]
    rows = []
    for i, (track, suite, pos, of, r) in enumerate(_entry_rows(doc, entry), 1):
        rule = doc["rules"][track]
        cost = r.get(rule["cost"]) if suite is not None else None
        where = el("a", {"href": f"../index.html#{_anchor(track, suite)}"}, "overall" if suite is None else suite)
        cells = [track, where, f"{pos} of {of}", lb._with_ci(r["score"], r["score_ci"], ".2f"), rule["label"],
                 f"{r['solved']:.2f}", lb._with_ci(cost, r.get("cost_ci") if suite else None, ".0f"),
                 str(r["trials"]), lb.failures_text(r["failures"])]
        values = [None, None, str(pos), f"{r['score']:.6f}", None, f"{r['solved']:.6f}",
                  "" if cost is None else str(cost), str(r["trials"]), str(sum(r["failures"].values()))]
        rows.append(({"data-pos": i}, cells, values))
    body.append(_table(heads, rows))

    page_dir = (out_dir / competition_dir(doc["competition"]) / "entry").resolve()

    def link(rec: Mapping[str, Any]) -> Child:
        path = src.recordings.get(rec["key"])
        return None if path is None else el("a", {"href": quote(Path(os.path.relpath(path, page_dir)).as_posix())},
                                            path.name)

    failed = [r for r in mine if r["result"]["status"] != "ok"]
    body.append(el("h2", {"id": "failures"}, "Failures"))
    if not failed:
        body.append(el("p", None, "No trial of this entry failed."))
    else:
        body.append(el("p", {"class": "caption"}, lb._FAILURES[0].upper() + lb._FAILURES[1:] + "."))
        rows = []
        for i, r in enumerate(failed, 1):
            res = r["result"]
            tail = res.get("stderr_tail")
            reason = [res.get("reason") or "-",
                      el("details", None, el("summary", None, "output"), el("pre", None, tail)) if tail else None]
            cells = [r["track"], r["suite"], _world(r), str(r.get("repeat", "-")), str(r.get("seed", "-")),
                     res["status"], str(res.get("steps", "-")), el("div", None, reason), link(r) or "-"]
            values = [None, None, _world(r) if isinstance(r.get("world"), int) else None, str(r.get("repeat", "")),
                      str(r.get("seed", "")), None, str(res.get("steps", "")), None, None]
            rows.append(({"data-pos": i, "data-key": r["key"]}, cells, values))
        body.append(el("h3", None, f"Failed trials ({len(failed)})"))
        failed_table = _table([("track", "", None), ("suite", "", None), ("world", "", "num"), ("repeat", "", "num"),
                               ("seed", "", "num"), ("status", "", None), ("steps", "", "num"),
                               ("reason", "", "wrap"), ("recording", "", None)], rows)
        body.append(failed_table)

    body.append(el("h2", {"id": "recordings"}, "Recordings"))
    recorded = [r for r in mine if r["key"] in src.recordings]
    if recorded:
        body.append(el("p", {"class": "caption"}, "Rerun recordings of this entry's trials; open one with "
                       "`rerun FILE.rrd`."))
        body.append(_table([("track", "", None), ("suite", "", None), ("world", "", "num"), ("repeat", "", "num"),
                            ("status", "", None), ("recording", "", None)],
                           [({"data-pos": i}, [r["track"], r["suite"], _world(r), str(r.get("repeat", "-")),
                                               r["result"]["status"], link(r)],
                             [None, None, None, str(r.get("repeat", "")), None, None])
                            for i, r in enumerate(recorded, 1)]))
    else:
        body.append(el("p", None, "No recordings of this entry's trials were linked (`topobench leaderboard "
                       "RESULTS --html DIR --recordings FOLDER` links those `compete --record FOLDER` wrote)."))
    body.append(el("p", {"class": "caption"}, "Versions, machine and suite hashes: ",
                   el("a", {"href": "../index.html#provenance"}, "the board's provenance"), "."))
    return _page(f"topobench: {entry} in {comp}", [("all competitions", "../../index.html"),
                                                    (comp, "../index.html"), (entry, None)], body)


def index_page(sources: Sequence[Source]) -> str:
    """The list of competitions."""
    heads = [("competition", "", None), ("version", "", None), ("ranked by", "", None), ("tracks", "", None),
             ("entries", "", "num"), ("trials", "", "num"), ("run", "the date stored with the results", None),
             ("results file", "", None)]
    rows = []
    for i, s in enumerate(sources, 1):
        d = s.doc
        entries = {r["entry"] for by in d["tracks"].values() for rows_ in by.values() for r in rows_}
        rows.append(({"data-pos": i},
                     [el("a", {"href": f"{competition_dir(d['competition'])}/index.html"}, d["competition"]),
                      d["version"], d["rank_by"], ", ".join(d["tracks"]), str(len(entries)), str(len(s.records)),
                      str(d["environment"].get("date", "-")) if s.provenance else "-",
                      el("code", None, s.results_name)],
                     [None, None, None, None, str(len(entries)), str(len(s.records)), None, None]))
    body = [el("h1", None, "topobench leaderboards"), el("p", {"class": "caption"}, lb.INTRO), _table(heads, rows)]
    return _page("topobench leaderboards", [("all competitions", None)], body)


def render(sources: Sequence[Source], out_dir: Path) -> dict[str, str]:
    """Every page of the site, by path relative to ``out_dir`` (which only places the
    links to recordings), in a fixed order."""
    from ..errors import OptionError

    names = [s.doc["competition"] for s in sources]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise OptionError(f"two results files of competition {twice[0]!r}; a site holds one board per competition")
    pages = {"index.html": index_page(sources)}
    for s in sources:
        folder = competition_dir(s.doc["competition"])
        pages[f"{folder}/index.html"] = competition_page(s, True)
        for entry in sorted({r["entry"] for r in s.records}):
            pages[f"{folder}/{entry_page(entry)}"] = entry_page_html(s, entry, out_dir)
    return pages


def write(sources: Sequence[Source], out_dir: Path, inputs: Sequence[Path] = ()) -> list[Path]:
    """Write the site into ``out_dir``, each file replaced whole (a temporary file renamed
    over it); never one of ``inputs``.  Files of other competitions already there are
    left alone.  OSError becomes a one-line error."""
    from ..errors import OptionError, TopobenchError
    from ..paths import check_output_dir, same_file, write_whole

    pages = render(sources, out_dir)
    check_output_dir(out_dir, "--html")
    paths = [out_dir / rel for rel in pages]
    for p in paths:
        if any(same_file(p, i) for i in inputs):
            raise OptionError(f"--html {out_dir}: the page {p} would overwrite its input")
    try:
        for path, text in zip(paths, pages.values()):
            path.parent.mkdir(parents=True, exist_ok=True)
            write_whole(path, text)
    except OSError as exc:
        raise TopobenchError(f"cannot write the site into {out_dir}: {exc.strerror or exc}") from None
    return paths
