"""Planarity as public knowledge: suites declared planar in a competition, the managers
that receive it, the checks that keep it true, and the board that says who used it."""

from __future__ import annotations

import json

import pytest

from topobench import leaderboard
from topobench.competitions import Competition, load_competition
from topobench.competitions.validate import check_competition
from topobench.errors import OptionError
from topobench.harness.catalog import CatalogEntries, discover
from topobench.harness.plan import plan, validation_requests
from topobench.harness.trial import run_trial
from topobench.mapping.genus import export_genus

from helpers import run_cli
from test_leaderboard import rec


def _comp(tracks: list[dict]) -> Competition:
    return Competition.model_validate({"name": "planar-test", "version": "1", "description": "test", "seed": 1,
                                       "tracks": tracks}, strict=True)


def _strategies(suites: list[dict], **manager_options) -> dict:
    return {"name": "strategies", "entries": ["lbe"], "suites": suites, "manager": "hma",
            "manager_options": {"n": 10, "engine": "reference", **manager_options}, "stop": "steps:40"}


@pytest.fixture(scope="module")
def cat():
    return discover(plugins=False)


def test_a_declared_planar_suite_gives_planar_managers_the_option(cat):
    comp = _comp([_strategies([{"suite": "ci-tiny", "worlds": 2, "planar": True}, {"suite": "hard-regular",
                                                                                   "worlds": 1}])])
    assert check_competition(comp, CatalogEntries(cat)) == 3
    tasks = plan(comp, cat)
    opts = {t.ident["suite"]: t.ident["manager_options"] for t in tasks}
    assert opts == {"ci-tiny": {"n": 10, "engine": "reference", "planar": True},
                    "hard-regular": {"n": 10, "engine": "reference"}}
    assert all(t.spec.manager_options == t.ident["manager_options"] for t in tasks)
    # the knowledge is part of the key: the same trial without the declaration is another trial
    undeclared = plan(_comp([_strategies([{"suite": "ci-tiny", "worlds": 2}])]), cat)
    assert {t.key for t in undeclared}.isdisjoint(t.key for t in tasks)
    assert ("manager", "hma", {"n": 10, "engine": "reference", "planar": True}) in validation_requests(comp)
    out = run_trial(tasks[0].spec)  # the manager is built with the option and runs
    assert out.result.status == "ok", out.result.reason


def test_a_track_may_opt_out_but_never_use_planar_on_an_undeclared_suite(cat):
    off = _comp([_strategies([{"suite": "ci-tiny", "worlds": 2, "planar": True}], planar=False)])
    check_competition(off, CatalogEntries(cat))
    assert all(t.ident["manager_options"]["planar"] is False for t in plan(off, cat))
    on = _comp([_strategies([{"suite": "hard-grid", "worlds": 2}], planar=True)])
    with pytest.raises(OptionError, match="would run with planar=true on suite 'hard-grid', which the competition "
                                          "does not declare planar"):
        check_competition(on, CatalogEntries(cat))


@pytest.mark.parametrize("suite, worlds, bad", [("ci-tiny", None, 7), ("hard-regular", 3, 1), ("hard-deg24", 1, 0)])
def test_a_suite_declared_planar_must_be(cat, suite, worlds, bad):
    comp = _comp([_strategies([{"suite": suite, "worlds": worlds, "planar": True}])])
    with pytest.raises(OptionError, match=f"suite '{suite}' is declared planar, but its world {bad} is not"):
        check_competition(comp, CatalogEntries(cat))
    ok = _comp([_strategies([{"suite": "ci-tiny", "worlds": 7, "planar": True}])])  # worlds 0..6 are planar
    assert check_competition(ok, CatalogEntries(cat)) == 7


def test_the_builtin_managers_run_planar_on_a_declared_suite(cat):
    """The managers track runs each manager with its defaults (engine=fast), which has the
    genus test: the track is accepted and asks for the option."""
    comp = _comp([{"name": "managers", "entries": ["hma"], "suites": [{"suite": "hard-grid", "worlds": 2,
                                                                        "planar": True}]}])
    assert ("manager", "*", {"planar": True}) in validation_requests(comp)
    assert check_competition(comp, CatalogEntries(cat)) == 2


def test_the_competition_file_declares_planar_strictly(tmp_path):
    raw = {"name": "x", "version": "1", "description": "d", "seed": 0,
           "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "planar": "true"}]}]}
    path = tmp_path / "c.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(OptionError, match="planar"):
        load_competition(str(path))
    raw["tracks"][0]["suites"][0]["planar"] = True
    path.write_text(json.dumps(raw))
    assert load_competition(str(path)).tracks[0].suites[0].planar is True


def _with(record: dict, **manager_options) -> dict:
    return {**record, "manager_options": {"n": 100, **manager_options}}


def test_the_board_says_which_entries_used_the_planar_prior():
    records = ([_with(rec("a", w, suite="flat"), planar=True) for w in range(3)]
               + [rec("a", w, suite="other") for w in range(3)]
               + [_with(rec("b", w, suite="flat"), planar=bool(w)) for w in range(3)]
               + [rec("b", w, suite="other") for w in range(3)])
    doc = leaderboard.build(records)
    rows = {(s, r["entry"]): r["planar"] for s, rs in doc["tracks"]["strategies"].items() for r in rs}
    assert rows == {("flat", "a"): 3, ("flat", "b"): 2, ("other", "a"): 0, ("other", "b"): 0}
    assert doc["rules"]["strategies"]["settings"] == "manager hma n=100, stop cover:20000"  # planar varies by suite
    md = leaderboard.markdown(doc)
    flat = md[md.index("suite `flat`"):md.index("suite `other`")]
    assert "| planar |" in flat and "| yes |" in flat and "| 2/3 |" in flat and "planar=true" in flat
    assert "| planar |" not in md[md.index("suite `other`"):]  # no column where nobody used it


def test_world_info_and_suites_report_planarity():
    info = run_cli("world", "info", "ci-tiny:7", "--json")
    assert info.code == 0, info.err
    assert (info.json()["genus"], info.json()["planar"]) == (2, False)
    rows = {r["name"]: r for r in run_cli("suites", "--json").json()}
    assert rows["ci-tiny"]["planar"] == [True] * 7 + [False]
    assert all(rows["paper-30-1.6"]["planar"])


def test_run_and_infer_take_the_option(tmp_path):
    log = tmp_path / "walk.json"
    out = {}
    for engine in ("fast", "reference"):
        r = run_cli("run", "--world", "paper-10-1.6:2", "--manager-option", "planar=true", "--manager-option",
                    f"engine={engine}", "--stop", "steps:150", "--save-log", str(log), "--json")
        assert r.code == 0 and r.json()["status"] == "ok", r.err
        out[engine] = run_cli("infer", str(log), "-n", "20", "--manager-option", "planar=true", "--manager-option",
                              f"engine={engine}", "--json").json()
    inf = out["fast"]
    assert len(inf["planar_pruned"]) == len(inf["level_sizes"]) and sum(inf["planar_pruned"]) > 0
    assert inf["planar_pruned"] == out["reference"]["planar_pruned"]
    assert inf["hypotheses"] == out["reference"]["hypotheses"]
    assert all(export_genus(h) == 0 for h in inf["hypotheses"])
