"""The project's documentation says what the code does.

* the committed JSON Schemas equal the generated ones, and the files they
  describe (committed results, shipped competitions and suites, a saved log)
  validate against them;
* the links in the docs resolve, their code examples run, and nothing points
  outside the repository;
* the strategy API's documented guarantees hold (belief includes the current
  observation, vertex numbers stable along a line of descent, one object per
  trial);
* every number README.md and CONTRIBUTING.md state in prose is checked here
  against the code.
"""

from __future__ import annotations

import ast
import inspect
import json
import re
import subprocess
from collections.abc import Callable
from pathlib import Path

import jsonschema
import pytest

from topobench.competitions import load_competition, shipped_names
from topobench.harness.compete import record_of
from topobench.harness.plan import plan
from topobench.harness.records import ResultLine
from topobench.harness.trial import run_trial
from topobench.plugins import Entry, load_registry
from topobench.protocols import TrialSpec
from topobench.schemas import NAMES, file_name, schema, schema_text
from topobench.strategies.base import NoOptions

from helpers import ROOT, run_cli

DOCS = ROOT / "docs"
SCHEMAS = DOCS / "schemas"
REGENERATE = "topobench schema --write docs/schemas"


# --- schemas ------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_committed_schema_equals_the_generated_one(name):
    committed = SCHEMAS / file_name(name)
    assert committed.exists(), f"{committed} is missing; run `{REGENERATE}`"
    assert committed.read_text() == schema_text(name), f"{committed} is stale; run `{REGENERATE}`"


def test_schema_command_prints_and_writes(tmp_path):
    r = run_cli("schema", "competition")
    assert r.code == 0 and json.loads(r.out) == schema("competition")
    r = run_cli("schema", "--write", str(tmp_path / "s"))
    assert r.code == 0, r.err
    for name in NAMES:
        assert (tmp_path / "s" / file_name(name)).read_text() == schema_text(name)
    bad = run_cli("schema", "colour")
    assert bad.code == 2 and bad.err == "topobench: error: unknown schema 'colour'; choose from world, log, " \
                                        "competition, result\n"


def validator(name: str) -> jsonschema.Draft202012Validator:
    doc = json.loads((SCHEMAS / file_name(name)).read_text())
    jsonschema.Draft202012Validator.check_schema(doc)
    return jsonschema.Draft202012Validator(doc)


def test_committed_results_lines_follow_the_result_schema():
    check = validator("result")
    files = sorted((ROOT / "leaderboards").glob("*.results.jsonl"))
    assert files
    for f in files:
        for line in f.read_text().splitlines():
            rec = json.loads(line)
            check.validate(rec)
            ResultLine.model_validate(rec)


def test_records_compete_and_reproduce_build_follow_the_result_schema():
    from topobench.reproduce import EXPERIMENTS, tasks_of

    check = validator("result")
    result = run_trial(TrialSpec(world="ci-tiny:0", stop="steps:5")).result.model_dump(mode="json")
    result["peak_rss"] = 1 << 20
    from topobench.harness.catalog import discover

    for task in plan(load_competition("standard"), discover())[:3] + tasks_of(EXPERIMENTS["table1"], True)[:3]:
        check.validate(record_of(task, result))
    with pytest.raises(jsonschema.ValidationError):
        check.validate({**record_of(task, result), "colour": 1})


def test_shipped_files_follow_their_schemas(tmp_path):
    from topobench.suites import load_builtin_suite

    for name in shipped_names():
        validator("competition").validate(json.loads((ROOT / "topobench" / "competitions" / f"{name}.json").read_text()))
    world = validator("world")
    for w in load_builtin_suite("ci-tiny").worlds:
        world.validate(w.to_spec().model_dump(mode="json"))
    log = tmp_path / "log.json"
    r = run_cli("run", "--world", "ci-tiny:1", "--stop", "steps:4", "--save-log", str(log))
    assert r.code == 0, r.err
    validator("log").validate(json.loads(log.read_text()))


# --- links, examples, references ------------------------------------------------------

MARKDOWN = sorted(DOCS.glob("*.md")) + [ROOT / "README.md", ROOT / "CONTRIBUTING.md"]


def slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@pytest.mark.parametrize("page", MARKDOWN, ids=lambda p: p.name)
def test_links_between_pages_resolve(page):
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        if target.startswith(("http://", "https://")):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.name}: link to {target} does not resolve"
        assert ROOT in dest.parents or dest == ROOT, f"{page.name}: {target} leads outside the repository"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", dest.read_text(), flags=re.M)
            assert anchor in {slug(h) for h in headings}, f"{page.name}: no heading #{anchor} in {dest.name}"


