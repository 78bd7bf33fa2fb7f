"""The fast engine's store: children take over their parents' rows, rows are reused and grown.

White-box checks of what the exports cannot show (the exports themselves are
compared with the reference engine in test_engine.py): which rows a step
copies, that every held hypothesis has a row of its own, and that growth and
compaction change nothing the engine answers.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from topobench.mapping.fast import COMPACT, FAR, FastEngine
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


# --- chunks shared between rows (copy on write) and the one-call replay ----------------

def _references(eng: FastEngine) -> np.ndarray:
    """How many held rows name each chunk, counted from the rows themselves."""
    from topobench.mapping.fast import CHUNK, CHUNK_ID

    st = eng.store
    refs = np.zeros(st.chunks, np.int64)
    for row in eng.slot:
        nv = int(st.hdr[row, 0])
        np.add.at(refs, st.ctab[row, : (nv + CHUNK - 1) // CHUNK] & CHUNK_ID, 1)
    return refs


def _check_chunks(eng: FastEngine) -> None:
    """A chunk a held row owns (may write in place) is named by that row alone,
    the free stack holds each chunk at most once and none that a held row
    names, and each held row's pending mask matches its records (chunks carry
    no mask of their own any more).  Then a sweep gives back exactly the
    chunks no held row names, and changes no answer."""
    from topobench.mapping.fast import CHUNK, CHUNK_ID, IP_NFREE, OWNED

    st = eng.store
    refs = _references(eng)
    for row in eng.slot:
        ids = st.ctab[row, : (int(st.hdr[row, 0]) + CHUNK - 1) // CHUNK]
        assert (refs[ids[(ids & OWNED) != 0] & CHUNK_ID] == 1).all()
    free = st.cm[1, : int(eng._ip[IP_NFREE])]
    assert len(set(free.tolist())) == len(free) and (refs[free] == 0).all()
    _check_row_masks(eng)
    before = eng.export()
    eng._collect()
    st = eng.store
    nfree = int(eng._ip[IP_NFREE])
    assert sorted(st.cm[1, :nfree].tolist()) == np.flatnonzero(refs == 0).tolist()
    assert eng.export() == before


def test_a_copied_child_shares_its_parents_chunks_until_it_writes():
    """Fig. 6's cycle, step 3: the path of three keeps a join (in place) and a
    new vertex (a copy).  Both changed the chunk of vertices 0-7, so each holds
    its own copy of it; nothing else is shared or left behind."""
    eng = FastEngine(FULL, 2, None)
    for _ in range(2):
        eng.step(1, 2, None)
        assert eng.copies == 0 and len(eng) == 1
        _check_chunks(eng)
    eng.step(1, 2, None)
    assert len(eng) == 2 and eng.copies == 1
    a, b = eng.slot
    assert eng.store.ctab[a, 0] != eng.store.ctab[b, 0]  # each wrote vertex 2's record: two chunks
    _check_chunks(eng)


def test_children_share_the_chunks_they_do_not_write():
    """Along a walk at N = 200 the held models name more chunks than are
    stored: each copied child wrote one or two of its parent's, and shares the
    rest (and the chunk bookkeeping stays exact, see ``_check_chunks``)."""
    world = generate("delaunay", 3, n=30, ratio=1.2)
    _, obs, acts = random_log(world, 80, 3)
    eng = FastEngine(Policy(n=200), obs[0].degree, None)
    for a, o in zip(acts, obs[1:]):
        eng.step(a, o.degree, None)
    _check_chunks(eng)
    refs = _references(eng)
    assert len(eng) == 200 and int(eng.held("nv").min()) > 16
    assert (refs > 0).sum() < 0.8 * refs.sum() and refs.max() >= 4  # fewer stored than named; some by many rows


def test_a_parent_without_kept_children_gives_its_chunks_back():
    """HMA n = 4 on a random walk: most parents keep no child each step; their
    rows are free and every chunk no held row names is back on the free stack."""
    world = generate("delaunay", 11, n=10, ratio=1.4)
    _, obs, acts = random_log(world, 60, 11)
    eng = FastEngine(Policy(n=4), obs[0].degree, None)
    steps = 0
    for a, o in zip(acts, obs[1:]):
        eng.step(a, o.degree, None)
        if not len(eng):
            break
        _check_chunks(eng)
        steps += 1
    assert steps >= 20


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.sampled_from([2, 7, 40]), steps=st.integers(5, 50),
       sigma=st.sampled_from([None, 6.0]))
def test_chunk_bookkeeping_stays_exact_along_random_walks(seed, n, steps, sigma):
    world = generate("delaunay", seed, n=12, ratio=1.3)
    _, obs, acts = random_log(world, steps, seed, sigma=sigma)
    pol = Policy(n=n, use_features=sigma is not None)
    feats = (lambda o: None) if sigma is None else (lambda o: np.asarray(o.features))
    eng = FastEngine(pol, obs[0].degree, feats(obs[0]))
    for a, o in zip(acts, obs[1:]):
        if not len(eng):
            break
        eng.step(a, o.degree, feats(o))
        _check_chunks(eng)


def _check_row_masks(eng: FastEngine) -> None:
    """Each held row's own pending mask (``pmask``) has a bit set for exactly
    its vertices with a pending port (bits past the model are never read), and
    its header's copy of the robot vertex's record equals that record."""
    from topobench.mapping.fast import H_PV, H_TPD, PBITS, PENDING

    st = eng.store
    rs = st.dcap + 1
    for row in eng.slot:
        nv = int(st.hdr[row, 0])
        recs = st.records(int(row), nv)
        real = np.arange(recs.shape[1] - 1) < recs[:, :1]  # the ports each vertex has
        has_pending = ((recs[:, 1:] == PENDING) & real).any(axis=1)
        v = np.arange(nv)
        bits = (st.pmask[row, v // PBITS].astype(np.int64) >> (v % PBITS)) & 1
        assert np.array_equal(bits.astype(bool), has_pending), (int(row), bits, has_pending)
        robot = recs[int(st.hdr[row, H_PV])].tolist()
        assert st.hdr[row, H_TPD + rs : H_TPD + 2 * rs].tolist() == robot, (int(row), robot)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.sampled_from([3, 40, 400]), steps=st.integers(5, 120),
       sigma=st.sampled_from([None, 6.0]), planar=st.booleans())
def test_row_pending_masks_match_the_records_along_random_walks(seed, n, steps, sigma, planar):
    """The row masks that join targets are found from stay exact through copies,
    joins, new vertices and the store's growth and compaction (models past 32
    vertices span several words), and the ranked set is the reference engine's.
    At N = 400 only the masks are checked: the reference engine there took most
    of this test's time, and the engines' agreement is the business of
    test_engine's 800-example comparison (and test_the_one_call_replay below)."""
    world = generate("delaunay", seed, n=30, ratio=1.3)
    _, obs, acts = random_log(world, steps, seed, sigma=sigma)
    pol = Policy(n=n, use_features=sigma is not None, planar=planar)
    feats = (lambda o: None) if sigma is None else (lambda o: np.asarray(o.features))
    eng = FastEngine(pol, obs[0].degree, feats(obs[0]))
    ref = ReferenceEngine(pol, obs[0].degree, feats(obs[0])) if n <= 40 else None
    for a, o in zip(acts, obs[1:]):
        if not len(eng):
            break
        eng.step(a, o.degree, feats(o))
        if ref is not None:
            ref.step(a, o.degree, feats(o))
        _check_row_masks(eng)
    if ref is not None:
        assert eng.export() == ref.export()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), steps=st.integers(1, 60), keep=st.sampled_from(["hma", "dst", "full"]),
       multigraph=st.booleans())
