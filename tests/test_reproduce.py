"""``topobench reproduce --quick``: every implemented experiment produces its section."""

import json

import pytest

from topobench.reproduce import EXPERIMENTS, tasks_of
from topobench.reproduce.report import section, summarise

from helpers import run_cli


def test_quick_reproduction_writes_every_section_beside_the_papers_numbers(tmp_path):
    """Every experiment end to end, on one world per row of the quick grid (``--worlds 1``:
    the quick grid's own trials, a fifth of them)."""
    report = tmp_path / "lb" / "paper-reproduction.md"
    r = run_cli("reproduce", "--quick", "--worlds", "1", "--out", str(report), "--results", str(tmp_path / "res"),
                env={"TOPOBENCH_PLUGINS": ""}, timeout=900)
    assert r.code == 0, r.err
    text = report.read_text()
    for exp in EXPERIMENTS.values():
        assert f"## {exp.title}" in text and exp.paper in text
        n = len(tasks_of(exp, True, 1))
        assert f"*Run:* capped: at most 1 world per row of the quick grid, {n} trials" in text
    assert "7027 of 10 000" in text and "0.2 / 0.5 / 1.0" in text
    assert (tmp_path / "lb" / "paper-reproduction" / "fig8.png").exists() or "![fig8]" not in text
    again = run_cli("reproduce", "fig14", "--quick", "--worlds", "1", "--out", str(report), "--results",
                    str(tmp_path / "res"), env={"TOPOBENCH_PLUGINS": ""})
    n = len(tasks_of(EXPERIMENTS["fig14"], True, 1))
    assert f"{n} trials, {n} already done, running 0" in again.out
    assert report.read_text().count("\n## ") == len(EXPERIMENTS)  # the other sections are kept
    for reading in ("trace/std", "spectral/variance", "frobenius/std"):   # a row per reading of the metric
        assert f"| a: N=8, omega=2 | {reading} | 8 |" in text and f"| {reading} | 16 | 1.0 |" in text
    assert (tmp_path / "lb" / "paper-reproduction" / "fig17.png").exists() or "![fig17]" not in text


def test_a_report_keeps_the_sections_of_experiments_not_run_again(tmp_path):
    from topobench.reproduce.report import write_report

    path = tmp_path / "r.md"
    names = list(EXPERIMENTS)
    write_report({n: f"## {EXPERIMENTS[n].title}\n\nold {n}\n" for n in names[:3]}, path)
    write_report({names[1]: f"## {EXPERIMENTS[names[1]].title}\n\nnew\n",
                  names[5]: f"## {EXPERIMENTS[names[5]].title}\n\nnew 5\n"}, path)
    body = path.read_text().split("\n## ")[1:]
    assert [b.split("\n")[0] for b in body] == [EXPERIMENTS[n].title for n in (names[0], names[1], names[2], names[5])]
    assert [b.split("\n")[2] for b in body] == [f"old {names[0]}", "new", f"old {names[2]}", "new 5"]


def test_unknown_experiment_is_a_one_line_error(tmp_path):
    r = run_cli("reproduce", "fig99", "--quick", "--results", str(tmp_path))
    assert r.code == 2 and "unknown experiment 'fig99'" in r.err


def test_summary_arithmetic_and_the_report_row():
    exp = EXPERIMENTS["table2"]
    recs = [{"labels": {"suite": "s"}, "result": {"status": "ok", "solved": s, "rank": 1 if s else None,
                                                  "cover_step": c, "wall_s": 0.1}}
            for s, c in [(True, 10), (True, 20), (False, 30), (True, None)]]
    recs[1]["result"]["rank"] = 2
    [row] = summarise(exp, recs)
    assert row["trials"] == 4 and row["solved"] == 0.75 and row["rank1_of_solved"] == pytest.approx(2 / 3)
    assert row["median_cover"] == 20 and row["ci"][0] < 0.75 < row["ci"][1]
    text = section(exp, True, [row], None, None)
    assert exp.paper in text and "| s | 4 | 0.75 |" in text


