"""The leaderboard web site (``topobench leaderboard RESULTS --html DIR``).

Every check reads the pages as a browser would (an HTML parser here, headless
Chromium in ``test_the_site_in_a_real_browser``) and compares them with the
board's own document: one row per board row, one plot marker per entry, the
columns the board has.  Hostile plugin text (``<script>`` in an entry name, a
description, a failure reason, an output tail) must stay text.  The committed
site under ``leaderboards/site/`` must equal a fresh generation.
"""

from __future__ import annotations

import base64
import json
import os
import random
import select
import shutil
import signal
import subprocess
import time
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from topobench import leaderboard as lb
from topobench import site
from topobench.recording import recording_name
from topobench.harness.store import ResultsStore

from helpers import ROOT, run_cli
from test_leaderboard import rec as hand_rec

SITE = ROOT / "leaderboards" / "site"
COMMITTED = ("standard", "paper", "scale")
REGENERATE = ("topobench leaderboard leaderboards/standard.results.jsonl leaderboards/paper.results.jsonl "
              "leaderboards/scale.results.jsonl "
              "--html leaderboards/site")
HOSTILE = "<script>window.pwned=1</script>"
HOSTILE_REASON = '</td></tr></table><img src=x onerror="window.pwned=2"><script>window.pwned=3</script>'
HOSTILE_PLUGIN = '"><svg onload="window.pwned=4">'
ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}


def _records(hostile: bool = True, competition: str = "hand") -> list[dict[str, Any]]:
    """Two suites of a strategies track: ``zeta`` solves most and walks furthest, so
    sorting by median cover reorders the rows; the hostile entry (or ``omega``)
    never reaches coverage on ``s2`` (a missing cost) and fails with a reason."""
    bad = HOSTILE if hostile else "omega"
    out = []

    def rec(*args: Any, **kw: Any) -> dict[str, Any]:
        return hand_rec(*args, competition=competition, **kw)

    for w in range(6):
        out += [rec("zeta", w, cover_step=300 + w),
                rec("mid", w, solved=w > 1, cover_step=100 + w),
                rec("alpha", w, solved=w > 3, cover_step=200 + w, status="ok" if w else "exhausted",
                    reason=None if w else "the hypothesis set died out at step 7"),
                rec(bad, w, solved=w > 2, cover_step=50 + w, status="error" if w == 5 else "ok",
                    reason=HOSTILE_REASON if w == 5 else None,
                    stderr_tail="Traceback: <script>window.pwned=5</script>" if w == 5 else None)]
        out += [rec("zeta", w, suite="s2", cover_step=900), rec("mid", w, suite="s2", solved=w > 2, cover_step=400),
                rec("alpha", w, suite="s2", solved=w > 0, cover_step=700)]
        out.append(rec(bad, w, suite="s2", solved=w > 0, cover_step=None))
    if hostile:
        for r in out:
            if r["entry"] == HOSTILE:
                r["plugin"] = HOSTILE_PLUGIN
    return out


def _source(records: list[dict[str, Any]], meta: dict[str, Any] | None = None) -> site.Source:
    descriptions = {"zeta": "walks far", HOSTILE: "</dd><script>window.pwned=6</script>"}
    doc = lb.build(records, meta or {"date": "2026-01-02 03:04 UTC", "topobench": "0.3.0"}, descriptions)
    return site.Source(doc, records, "hand.jsonl", "0" * 64)


class Page(HTMLParser):
    """A page as the browser parses it: every tag with its attributes, the text, and
    per board table its rows' entries, per plot its markers' entries."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []
        self.scripts: list[str] = []
        self.tables: dict[str, list[str]] = {}
        self.headers: dict[str, list[str]] = {}
        self.plots: list[list[str]] = []
        self._in: list[str] = []
        self._table: str | None = None
        self._th = False
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.tags.append((tag, a))
        self._in.append(tag)
        if tag == "table" and "board" in (a.get("class") or ""):
            self._table = a["id"]
            self.tables[a["id"]], self.headers[a["id"]] = [], []
        elif tag == "tr" and self._table and "data-entry" in a:
            self.tables[self._table].append(a["data-entry"])
        elif tag == "th" and self._table:
            self._th = True
            self.headers[self._table].append("")
        elif tag == "svg":
            self.plots.append([])
        elif tag == "g" and a.get("class") == "point":
            self.plots[-1].append(a["data-entry"])

    def handle_endtag(self, tag: str) -> None:
        if tag == "table":
            self._table = None
        if tag == "th":
            self._th = False
        if self._in and self._in[-1] == tag:
            self._in.pop()

    def handle_data(self, data: str) -> None:
        if self._in and self._in[-1] == "script":
            self.scripts.append(data)
        self.text.append(data)
        if self._th and self._table:
            self.headers[self._table][-1] += data


def _board_tables(doc: dict[str, Any]) -> dict[str, tuple[list[str], list[str]]]:
    """Per board table: its column headers and its rows' entries, from the document."""
    return {f"table-{site._anchor(t, s)}": ([c.header for c in cols], [r["entry"] for r in rows])
            for t, s, cols, rows in lb._tables(doc, wide=True)}