def test_the_robot_records_in_the_headers_follow_every_policy(seed, steps, keep, multigraph):
    """The header's copy of the robot vertex's record (what pass 1 reads in place
    of the chunk) equals the record after every step: written in pass 1 for a
    top-N follow, in pass 3 for a full or DST one and for every join and new
    vertex, carried by copies and through a wider degree layout (the first
    vertex's degree sets the records' width, and a walk that reaches a vertex
    of a higher degree widens them).  The ranked set is the reference
    engine's."""
    from topobench.mapping.policy import KEEP_DST

    world = generate("delaunay", seed, n=12, ratio=1.4)
    _, obs, acts = random_log(world, steps, seed)
    pol = {"hma": Policy(n=20, multigraph=multigraph), "full": Policy(keep=KEEP_ALL, multigraph=multigraph),
           "dst": Policy(keep=KEEP_DST, gamma=1.1, c=1.0, multigraph=multigraph)}[keep]
    eng = FastEngine(pol, obs[0].degree, None)
    ref = ReferenceEngine(pol, obs[0].degree, None)
    for a, o in zip(acts, obs[1:]):
        if not len(eng) or len(eng) > 500:
            break
        eng.step(a, o.degree, None)
        ref.step(a, o.degree, None)
        _check_row_masks(eng)
    assert eng.export() == ref.export()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), steps=st.integers(2, 40), n=st.sampled_from([5, 60]))
