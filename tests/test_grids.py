"""Entries with options and grids of them; ``--entry`` beside the baselines and ``--only``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import pytest

from helpers import run_cli
from topobench.competitions import Competition, EntrySpec, Variant, entry_name, variant_label
from topobench.competitions.validate import check_competition, resolve_entries
from topobench.errors import OptionError
from topobench.names import is_label

ENV = {"TOPOBENCH_PLUGINS": "randomwalk"}


def test_a_grid_expands_to_one_labelled_variant_per_combination_in_key_order():
    spec = EntrySpec(name="hma", options={"multigraph": True}, grid={"n": [10, 100], "features": ["off", "on"]})
    assert [v.label for v in spec.variants()] == [
        "hma[features=off,multigraph=true,n=10]", "hma[features=off,multigraph=true,n=100]",
        "hma[features=on,multigraph=true,n=10]", "hma[features=on,multigraph=true,n=100]"]
    assert spec.variants()[1].options == {"features": "off", "multigraph": True, "n": 100}
    assert variant_label("lbe", {}) == "lbe" and variant_label("lbe", {"p": 0.9}) == "lbe[p=0.9]"
    assert variant_label("x", {"a": None, "b": 1e-05}) == "x[a=null,b=1e-05]"
    assert entry_name("lbe[p=0.9]") == "lbe" and entry_name("lbe") == "lbe"
    assert all(is_label(v.label) for v in spec.variants())
    assert not is_label("lbe[p=../x]") and not is_label("lbe[]") and not is_label("[p=1]")
    assert Variant.of("lbe", {"p": 0.9}) == Variant.of("lbe", {"p": 0.9}) != Variant.of("lbe")


@dataclass
class Catalog:
    """An EntryCatalog with two built-in strategies and a plugin's."""

    strategies: list[str] = field(default_factory=lambda: ["bft", "lbe", "mine"])
    checked: list[tuple[str, str, dict]] = field(default_factory=list)

    def names(self, kind: str) -> list[str]:
        return self.strategies if kind == "strategy" else ["hma"] if kind == "manager" else ["ci-tiny"]

    def builtin_names(self, kind: str) -> list[str]:
        return [n for n in self.names(kind) if n != "mine"]

    def suite_size(self, name: str) -> int:
        return 8

    def suite_planarity(self, name: str) -> tuple[bool, ...]:
        return (True,) * 8

    def option_names(self, kind: str, name: str) -> list[str]:
        return []

    def check_options(self, kind: str, name: str, values: dict, where: str) -> None:
        self.checked.append((kind, name, values))