def test_nothing_points_to_a_design_file_outside_the_repository():
    out = subprocess.run(["git", "grep", "-n", "-I", "DESIGN", "--", ".", ":!tests/test_docs.py"], cwd=ROOT,
                         capture_output=True, text=True).stdout
    assert out == ""


def python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)


def test_the_networkx_example_in_worlds_md_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (block,) = python_blocks(DOCS / "worlds.md")
    exec(compile(block, "worlds.md", "exec"), {})
    from topobench.worlds.io import load_world

    assert load_world(tmp_path / "k5.graphml").rotation[0] == (1, 2, 3, 4)


def test_the_strategy_example_in_strategies_md_runs_a_trial():
    blocks = python_blocks(DOCS / "strategies.md")
    ns: dict[str, object] = {}
    exec(compile(blocks[-1], "strategies.md", "exec"), ns)
    registered = []
    ns["register_strategies"](lambda *a, **k: registered.append((a, k)))
    ((name, factory), kw), = registered
    reg = load_registry()
    reg.entries["strategy"][name] = Entry("strategy", name, factory, kw["options"], kw["description"], "docs", "0")
    for i in range(3):                                         # halts on the true map of 10-node worlds
        res = run_trial(TrialSpec(world=f"paper-10-1.2:{i}", strategy=name, stop="halt:2000"), reg).result
        assert res.status == "ok" and res.halted and res.solved and res.rank == 1
    prism = run_trial(TrialSpec(world="ci-tiny:2", strategy=name, stop="halt:2000"), reg).result
    assert prism.halted and not prism.solved and prism.steps < 10  # ...and early, wrongly, as the page says


# --- the strategy API's guarantees ----------------------------------------------------

class Watcher:
    """Checks, at every call, what docs/strategies.md promises about the belief."""

    made = 0

    def __init__(self, options):
        Watcher.made += 1
        self.calls = 0
        self.kept = []
        self.belief = None

    def reset(self, seed):
        self.calls = 0

    def act(self, observation, belief):
        assert self.belief is None or belief is self.belief          # one live object per trial
        self.belief = belief
        assert belief.step == self.calls                               # updates seen = actions so far
        views = belief.top(5)
        assert views, "the belief holds at least the hypotheses consistent with this observation"
        for h in views:                                                # ...including this observation
            assert h.degrees[h.position[0]] == observation.degree
        self.kept.append((self.calls, views))
        self.calls += 1
        return 0 if observation.degree == 1 else 1


def test_the_belief_includes_the_current_observation_and_is_live(monkeypatch):
    reg = load_registry()
    reg.entries["strategy"]["watcher"] = Entry("strategy", "watcher", Watcher, NoOptions, "", "t", "0")
    Watcher.made = 0
    for seed in (0, 1):
        run_trial(TrialSpec(world="paper-10-1.6:0", strategy="watcher", stop="steps:30", seed=seed), reg)
    assert Watcher.made == 2                                           # a fresh object per trial


def test_vertex_numbers_and_frames_are_stable_along_a_line_of_descent():
    """Every hypothesis held at step t+1 extends one held at step t: same degrees
    for the old vertices, a superset of its edges, at most one new join."""
    from topobench.harness.trial import record_walk
    from topobench.mapping.managers import HMAOptions, make_manager

    log = record_walk(TrialSpec(world="ci-tiny:6", strategy="lbe", stop="steps:40", seed=3))
    mgr = make_manager("hma", HMAOptions(n=30))
    mgr.start(log.observations[0])
    before = mgr.ranked()
    for a, o in zip(log.actions, log.observations[1:]):
        mgr.update(a, o)
        after = mgr.ranked()
        for child in after:
            edges = {tuple(e) for e in child["edges"]}
            assert any(child["degrees"][: p["vertices"]] == p["degrees"] and {tuple(e) for e in p["edges"]} <= edges
                       and len(edges) - len(p["edges"]) <= 1 and child["vertices"] - p["vertices"] <= 1
                       for p in before), child
        before = after


# --- numbers in README.md and CONTRIBUTING.md -----------------------------------------

def _standard_track(name: str):
    return next(t for t in load_competition("standard").tracks if t.name == name)


def _suite_plan(track, suite: str):
    return next(sp for sp in track.suites if sp.suite == suite)