def test_higher_degrees_widen_the_records_and_the_headers_copies(seed, steps, n):
    """A log that starts at degree 3 and later meets degrees 16 and 20: every
    record gains ports, and so does each header's copy of the robot's, whose
    columns move with the wider ``tpd`` (see ``Store.resized``); the masks, the
    copies and the ranked set stay exact (a log need not come from a world:
    the engines take any)."""
    rng = np.random.default_rng(seed)
    degrees = [3] + [int(rng.choice([2, 3, 16, 20])) for _ in range(steps)]
    pol = Policy(n=n)
    eng = FastEngine(pol, degrees[0], None)
    ref = ReferenceEngine(pol, degrees[0], None)
    for prev, d in zip(degrees, degrees[1:]):
        a = int(rng.integers(prev))
        eng.step(a, d, None)
        ref.step(a, d, None)
        _check_row_masks(eng)
    assert eng.export() == ref.export()
    assert eng.store.dcap == max(degrees)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.sampled_from([1, 5, 30, 300]), steps=st.integers(1, 80),
       sigma=st.sampled_from([None, 4.0]), keep=st.sampled_from(["hma", "dst"]))
def test_the_one_call_replay_equals_the_step_loop(seed, n, steps, sigma, keep):
    """``FastEngine.replay`` (the whole log in one compiled call, returning to
    Python only to grow the store) against one ``step`` call per observation:
    the same level sizes, candidate counts and ranked set, on random logs."""
    from topobench.mapping.policy import KEEP_DST

    world = generate("delaunay", seed, n=9, ratio=1.4)
    _, obs, acts = random_log(world, steps, seed, sigma=sigma)
    pol = Policy(n=n, use_features=sigma is not None) if keep == "hma" else Policy(keep=KEEP_DST, gamma=1.1, c=1.0)
    feats = (lambda o: None) if sigma is None else (lambda o: np.asarray(o.features))
    loop = FastEngine(pol, obs[0].degree, feats(obs[0]))
    sizes, cands = [1], [1]
    for a, o in zip(acts, obs[1:]):
        if not len(loop):
            sizes.append(0)
            cands.append(0)
            continue
        cands.append(loop.step(a, o.degree, feats(o)))
        sizes.append(len(loop))
    one = FastEngine(pol, obs[0].degree, feats(obs[0]))
    features = None if sigma is None else np.asarray([o.features for o in obs])
    assert one.replay(acts, [o.degree for o in obs], features) == (sizes, cands, [0] * len(obs))
    assert one.export() == loop.export()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.sampled_from([1, 2, 8]), steps=st.integers(1, 120),
       recover=st.booleans(), planar=st.booleans())
def test_a_manager_run_on_a_whole_log_equals_the_online_run(seed, n, steps, recover, planar):
    """``TreeManager.run_log`` (``infer``: one compiled call per attempt) gives what
    ``start``/``update`` give: sizes, candidates, planar counts, status, the
    step it died at, recoveries, the most held and the ranked set."""
    from topobench.mapping.managers import TreeManager

    world = generate("delaunay", seed, n=9, ratio=1.4)
    _, obs, acts = random_log(world, steps, seed)
    pol = Policy(n=n, planar=planar)
    online = TreeManager(pol, recover=recover)
    online.start(obs[0])
    for a, o in zip(acts, obs[1:]):
        online.update(a, o)
    offline = TreeManager(pol, recover=recover)
    offline.run_log(obs, acts)
    for field in ("level_sizes", "candidate_sizes", "planar_pruned", "status", "exhausted_step", "recoveries",
                  "max_held", "policy"):
        assert getattr(offline, field) == getattr(online, field), field
    assert offline.ranked() == online.ranked()
    assert offline.peak_bytes >= online.peak_bytes > 0