# --- the pages, parsed ---------------------------------------------------------------------------------------

def test_pages_show_the_board_its_plots_and_the_entries_failures():
    src = _source(_records(hostile=False))
    pages = site.render([src], Path("/nowhere"))
    assert set(pages) == {"index.html", "hand/index.html"} | {f"hand/entry/{e}.html" for e in
                                                                ("alpha", "mid", "omega", "zeta")}
    board = Page(pages["hand/index.html"])
    want = _board_tables(src.doc)
    assert set(board.tables) == set(want)  # the standing and both suites
    for tid, (headers, entries) in want.items():
        assert board.tables[tid] == entries  # every row, in the board's order
        assert board.headers[tid] == headers  # the board's own columns (all of them, as in --wide)
    assert board.plots == [[r["entry"] for r in src.doc["tracks"]["strategies"][s]] for s in ("s1", "s2")]
    circles = [a for t, a in board.tags if t == "circle"]
    assert len(circles) == 8 and sum(a["fill"] == "#fff" for a in circles) == 1  # omega: "not reached" on s2
    bars = [a for t, a in board.tags if t == "line" and a.get("class") == "bar"]
    assert bars  # the intervals as error bars
    text = " ".join(board.text)
    assert "walks far" in text and "sha256" in text and "2026-01-02 03:04 UTC" in text  # provenance
    assert all(c in text for c in lb.captions(src.doc, "strategies", "s1", [], src.doc["tracks"]["strategies"]["s1"])
               [:2])
    alpha = Page(pages["hand/entry/alpha.html"])
    alpha_text = " ".join(alpha.text)
    assert "the hypothesis set died out at step 7" in alpha_text and "exhausted" in alpha_text
    assert "No trial of this entry failed." in " ".join(Page(pages["hand/entry/zeta.html"]).text)
    index = Page(pages["index.html"])
    assert ("a", {"href": "hand/index.html"}) in index.tags


def test_cells_carry_sort_values_numbers_missing_and_totals():
    src = _source(_records(hostile=False))
    page = site.render([src], Path("/nowhere"))["hand/index.html"]
    rows = src.doc["tracks"]["strategies"]["s2"]
    start = page.index('id="table-strategies--s2"')
    table = page[start:page.index("</table>", start)]
    cells = [a for t, a in Page(table).tags if t == "td"]
    per_row = len(cells) // len(rows)
    k = _board_tables(src.doc)["table-strategies--s2"][0].index("median cover")
    cover = [c.get("data-value") for c in cells[k::per_row]]
    assert cover == [("" if r["median_cover"] is None else format(r["median_cover"], ".0f")) for r in rows]
    fails = [c.get("data-value") for c in cells[per_row - 1::per_row]]  # failures: the total count
    assert fails == [str(sum(r["failures"].values())) for r in rows]


def test_hostile_plugin_text_stays_text():
    src = _source(_records())
    pages = site.render([src], Path("/nowhere"))
    assert all("<" not in rel and '"' not in rel for rel in pages)  # a hostile name is never a path
    js = (Path(site.__file__).parent / "sort.js").read_text()
    seen = set()
    for rel, text in pages.items():
        page = Page(text)
        assert [t for t, _ in page.tags if t == "script"] == ["script"], rel  # only the site's own script
        assert page.scripts == [js], rel
        assert not [t for t, _ in page.tags if t in ("img", "iframe", "object", "embed")], rel
        assert not [(t, k) for t, a in page.tags for k in a if k.startswith("on")], rel
        seen |= {s for s in (HOSTILE, HOSTILE_REASON, HOSTILE_PLUGIN, "</dd><script>window.pwned=6</script>",
                             "Traceback: <script>window.pwned=5</script>") if s in "".join(page.text)}
    assert len(seen) == 5  # each hostile string is shown, as text
    board = Page(pages["hand/index.html"])
    assert HOSTILE in board.tables["table-strategies--s1"]