def _lbe_covers_every_50_vertex_world_inside_the_cap() -> bool:
    from topobench.harness.trial import walk_alone
    from topobench.stop import DEFAULT_COVER_CAP
    from topobench.suites import load_builtin_suite

    suite = load_builtin_suite("paper-50-1.2")
    assert {w.n for w in suite.worlds} == {50}
    for i in range(len(suite)):
        for seed in (0, 1, 2):
            _, robot = walk_alone(TrialSpec(world=f"paper-50-1.2:{i}", strategy_options={"p": 0.99}, seed=seed))
            assert robot.covered and robot.edge_cover_step < DEFAULT_COVER_CAP
    return True


def _asserted_in(test: str, literal: str) -> bool:
    """The named test exists and asserts ``literal`` (for exit statuses, checked by running the CLI)."""
    path, _, func = test.partition("::")
    tree = ast.parse((ROOT / path).read_text())
    fn = next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == func)
    return literal in ast.get_source_segment((ROOT / path).read_text(), fn)


def _not_identifiable() -> dict[str, int]:
    """Per hypothesis class, how many shipped worlds are not identifiable (from the suites' manifest)."""
    from topobench.identify import CLASSES
    from topobench.suites import builtin_suite_names, load_builtin_suite

    rows = [r for name in builtin_suite_names() for r in load_builtin_suite(name).identifiability()]
    return {c: sum(not r[c]["identifiable"] for r in rows) for c in CLASSES}


def _not_planar() -> dict[str, int]:
    """Per shipped suite with any, how many of its worlds' rotation systems are not planar (from the manifest)."""
    from topobench.suites import builtin_suite_names, load_builtin_suite

    counts = {name: load_builtin_suite(name).planar.count(False) for name in builtin_suite_names()}
    return {name: k for name, k in counts.items() if k}


def _antiprisms_of_3_cross() -> bool:
    """The non-planar worlds of hard-deg24 and ci-tiny are exactly their antiprisms with k = 3."""
    from topobench.suites import RECIPES, load_builtin_suite

    for name in ("hard-deg24", "ci-tiny"):
        params = [dict(p) for p in RECIPES[name].params]
        k3 = [i for i, p in enumerate(params) if p.get("family", "deg24") == "deg24" and p["k"] == 3]
        if [i for i, flat in enumerate(load_builtin_suite(name).planar) if not flat] != k3:
            return False
    return True


def _smallest_simple_maps() -> bool:
    """Every cycle looks like C3, every 3-regular world like K4, the 4x4 grid like a 12-vertex map."""
    from topobench.suites import load_builtin_suite

    def smallest(suite: str) -> list[tuple[list[int], int]]:
        s = load_builtin_suite(suite)
        return [(sorted(set(w.degrees)), r["simple"]["minimal_vertices"])
                for w, r in zip(s.worlds, s.identifiability(), strict=True)]

    cycles, regular = smallest("hard-cycle"), smallest("hard-regular")
    grid = load_builtin_suite("hard-grid")
    four_by_four = [i for i, w in enumerate(grid.worlds) if w.n == 16 and sorted(set(w.degrees)) == [2, 3, 4]]
    return (cycles and all(d == [2] and m == 3 for d, m in cycles)
            and any(d == [3] for d, _ in regular) and all(m == 4 for d, m in regular if d == [3])
            and bool(four_by_four) and all(grid.identifiability()[i]["simple"]["minimal_vertices"] == 12
                                           for i in four_by_four))


def _default(command: Callable, param: str):
    return inspect.signature(command).parameters[param].default.default