def _step_both(pol: Policy, obs: list, acts: list, before=lambda eng: None) -> tuple[FastEngine, ReferenceEngine]:
    """The fast and the reference engine stepped together along a log (features off),
    ``before(fast)`` called before each step."""
    fast, ref = FastEngine(pol, obs[0].degree, None), ReferenceEngine(pol, obs[0].degree, None)
    for a, o in zip(acts, obs[1:]):
        before(fast)
        fast.step(a, o.degree, None)
        ref.step(a, o.degree, None)
    return fast, ref


def test_levels_past_far_are_prefetched_and_answer_as_the_reference_engine():
    """At N = 6 000 on a dense 20-node world the levels pass FAR parents, where
    scoring and materialising prefetch the rows and chunks of the
    parents ahead (reads of other rows' headers and chunk tables): the ranked
    set still equals the reference engine's, and the chunk bookkeeping stays exact."""
    world = generate("delaunay", 2, n=20, ratio=2.0)
    _, obs, acts = random_log(world, 30, 2)
    levels: list[int] = []
    fast, ref = _step_both(Policy(n=6000), obs, acts, lambda eng: levels.append(len(eng)))
    assert max(levels) >= FAR and len(fast) == 6000
    assert fast.export() == ref.export()
    _check_chunks(fast)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.sampled_from([3, 40, 300]), sigma=st.sampled_from([None, 1.0]))
def test_a_top_n_store_grows_to_at_most_n_rows(seed, n, sigma):
    """A top-N store's rows double as its set fills, never past N (a top-N set
    never needs more), and are not given back along the way."""
    world = generate("delaunay", seed, n=15, ratio=1.6)
    _, obs, acts = random_log(world, 60, seed, sigma=sigma)
    use = sigma is not None

    def feats(o):
        return np.asarray(o.features, dtype=float) if use else None

    eng = FastEngine(Policy(n=n, use_features=use, omega=2.0), obs[0].degree, feats(obs[0]))
    rows = [eng.store.rows]
    for a, o in zip(acts, obs[1:]):
        if len(eng) == 0:
            break
        eng.step(a, o.degree, feats(o))
        rows.append(eng.store.rows)
    assert max(rows) <= n and rows == sorted(rows)