def test_the_same_results_give_the_same_bytes():
    records = _records()
    first = site.render([_source(records)], Path("/nowhere"))
    shuffled = records[:]
    random.Random(1).shuffle(shuffled)
    assert site.render([_source(shuffled)], Path("/nowhere")) == first


# --- the command ----------------------------------------------------------------------------------------------

def _results(folder: Path, competition: str, meta: bool) -> Path:
    folder.mkdir()
    res = folder / f"{competition}.jsonl"
    store = ResultsStore(res)
    for r in _records(hostile=False, competition=competition):
        store.append(r)
    store.close()
    if meta:
        (folder / f"{competition}.jsonl.meta.json").write_text(json.dumps(
            {"date": "2026-01-02 03:04 UTC", "topobench": "0.3.0", "descriptions": {"zeta": "walks far"}}))
    return res


def test_html_writes_one_site_for_several_results_files(tmp_path):
    """One run, two competitions: ``hand`` with its provenance, ``bare`` without a
    meta file and with a recording of a failed trial."""
    hand, bare = _results(tmp_path / "a", "hand", True), _results(tmp_path / "b", "bare", False)
    failed = next(r for r in ResultsStore(bare).values() if r["entry"] == "alpha" and r["result"]["status"] != "ok")
    rec_dir = tmp_path / "rec"
    rec_dir.mkdir()
    (rec_dir / recording_name(failed, failed["key"])).write_bytes(b"rrd")
    out = tmp_path / "site"
    r = run_cli("leaderboard", str(hand), str(bare), "--html", str(out), "--recordings", str(rec_dir), env=ENV)
    assert r.code == 0, r.err
    assert r.out.startswith("wrote 11 pages into ")  # the index, and per competition its board and 4 entries
    written = {p.relative_to(out).as_posix(): p.read_text() for p in out.rglob("*") if p.is_file()}

    sources = []  # the same site from the library: the command adds nothing of its own
    for res, meta in ((hand, {"date": "2026-01-02 03:04 UTC", "topobench": "0.3.0"}), (bare, None)):
        records = list(ResultsStore(res).values())
        doc = lb.build(records, meta or lb.environment(), {"zeta": "walks far"})
        sources.append(site.source(res, doc, records, rec_dir, provenance=meta is not None))
    expected = site.render(sources, out)
    assert set(written) == set(expected)
    assert {k: v for k, v in written.items() if not k.startswith("bare/")} == \
           {k: v for k, v in expected.items() if not k.startswith("bare/")}  # byte for byte
    index = Page(written["index.html"])
    assert {a["href"] for t, a in index.tags if t == "a"} >= {"hand/index.html", "bare/index.html"}

    page = Page(written["bare/entry/alpha.html"])
    links = [a["href"] for t, a in page.tags if t == "a" and a.get("href", "").endswith(".rrd")]
    assert len(links) == 2  # in the failed trials and under recordings
    assert (out / "bare" / "entry" / links[0]).resolve() == (rec_dir / recording_name(failed, failed["key"])).resolve()
    assert not any(".rrd" in v for k, v in written.items() if k.startswith("hand/"))  # other keys: no recordings
    assert "No provenance was stored beside the results" in written["bare/index.html"]
    assert "UTC" not in written["bare/index.html"]  # no date made up now: the pages would change on every run
    assert "2026-01-02 03:04 UTC" in written["hand/index.html"]


@pytest.mark.parametrize("args, message", [
    (["missing.jsonl", "--html", "site"], "results file missing.jsonl does not exist"),
    (["a.jsonl", "b.jsonl"], "several results files make one web site: give --html DIR"),
    (["a.jsonl", "--recordings", "rec"], "--recordings needs --html"),
])
def test_bad_input_is_one_line_and_status_2(tmp_path, args, message):
    r = run_cli("leaderboard", *args, cwd=tmp_path, env=ENV)
    assert r.code == 2 and r.err.startswith(f"topobench: error: {message}") and r.err.count("\n") == 1, r.err
    assert not (tmp_path / "site").exists()


