"""topobench.gym: the Gymnasium environment, its observation and rewards, and PolicyStrategy.

The environment must be a trial whose strategy is the agent: the same staging,
seeds and scoring (so an episode and ``run_trial`` of the adapted policy agree
exactly), an exact action mask, and the documented rewards on a world small
enough to check by hand (``ci-tiny:0``, a triangle: every action ``1`` goes
round it, three steps cover it).
"""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import topobench.gym as tg  # noqa: E402 - after the skip
from gymnasium.utils.env_checker import check_env  # noqa: E402

from topobench.belief import EMPTY_BELIEF, Belief  # noqa: E402
from topobench.errors import InvalidActionError, OptionError  # noqa: E402
from topobench.gym.summary import belief_size, summarize  # noqa: E402
from topobench.harness.trial import run_trial  # noqa: E402
from topobench.plugins import Entry, load_registry  # noqa: E402
from topobench.protocols import HALT, HypothesisView, Observation, TrialSpec  # noqa: E402
from topobench.strategies.base import NoOptions  # noqa: E402

H = tg.DEFAULT_MAX_DEGREE  # the HALT action of a default environment


def test_import_topobench_does_not_import_gymnasium():
    code = "import sys, topobench, topobench.cli, topobench.harness.trial; print('gymnasium' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr


@pytest.mark.parametrize("world", ["ci-tiny:0", "paper-10-1.6:3", "hard-prism:0"])
def test_check_env_passes_without_a_warning(world):
    env = gym.make("topobench/TopoMap-v0", world=world, manager="hma")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # through make: the render and close checks run too
    assert env.action_space == gym.spaces.Discrete(H + 1)


def test_the_module_colon_id_form_imports_the_module():
    env = gym.make("topobench.gym:topobench/TopoMap-v0", world="ci-tiny:0")
    assert isinstance(env.unwrapped, tg.TopoMapEnv)


def _mask(degree: int, max_degree: int = H) -> list[int]:
    return [1] * min(degree, max_degree) + [0] * (max_degree - min(degree, max_degree)) + [1]


def test_the_action_mask_is_exact_at_every_step():
    env = tg.TopoMapEnv(world="ci-tiny:6", stop="steps:40")  # degrees 2..5
    obs, info = env.reset(seed=3)
    assert info["action_mask"].tolist() == [1, 1, 1, 0, 0, 0, 0, 0, 1] and info["action_mask"].dtype == np.int8
    seen = set()
    for t in range(40):
        deg = env.robot.world.degree(env.robot.vertex)
        seen.add(deg)
        assert info["action_mask"].tolist() == _mask(deg) and obs["degree"] == deg
        obs, _, terminated, truncated, info = env.step(t % deg)
        if terminated or truncated:
            break
    assert seen == {2, 3, 4, 5}
    small = tg.TopoMapEnv(world="ci-tiny:6", max_degree=5)
    assert small.action_space.n == 6 and tg.action_mask(5, 5).tolist() == [1] * 6
    with pytest.raises(OptionError, match="degree 5, over max_degree 4"):
        tg.TopoMapEnv(world="ci-tiny:6", max_degree=4)


def _play(env, actions, seed=0):
    env.reset(seed=seed)
    return [env.step(a) for a in actions]


def test_default_reward_on_the_triangle():
    env = tg.TopoMapEnv(world="ci-tiny:0")
    steps = _play(env, [1, 1, 1])
    assert [s[1] for s in steps] == [-1.0, -1.0, 99.0]             # three moves, covered on the true map
    assert [(s[2], s[3]) for s in steps] == [(False, False)] * 2 + [(True, False)]
    res = steps[-1][4]["result"]
    assert steps[-1][4]["end"] == "cover" and res.status == "ok" and res.solved and res.rank == 1
    assert res.top_equivalent and res.cover_step == 3 and res.steps == 3 and res.wall_s == 0.0
    # HALT at once: the best map is one vertex with two pending ports, not correct
    (halt,) = _play(env, [H])
    assert halt[1] == -100.0 and halt[2] and halt[4]["result"].halted and not halt[4]["result"].top_equivalent
    # round the triangle, then HALT under the halt rule: the bonus
    env = tg.TopoMapEnv(world="ci-tiny:0", stop="halt:10")
    assert [s[1] for s in _play(env, [1, 1, 1, H])] == [-1.0, -1.0, -1.0, 100.0]
    # a masked-out port ends the episode as an invalid trial
    env = tg.TopoMapEnv(world="ci-tiny:0")
    bad = _play(env, [1, 2])
    assert [s[1] for s in bad] == [-1.0, -100.0] and bad[-1][2] and bad[-1][4]["end"] == "invalid"
    assert bad[-1][4]["result"].status == "invalid"
    assert bad[-1][4]["result"].reason == \
        "strategy 'gym-agent': invalid action 2 at a vertex of degree 2 (valid 0..1) at step 1"