def test_compaction_keeps_a_top_n_stores_rows_and_shrinks_a_full_trees():
    """Compacting a store whose set is far smaller than its rows (here features
    prune a set of three to one): a top-N store keeps its rows (its set fills
    again within tens of steps, and with features a regrown row is a copy of
    every pair dispersion), a full tree's store shrinks to its set and a
    quarter; neither changes an answer."""
    world = generate("delaunay", 2, n=12, ratio=1.4)
    _, obs, acts = random_log(world, 40, 2, sigma=1.0)
    for policy, kept in ((Policy(n=64, use_features=True, omega=2.0), True),
                         (Policy(keep=KEEP_ALL, use_features=True, omega=2.0), False)):
        eng = FastEngine(policy, obs[0].degree, np.asarray(obs[0].features))
        for a, o in zip(acts, obs[1:]):
            eng.step(a, o.degree, np.asarray(o.features))
            if 0 < len(eng) and len(eng) + len(eng) // 4 < eng.store.rows:
                break
        before, rows = eng.export(), eng.store.rows
        assert 0 < len(eng) and len(eng) + len(eng) // 4 < rows  # the set shrank within the log
        eng._room(COMPACT)
        assert eng.export() == before
        assert eng.store.rows == (rows if kept else len(eng) + len(eng) // 4)
        _check_chunks(eng)


# --- chunks given back by sweeps, and what a step must leave alone ------------------

def test_sweeps_give_back_the_chunks_of_dropped_rows_and_abandoned_copies():
    """HMA n = 16 along a 300-step walk: every step drops parents and copies
    shared chunks, and no count says when a chunk is free, so the free stack
    runs short again and again.  Each time a sweep gives back what no kept row
    names, and the store never grows past twice its first 64 chunks (had a
    sweep given back nothing, each shortage would have grown it by a quarter
    at least: 64 * 1.25 ** 10 > 590)."""
    from topobench.mapping.fast import IP_SWEEPS

    world = generate("delaunay", 4, n=14, ratio=1.4)
    _, obs, acts = random_log(world, 300, 4)
    chunks: list[int] = []

    def watch(eng: FastEngine) -> None:
        chunks.append(eng.store.chunks)
        _check_row_masks(eng)

    eng, ref = _step_both(Policy(n=16), obs, acts, watch)
    most = max(chunks + [eng.store.chunks])
    assert len(eng) > 0 and eng.export() == ref.export()
    assert int(eng._ip[IP_SWEEPS]) >= 10 and most <= 128
    _check_chunks(eng)


def test_a_level_over_its_cap_leaves_the_held_set_as_it_was():
    """A full tree refused for its cap raises before anything is written: the
    held set is the one before the step (the reference engine keeps it too),
    so a follow's position is written early only under top-N."""
    from topobench.errors import TreeTooLargeError

    world = generate("delaunay", 3, n=12, ratio=1.4)
    _, obs, acts = random_log(world, 60, 3)
    pol = Policy(keep=KEEP_ALL, cap=300)
    eng, ref = FastEngine(pol, obs[0].degree, None), ReferenceEngine(pol, obs[0].degree, None)
    for a, o in zip(acts, obs[1:]):
        before = eng.export()
        try:
            eng.step(a, o.degree, None)
        except TreeTooLargeError:
            with pytest.raises(TreeTooLargeError):
                ref.step(a, o.degree, None)
            break
        ref.step(a, o.degree, None)
    else:
        pytest.fail("the tree never passed its cap")
    assert eng.export() == before == ref.export()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), turn=st.integers(-9, 40))
def test_any_turn_counts_clockwise_as_the_reference_engine(seed, turn):
    """The port ``r`` clockwise from the entry port is ``(entry + r) % degree``
    for any integer ``r``, the fast engine's subtraction included (an action
    past the degree or below zero is refused before it reaches an engine, but
    the engine still answers as the reference one does)."""
    world = generate("delaunay", seed, n=10, ratio=1.5)
    _, obs, acts = random_log(world, 12, seed)
    pol = Policy(n=50)
    eng, ref = FastEngine(pol, obs[0].degree, None), ReferenceEngine(pol, obs[0].degree, None)
    for i, (a, o) in enumerate(zip(acts, obs[1:])):
        r = turn if i == len(acts) // 2 else a
        assert eng.step(r, o.degree, None) == ref.step(r, o.degree, None)
        assert eng.export() == ref.export()


def test_the_chunks_follow_a_collapsing_set_down():
    """LBE to edge coverage on a 50-node world at N = 1000 (``benchmarks/engine.py``'s
    log): the set fills (over 6 000 chunks), collapses and fills again, and
    ends at a few dozen models held through hundreds of steps of follows,
    which take no chunk, so no shortage ever sweeps.  Garbage is on no free
    stack until a sweep; a sweep every OVERSIZED_STEPS steps keeps the
    store's test of what is live true, so it still gives its chunks back, each
    time compacted to those its rows name and a quarter."""
    from topobench.harness.trial import record_walk
    from topobench.protocols import TrialSpec

    log = record_walk(TrialSpec(world="paper-50-1.2:3", strategy="lbe", strategy_options={"p": 0.99},
                                stop="cover", seed=3))
    eng = FastEngine(Policy(n=1000), log.observations[0].degree, None)
    peak, shrinks = 0, 0
    for a, o in zip(log.actions, log.observations[1:]):
        before = eng.store.chunks
        eng.step(a, o.degree, None)
        peak = max(peak, eng.store.chunks)
        if eng.store.chunks < before // 2:
            named = int((_references(eng) > 0).sum())
            assert eng.store.chunks <= named + named // 4 + 2
            shrinks += 1
    assert peak > 6000 and shrinks >= 3
    assert 0 < len(eng) < 100 and eng.store.chunks < 1000
    _check_chunks(eng)