def test_two_results_files_of_one_competition_are_refused():
    src = _source(_records(hostile=False))
    with pytest.raises(Exception, match="two results files of competition 'hand'"):
        site.render([src, src], Path("/nowhere"))


# --- the committed site ---------------------------------------------------------------------------------------

def test_committed_site_is_a_fresh_generation():
    from topobench.cli import _descriptions, _read_results

    sources = []
    for name in COMMITTED:
        path = ROOT / "leaderboards" / f"{name}.results.jsonl"
        records, meta = _read_results(path)
        assert meta is not None and "descriptions" in meta, f"{path}'s meta file is missing or incomplete"
        sources.append(site.source(path, lb.build(records, meta, _descriptions(meta)), records))
    pages = site.render(sources, SITE)
    committed = {p.relative_to(SITE).as_posix() for p in SITE.rglob("*") if p.is_file()}
    assert committed == set(pages), f"leaderboards/site holds other files than a fresh generation; `{REGENERATE}`"
    stale = [rel for rel, text in pages.items() if (SITE / rel).read_text(encoding="utf-8") != text]
    assert not stale, f"stale pages {stale[:3]}...; regenerate with `{REGENERATE}`"


# --- a real browser -------------------------------------------------------------------------------------------

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


class Chromium:
    """Headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
    JSON messages, each ended by a NUL, on file descriptors 3 and 4).

    Why not selenium or playwright: the protocol is all this needs (open a page,
    evaluate, click, screenshot), a pipe needs nothing but the standard library,
    and there is no driver to keep in step with the distribution's Chromium
    (chromedriver must match its version exactly; playwright pins its own
    browser build and a Node runtime).  The click is a real mouse event at the
    header's position (``Input.dispatchMouseEvent``), not a script calling click().
    """

    def __init__(self, binary: str, profile: Path) -> None:
        to_chrome, self._out = os.pipe()
        self._in, from_chrome = os.pipe()

        def fds() -> None:  # in the child: the protocol's fds 3 (commands) and 4 (replies)
            os.dup2(to_chrome, 3)
            os.dup2(from_chrome, 4)

        args = [binary, "--headless", "--remote-debugging-pipe", f"--user-data-dir={profile}", "--no-first-run",
                "--no-default-browser-check", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars",
                "--window-size=1280,1800", "about:blank"]
        if os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # Chromium refuses to run its own sandbox as root
        self.proc = subprocess.Popen(args, pass_fds=(3, 4), preexec_fn=fds, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        os.close(to_chrome)
        os.close(from_chrome)
        self._buf = b""
        self._id = 0
        self.session: str | None = None
        target = self.call("Target.createTarget", {"url": "about:blank"}, browser=True)["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True},
                                 browser=True)["sessionId"]

    def call(self, method: str, params: dict[str, Any] | None = None, browser: bool = False) -> dict[str, Any]:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if self.session and not browser:
            msg["sessionId"] = self.session
        os.write(self._out, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + 60
        while True:
            while b"\0" not in self._buf:
                if not select.select([self._in], [], [], max(0.0, deadline - time.monotonic()))[0]:
                    raise TimeoutError(f"chromium did not answer {method}")
                chunk = os.read(self._in, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe during {method}")
                self._buf += chunk
            raw, _, self._buf = self._buf.partition(b"\0")
            reply = json.loads(raw)
            if reply.get("id") == self._id:  # events (no id) are not needed here
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def eval(self, expression: str) -> Any:
        res = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        assert "exceptionDetails" not in res, res["exceptionDetails"]
        return res["result"].get("value")

    def open(self, url: str) -> None:
        self.call("Page.navigate", {"url": url})
        deadline = time.monotonic() + 30
        while self.eval("location.href") != url or self.eval("document.readyState") != "complete":
            assert time.monotonic() < deadline, f"{url} did not load"
            time.sleep(0.05)

    def click(self, selector: str) -> None:
        box = self.eval(f"(() => {{ const e = document.querySelector({json.dumps(selector)}); e.scrollIntoView(); "
                        "const b = e.getBoundingClientRect(); return [b.x + b.width / 2, b.y + b.height / 2]; })()")
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", {"type": kind, "x": box[0], "y": box[1], "button": "left",
                                                   "clickCount": 1})

    def screenshot(self, path: Path) -> None:
        path.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"]))

    def close(self) -> None:
        try:
            self.call("Browser.close", browser=True)
            self.proc.wait(10)
        except Exception:
            pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # its own session: the browser and its helpers
            self.proc.wait()
        os.close(self._in)
        os.close(self._out)


def _chromium() -> str:
    """The browser; skipped on a machine without it, a failure in CI (``CI`` set),
    where ``.ci/run`` installs the distribution's ``chromium``."""
    if not os.access(CHROMIUM, os.X_OK):
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the browser test, but {CHROMIUM} is missing (.ci/run installs chromium)")
        pytest.skip(f"headless Chromium is not installed ({CHROMIUM}); apt-get install chromium")
    return CHROMIUM


def test_the_site_in_a_real_browser(tmp_path):
    """The board page in headless Chromium (the distribution's package): a row per
    board entry in every table, a marker per entry in every plot, a real click on a
    header sorts the rows (numbers as numbers, a missing value last) and a second
    reverses them; no hostile script ran; screenshots in ``tmp_path``.

    Driven over Chromium's DevTools protocol on a pipe (:class:`Chromium`), not
    selenium or playwright: no Python dependency, no chromedriver to match to the
    browser's exact version, no browser build of playwright's own."""
    binary = _chromium()
    src = _source(_records())
    site.write([src], tmp_path / "site")
    browser = Chromium(binary, tmp_path / "profile")
    try:
        browser.open((tmp_path / "site" / "hand" / "index.html").as_uri())
        tables = browser.eval("Object.fromEntries([...document.querySelectorAll('table.board')].map(t => "
                              "[t.id, [...t.tBodies[0].rows].map(r => r.dataset.entry)]))")
        want = _board_tables(src.doc)
        assert tables == {tid: entries for tid, (_, entries) in want.items()}  # a row per board entry
        plots = browser.eval("[...document.querySelectorAll('svg.plot')].map(s => "
                             "[...s.querySelectorAll('g.point circle.marker')].length)")
        assert plots == [len(src.doc["tracks"]["strategies"][s]) for s in ("s1", "s2")]  # a marker per entry
        assert browser.eval("document.querySelector('svg.plot').getBoundingClientRect().width") > 300  # drawn

        rows = src.doc["tracks"]["strategies"]["s2"]
        tid = "table-strategies--s2"
        col = want[tid][0].index("median cover") + 1
        board_order = [r["entry"] for r in rows]
        ascending = [r["entry"] for r in sorted(rows, key=lambda r: (r["median_cover"] is None,
                                                                     r["median_cover"] or 0))]
        descending = [r["entry"] for r in sorted(rows, key=lambda r: (r["median_cover"] is None,
                                                                      -(r["median_cover"] or 0)))]
        assert ascending != board_order and rows[-1]["median_cover"] is not None  # the sort has work to do
        order = f"[...document.getElementById('{tid}').tBodies[0].rows].map(r => r.dataset.entry)"
        browser.click(f"#{tid} thead th:nth-child({col})")
        assert browser.eval(order) == ascending  # numbers as numbers, the missing cost last
        browser.click(f"#{tid} thead th:nth-child({col})")
        assert browser.eval(order) == descending  # and back; missing still last
        assert browser.eval(f"document.querySelector('#{tid} thead th:nth-child({col})')"
                            ".getAttribute('aria-sort')") == "descending"
        browser.screenshot(tmp_path / "board.png")
        assert (tmp_path / "board.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert browser.eval("window.pwned === undefined")  # no hostile script ran

        browser.open((tmp_path / "site" / "hand" / site.entry_page(HOSTILE)).as_uri())
        assert browser.eval("document.querySelector('h1').textContent") == HOSTILE
        assert HOSTILE_REASON in browser.eval("document.body.textContent")
        assert browser.eval("window.pwned === undefined")
        browser.screenshot(tmp_path / "entry.png")
    finally:
        browser.close()


def test_a_missing_browser_skips_here_and_fails_in_ci(monkeypatch):
    monkeypatch.setitem(globals(), "CHROMIUM", "/nonexistent/chromium")
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="not installed"):
        _chromium()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI must run the browser test"):
        _chromium()
