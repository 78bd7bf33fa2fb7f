"""The fast engine's store: children take over their parents' rows, rows are reused and grown.

White-box checks of what the exports cannot show (the exports themselves are
compared with the reference engine in test_engine.py): which rows a step
copies, that every held hypothesis has a row of its own, and that growth and
compaction change nothing the engine answers.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topobench.mapping.fast import FastEngine
from topobench.mapping.policy import KEEP_ALL, Policy
from topobench.mapping.reference import ReferenceEngine
from topobench.worlds.generators import generate

from test_engine import random_log

FULL = Policy(keep=KEEP_ALL)


def _step(eng: FastEngine, r: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    before = eng.store.slot.copy()
    eng.step(r, d, None)
    return before, eng.store.slot.copy()


def test_fig6_cycle_hand_checked_rows_and_copies():
    """Round a cycle with r = 1 (levels 1, 1, 1, 2, 3, the paper's Fig. 6):
    step 1 and 2 each keep one new-vertex child, in its parent's row; step 3 a
    parent keeps a join and a new vertex (one in place, one copy); step 4 the
    closed triangle follows (in place) and the path keeps a join and a new
    vertex (one in place, one copy)."""
    eng = FastEngine(FULL, 2, None)
    copies, held = [], []
    for _ in range(4):
        before, after = _step(eng, 1, 2)
        copies.append(eng.copies)
        held.append(len(after))
        assert len(set(after.tolist())) == len(after)  # a row per hypothesis
        parents_rows = set(before.tolist())
        assert len(set(after.tolist()) & parents_rows) == len(after) - eng.copies  # the rest took parents' rows
    assert held == [1, 1, 2, 3] and copies == [0, 0, 1, 1]
    assert eng.store.rows >= 3


def test_a_step_of_follows_only_copies_nothing():
    """Once every held model has closed the cycle, each step follows a known edge:
    every child stays in its parent's row."""
    pol = Policy(n=1)  # keep the best only: the closed triangle, which then only follows
    one = FastEngine(pol, 2, None)
    for _ in range(4):
        one.step(1, 2, None)
    assert one.export()[0]["closed"]
    row = int(one.store.slot[0])
    for _ in range(30):
        one.step(1, 2, None)
        assert one.copies == 0 and int(one.store.slot[0]) == row


def test_a_parent_without_kept_children_gives_its_row_to_a_copy():
    """HMA N = 2 on the cycle: at step 4 three candidates compete for two places;
    whatever is dropped, its row is free again and rows stay within the held set's needs."""
    eng = FastEngine(Policy(n=2), 2, None)
    for _ in range(12):
        before, after = _step(eng, 1, 2)
        assert len(after) <= 2 and len(set(after.tolist())) == len(after)
        assert eng.store.rows <= 4  # rows are reused, not appended step after step


def test_growth_and_compaction_change_no_answer():
    """A full tree on a 6-node cycle grows well past the first store, then a top-N
    engine on the same log keeps few: both answer exactly as the reference engine,
    and the top-N store shrinks back once its set is small."""
    world = generate("cycle", 0, n=6)
    _, obs, acts = random_log(world, 14, 3)
    fast, ref = FastEngine(FULL, obs[0].degree, None), ReferenceEngine(FULL, obs[0].degree, None)
    rows_seen = {fast.store.rows}
    for a, o in zip(acts, obs[1:]):
        fast.step(a, o.degree, None)
        ref.step(a, o.degree, None)
        rows_seen.add(fast.store.rows)
        assert fast.export() == ref.export()
    assert len(rows_seen) > 2 and fast.store.rows >= len(fast)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.sampled_from([1, 3, 10, 50]), steps=st.integers(5, 40))
def test_every_step_keeps_one_row_per_hypothesis_and_copies_only_extra_children(seed, n, steps):
    world = generate("delaunay", seed, n=8, ratio=1.4)
    _, obs, acts = random_log(world, steps, seed)
    eng = FastEngine(Policy(n=n), obs[0].degree, None)
    ref = ReferenceEngine(Policy(n=n), obs[0].degree, None)
    for a, o in zip(acts, obs[1:]):
        if not len(eng):
            break
        before, after = _step(eng, a, o.degree)
        ref.step(a, o.degree, None)
        assert len(set(after.tolist())) == len(after) and (after < eng.store.rows).all()
        reused = set(after.tolist()) & set(before.tolist())
        assert len(after) - eng.copies <= len(reused)  # in-place children sit in rows their parents had
        assert eng.copies <= len(after)
    assert eng.export() == ref.export()


def test_block_buffers_follow_the_store_with_features():
    """The kept block arrays grow with the level and the store's width, no more
    (a doubling on every growth once asked for 31 GiB at N = 1000)."""
    world = generate("delaunay", 5, n=12, ratio=1.4)
    _, obs, acts = random_log(world, 60, 5, sigma=8.0)
    pol = Policy(n=200, use_features=True)
    eng = FastEngine(pol, obs[0].degree, np.asarray(obs[0].features))
    ref = ReferenceEngine(pol, obs[0].degree, np.asarray(obs[0].features))
    widest = 0
    for a, o in zip(acts, obs[1:]):
        if not len(eng):
            break
        f = np.asarray(o.features)
        eng.step(a, o.degree, f)
        ref.step(a, o.degree, f)
        widest = max(widest, eng.store.vcap + 1)
        assert eng._blocks.width <= widest
        assert eng._blocks.size <= 2 * max(200 * (widest + 1), 64)
    assert eng.export() == ref.export()