def _claims() -> list[tuple[str, str, Callable[[], bool]]]:
    """(file, the sentence fragment holding the number, a check against the code)."""
    import tomllib

    from topobench import cli, jsonio, protocols, recording
    from topobench.check import STEP_TIMEOUT
    from topobench.competitions import MAX_REPEATS
    from topobench.competitions.validate import MAX_TRIALS
    from topobench.harness import catalog, executors, sandbox
    from topobench.intervals import clopper_pearson
    from topobench.mapping import fast
    from topobench.mapping.managers import MAX_RECOVER_N, HMAOptions
    from topobench.protocols import FeatureSettings
    from topobench.stop import MAX_STEPS
    from topobench.worlds import world
    from topobench.intervals import CONFIDENCE as CI_LEVEL
    from topobench.mapping.managers import FullOptions
    from topobench.reproduce import EXPERIMENTS, tasks_of
    from topobench.reproduce.kinds import FIG13_N_MAX
    from topobench.stop import DEFAULT_COVER_CAP
    from topobench.suites import load_builtin_suite

    strategies, managers, halting = (_standard_track(t) for t in ("strategies", "managers", "halting"))
    paper = load_competition("paper")
    scale = load_competition("scale")
    ci = CI_LEVEL == 0.95
    hma_n = strategies.manager == "hma" and strategies.manager_options == {"n": 100}
    fig = lambda n: f"fig{n}" in EXPERIMENTS  # noqa: E731 - a citation of the paper's figure we reproduce
    readme, contrib = "README.md", "CONTRIBUTING.md"
    return [
        (readme, "IEEE T-RO 2010", lambda: "2010" in paper.description),
        (readme, "Python >= 3.11",
         lambda: tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"] == ">=3.11"),
        (readme, "exit with status 2", lambda: _asserted_in(
            "tests/test_cli_run_infer.py::test_bad_arguments_are_one_line_errors_with_status_2", "r.code == 2")),
        (readme, "(default 20 000; LBE p = 0.99 covers every shipped 50-vertex world inside it)",
         lambda: DEFAULT_COVER_CAP == 20_000 and _lbe_covers_every_50_vertex_world_inside_the_cap()),
        (readme, "0 when the trial ran (solved or not), 1 when the strategy or manager failed",
         lambda: _asserted_in("tests/test_cli_run_infer.py::test_run_with_features_and_a_world_file", "r.code == 0")
         and _asserted_in("tests/test_cli_run_infer.py::test_full_manager_past_its_cap_fails_the_trial_with_the_reason",
                          "r.code == 1")),
        (readme, "), 2 for bad input", lambda: _asserted_in(
            "tests/test_cli_run_infer.py::test_bad_arguments_are_one_line_errors_with_status_2", "r.code == 2")),
        (readme, "runs the three tracks", lambda: [t.name for t in load_competition("standard").tracks]
         == ["strategies", "managers", "halting"]),
        (readme, "`topobench/competitions/standard.json`, version 3", lambda: load_competition("standard").version == "3"),
        (readme, "HMA N = 100 (the paper's setting for Fig. 8)", lambda: hma_n and fig(8)),
        (readme, "(capped at 20 000 steps), on 25 worlds each of `paper-10-1.2` and `paper-10-1.6` and 6 each of "
                 "`hard-prism` and `hard-deg24`",
         lambda: strategies.stop == "cover:20000" and [(s.suite, s.worlds, s.repeats) for s in strategies.suites] == [
             ("paper-10-1.2", 25, 1), ("paper-10-1.6", 25, 1), ("hard-prism", 6, 1), ("hard-deg24", 6, 1)]),
        (readme, "with LBE p = 0.99 on `ci-tiny` and 15 worlds of `paper-10-1.2`",
         lambda: managers.strategy == "lbe" and managers.strategy_options == {"p": 0.99}
         and [(s.suite, s.worlds) for s in managers.suites] == [("ci-tiny", None), ("paper-10-1.2", 15)]),
        (readme, "its 100 000-hypothesis cap", lambda: FullOptions().cap == 100_000),
        (readme, "capped at 3000 steps) on 15 worlds of `paper-10-1.6`",
         lambda: halting.stop == "halt:3000" and [(s.suite, s.worlds) for s in halting.suites] == [("paper-10-1.6", 15)]),
        (readme, "(100 worlds per density, 10- and 30-node graphs)",
         lambda: {(len(load_builtin_suite(s.suite)), load_builtin_suite(s.suite)[0].n)
                  for t in paper.tracks for s in t.suites if s.worlds is None} == {(100, 10), (100, 30)}),
        (readme, "every strategy but\nBFET with HMA N = 10 000".replace("\n", " "),
         lambda: [(t.manager, t.manager_options, t.stop.split(":")[0], t.exclude) for t in scale.tracks]
         == [("hma", {"n": 10_000}, "cover", ["bfet"])]),
        (readme, "(100 Delaunay worlds each, of 50 and of 100 nodes)",
         lambda: [(len(load_builtin_suite(s.suite)), load_builtin_suite(s.suite)[0].n, s.worlds)
                  for s in scale.tracks[0].suites] == [(100, 50, None), (100, 100, None)]),
        (readme, "its last 8 vertices", lambda: recording.TRAIL == 8),
        (readme, "**hypothesis #1..#k** (top right, `--record-top`, default 3)",
         lambda: _default(cli.run, "record_top") == 3 == _default(cli.compete, "record_top")
         and 'name=f"hypothesis #{k + 1}"' in inspect.getsource(recording)),
        (readme, "*true map held* (1 or 0)", lambda: '"truth_held"].append(0.0 if rank is None else 1.0)'
         in inspect.getsource(recording)),
        (readme, "in batches (every 50 steps or every second)",
         lambda: recording.FLUSH_STEPS == 50 and recording.FLUSH_SECONDS == 1.0),
        (readme, "Table I, Fig. 13 and Table III", lambda: fig(13)),
        (readme, "Fig. 13 uses the suites `paper-20-1.2` and `paper-40-1.2` besides the 10- and 30-node ones, doubles "
                 "N from 1 up to 32 768",
         lambda: FIG13_N_MAX == 32_768 and {t.spec.world.rsplit(":", 1)[0] for t in tasks_of(EXPERIMENTS["fig13"], False)}
         == {"paper-10-1.2", "paper-20-1.2", "paper-30-1.2", "paper-40-1.2"}),
        (readme, "bundled with Python 3.11 does not",
         lambda: tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"] == ">=3.11"),
        (readme, "nesting at most 64 deep, number literals at most 40 characters",
         lambda: jsonio.MAX_DEPTH == 64 and jsonio.MAX_NUMBER_CHARS == 40),
        (readme, "at most 256 MiB", lambda: jsonio.MAX_FILE_BYTES == 256 * 2**20),
        (readme, "a world has at most 1 000 000 vertices and 4 000 000 ports",
         lambda: world.MAX_VERTICES == 1_000_000 and world.MAX_PORTS == 4_000_000),
        (readme, "feature vectors at most 64 values within ±10^6, `sigma` at most 10^6",
         lambda: protocols.MAX_FEATURES == 64 and protocols.MAX_FEATURE_ABS == 1e6 == protocols.MAX_SIGMA),
        (readme, "a stop rule at most 10 000 000 steps", lambda: MAX_STEPS == 10_000_000),
        (readme, "HMA's `n` at most 2^20",
         lambda: MAX_RECOVER_N == 2**20 and any(getattr(m, "le", None) == 2**20
                                                for m in HMAOptions.model_fields["n"].metadata)),
        (readme, "at most 1 000 repeats per suite and 1 000 000 trials",
         lambda: MAX_REPEATS == 1000 and MAX_TRIALS == 1_000_000),
        (readme, "Fig. 14's 50-node world with N = 8",
         lambda: {(t.spec.world, t.spec.manager_options.get("n")) for t in tasks_of(EXPERIMENTS["fig14"], False)
                  if t.spec.features} == {("paper-50-1.2:0", 8)} and load_builtin_suite("paper-50-1.2")[0].n == 50),
        (readme, "Since 0.3.0; 0.2.0 read spectral + variance",
         lambda: tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"] == "0.3.0"
         and HMAOptions().dispersion == "trace" and FeatureSettings.model_fields["sigma_is"].default == "std"),
        (readme, "every cycle looks like C3, every 3-regular world like K4, the 4x4 grid like a 12-vertex map",
         _smallest_simple_maps),
        (readme, "33 shipped worlds are not identifiable under simple-graph hypotheses (all of hard-cycle, hard-prism "
                 "and hard-regular, the 4x4 world of hard-grid, ci-tiny's C5 and 3-prism), 42 under multigraph ones",
         lambda: _not_identifiable() == {"simple": 33, "multigraph": 42}),
        (readme, "12 shipped worlds are not (9 of hard-regular; the 3-antiprisms of hard-deg24 and ci-tiny",
         lambda: _not_planar() == {"hard-regular": 9, "hard-deg24": 2, "ci-tiny": 1} and _antiprisms_of_3_cross()),
        (readme, "so a 100-world suite does not drown a 6-world one",
         lambda: {100, 6} <= {s.worlds or len(load_builtin_suite(s.suite)) for c in shipped_names()
                              for tr in load_competition(c).tracks for s in tr.suites}),
        (readme, "**Intervals** (95%", lambda: ci),
        (readme, "15 of 15 gives [0.78, 1.00], not [1, 1]",
         lambda: tuple(round(x, 2) for x in clopper_pearson(15, 15)) == (0.78, 1.0)),
        (readme, "with 95% intervals (as the board's", lambda: ci),
        (contrib, "a step takes more than 5 s", lambda: STEP_TIMEOUT == 5.0),
        (contrib, "95% intervals shown", lambda: ci),
        (contrib, "the budget plus 1 GiB of address space", lambda: sandbox.AS_HEADROOM_MB == 1024),
        (contrib, "The budget is a cgroup v2 where", lambda: "cgroup v2" in inspect.getsource(sandbox.Cgroup)),
        (contrib, "without cgroup v2,", lambda: "cgroup v2" in inspect.getsource(sandbox.Cgroup)),
        (contrib, "every 0.1 s", lambda: sandbox.POLL_S == 0.1),
        (contrib, "120 s by default: room for a first numba compile", lambda: catalog.DISCOVERY_TIMEOUT_S == 120.0),
        (contrib, "Exit status 0 means pass", lambda: _asserted_in(
            "tests/test_plugins.py::test_check_passes_the_builtins", "r.code == 0")),
        (contrib, "(HMA, N = 100)", lambda: hma_n),
        (readme, "runs up to 16 trials of one entry in a row", lambda: executors.BATCH == 16
         and "(default 16 locally" in inspect.signature(cli.compete).parameters["batch"].default.help),
        (readme, "retried twice on a fresh process", lambda: executors.RETRIES == 2),
        (readme, "one line per kind of failure and exit status 3", lambda: _asserted_in(
            "tests/test_faults.py::_compete_with_run_one_broken", "proc.returncode == 3")),
        (readme, "When 8 trials in a row fail that way", lambda: executors.FAIL_FAST == 8 and _asserted_in(
            "tests/test_faults.py::test_a_failure_that_persists_stops_the_run_early_instead_of_churning_through_every_trial",
            "len(set(tried)) == FAIL_FAST")),
        (readme, "8 per task on Dask", lambda: executors.DASK_BATCH == 8
         and ", 8 on Dask;" in inspect.signature(cli.compete).parameters["batch"].default.help),
        (readme, "far smaller for 64 steps in a row", lambda: fast.OVERSIZED_STEPS == 64),
        (readme, "Levels of 4 096 parents or more", lambda: fast.FAR == 4096),
        (readme, "wall time under 0.2.0, built in its own worktree",
         lambda: 'BASELINE_VERSION = "0.2.0"' in (ROOT / "benchmarks" / "compete.py").read_text()),
    ]


def _text(path: Path) -> str:
    """The page without fenced code blocks (commands and examples, not claims), one space for any run of blanks."""
    return " ".join(re.sub(r"```.*?```", " ", path.read_text(), flags=re.S).split())


NUMBER = re.compile(r"(?<![\w.#/-])v?\d+(?:[ ,]\d{3})*(?:\.\d+)?(?![\w])")  # "v2" is a number too
CODE_OR_LINK = re.compile(r"`[^`]*`|\]\([^)]*\)")


def unchecked_numbers(text: str, fragments: list[str]) -> list[str]:
    """Numbers in ``text`` outside inline code, link targets and every occurrence of ``fragments``."""
    covered = [m.span() for frag in fragments for m in re.finditer(re.escape(frag), text)]
    covered += [m.span() for m in CODE_OR_LINK.finditer(text)]
    return [m.group() for m in NUMBER.finditer(text) if not any(a <= m.start() < b for a, b in covered)]


def test_the_number_scan_finds_unchecked_numbers():
    text = "It runs two tracks (4100 trials, about 5 minutes on 2 cores) of `paper-10-1.2` [x](a/b2.md) v1 sha256 1.5"
    assert unchecked_numbers(text, ["about 5 minutes"]) == ["4100", "2", "v1", "1.5"]
    assert unchecked_numbers("capped at 20 000 steps", []) == ["20 000"]


def test_every_number_in_the_readme_and_contributing_is_checked_against_the_code():
    claims = _claims()
    for page in (ROOT / "README.md", ROOT / "CONTRIBUTING.md"):
        text = _text(page)
        unchecked = unchecked_numbers(text, [frag for f, frag, _ in claims if f == page.name])
        assert not unchecked, f"{page.name} states numbers no test checks; add a claim to _claims() in " \
                              f"tests/test_docs.py or drop them: {unchecked}"


@pytest.mark.parametrize("page, fragment, check", _claims(), ids=lambda x: x[:40] if isinstance(x, str) else "")
def test_each_stated_number_matches_the_code(page, fragment, check):
    assert fragment in _text(ROOT / page), f"{page} no longer says {fragment!r}: update the claim"
    assert check(), f"{page}: {fragment!r} does not match the code"