def test_truncation_at_the_cap_and_the_other_rewards():
    env = tg.TopoMapEnv(world="ci-tiny:0", stop="cover:2")
    steps = _play(env, [1, 1])
    assert [(s[1], s[2], s[3]) for s in steps] == [(-1.0, False, False), (-1.0, False, True)]
    assert steps[-1][4]["end"] == "truncated" and steps[-1][4]["result"].capped
    assert [s[1] for s in _play(tg.TopoMapEnv(world="ci-tiny:0", reward="sparse"), [1, 1, 1])] == [0.0, 0.0, 1.0]
    assert [s[1] for s in _play(tg.TopoMapEnv(world="ci-tiny:0", reward="coverage"), [1, 0, 1, 1])] == \
        [1.0, 0.0, 1.0, 1.0]                                          # back over the first edge: nothing new
    events = []
    env = tg.TopoMapEnv(world="ci-tiny:0", reward=lambda e: events.append(e) or 2.5)
    assert [s[1] for s in _play(env, [1, 1, 1])] == [2.5] * 3
    assert [(e.moved, e.new_edges, e.end, e.correct) for e in events] == \
        [(True, 1, None, None), (True, 1, None, None), (True, 1, "cover", True)]
    assert events[-1].result.solved
    # the prism is not identifiable: this walk makes K4 the best map, closed and predicting every degree but
    # not the truth.  top_equivalent (the default) counts it correct, top_is_truth (rank 1) and solved do not.
    walk = [1, 2, 1, 2, 1, 2, 1, H]
    prism = {how: [s[1] for s in _play(tg.TopoMapEnv(world="ci-tiny:2", stop="halt:20", correct=how), walk)]
             for how in ("top_equivalent", "top_is_truth", "solved")}
    assert prism == {"top_equivalent": [-1.0] * 7 + [100.0], "top_is_truth": [-1.0] * 7 + [-100.0],
                     "solved": [-1.0] * 7 + [-100.0]}


def test_exhaustion_terminates_with_the_penalty():
    # HMA with N = 1 keeps only its best guess; on this tree (dead ends) it is refuted at step 4
    env = tg.TopoMapEnv(world="ci-tiny:4", manager_options={"n": 1}, stop="cover:200")
    obs, _ = env.reset(seed=0)
    rewards = []
    for _ in range(200):
        obs, r, terminated, truncated, info = env.step(1 % int(obs["degree"]))
        rewards.append(r)
        if terminated or truncated:
            break
    assert rewards == [-1.0, -1.0, -1.0, -101.0] and terminated and not truncated
    assert info["end"] == "exhausted" and info["result"].status == "exhausted"
    assert obs["belief"].tolist() == [0.0] * belief_size(H) and info["held"] == 0 and info["top"] == ()


def test_bad_actions_and_misuse_are_clear_errors():
    env = tg.TopoMapEnv(world="ci-tiny:0", invalid="raise")
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match="invalid action 3 at a vertex of degree 2"):
        env.step(3)
    with pytest.raises(ValueError, match="not in the action space"):
        env.step(H + 1)
    for bad in (0.5, None, "1"):
        with pytest.raises(ValueError, match="not in the action space"):
            env.step(bad)
    env.step(np.int64(H))                                             # numpy ints are actions
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    with pytest.raises(OptionError, match="unknown manager"):
        tg.TopoMapEnv(world="ci-tiny:0", manager="nope")
    with pytest.raises(OptionError, match="unknown reward"):
        tg.TopoMapEnv(world="ci-tiny:0", reward="shiny")
    with pytest.raises(OptionError, match="at least 1"):
        tg.TopoMapEnv(world="ci-tiny:0", stop="cover:0")


class Wander:
    """A seeded policy: random valid ports, HALT once the best map is closed and enough steps passed."""

    def __init__(self, halt_after: int = 10) -> None:
        self.halt_after = halt_after
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs, info):
        if info["step"] >= self.halt_after and info["top"] and info["top"][0].closed:
            return len(info["action_mask"]) - 1
        return int(self.rng.choice(np.flatnonzero(info["action_mask"][:-1])))


#: features on, and ranked with: the noise stream and theta are part of what must agree
FEATURED = dict(features={"sigma": 3.0, "m": 2}, manager_options={"n": 30, "use_features": True, "omega": 50.0})


def _episode(env, seed):
    """Every observation, reward and flag of one Wander episode, with its result."""
    obs, info = env.reset(seed=seed)
    policy = Wander()
    policy.reset(info["strategy_seed"])
    rows = [(obs["degree"], obs["belief"].tolist(), info["features"])]
    while True:
        obs, r, term, trunc, info = env.step(policy(obs, info))
        rows.append((obs["degree"], obs["belief"].tolist(), info["features"], r, term, trunc))
        if term or trunc:
            return rows, info["result"]


