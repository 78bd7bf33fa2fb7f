"""Bad input, table-driven: one line ``topobench: error: ...``, exit 2, no file changed.

Each row is a command line and the files it finds in an otherwise empty working
folder.  Most rows run ``topobench.cli.main`` in-process (a subprocess per row
would cost a plugin-loading interpreter each); the rows marked ``SUB`` run the
real ``topobench`` command as a subprocess.  For every row the test hashes
every file under the working folder before and after: nothing may be created,
changed or deleted — above all nothing run.

Then the properties the table cannot express: ``leaderboard`` never modifies
its input; ``results repair`` drops only a torn last line; a compete store
keeps a complete last record that lacks its newline; a 100 000-leaf star loads
(the port check is linear — it was quadratic, 21.8 s at 20 000 leaves).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

import pytest

from helpers import ROOT, run_cli

SUB = "subprocess"
STANDARD_RESULTS = ROOT / "leaderboards" / "standard.results.jsonl"


def _lines(n: int = 3) -> list[str]:
    """The first ``n`` lines of the shipped standard results (real records)."""
    with open(STANDARD_RESULTS) as f:
        return [next(f) for _ in range(n)]


def _record(**result: Any) -> dict[str, Any]:
    rec = json.loads(_lines(1)[0])
    rec["result"].update(result)
    return rec


def _comp(**track: Any) -> str:
    """A small valid competition with one track's fields overridden."""
    t = {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 1}], "manager": "hma",
         "manager_options": {"n": 4}, "stop": "cover:200"}
    t.update(track)
    return json.dumps({"name": "bad", "version": "1", "description": "d", "seed": 1, "tracks": [t]})


def _comp_top(**top: Any) -> str:
    doc = json.loads(_comp())
    doc.update(top)
    return json.dumps(doc)


def _world(**fields: Any) -> str:
    w: dict[str, Any] = {"name": "w", "rotation": [[1, 2], [2, 0], [0, 1]]}
    w.update(fields)
    return json.dumps(w)


def _log(observations: Any, actions: Any) -> str:
    return json.dumps({"observations": observations, "actions": actions})


OBS3 = [{"degree": 2, "features": [0.5, 1.0]}] * 3
GOOD_LOG = _log(OBS3, [1, 1])
DEEP = "[" * 200_000 + "]" * 200_000
BIG_INT = "1" + "0" * 5000