def _comp(entries) -> Competition:
    return Competition.model_validate({
        "name": "c", "version": "1", "description": "d", "seed": 1,
        "tracks": [{"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 2}], "entries": entries}]})


def _labels(comp, **kw) -> list[str]:
    return [v.label for v in resolve_entries(comp, Catalog(), **kw)["strategies"]]


def test_entry_adds_beside_the_tracks_own_and_only_runs_it_alone():
    grid = _comp(["bft", {"name": "lbe", "grid": {"p": [0.9, 0.99]}}])
    assert _labels(grid) == ["bft", "lbe[p=0.9]", "lbe[p=0.99]"]
    assert _labels(grid, entries=["mine"]) == ["bft", "lbe[p=0.9]", "lbe[p=0.99]", "mine"]
    assert _labels(grid, entries=["mine"], only=True) == ["mine"]
    # a name the track lists keeps the track's variants of it
    assert _labels(grid, entries=["lbe"], only=True) == ["lbe[p=0.9]", "lbe[p=0.99]"]
    assert _labels(grid, entries=["lbe"]) == ["bft", "lbe[p=0.9]", "lbe[p=0.99]"]
    assert _labels(grid, all_installed=True) == ["bft", "lbe[p=0.9]", "lbe[p=0.99]", "mine"]
    assert _labels(_comp(None), entries=["mine"]) == ["bft", "lbe", "mine"]  # the built-ins are the baselines
    with pytest.raises(OptionError, match="--only runs the --entry entries alone"):
        check_competition(grid, Catalog(), only=True)


def test_every_variants_options_are_checked_and_counted():
    cat = Catalog()
    grid = _comp(["bft", {"name": "lbe", "options": {"q": 1}, "grid": {"p": [0.9, 0.99]}}])
    assert check_competition(grid, cat) == 3 * 2
    assert [c for c in cat.checked if c[0] == "strategy"] == [("strategy", "lbe", {"p": 0.9, "q": 1}),
                                                              ("strategy", "lbe", {"p": 0.99, "q": 1})]


def test_a_grid_competition_runs_one_row_per_combination(tmp_path):
    comp = tmp_path / "g.json"
    comp.write_text(json.dumps({
        "name": "g", "version": "1", "description": "grids", "seed": 3, "time_limit_s": 120,
        "tracks": [
            {"name": "strategies", "suites": [{"suite": "ci-tiny", "worlds": 2}], "stop": "steps:12",
             "manager_options": {"n": 20}, "entries": ["bft", {"name": "lbe", "grid": {"p": [0.5, 0.99]}}]},
            {"name": "managers", "suites": [{"suite": "ci-tiny", "worlds": 2}], "stop": "steps:12",
             "entries": [{"name": "hma", "grid": {"n": [1, 50]}}]}]}))
    base = ["compete", str(comp), "--workers", "2", "--out", str(tmp_path / "board")]
    r = run_cli(*base, "--results", str(tmp_path / "r.jsonl"), env=ENV)
    assert r.code == 0, r.err
    recs = [json.loads(line) for line in (tmp_path / "r.jsonl").read_text().splitlines()]
    seen = {(x["track"], x["entry"], json.dumps(x["strategy_options"]), json.dumps(x["manager_options"]))
            for x in recs}
    assert seen == {("strategies", "bft", "{}", '{"n": 20}'), ("strategies", "lbe[p=0.5]", '{"p": 0.5}', '{"n": 20}'),
                    ("strategies", "lbe[p=0.99]", '{"p": 0.99}', '{"n": 20}'),
                    ("managers", "hma[n=1]", '{"p": 0.99}', '{"n": 1}'),
                    ("managers", "hma[n=50]", '{"p": 0.99}', '{"n": 50}')}
    assert len(recs) == 10
    assert {x["result"]["max_hypotheses"] for x in recs if x["entry"] == "hma[n=1]"} == {1}
    board = json.loads((tmp_path / "board" / "g.json").read_text())
    assert sorted(row["entry"] for row in board["tracks"]["strategies"]["ci-tiny"]) == ["bft", "lbe[p=0.5]",
                                                                                       "lbe[p=0.99]"]
    assert board["descriptions"]["lbe"].startswith("loop-based exploration")
    # the printed board shows the labels as they are (not eaten as rich markup)
    assert "lbe[p=0.5]" in r.out and "hma[n=50]" in r.out
    # --entry keeps the baselines (already in the results: not rerun); --only shows the entry alone
    more = run_cli(*base, "--results", str(tmp_path / "r.jsonl"), "--entry", "random-walk", "--track", "strategies",
                   "--json", env=ENV)
    assert more.code == 0, more.err
    assert sorted(row["entry"] for row in more.json()["tracks"]["strategies"]["ci-tiny"]) == [
        "bft", "lbe[p=0.5]", "lbe[p=0.99]", "random-walk"]
    assert "8 trials, 6 already in" in more.err and "running 2 " in more.err
    alone = run_cli(*base, "--results", str(tmp_path / "r.jsonl"), "--entry", "random-walk", "--only", "--json",
                    env=ENV)
    assert alone.code == 0, alone.err
    assert [row["entry"] for row in alone.json()["tracks"]["strategies"]["ci-tiny"]] == ["random-walk"]
    assert "managers" not in alone.json()["tracks"]