def test_the_same_seed_gives_the_same_episode():
    env = tg.TopoMapEnv(world="ci-tiny:6", stop="halt:80", **FEATURED)
    a, b, c = _episode(env, 7), _episode(env, 7), _episode(env, 8)
    assert a == b and a[0][0][2] is not None                          # features on: the noise is seeded too
    assert a != c
    # without a seed the trial seed comes from np_random, itself from the last seed
    first = tg.TopoMapEnv(world=["ci-tiny:1", "ci-tiny:6"])
    second = tg.TopoMapEnv(world=["ci-tiny:1", "ci-tiny:6"])
    for env in (first, second):
        env.reset(seed=11)
    picks = [[(e.reset()[1]["strategy_seed"], e.trial.world) for _ in range(4)] for e in (first, second)]
    assert picks[0] == picks[1] and len({w for _, w in picks[0]}) == 2


def test_an_episode_is_the_trial_policy_strategy_runs():
    """The adapter in run_trial and the policy in the env: the same walk, the same score."""
    reg = load_registry()
    reg.entries["strategy"]["wander"] = Entry("strategy", "wander", lambda o: tg.PolicyStrategy(Wander()),
                                              NoOptions, "", "t", "0")
    for world, seed in (("ci-tiny:6", 4), ("paper-10-1.6:3", 1)):
        env = tg.TopoMapEnv(world=world, stop="halt:120", **FEATURED, reg=reg)
        total, actions, result = tg.run_episode(env, Wander(), seed=seed)
        out = run_trial(TrialSpec(world=world, strategy="wander", stop="halt:120", seed=seed, **FEATURED), reg)
        assert out.log.actions == [a for a in actions if a != H] and out.result.halted == (actions[-1] == H)
        assert out.result.model_copy(update={"wall_s": 0.0}) == result
        assert result.halted and len(actions) > 10 and out.ranked[0]["theta"] is not None


def _view(degrees, edges, position, pending_ports=()):
    return HypothesisView(vertices=len(degrees), pending=len(pending_ports), closed=not pending_ports,
                          degrees=tuple(degrees), edges=tuple(edges), pending_ports=tuple(pending_ports),
                          position=position)


def test_the_belief_summary_on_a_hand_made_belief():
    D = 3
    # a path 0 - 1 - 2 (degrees 1, 2, 2); vertex 2's second port is pending; the robot at 1, arrived from 0
    path = _view([1, 2, 2], [(0, 0, 1, 0), (1, 1, 2, 0)], (1, 0), pending_ports=[(2, 1)])
    # the same robot vertex with its second port pending itself
    here = _view([1, 2], [(0, 0, 1, 0)], (1, 0), pending_ports=[(1, 1)])
    closed = _view([2, 2], [(0, 0, 1, 0), (0, 1, 1, 1)], (1, 0))
    v = summarize((path,), 1, D)
    assert v.tolist() == pytest.approx([np.log1p(1) / np.log1p(2**20), 0, 1 / 5, 0, 1, 0, 0, 0, 0, 1, 0])
    v = summarize((here, path, closed), 3, D)
    assert v[1:5].tolist() == pytest.approx([0, 1 / 3, 1 / 3, 2 / 3])           # best: here (2 vertices, 1 pending)
    assert v[5:8].tolist() == pytest.approx([0, 1 / 3, 0]) and v[8:].tolist() == pytest.approx([0, 2 / 3, 0])
    assert summarize((), 0, D).tolist() == [0.0] * belief_size(D)


def test_policy_strategy_halts_clips_and_resets_its_policy():
    calls = []

    class Echo:
        def reset(self, seed):
            calls.append(("reset", seed))

        def __call__(self, obs, info):
            calls.append((int(obs["degree"]), info["action_mask"].tolist(), info["step"], info["held"]))
            return 4 if info["step"] else 0

    s = tg.PolicyStrategy(Echo(), max_degree=4)
    s.reset(9)
    assert s.act(Observation(degree=6), EMPTY_BELIEF) == 0 and s.act(Observation(degree=2), None) is HALT
    assert calls == [("reset", 9), (4, [1, 1, 1, 1, 1], 0, 0), (2, [1, 1, 0, 0, 1], 1, 0)]
    one = [_view([2], [], (0, 0), pending_ports=[(0, 0), (0, 1)]).model_dump()]
    s.reset(1)
    obs, info = tg.observe(Observation(degree=2), Belief(lambda k: one[:k], lambda: 1), 0, 4)
    assert obs["belief"][5:7].tolist() == [1.0, 1.0] and info["top"][0].pending == 2


def test_the_default_action_space_covers_every_shipped_world():
    """docs/gym.md: the default max_degree is the largest degree of any shipped world."""
    from topobench.suites import builtin_suite_names, load_builtin_suite

    assert max(max(w.degrees) for n in builtin_suite_names() for w in load_builtin_suite(n).worlds) == H == 8