# (id, argv, {file: text or bytes or None for a folder}, words in the error[, SUB])
CASES: list[tuple[Any, ...]] = [
    # --- competition files: resolved and validated before anything runs ---------------------------
    ("comp-stop-bogus", ["compete", "c.json"], {"c.json": _comp(stop="bogus")}, "unknown stop rule 'bogus'", SUB),
    ("comp-unknown-manager", ["compete", "c.json"], {"c.json": _comp(manager="nope")}, "unknown manager 'nope'"),
    ("comp-n-negative", ["compete", "c.json"], {"c.json": _comp(manager_options={"n": -1})},
     "option 'n' of competition 'bad', track 'strategies': manager 'hma': Input should be greater than or equal to 1"),
    ("comp-p-2", ["compete", "c.json"], {"c.json": _comp(name="managers", strategy="lbe", strategy_options={"p": 2})},
     "option 'p'", SUB),
    ("comp-n-huge", ["compete", "c.json"], {"c.json": _comp(manager_options={"n": 10**12})},
     "less than or equal to 1048576"),
    ("comp-n-string", ["compete", "c.json"], {"c.json": _comp(manager_options={"n": "100"})}, "valid integer"),
    ("comp-unknown-option", ["compete", "c.json"], {"c.json": _comp(manager_options={"q": 1})}, "unknown option 'q'"),
    ("comp-track-nope", ["compete", "c.json", "--track", "nope"], {"c.json": _comp()},
     "--track 'nope': competition 'bad' has tracks strategies", SUB),
    ("comp-entry-nope", ["compete", "c.json", "--entry", "nope"], {"c.json": _comp()}, "--entry 'nope' is not an installed strategy"),
    ("comp-only-alone", ["compete", "c.json", "--only"], {"c.json": _comp()}, "--only runs the --entry entries alone"),
    ("comp-grid-empty", ["compete", "c.json"], {"c.json": _comp(entries=[{"name": "lbe", "grid": {"p": []}}])},
     "entry 'lbe': the grid of 'p' is empty"),
    ("comp-grid-twice", ["compete", "c.json"], {"c.json": _comp(entries=[{"name": "lbe", "grid": {"p": [0.9, 0.9]}}])},
     "the grid of 'p' lists a value twice"),
    ("comp-grid-fixed-too", ["compete", "c.json"],
     {"c.json": _comp(entries=[{"name": "lbe", "options": {"p": 0.5}, "grid": {"p": [0.9]}}])},
     "option 'p' is both fixed and in the grid"),
    ("comp-grid-path", ["compete", "c.json"], {"c.json": _comp(entries=[{"name": "lbe", "grid": {"p": ["../x"]}}])},
     "its row 'lbe[p=../x]' is not a label"),
    ("comp-grid-list", ["compete", "c.json"], {"c.json": _comp(entries=[{"name": "lbe", "grid": {"p": [[1]]}}])},
     "option 'p' must be a number, true/false, null or a word"),
    ("comp-grid-huge", ["compete", "c.json"],
     {"c.json": _comp(entries=[{"name": "lbe", "grid": {"p": list(range(20)), "q": list(range(20))}}])},
     "its grid has 400 combinations, over 256"),
    ("comp-grid-bad-value", ["compete", "c.json"], {"c.json": _comp(entries=[{"name": "lbe", "grid": {"p": [0.9, 2]}}])},
     "entry 'lbe[p=2]': strategy 'lbe'"),
    ("comp-grid-twice-listed", ["compete", "c.json"],
     {"c.json": _comp(entries=[{"name": "lbe", "options": {"p": 0.9}}, {"name": "lbe", "grid": {"p": [0.9]}}])},
     "entry 'lbe[p=0.9]' is listed twice"),
    ("comp-name-slash", ["compete", "c.json"], {"c.json": _comp_top(name="a/b")}, "name: 'a/b' is not a name"),
    ("comp-name-escape", ["compete", "c.json"], {"c.json": _comp_top(name="../../escaped")}, "is not a name", SUB),
    ("comp-version-slash", ["compete", "c.json"], {"c.json": _comp_top(version="1/2")}, "version: '1/2' is not a name"),
    ("comp-repeats-huge", ["compete", "c.json"], {"c.json": _comp(suites=[{"suite": "ci-tiny", "repeats": 10**9}])},
     "repeats: Input should be less than or equal to 1000"),
    ("comp-too-many-trials", ["compete", "c.json"],
     {"c.json": _comp(suites=[{"suite": s, "repeats": 1000}  # 4 x 100 worlds x 1000 x the 3 built-in strategies
                              for s in ("paper-10-1.2", "paper-10-1.4", "paper-10-1.6", "paper-10-1.8")])},
     "over the limit of 1000000 (MAX_TRIALS)"),
    ("comp-unknown-suite", ["compete", "c.json"], {"c.json": _comp(suites=[{"suite": "nope"}])}, "unknown suite 'nope'"),
    ("comp-worlds-over", ["compete", "c.json"], {"c.json": _comp(suites=[{"suite": "ci-tiny", "worlds": 999}])},
     "has 8 worlds, fewer than the 999"),
    ("comp-no-suites", ["compete", "c.json"], {"c.json": _comp(suites=[])}, "suites: List should have at least 1"),
    ("comp-dup-suite", ["compete", "c.json"], {"c.json": _comp(suites=[{"suite": "ci-tiny"}] * 2)},
     "suite 'ci-tiny' is listed twice"),
    ("comp-exclude-unknown", ["compete", "c.json"], {"c.json": _comp(exclude=["nope"])}, "unknown strategy 'nope'"),
    ("comp-dup-track", ["compete", "c.json"],
     {"c.json": _comp_top(tracks=[json.loads(_comp())["tracks"][0]] * 2)}, "track 'strategies' is listed twice"),
    ("comp-stop-huge", ["compete", "c.json"], {"c.json": _comp(stop="cover:" + "9" * 40)}, "(MAX_STEPS)"),
    ("comp-stop-number", ["compete", "c.json"], {"c.json": _comp(stop=5)}, "stop: Input should be a valid string"),
    ("comp-seed-string", ["compete", "c.json"], {"c.json": _comp_top(seed="5")}, "seed: Input should be a valid integer"),
    ("comp-seed-digits", ["compete", "c.json"], {"c.json": _comp().replace('"seed": 1', '"seed": ' + BIG_INT)},
     "5001-digit number, over the limit of 40 characters"),
    ("comp-memory-huge", ["compete", "c.json"], {"c.json": _comp_top(memory_mb=10**12)}, "memory_mb"),
    ("comp-time-nan", ["compete", "c.json"], {"c.json": _comp().replace('"seed": 1', '"seed": 1, "time_limit_s": NaN')},
     "NaN is not a number JSON allows"),
    ("comp-sigma-inf", ["compete", "c.json"], {"c.json": _comp().replace('"stop"', '"features": {"sigma": 1e999}, "stop"')},
     "1e999 is out of the range of a float"),
    ("comp-nested", ["compete", "c.json"], {"c.json": DEEP}, "nested more than 64 levels", SUB),
    ("comp-not-utf8", ["compete", "c.json"], {"c.json": b'{"name": "\xff"}'}, "not UTF-8 text"),
    ("comp-folder", ["compete", "c.json"], {"c.json": None}, "is a directory"),
    ("comp-list", ["compete", "c.json"], {"c.json": "[]"}, "(top level)"),
    ("comp-unknown-name", ["compete", "nope"], {}, "unknown competition 'nope'"),
    # --- compete options and its files ------------------------------------------------------------
    ("compete-workers-0", ["compete", "c.json", "--workers", "0"], {"c.json": _comp()},
     "Invalid value for '--workers'", SUB),
    ("compete-results-dir", ["compete", "c.json", "--results", "r"], {"c.json": _comp(), "r": None},
     "--results r is a folder"),
    ("compete-out-file", ["compete", "c.json", "--results", "r.jsonl", "--out", "o"], {"c.json": _comp(), "o": "x"},
     "--out o is a file"),
    ("compete-out-over-results", ["compete", "c.json", "--results", "bad.json", "--out", "."], {"c.json": _comp()},
     "would overwrite the results file"),
    ("compete-record-file", ["compete", "c.json", "--results", "r.jsonl", "--record", "o"],
     {"c.json": _comp(), "o": "x"}, "--record o is a file"),
    ("compete-record-only", ["compete", "c.json", "--record", "rec", "--record-only", "bogus"], {"c.json": _comp()},
     "--record-only 'bogus'"),
    ("compete-executor", ["compete", "c.json", "--executor", "slurm"], {"c.json": _comp()}, "unknown executor 'slurm'"),
    ("compete-foreign-results", ["compete", "c.json", "--results", "r.jsonl"],
     {"c.json": _comp(), "r.jsonl": "".join(_lines())}, "holds records of competition 'standard', not 'bad'", SUB),
    ("compete-executor-torn-results", ["compete", "c.json", "--executor", "slurm", "--results", "r.jsonl"],
     {"c.json": _comp(), "r.jsonl": _lines(1)[0] + '{"key": "ab'}, "unknown executor 'slurm'"),
    ("compete-corrupt-results", ["compete", "c.json", "--results", "r.jsonl"],
     {"c.json": _comp(), "r.jsonl": _lines(1)[0] + "{oops\n" + _lines(2)[1]},
     "line 2 is not a result record (not valid JSON"),
    # --- world files ------------------------------------------------------------------------------
    ("world-nested", ["run", "--world", "w.json"], {"w.json": DEEP}, "nested more than 64 levels", SUB),
    ("world-digits", ["run", "--world", "w.json"], {"w.json": _world().replace("[1, 2]", "[1, " + BIG_INT + "]")},
     "5001-digit number"),
    ("world-nan-position", ["run", "--world", "w.json"],
     {"w.json": _world(positions=[[0, 0], [1, 0], [0, 1]]).replace("[1, 0]", "[NaN, 0]")}, "NaN is not a number"),
    ("world-inf-position", ["run", "--world", "w.json"],
     {"w.json": _world(positions=[[0, 0], [1, 0], [0, 1]]).replace("[1, 0]", "[1e999, 0]")}, "out of the range"),
    ("world-huge-feature", ["run", "--world", "w.json"], {"w.json": _world(features=[[1e300], [0.0], [0.0]])},
     "features.0.0: Input should be less than or equal to 1000000"),
    ("world-partial-features", ["run", "--world", "w.json"], {"w.json": _world(features=[[1.0, 2.0], [1.0], [0.0, 0.0]])},
     "features rows have different lengths"),
    ("world-empty-feature", ["run", "--world", "w.json"], {"w.json": _world(features=[[], [], []])},
     "features must be 3 rows of equal length >= 1"),
    ("world-bool-string", ["run", "--world", "w.json"], {"w.json": _world(multigraph="false")},
     "multigraph: Input should be a valid boolean"),
    ("world-true-neighbour", ["run", "--world", "w.json"], {"w.json": _world(rotation=[[True, 2], [2, 0], [0, 1]])},
     "rotation.0.0: Input should be a valid integer"),
    ("world-float-neighbour", ["run", "--world", "w.json"], {"w.json": _world(rotation=[[1.0, 2], [2, 0], [0, 1]])},
     "rotation.0.0: Input should be a valid integer"),
    ("world-one-sided", ["run", "--world", "w.json"], {"w.json": _world(rotation=[[1, 2], [2], [0, 1]])},
     "edge 0-1 is listed 1 time(s) at vertex 0 but 0 time(s) at vertex 1"),
    ("world-name-number", ["run", "--world", "w.json"], {"w.json": _world(name=5)}, "name: Input should be a valid string"),
    ("world-not-utf8", ["run", "--world", "w.json"], {"w.json": b"\xff\xfe"}, "not UTF-8 text"),
    ("world-nodelink-nan", ["run", "--world", "w.json"],
     {"w.json": '{"nodes": [{"id": 0, "x": NaN, "y": 0}], "links": []}'}, "NaN is not a number"),
    ("world-suite-digits", ["run", "--world", "ci-tiny:" + BIG_INT], {}, "not of the form SUITE:INDEX"),
    ("world-suite-index", ["run", "--world", "ci-tiny:999"], {}, "has worlds 0..7, not 999"),
    ("world-suite-negative", ["run", "--world", "ci-tiny:-1"], {}, "not -1"),
    # --- observation logs -------------------------------------------------------------------------
    ("log-nested", ["infer", "l.json"], {"l.json": DEEP}, "nested more than 64 levels"),
    ("log-digits", ["infer", "l.json"], {"l.json": _log(OBS3, [1, 1]).replace("[1, 1]", "[1, " + BIG_INT + "]")},
     "5001-digit number"),
    ("log-nan-feature", ["infer", "l.json"], {"l.json": GOOD_LOG.replace("0.5", "NaN", 1)}, "NaN is not a number"),
    ("log-inf-feature", ["infer", "l.json"], {"l.json": GOOD_LOG.replace("0.5", "-Infinity", 1)}, "-Infinity is not"),
    ("log-huge-feature", ["infer", "l.json"], {"l.json": GOOD_LOG.replace("0.5", "1e300", 1)},
     "less than or equal to 1000000", SUB),
    ("log-partial-features", ["infer", "l.json"],
     {"l.json": _log([OBS3[0], {"degree": 2}, OBS3[0]], [1, 1])}, "observation 1 has no feature vector"),
    ("log-feature-lengths", ["infer", "l.json"],
     {"l.json": _log([OBS3[0], {"degree": 2, "features": [1.0]}, OBS3[0]], [1, 1])}, "different lengths"),
    ("log-action-true", ["infer", "l.json"], {"l.json": _log(OBS3, [True, 1])}, "actions.0: Input should be a valid integer"),
    ("log-degree-string", ["infer", "l.json"], {"l.json": _log([{"degree": "2"}] * 3, [1, 1])}, "valid integer"),
    ("log-feature-string", ["infer", "l.json"], {"l.json": GOOD_LOG.replace("0.5", '"0.5"', 1)}, "valid number"),
    ("log-action-range", ["infer", "l.json"], {"l.json": _log(OBS3, [2, 1])}, "action 2 at step 0 is out of range"),
    ("log-counts", ["infer", "l.json"], {"l.json": _log(OBS3, [1])}, "3 observations and 1 actions"),
    ("log-missing", ["infer", "l.json"], {}, "log l.json: no such file"),
    ("log-folder", ["infer", "l.json"], {"l.json": None}, "is a directory"),
    ("infer-n-0", ["infer", "l.json", "-n", "0"], {"l.json": GOOD_LOG}, "Invalid value for '-n'", SUB),
    ("infer-n-huge", ["infer", "l.json", "-n", "2000000"], {"l.json": GOOD_LOG}, "less than or equal to 1048576"),
    ("infer-top-negative", ["infer", "l.json", "--top", "-1"], {"l.json": GOOD_LOG}, "Invalid value for '--top'"),
    # --- run ----------------------------------------------------------------------------------------
    ("run-sigma-nan", ["run", "--world", "ci-tiny:0", "--features", "sigma=nan"], {}, "sigma: Input should be a finite",
     SUB),
    ("run-sigma-inf", ["run", "--world", "ci-tiny:0", "--features", "sigma=inf"], {}, "finite number"),
    ("run-sigma-huge", ["run", "--world", "ci-tiny:0", "--features", "sigma=1e9"], {}, "less than or equal to 1000000"),
    ("run-features-m", ["run", "--world", "ci-tiny:0", "--features", "sigma=1,m=1000"], {}, "m: Input should be less"),
    ("run-features-key", ["run", "--world", "ci-tiny:0", "--features", "tau=1"], {}, "use sigma=S[,m=M]"),
    ("run-save-log-root", ["run", "--world", "ci-tiny:0", "--save-log", "/"], {}, "--save-log / is a folder", SUB),
    ("run-save-log-under-file", ["run", "--world", "ci-tiny:0", "--save-log", "f/log.json"], {"f": "x"},
     "is a file, not a folder"),
    ("run-record-folder", ["run", "--world", "ci-tiny:0", "--record", "d"], {"d": None}, "--record d is a folder"),
    ("run-seed-negative", ["run", "--world", "ci-tiny:0", "--seed", "-1"], {}, "Invalid value for '--seed'", SUB),
    ("run-seed-huge", ["run", "--world", "ci-tiny:0", "--seed", str(2**64)], {}, "Invalid value for '--seed'"),
    ("run-stop-bogus", ["run", "--world", "ci-tiny:0", "--stop", "bogus"], {}, "unknown stop rule 'bogus'"),
    ("run-stop-huge", ["run", "--world", "ci-tiny:0", "--stop", "cover:99999999999"], {}, "(MAX_STEPS)"),
    ("run-stop-sign", ["run", "--world", "ci-tiny:0", "--stop", "steps:+5"], {}, "is not a whole number"),
    ("run-p-2", ["run", "--world", "ci-tiny:0", "--strategy-option", "p=2"], {}, "option 'p'"),
    ("run-n-negative", ["run", "--world", "ci-tiny:0", "--manager-option", "n=-1"], {}, "option 'n'"),
    ("run-option-inf", ["run", "--world", "ci-tiny:0", "--manager-option", "omega=inf"], {}, "must be a finite number"),
    ("run-option-twice", ["run", "--world", "ci-tiny:0", "--features", "sigma=1,sigma=2"], {}, "'sigma' is given twice"),
    ("run-save-log-proc", ["run", "--world", "ci-tiny:0", "--save-log", "/proc/x.json"], {}, "/proc is not writable"),
    ("run-option-form", ["run", "--world", "ci-tiny:0", "--strategy-option", "p"], {}, "not of the form KEY=VALUE"),
    ("run-unknown-strategy", ["run", "--world", "ci-tiny:0", "--strategy", "nope"], {}, "unknown strategy 'nope'"),
    ("run-no-world", ["run"], {}, "Missing option '--world'"),
    ("run-unknown-option", ["run", "--bogus"], {}, "No such option: --bogus"),
    # --- leaderboard --------------------------------------------------------------------------------
    ("lb-missing", ["leaderboard", "r.jsonl"], {}, "does not exist"),
    ("lb-folder", ["leaderboard", "r"], {"r": None}, "is a directory", SUB),
    ("lb-not-utf8", ["leaderboard", "r.jsonl"], {"r.jsonl": _lines(1)[0].encode() + b"\xff\xfe\n"},
     "line 2 is not a result record (not UTF-8 text)"),
    ("lb-corrupt-middle", ["leaderboard", "r.jsonl"], {"r.jsonl": _lines(1)[0] + "{oops\n" + _lines(2)[1]},
     "line 2 is not a result record (not valid JSON"),
    ("lb-corrupt-names-repair", ["leaderboard", "r.jsonl"], {"r.jsonl": "[1]\n" + _lines(1)[0]},
     "run `topobench results repair r.jsonl --drop-corrupt`"),
    ("lb-missing-field", ["leaderboard", "r.jsonl"],
     {"r.jsonl": json.dumps({k: v for k, v in _record().items() if k != "competition"}) + "\n"},
     "competition: Field required"),
    ("lb-solved-string", ["leaderboard", "r.jsonl"], {"r.jsonl": json.dumps(_record(solved="false")) + "\n"},
     "result.solved: Input should be a valid boolean", SUB),
    ("lb-duplicate-key", ["leaderboard", "r.jsonl"],
     {"r.jsonl": json.dumps(_record(solved=True))[:-1] + ', "competition": "standard"}\n'},
     "the key 'competition' appears twice"),
    ("lb-steps-bool", ["leaderboard", "r.jsonl"], {"r.jsonl": json.dumps(_record(steps=True)) + "\n"},
     "result.steps: Input should be a valid integer"),
    ("lb-steps-huge", ["leaderboard", "r.jsonl"], {"r.jsonl": json.dumps(_record(steps=10**30)) + "\n"},
     "result.steps: Input should be less than or equal to 9223372036854775807"),
    ("lb-nan-wall", ["leaderboard", "r.jsonl"], {"r.jsonl": json.dumps(_record(wall_s=float("nan"))) + "\n"},
     "NaN is not a number"),
    ("lb-escaping-name", ["leaderboard", "r.jsonl", "--out", "o"],
     {"r.jsonl": json.dumps({**_record(), "competition": "../../x"}) + "\n"}, "is not a name"),
    ("lb-bad-key", ["leaderboard", "r.jsonl"], {"r.jsonl": json.dumps({**_record(), "key": "k"}) + "\n"},
     "key: String should match pattern"),
    ("lb-a-world-file", ["leaderboard", "w.json"], {"w.json": _world()}, "line 1 is not a result record (key: Field"),
    ("lb-empty", ["leaderboard", "r.jsonl"], {"r.jsonl": ""}, "holds no records"),
    ("lb-mixed", ["leaderboard", "r.jsonl"],
     {"r.jsonl": _lines(1)[0] + json.dumps({**_record(), "key": "f" * 64, "competition": "other"}) + "\n"},
     "mixes competitions other, standard"),
    ("lb-out-file", ["leaderboard", "r.jsonl", "--out", "o"], {"r.jsonl": "".join(_lines()), "o": "x"},
     "--out o is a file", SUB),
    ("lb-out-over-input", ["leaderboard", "standard.json", "--out", "."], {"standard.json": "".join(_lines())},
     "would overwrite its input"),
    ("lb-bad-meta", ["leaderboard", "r.jsonl"], {"r.jsonl": "".join(_lines()), "r.jsonl.meta.json": "{"},
     "results meta file r.jsonl.meta.json: not valid JSON"),
    ("lb-meta-list", ["leaderboard", "r.jsonl"], {"r.jsonl": "".join(_lines()), "r.jsonl.meta.json": "[]"},
     "not a JSON object"),
    # --- results repair -----------------------------------------------------------------------------
    ("repair-corrupt-middle", ["results", "repair", "r.jsonl"], {"r.jsonl": _lines(1)[0] + "{oops\n" + _lines(2)[1]},
     "line 2 is not a result record", SUB),
    ("repair-not-results", ["results", "repair", "w.json"], {"w.json": _world()}, "line 1 is not a result record"),
    ("repair-binary", ["results", "repair", "b"], {"b": b"\x00\x01"}, "not valid JSON"),
    ("repair-missing", ["results", "repair", "r.jsonl"], {}, "no such file"),
    ("repair-folder", ["results", "repair", "r"], {"r": None}, "is a directory"),
    # --- the rest of the command line ------------------------------------------------------------------
    ("check-unknown", ["check", "nope"], {}, "nope"),
    ("new-plugin-path", ["new-plugin", "../x"], {}, "plugin name '../x'"),
    ("new-plugin-newline", ["new-plugin", "x\n"], {}, "plugin name 'x\\n'"),
    ("new-plugin-dir-file", ["new-plugin", "x", "--dir", "f"], {"f": "x"}, "--dir f is a file"),
    ("reproduce-results-file", ["reproduce", "fig8", "--results", "f"], {"f": "x"}, "--results f is a file"),
    ("reproduce-executor", ["reproduce", "fig8", "--executor", "slurm"], {}, "unknown executor 'slurm'"),
    ("unknown-command", ["bogus"], {}, "No such command 'bogus'"),
]