@pytest.mark.parametrize("name", ["fig17", "table4", "fig14"])
def test_feature_experiments_run_every_reading_of_the_metric_and_say_which_in_the_spec(name):
    from topobench.reproduce import READINGS

    grid = EXPERIMENTS[name].grid(False)
    featured = [(labels, spec) for labels, spec in grid if spec.features is not None]
    assert {labels["reading"] for labels, _ in featured} == {f"{d}/{s}" for d, s in READINGS}
    assert len(READINGS) == 6 and READINGS[0] == ("trace", "std")  # the defaults, first
    for labels, spec in featured:
        norm, sigma_is = labels["reading"].split("/")
        assert spec.manager_options["dispersion"] == norm and spec.manager_options["use_features"]
        assert spec.features.sigma_is == sigma_is
    per_reading = {r: sum(1 for lb, _ in featured if lb["reading"] == r) for r in {lb["reading"] for lb, _ in featured}}
    assert len(set(per_reading.values())) == 1  # the same trials under each reading
    assert all("reading" not in labels for labels, spec in grid if spec.features is None)


def test_a_plot_with_two_x_labels_draws_a_panel_for_each(tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib.image import imread

    from topobench.reproduce.report import plot

    rows = [{"reading": rd, "sigma": s, "solved": 0.5, "ci": [0.2, 0.8]} for rd in ("a", "b") for s in (1.0, 8.0)]
    rows += [{"reading": rd, "omega": o, "solved": 1.0, "ci": [1.0, 1.0]} for rd in ("a", "b") for o in (1.5, 3.0)]
    one, two = (plot(EXPERIMENTS[name], rows, tmp_path / f"{name}.png") for name in ("table4", "fig17"))
    assert imread(two).shape[1] == 2 * imread(one).shape[1] == 2 * 6 * 110


def test_trials_sharing_worlds_get_a_world_level_interval_named_in_the_report():
    exp = EXPERIMENTS["table2"]
    # 6 worlds x 4 seeds, a world's seeds all alike: as informative as about 6 trials, not 24
    recs = [{"labels": {"suite": "s"}, "spec": {"world": f"s:{w}"},
             "result": {"status": "ok", "solved": w % 2 == 0, "rank": 1, "cover_step": 10, "wall_s": 0.1}}
            for w in range(6) for _ in range(4)]
    [row] = summarise(exp, recs)
    [flat] = summarise(exp, [{**r, "spec": {"world": f"s:{i}"}} for i, r in enumerate(recs)])
    assert row["methods"] == ["clustered"] and flat["methods"] == ["exact"]
    assert row["ci"][1] - row["ci"][0] > 1.5 * (flat["ci"][1] - flat["ci"][0])
    text = section(exp, True, [row], None, None)
    assert "*Intervals* (95%, the `ci` columns): Clopper-Pearson on the effective sample size" in text


def test_quick_grids_are_smaller_and_keys_unique():
    for exp in EXPERIMENTS.values():
        quick, full = tasks_of(exp, True), tasks_of(exp, False)
        assert 0 < len(quick) <= len(full)
        assert len({t.key for t in full}) == len(full)


def _row_worlds(tasks) -> dict[str, list[str]]:
    rows: dict[str, list[str]] = {}
    for t in tasks:
        worlds = rows.setdefault(json.dumps(t.ident["labels"], sort_keys=True), [])
        if t.spec.world not in worlds:
            worlds.append(t.spec.world)
    return rows


@pytest.mark.parametrize("quick", [True, False])
def test_a_world_cap_keeps_each_rows_first_worlds_with_all_their_seeds_and_their_keys(quick):
    for exp in EXPERIMENTS.values():
        whole = tasks_of(exp, quick)
        for cap in (1, 2):
            kept = tasks_of(exp, quick, cap)
            rows, whole_rows = _row_worlds(kept), _row_worlds(whole)
            assert rows.keys() == whole_rows.keys()  # every row of the report keeps a trial
            assert all(rows[r] == whole_rows[r][:cap] for r in rows)
            # the same tasks, in the grid's order: every seed of a kept world, nothing else
            assert [t.key for t in kept] == [t.key for t in whole
                                             if t.spec.world in rows[json.dumps(t.ident["labels"], sort_keys=True)]]
    table2 = tasks_of(EXPERIMENTS["table2"], True, 1)
    assert len(table2) == 5 and len({t.spec.world for t in table2}) == 1  # one world, its five seeds
    assert len(tasks_of(EXPERIMENTS["fig8"], True, 2)) == len(tasks_of(EXPERIMENTS["fig8"], True)) // 5


# -- the trial kinds of Table I, Fig. 13 and Table III ------------------------------------------------

from topobench.harness.isolation import Limits, run_isolated  # noqa: E402
from topobench.harness.trial import run_trial  # noqa: E402
from topobench.protocols import TrialSpec  # noqa: E402
from topobench.reproduce import kinds  # noqa: E402
from topobench.reproduce.report import _aggregate  # noqa: E402


def _kind_spec(world, strategy="bft", manager="hma", manager_options=None, stop="cover:20000", seed=5, **s_opts):
    return TrialSpec(world=world, strategy=strategy, strategy_options=s_opts, manager=manager,
                     manager_options=manager_options or {}, stop=stop, seed=seed)


@pytest.mark.parametrize("world", ["paper-10-1.4:2", "paper-10-1.6:4", "hard-prism:1"])
def test_table1_kind_agrees_with_plain_dst_and_hma_trials_on_the_same_walk(world):
    spec = _kind_spec(world, manager="dst", manager_options={"cap": 500_000})
    res = kinds.table1(spec)
    dst = run_trial(spec).result  # BFT ignores the belief, so the plain trial walks the same walk
    assert res.measures["dst_memory"] == dst.max_hypotheses > 1
    assert res.measures["dst_solved"] == dst.solved and res.measures["dst_rank"] == dst.rank
    hma = run_trial(spec.model_copy(update={"manager": "hma",
                                            "manager_options": {"n": dst.max_hypotheses}})).result
    assert res.measures["hma_solved"] == hma.solved == res.solved and res.rank == hma.rank
    assert res.cover_step == dst.cover_step == res.steps


@pytest.mark.parametrize("world", ["paper-10-1.6:0", "k4-torus"])
def test_planar_kind_agrees_with_plain_trials_with_and_without_the_option(world, tmp_path):
    if world == "k4-torus":  # K4 with every vertex in increasing order: genus 1
        from topobench.worlds.io import save_world
        from topobench.worlds.world import build_world

        world = str(tmp_path / "k4-torus.json")
        save_world(build_world("k4-torus", [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]), world)
    spec = _kind_spec(world, manager_options={"n": 100, "engine": "reference"})
    res = kinds.planar(spec)
    m = res.measures
    for tag in ("plain", "planar"):  # BFT ignores the belief, so the plain trials walk the same walk
        opts = {**spec.manager_options, "planar": tag == "planar"}
        trial = run_trial(spec.model_copy(update={"manager_options": opts})).result
        # an exhausted trial stops its walk and reports no top map (None); the kind's run counts it as False
        assert m[f"{tag}_solved"] == trial.solved and m[f"{tag}_top_eq"] == bool(trial.top_equivalent)
        assert m[f"{tag}_exhausted"] == (trial.status == "exhausted")
        assert m[f"{tag}_rank1_of_solved"] == (None if trial.rank is None else trial.rank == 1)
    assert (res.solved, res.rank, res.steps) == (m["planar_solved"], trial.rank, trial.steps)
    assert m["pruned_per_step"] == m["pruned_total"] / res.steps > 0
    if world.endswith("k4-torus.json"):  # not planar: the prior loses the truth the plain run keeps
        assert m["plain_solved"] and not m["planar_solved"]
    else:  # planar: the prior keeps the truth here, which HMA N = 100 alone drops
        assert m["planar_solved"] and not m["plain_solved"]


@pytest.mark.parametrize("world,strategy,opts", [("paper-10-1.2:3", "bft", {}), ("paper-20-1.2:1", "lbe", {"p": 0.99}),
                                                 ("paper-10-1.6:0", "lbe", {"p": 0.99})])
def test_fig13_kind_finds_the_smallest_power_of_two_that_keeps_the_truth(world, strategy, opts):
    spec = _kind_spec(world, strategy, manager_options={"n": 1}, **opts)
    res = kinds.fig13(spec)
    n = res.measures["n_needed"]
    assert res.solved and n is not None and n & (n - 1) == 0 and res.measures["wall_total_s"] > 0

    def solved_at(k):
        return run_trial(spec.model_copy(update={"manager_options": {"n": k}})).result.solved

    assert solved_at(n) and (n == 1 or not solved_at(n // 2))


def test_fig13_kind_gives_up_at_its_cap(monkeypatch):
    monkeypatch.setattr(kinds, "FIG13_N_MAX", 2)
    res = kinds.fig13(_kind_spec("paper-20-1.2:0", manager_options={"n": 1}))  # BFT needs far more than N = 2
    assert not res.solved and res.measures["n_needed"] is None and res.measures["n_tried"] == 2


@pytest.mark.parametrize("first,level,coverage,normalized", [
    # Fig. 6 on a 6-cycle walked around: after 3 moves, {triangle (3 vertices), open path (4)}, 4 vertices seen;
    # after 4 moves, the triangle's one child (3) then the path's (a 4-cycle, 4; a 5-path, 5), 5 vertices seen
    (2, 3, 4, 3.5 / 4), (3, 4, 5, 4.0 / 5)])
def test_table3_kind_by_hand_on_fig6(monkeypatch, first, level, coverage, normalized):
    monkeypatch.setattr(kinds, "FIRST", first)
    res = kinds.table3(_kind_spec("hard-cycle:0", "lbe", "full", stop="steps:50", p=0.9))
    assert res.measures == {"coverage": coverage, "normalized_size": pytest.approx(normalized),
                            "mean_size": pytest.approx(normalized * coverage), "level": level}


def test_table3_kind_counts_a_whole_level_as_the_fast_engine_exports_it(monkeypatch):
    """With FIRST set to the size of the first level holding more than 20 models, the
    first FIRST generated are that whole level: their mean size must equal the fast
    engine's export of it, and coverage the distinct vertices the robot stood on."""
    from topobench.harness.trial import record_walk
    from topobench.harness.worlds import resolve_world
    from topobench.mapping.managers import FullOptions, policy_for, replay
    from topobench.robot import Robot

    spec = _kind_spec("paper-10-1.6:7", "bfet", "full", stop="steps:60")
    log = record_walk(spec)
    sizes, _, _ = replay(policy_for("full", FullOptions()), "fast", log.observations, log.actions)
    level = next(t for t, k in enumerate(sizes) if k > 20)
    _, _, eng = replay(policy_for("full", FullOptions()), "fast", log.observations[:level + 1], log.actions[:level])
    robot = Robot(resolve_world(spec.world), 0)
    seen = {robot.vertex}
    for a in log.actions[:level]:
        robot.move(a)
        seen.add(robot.vertex)
    monkeypatch.setattr(kinds, "FIRST", sizes[level])
    res = kinds.table3(spec)
    mean = sum(h["vertices"] for h in eng.export()) / len(eng)
    assert res.measures["level"] == level and res.measures["coverage"] == len(seen)
    assert res.measures["mean_size"] == pytest.approx(mean) and res.max_hypotheses == sizes[level]


def test_a_task_kind_runs_isolated_and_a_bad_kind_is_the_trials_error():
    spec = _kind_spec("paper-10-1.2:0", manager="dst", manager_options={"cap": 500_000})
    out = run_isolated(spec, Limits(120, 2048), kind="topobench.reproduce.kinds:table1")
    assert out["status"] == "ok" and out["measures"] == kinds.table1(spec).measures and out["peak_rss"] > 0
    bad = run_isolated(spec, Limits(120, 2048), kind="topobench.reproduce.kinds:nope")
    assert bad["status"] == "error" and "trial kind 'topobench.reproduce.kinds:nope'" in bad["reason"]


def test_measures_aggregate_booleans_as_fractions_and_numbers_over_known_values():
    rs = [{"measures": {"ok": True, "n": 4}}, {"measures": {"ok": False, "n": None}}, {"measures": {"ok": True, "n": 16}},
          {"measures": None}]
    ok = _aggregate("ok", rs)
    assert ok["ok"] == pytest.approx(2 / 3) and ok["ok_ci"][0] < 2 / 3 < ok["ok_ci"][1]
    n = _aggregate("n", rs)
    assert (n["n"], n["n_median"], n["n_max"]) == (10.0, 10.0, 16.0) and n["n_sd"] == pytest.approx(8.485, abs=1e-3)
    assert n["n_ci"][0] >= 4 and n["n_ci"][1] <= 16
    assert _aggregate("missing", rs) == {}


def test_the_report_puts_the_papers_number_in_the_row_beside_ours():
    exp = EXPERIMENTS["table1"]
    recs = [{"labels": {"suite": "paper-10-1.4", "dst_s": "held"},
             "result": {"status": "ok", "solved": h, "rank": 1 if h else None, "cover_step": 50, "wall_s": 0.1,
                        "measures": {"dst_memory": m, "dst_solved": d, "hma_solved": h}}}
            for m, d, h in [(100, True, True), (300, False, True)]]
    [row] = summarise(exp, recs)
    assert row["dst_memory"] == 200 and row["dst_solved"] == 0.5 and row["hma_solved"] == 1.0
    text = section(exp, False, [row], None, None)
    assert "| paper-10-1.4 | held | memory 157.9; solved 0.77 DST, 0.90 HMA | 2 | 200.0 | 200 | 300 | 0.50 |" in text


def test_executors_pass_a_tasks_kind_through_local_and_dask_entry_points():
    from topobench.competitions import Task
    from topobench.harness.executors import dask_trial, run_tasks

    spec = _kind_spec("paper-10-1.2:1", manager="dst", manager_options={"cap": 500_000})
    kind = "topobench.reproduce.kinds:table1"
    want = kinds.table1(spec).measures
    task = Task(key="k", ident={}, spec=spec, kind=kind)
    [(_, local)] = list(run_tasks("local", [task], Limits(120, 2048), 1))
    assert local["measures"] == want
    assert dask_trial(task.model_dump_json(), Limits(120, 2048))["measures"] == want


def test_a_single_trial_row_shows_no_interval_for_a_mean_rather_than_nan():
    # a capped report (--worlds 1, one seed) has rows of one trial: a mean has no interval there
    exp = EXPERIMENTS["fig13"]

    def rec(size, n):
        return {"labels": {"size": size, "strategy": "lbe"}, "result": {
            "status": "ok", "solved": True, "rank": 1, "cover_step": 50, "wall_s": 0.1,
            "measures": {"n_needed": n, "wall_total_s": 0.5}}}

    one, two = summarise(exp, [rec(10, 8.0), rec(20, 4.0), rec(20, 8.0)])
    assert one["n_needed"] == 8.0 and one["n_needed_ci"] is None and one["wall_total_s_ci"] is None
    assert one["ci"] is not None  # one trial's fraction still has its exact interval
    assert two["n_needed_ci"] is not None
    text = section(exp, True, [one, two], None, None)
    assert "nan" not in text.lower()
    assert "| 10 | lbe | 1 | 1.00 | [0.03, 1.00] | 8.0 | - | 8 |" in text
