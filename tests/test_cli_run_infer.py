"""``topobench run`` and ``topobench infer`` as real subprocesses, error paths included."""

import json

import numpy as np
import pytest

RUN_FIELDS = {"status", "solved", "isomorphic", "rank", "cover_step", "vertex_cover_step", "steps", "max_hypotheses",
              "peak_bytes", "wall_s"}


def test_run_json_then_infer_the_saved_log(cli, tmp_path):
    log = tmp_path / "walk.json"
    r = cli("run", "--world", "paper-10-1.2:1", "--strategy", "lbe", "--strategy-option", "p=0.95", "--manager", "hma",
            "--manager-option", "n=50", "--seed", "3", "--save-log", str(log), "--json")
    assert r.code == 0, r.err
    res = r.json()
    assert RUN_FIELDS <= set(res)
    assert res["status"] == "ok" and res["solved"] and res["rank"] == 1 and res["isomorphic"]
    assert res["cover_step"] == res["steps"] and res["max_hypotheses"] <= 50
    doc = json.loads(log.read_text())
    assert len(doc["observations"]) == len(doc["actions"]) + 1 == res["steps"] + 1
    again = cli("run", "--world", "paper-10-1.2:1", "--strategy", "lbe", "--strategy-option", "p=0.95",
                "--manager-option", "n=50", "--seed", "3", "--json").json()
    assert {k: v for k, v in again.items() if k != "wall_s"} == {k: v for k, v in res.items() if k != "wall_s"}

    inf = cli("infer", str(log), "-n", "50", "--json")
    assert inf.code == 0, inf.err
    d = inf.json()
    assert set(d) >= {"level_sizes", "n", "status", "wall_s", "hypotheses"}
    assert len(d["level_sizes"]) == len(doc["observations"]) and d["n"] == 50 and d["status"] == "ok"
    top = d["hypotheses"][0]
    assert top["closed"] and top["vertices"] == 10
    assert set(top) >= {"vertices", "pending", "closed", "degrees", "edges", "position", "theta"}

    dbl = cli("infer", str(log), "--double", "--json").json()
    assert dbl["n"] == dbl["attempts"][-1] and dbl["attempts"][0] == 1
    assert any(h["closed"] for h in dbl["hypotheses"])
    assert dbl["attempts"] == [2 ** i for i in range(len(dbl["attempts"]))]
    if len(dbl["attempts"]) > 1:  # the previous N retained no closed model
        prev = cli("infer", str(log), "-n", str(dbl["attempts"][-2]), "--json").json()
        assert not any(h["closed"] for h in prev["hypotheses"])

    table = cli("infer", str(log), "-n", "50")
    assert table.code == 0 and "ranked hypotheses" in table.out


def test_run_with_features_and_a_world_file(cli, tmp_path):
    from topobench.suites import load_builtin_suite
    from topobench.worlds.io import save_world

    wf = tmp_path / "w.json"
    save_world(load_builtin_suite("ci-tiny")[5], wf)
    r = cli("run", "--world", str(wf), "--features", "sigma=8", "--manager-option", "use_features=true", "--json")
    assert r.code == 0, r.err and r.json()["status"] == "ok"
    human = cli("run", "--world", str(wf), "--stop", "steps:50")
    assert human.code == 0 and "50 steps" in human.out


def test_features_sigma_is_a_standard_deviation_unless_told_otherwise(cli, tmp_path):
    """The same trial seed draws the same standard normal z per mean and the same unit
    noise e per visit: a feature is sigma z + e (std, the default) or sqrt(sigma) z + e."""
    logs = {}
    for extra in ("", ",sigma_is=std", ",sigma_is=variance"):
        log = tmp_path / f"log{extra}.json"
        r = cli("run", "--world", "ci-tiny:5", "--features", f"sigma=1e6{extra}", "--stop", "steps:10",
                "--seed", "3", "--save-log", str(log))
        assert r.code == 0, r.err
        logs[extra] = np.array([o["features"] for o in json.loads(log.read_text())["observations"]])
    assert np.array_equal(logs[""], logs[",sigma_is=std"])
    z = (logs[""] - logs[",sigma_is=variance"]) / (1e6 - 1e3)
    noise = logs[",sigma_is=variance"] - 1e3 * z
    assert np.abs(noise).max() < 6 and np.abs(noise).std() > 0.3 and np.abs(logs[""]).max() > 1e5