def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        out[rel] = "<dir>" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _populate(folder: Path, files: dict[str, Any]) -> None:
    for name, content in files.items():
        p = folder / name
        if content is None:
            p.mkdir(parents=True)
        elif isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)


def _in_process(args: list[str], cwd: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[int, str, str]:
    from topobench.cli import main

    monkeypatch.chdir(cwd)
    monkeypatch.setattr(sys, "argv", ["topobench", *args])
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_no_file(case, tmp_path, monkeypatch):
    _id, args, files, words, *how = case
    work = tmp_path / "work"
    work.mkdir()
    _populate(work, files)
    before = _snapshot(work)
    if how == [SUB]:
        r = run_cli(*args, cwd=work, timeout=120)
        code, err = r.code, r.err
    else:
        code, _out, err = _in_process(args, work, monkeypatch)
    lines = [ln for ln in err.splitlines() if not ln.startswith("topobench: warning:")]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("topobench: error: "), err
    assert words in lines[0]
    assert len(lines[0]) < 600  # hostile input is clipped, not echoed whole
    assert _snapshot(work) == before


def test_the_table_runs_every_command_and_real_subprocesses():
    commands = {c[1][0] for c in CASES}
    assert {"compete", "run", "infer", "leaderboard", "results", "check", "new-plugin"} <= commands
    assert sum(1 for c in CASES if c[4:] == (SUB,)) >= 10


# --- properties beyond one line and exit 2 ------------------------------------------------------------

def test_leaderboard_never_modifies_its_input(tmp_path):
    """Ten records, the last without its final newline (the file 0.2.0 truncated,
    deleting a valid record): read, rendered with all ten, byte-identical after."""
    lines = _lines(10)
    res = tmp_path / "r.jsonl"
    res.write_bytes("".join(lines).rstrip("\n").encode())
    before = res.read_bytes()
    r = run_cli("leaderboard", str(res), "--json", "--out", str(tmp_path / "lb"))
    assert r.code == 0, r.err
    assert res.read_bytes() == before
    doc = r.json()
    assert sum(row["trials"] for rows in doc["tracks"]["strategies"].values() for row in rows) == 10
    assert sorted(p.name for p in (tmp_path / "lb").iterdir()) == ["standard.json", "standard.md"]
    # a torn last line: ignored with a warning naming the repair; still not written
    res.write_bytes("".join(lines).encode() + lines[0].encode()[:40])
    before = res.read_bytes()
    r = run_cli("leaderboard", str(res), "--json")
    assert r.code == 0 and res.read_bytes() == before
    assert "ignored the torn last line 11" in r.err and "topobench results repair" in r.err
    assert sum(row["trials"] for rows in r.json()["tracks"]["strategies"].values() for row in rows) == 10


def test_results_repair_drops_only_a_torn_last_line(tmp_path):
    lines = _lines(3)
    res = tmp_path / "r.jsonl"
    torn = lines[2].encode()[:50]
    res.write_bytes("".join(lines[:2]).encode() + torn)
    r = run_cli("results", "repair", str(res))
    assert r.code == 0, r.err
    assert "dropped the torn last line 3" in r.out and "2 records kept" in r.out
    assert res.read_bytes() == "".join(lines[:2]).encode()
    assert (tmp_path / "r.jsonl.dropped").read_bytes() == torn + b"\n"  # kept aside, not lost
    # a complete last record without its newline is not torn: nothing changes
    res.write_bytes("".join(lines).rstrip("\n").encode())
    before = res.read_bytes()
    r = run_cli("results", "repair", str(res))
    assert r.code == 0 and "nothing to repair (3 records)" in r.out and res.read_bytes() == before


def test_results_repair_drop_corrupt_keeps_every_valid_record(tmp_path):
    from topobench.harness.store import ResultsStore, repair

    lines = _lines(3)
    res = tmp_path / "r.jsonl"
    res.write_text(lines[0] + "{oops\n" + lines[1] + '{"key": 1}\n' + lines[2])
    rep = repair(res, drop_corrupt=True)
    assert rep.corrupt == [2, 4] and rep.torn is None and rep.kept == 3
    assert res.read_text() == "".join(lines)
    assert (tmp_path / "r.jsonl.dropped").read_text() == '{oops\n{"key": 1}\n'
    assert len(ResultsStore(res)) == 3


def test_compete_store_drops_a_torn_line_but_keeps_a_record_without_newline(tmp_path):
    from topobench.harness.store import ResultsStore

    lines = _lines(3)
    res = tmp_path / "r.jsonl"
    res.write_bytes("".join(lines).rstrip("\n").encode())
    store = ResultsStore(res)
    assert len(store) == 3 and store.drop_torn_line() is None
    extra = {**json.loads(lines[0]), "key": "e" * 64}
    store.append(extra)
    assert res.read_text().splitlines() == [ln.rstrip("\n") for ln in lines] + [
        json.dumps(extra, sort_keys=True, separators=(",", ":"))]
    assert len(ResultsStore(res)) == 4
    # a torn tail: reading leaves it; a writer drops exactly those bytes and says which line
    whole = res.read_bytes()
    res.write_bytes(whole + b'{"key": "abc", "res')
    store = ResultsStore(res)
    assert store.torn_line == 5 and res.read_bytes().endswith(b'"res')
    with pytest.raises(Exception, match="torn line 5"):
        store.append(extra)
    assert store.drop_torn_line() == 5 and res.read_bytes() == whole


def test_a_100000_leaf_star_loads(tmp_path):
    """The loader's checks are linear in the ports: 100 000 leaves load within the
    test's normal runtime (the quadratic check took 21.8 s at 20 000)."""
    from topobench.worlds.io import load_world

    n = 100_000
    p = tmp_path / "star.json"
    p.write_text(json.dumps({"name": "star", "rotation": [list(range(1, n + 1))] + [[0]] * n}))
    w = load_world(p)
    assert w.n == n + 1 and w.n_edges == n and w.degree(0) == n and w.target[0][n - 1] == (n, 0)


def test_world_bounds_are_named(monkeypatch):
    from topobench.errors import WorldError
    from topobench.worlds import world as world_mod

    monkeypatch.setattr(world_mod, "MAX_VERTICES", 3)
    with pytest.raises(WorldError, match=r"has 4 vertices, over the limit of 3 \(MAX_VERTICES\)"):
        world_mod.build_world("c", [[1, 3], [2, 0], [3, 1], [0, 2]])
    monkeypatch.setattr(world_mod, "MAX_PORTS", 5)
    with pytest.raises(WorldError, match=r"has 6 ports \(sum of degrees\), over the limit of 5 \(MAX_PORTS\)"):
        world_mod.build_world("t", [[1, 2], [2, 0], [0, 1]])


def test_bounded_reader_accepts_what_the_shipped_files_hold():
    """The bounds refuse the hostile inputs above and nothing real: every shipped
    competition, the shipped results and the suites load through the same reader."""
    from topobench.competitions import load_competition, shipped_names
    from topobench.harness.store import CompetitionRecord, ResultsStore

    assert [load_competition(n).name for n in shipped_names()] == shipped_names()
    for name in ("standard", "paper"):
        assert len(ResultsStore(ROOT / "leaderboards" / f"{name}.results.jsonl", model=CompetitionRecord)) > 400
    assert os.path.getsize(STANDARD_RESULTS) > 0


def test_a_result_the_reader_would_refuse_is_never_written(tmp_path):
    """A manager reporting a non-finite time or a huge count cannot produce a
    results line that poisons the file: the result itself is refused."""
    from pydantic import ValidationError

    from topobench.harness.store import ResultsStore
    from topobench.protocols import TrialResult

    for bad in ({"wall_s": float("nan")}, {"wall_s": float("inf")}, {"max_hypotheses": 2**64}):
        with pytest.raises(ValidationError):
            TrialResult(status="ok", **bad)
    store = ResultsStore(tmp_path / "r.jsonl")
    with pytest.raises(ValueError):
        store.append({**_record(), "key": "a" * 64, "result": {"status": "ok", "wall_s": float("nan")}})
    assert not (tmp_path / "r.jsonl").exists()


def test_compete_keeps_every_record_and_drops_only_a_torn_line(tmp_path):
    """The real compete: a last record without its newline is kept (0.2.0 deleted
    it); a torn tail is dropped, with a note, and nothing else changes."""
    comp = tmp_path / "c.json"
    comp.write_text(_comp(exclude=["bfet"]))
    res = tmp_path / "r.jsonl"
    args = ("compete", str(comp), "--results", str(res), "--out", str(tmp_path / "lb"))
    env = {"TOPOBENCH_PLUGINS": ""}  # the built-in strategies only: lbe and bft
    first = run_cli(*args, env=env)
    assert first.code == 0, first.err
    records = res.read_bytes()
    assert records.count(b"\n") == 2
    res.write_bytes(records.rstrip(b"\n"))
    again = run_cli(*args, env=env)
    assert again.code == 0 and "2 already in" in again.out and "running 0" in again.out
    assert res.read_bytes() == records.rstrip(b"\n")
    res.write_bytes(records + records[:30])
    again = run_cli(*args, env=env)
    assert again.code == 0 and "dropped the torn last line 3" in again.out and "2 already in" in again.out
    assert res.read_bytes() == records