@pytest.mark.parametrize("content, words", [
    ("{oops", "not valid JSON: Expecting property name"),
    ('{"observations": [], "actions": []}', "observations"),
    ('{"observations": [{"degree": 0}], "actions": []}', "observations.0.degree"),
    ('{"observations": [{"degree": 2}], "actions": [1]}', "1 observations and 1 actions"),
    ('{"observations": [{"degree": 2}, {"degree": 2}], "actions": [2]}', "action 2 at step 0 is out of range for degree 2"),
    ('{"observations": [{"degree": 2}], "actions": [], "extra": 1}', "extra"),
])
def test_bad_logs_are_one_line_errors(cli, tmp_path, content, words):
    p = tmp_path / "log.json"
    p.write_text(content)
    r = cli("infer", str(p))
    assert r.code == 2
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("topobench: error: log ") and words in lines[0]


@pytest.mark.parametrize("args, words", [
    (["run", "--world", "paper-10-1.6:0", "--manager", "nope"], "unknown manager 'nope'"),
    (["run", "--world", "paper-10-1.6:0", "--strategy", "nope"], "unknown strategy 'nope'"),
    (["run", "--world", "paper-10-1.6:0", "--strategy-option", "q=1"], "unknown option 'q' for strategy 'lbe'"),
    (["run", "--world", "paper-10-1.6:0", "--strategy-option", "p=1.5"], "bad value '1.5' for option 'p'"),
    (["run", "--world", "paper-10-1.6:0", "--manager-option", "n=0"], "bad value '0' for option 'n'"),
    (["run", "--world", "paper-10-1.6:0", "--stop", "forever"], "unknown stop rule"),
    (["run", "--world", "paper-10-1.6:100"], "has worlds 0..99, not 100"),
    (["run", "--world", "nowhere.json"], "no such file"),
    (["run", "--world", "paper-10-1.6:0", "--features", "sigma=-1"], "sigma: Input should be greater than or equal to 0"),
    (["run", "--world", "paper-10-1.6:0", "--features", "sigma=4,sigma_is=range"], "sigma_is: Input should be 'std' or 'variance'"),
    (["run", "--world", "paper-10-1.6:0", "--manager-option", "dispersion=l1"], "bad value 'l1' for option 'dispersion'"),
    (["run", "--world", "paper-10-1.6:0", "--features", "sigma=4,spread=1"], "sigma_is=std|variance"),
    (["infer", "missing.json"], "log missing.json: no such file"),
])
def test_bad_arguments_are_one_line_errors_with_status_2(cli, args, words):
    r = cli(*args)
    assert r.code == 2, (r.out, r.err)
    assert words in r.err and len(r.err.strip().splitlines()) == 1


def test_infer_double_needs_a_top_n_manager(cli, tmp_path):
    p = tmp_path / "log.json"
    p.write_text('{"observations": [{"degree": 2}, {"degree": 2}], "actions": [1]}')
    r = cli("infer", str(p), "--manager", "full", "--double")
    assert r.code == 2 and "no n option" in r.err


def test_full_manager_past_its_cap_fails_the_trial_with_the_reason(cli):
    r = cli("run", "--world", "paper-10-1.6:0", "--strategy", "bft", "--manager", "full", "--manager-option",
            "cap=100", "--json")
    assert r.code == 1
    res = r.json()
    assert res["status"] == "error" and "over the cap of 100" in res["reason"] and "hma" in res["reason"]
