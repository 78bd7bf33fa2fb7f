"""topobench-refute: refute the held hypotheses before exploring, so the truth stays inside N.

HMA keeps the N best models by ``h_w`` (fewer vertices first).  Each step into a
place that could be one seen before spawns join children with fewer vertices
than the truth, which rank above it; once more than N consistent models rank
above the truth it is gone for good.  This strategy spends its steps on
refuting held models and explores only when nothing it can reach refutes any.
At every step, in this order:

0. **Opening** (``opening`` = 80 steps, on dense worlds): LBE moves (``r = 1``
   with probability ``p``).  LBE's face walks return to known places within a
   few steps, so small wrong models are refuted while few are held; refute
   0.1.0's opening entered a new place at almost every step and lost the truth
   below rank N in the first 9-40 steps on dense 10-node worlds.  The opening
   and the crowded rule apply only while the mean degree observed so far is
   at least ``dense`` (3.0): on sparse worlds (30 nodes, density 1.2) long
   face walks lose the truth instead.  ``opening=0 crowded=0`` is refute 0.1.0.
1. **Halt** (see below), when the rule says the map is done.
1b. **Rivals** (``rivals`` = 20, with ``dense``; 0.3.0).  The held models with no
   more vertices than the top one are those that could be first when the walk
   ends (on a tie in vertices and pending gateways the parent's rank decides,
   so a wrong twin of the truth can stay on top through coverage).  When two
   of them disagree on a sequence of up to ``depth`` moves along edges they
   know, it takes the best such sequence (scored as in 3, over those models
   only): whatever is observed refutes one of them.  At most ``rivals`` such
   steps in a row, so the walk cannot be held there.  On 0.2.0's failing
   trials the truth was ranked second at coverage behind a 10-vertex twin
   that one known move would have refuted; the mass-weighted score of 3
   preferred moves refuting many larger models, and patience then explored.
2. **Patience.**  Once ``patience`` (30) steps of any kind have passed since the
   trial began or since this rule last took a gateway, it walks the top
   model's known edges to that model's nearest pending gateway and takes it
   (the count restarts when it leaves by the gateway), so the walk always
   makes progress: larger wrong models with fresh gateways keep arriving, and
   there is always a join to test.
3. **Refute.**  For every action sequence of up to ``depth`` (2) moves from here
   it asks each held hypothesis (all of them, up to ``top_k`` = 100) what the
   robot would observe: the degrees of the vertices reached, up to the first
   pending gateway of that model.  The outcome is drawn from the models
   themselves, each weighted by ``weight`` (uniform by default, or 1/rank, or
   growing with rank towards the N boundary), so the mass of the whole held
   set counts, not a top pair.  A sequence's score is the expected weight of
   held models its observations refute; a model is refuted where its known
   prediction disagrees with the outcome (its string up to a pending gateway
   can be refuted too).  *Testing joins* (``test_joins``, on): a model whose
   prediction stops at a pending gateway contributes outcomes too, its known
   prefix followed by a degree drawn from the degrees observed so far, so a
   move that is a known edge in a merged model but a gateway in the model that
   keeps the places apart scores the merged model's mass times the chance the
   place is not the one it claims.  The shortest sequences that refute
   anything win (one move, then two, ...); among them the best (lower actions
   first on ties); its first move is taken.
3b. **Crowded** (``crowded`` = 0.5, with ``dense``): while at least that
   fraction of N (``n``, or 100) models is held, join tests are not counted
   (only known-edge refutations), and when nothing refutes it takes an LBE
   move instead of exploring.
4. **Explore.**  When no sequence refutes anything, the robot walks the top
   model's known edges to its nearest pending gateway and takes it.
5. **Loop.**  When the top model has no reachable gateway either (or the belief
   is empty), an LBE move (``r = 1`` with probability ``p`` at degree >= 3).

**Halting.**  HALT when the top model is closed, has been first (same edges)
for ``halt_after`` (20) consecutive steps, and no two held models' *known*
edges disagree on any sequence of up to ``depth`` moves from here (joins still
to test are not counted: wrong, larger models keep arriving).  It never halts
while the top model has a pending gateway (a closed model has none).
``halt=false`` turns the rule off.

Off by default, the alternatives measured in the README: ``branch_cost`` (0)
charges a sequence for the expected extra join children of the models it sends
through a pending gateway (counted from the degrees observed, so it needs
``test_joins``); ``n`` (0: off) is an N guard, passing over a sequence whose
expected next level (held - refuted + extra children) would overflow ``n`` for
one that fits (the shortest, best overflowing one when none does);
``explore_below`` (0: off), checked before refuting, takes the top model's
nearest gateway while the next level is expected to stay under that fraction
of ``n``.

The strategy reads only its belief and its own observations; it runs no
manager of its own and asks for no larger N.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from topobench.hookspecs import hookimpl
from topobench.protocols import HALT, HypothesisView, Observation

#: the outcome of a move through a pending gateway
UNKNOWN = -1


class RefuteOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    top_k: int = Field(100, ge=1, le=10000, description="hypotheses read from the belief each step")
    depth: int = Field(2, ge=1, le=4, description="longest action sequence looked ahead")
    weight: Literal["uniform", "rank", "boundary"] = Field(
        "uniform", description="model weights: uniform, 1/rank, or growing with rank towards the N boundary")
    n: int = Field(0, ge=0, description="the manager's N the strategy keeps the next level under (0: no guard)")
    explore_below: float = Field(0.0, ge=0.0, le=1.0, description="head for the top model's nearest pending "
                                 "gateway while the next level is expected to hold at most this fraction of n")
    patience: int = Field(30, ge=1, description="after this many steps without leaving by a pending gateway of the "
                          "top model, walk to and take its nearest one")
    test_joins: bool = Field(True, description="count the chance that a pending gateway's place differs from the "
                             "one a merged model claims (degrees drawn from those observed so far)")
    branch_cost: float = Field(0.0, ge=0.0, description="charge per expected extra child of a model a sequence "
                               "sends through a pending gateway (1: the score is the next level's expected shrinking)")
    p: float = Field(0.99, ge=0.0, le=1.0, description="the LBE fallback's probability of r=1")
    halt: bool = Field(True, description="return HALT when the map is judged done")
    halt_after: int = Field(20, ge=1, description="steps the closed top model must stay first before halting")
    opening: int = Field(80, ge=0, description="LBE moves (r=1 with probability p) for the first this many steps "
                         "(0: off, refute 0.1.0's walk)")
    opening_held: float = Field(0.0, ge=0.0, le=1.0, description="after the opening, go on with LBE moves while "
                                "at least this fraction of N (n, or 100) models are held (0: off)")
    opening_max: int = Field(200, ge=0, description="the opening (with opening_held) ends after at most this many steps")
    dense: float = Field(3.0, ge=0.0, description="the opening and crowded rules apply only while the mean degree "
                         "observed so far is at least this (0: always)")
    crowded: float = Field(0.5, ge=0.0, le=1.0, description="while at least this fraction of N (n, or 100) models "
                           "are held: no join tests, and an LBE move instead of exploring (0: off)")
    rivals: int = Field(20, ge=0, description="with dense, before patience: while held models with no more vertices "
                        "than the top one disagree on a sequence of up to depth moves along edges they know, take "
                        "it, at most this many steps in a row (0: off, refute 0.2.0)")


class Model:
    """One hypothesis prepared for fast prediction: ``nbr[(v, p)] = (w, s)``."""

    __slots__ = ("degrees", "nbr", "position", "pending_by_degree")

    def __init__(self, h: HypothesisView) -> None:
        self.degrees = h.degrees
        self.position = h.position
        nbr: dict[tuple[int, int], tuple[int, int]] = {}
        for a, pa, b, pb in h.edges:
            nbr[(a, pa)] = (b, pb)
            nbr[(b, pb)] = (a, pa)
        self.nbr = nbr
        #: degree -> pending gateways at vertices of that degree: the joins a new arrival can make
        pbd: dict[int, int] = {}
        for v, _p in h.pending_ports:
            pbd[h.degrees[v]] = pbd.get(h.degrees[v], 0) + 1
        self.pending_by_degree = pbd

    def growth(self, prior: dict[int, float] | None) -> float:
        """Expected number of extra children when a move leaves by a pending gateway: one per
        pending port, at a vertex of the degree observed, it could be joined to."""
        if not prior:
            return 0.0
        return sum(q * self.pending_by_degree.get(x, 0) for x, q in prior.items())

    def step(self, at: tuple[int, int], r: int) -> tuple[int, int] | None:
        """Where action ``r`` from ``at`` leads, or None through a pending gateway."""
        v, ref = at
        return self.nbr.get((v, (ref + r) % self.degrees[v]))


def predict(h: HypothesisView | Model, r: int) -> int:
    """The degree hypothesis ``h`` predicts after action ``r`` (UNKNOWN for a pending gateway)."""
    m = h if isinstance(h, Model) else Model(h)
    nxt = m.step(m.position, r)
    return UNKNOWN if nxt is None else m.degrees[nxt[0]]


def outcomes(m: Model, depth: int) -> dict[tuple[int, ...], tuple[int, ...]]:
    """For every action sequence of 1..``depth`` moves, what ``m`` predicts: the degrees seen,
    ending with UNKNOWN where the sequence leaves by a pending gateway (the rest is then
    unpredicted; such sequences are not extended)."""
    out: dict[tuple[int, ...], tuple[int, ...]] = {}
    stack: list[tuple[tuple[int, ...], tuple[int, int], tuple[int, ...]]] = [((), m.position, ())]
    while stack:
        seq, at, seen = stack.pop()
        d = m.degrees[at[0]]
        for r in range(d):
            nxt = m.step(at, r)
            s2 = seq + (r,)
            if nxt is None:
                out[s2] = seen + (UNKNOWN,)
                continue
            obs = seen + (m.degrees[nxt[0]],)
            out[s2] = obs
            if len(s2) < depth:
                stack.append((s2, nxt, obs))
    return out


def score_sequence(preds: list[tuple[int, ...] | None], weights: list[float],
                   prior: dict[int, float] | None = None, branch_cost: float = 0.0,
                   growth: list[float] | None = None) -> float:
    """Expected refuted weight of one action sequence over the models.

    ``preds[i]`` is model ``i``'s predicted observations (ending with UNKNOWN where the
    sequence leaves by one of its pending gateways), or None when the sequence is not
    valid in it.  The outcome is drawn from the models themselves, each with its weight:
    a model predicting a full string makes that string the observation; a model whose
    string ends in UNKNOWN makes the observation its known prefix followed by a degree
    drawn from ``prior`` (degree -> probability; None: such models produce no outcome).
    A model is refuted by an outcome that differs from its prediction somewhere both
    determine.  Testing a join (a move that is a known edge in a merged model but a
    pending gateway in the model that keeps the places apart) is therefore worth the
    merged models' mass times the chance the place is not the one they claim.

    A model whose string ends in UNKNOWN branches: ``growth[i]`` is the number of extra
    children model ``i`` is expected to have (1 when not given), and the score is charged
    ``branch_cost`` times their weight, so with uniform weights and ``branch_cost = 1``
    the score is the expected shrinking of the next level.
    """
    events: dict[tuple[int, ...], float] = {}
    total = 0.0
    branch = 0.0
    live: list[tuple[tuple[int, ...], float]] = []
    for i, (pr, w) in enumerate(zip(preds, weights)):
        if pr is None or w <= 0.0:
            continue
        total += w
        if pr[-1] == UNKNOWN:
            branch += w * (1.0 if growth is None else growth[i])
            live.append((pr[:-1], w))
            if prior:
                for x, q in prior.items():
                    e = pr[:-1] + (x,)
                    events[e] = events.get(e, 0.0) + w * q
        else:
            live.append((pr, w))
            events[pr] = events.get(pr, 0.0) + w
    mass = sum(events.values())
    if mass <= 0.0:
        return -branch_cost * branch
    expected = 0.0
    for e, pe in events.items():
        refuted = 0.0
        for det, w in live:
            k = min(len(e), len(det))
            if det[:k] != e[:k]:
                refuted += w
        expected += pe / mass * refuted
    return expected - branch_cost * branch


def model_weights(n: int, kind: str) -> list[float]:
    if kind == "rank":
        return [1.0 / (i + 1) for i in range(n)]
    if kind == "boundary":
        return [1.0 + i / max(1, n - 1) for i in range(n)]
    return [1.0] * n


def best_plan(models: list[Model], weights: list[float], depth: int,
              prior: dict[int, float] | None = None, branch_cost: float = 0.0,
              room: float | None = None) -> tuple[float, tuple[int, ...]]:
    """The action sequence to start on: the shortest sequences (1, then 2, ... up to
    ``depth`` moves) that refute anything, and among those the one with the largest score
    (:func:`score_sequence`; lower actions first on ties).  ``(0.0, ())`` when none does.

    ``room`` (the manager's N minus the models held) guards the truth: a sequence whose
    expected next level (held - refuted + extra children, counted one per model) would
    overflow it is passed over for a longer one that fits; when none of any length fits,
    the plan chosen without the guard is taken.
    """
    growth = [m.growth(prior) for m in models]
    ones = [1.0] * len(models)
    fallback: tuple[float, tuple[int, ...]] | None = None
    tables = [outcomes(m, depth) for m in models]
    for length in range(1, depth + 1):
        seqs = sorted({s for t in tables for s in t if len(s) == length})
        best, plan = 0.0, ()
        for s in seqs:
            preds = []
            for t in tables:
                pr = t.get(s)
                if pr is None:
                    # the sequence left by a gateway earlier in this model
                    for k in range(length - 1, 0, -1):
                        q = t.get(s[:k])
                        if q is not None:
                            pr = q if q[-1] == UNKNOWN else None
                            break
                preds.append(pr)
            sc = score_sequence(preds, weights, prior, branch_cost, growth)
            if sc <= 1e-12:
                continue
            if room is not None:
                change = -score_sequence(preds, ones, prior, 1.0, growth)  # expected growth of the level
                if change > room:
                    if fallback is None or (len(s), -sc) < (len(fallback[1]), -fallback[0]):
                        fallback = (sc, s)
                    continue
            if sc > best + 1e-12:
                best, plan = sc, s
        if best > 0.0:
            return best, plan
    if fallback is not None:
        return fallback
    return 0.0, ()


def path_to_gateway(h: HypothesisView | Model) -> int | None:
    """First action of a shortest walk, along ``h``'s joined edges, to a pending gateway of ``h``."""
    m = h if isinstance(h, Model) else Model(h)
    start, ref = m.position
    first: dict[int, int | None] = {start: None}
    queue = deque([start])
    while queue:
        v = queue.popleft()
        ports = range(m.degrees[v])
        hit = next((p for p in ports if (v, p) not in m.nbr), None)
        if hit is not None:
            if v == start:
                return (hit - ref) % m.degrees[v]
            return first[v]
        for p in ports:
            w, _ = m.nbr[(v, p)]
            if w not in first:
                first[w] = first[v] if v != start else (p - ref) % m.degrees[v]
                queue.append(w)
    return None


class Refute:
    def __init__(self, options: RefuteOptions) -> None:
        self.options = options
        self.reset(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._top_edges: tuple | None = None
        self._stable = 0
        self._degrees: dict[int, int] = {}
        self._since_explore = 0
        self._step = 0
        self._opening = True
        self._rival_run = 0
        self.rule = ""  #: the rule that chose the last move (see :meth:`decide`)

    def _prior(self) -> dict[int, float] | None:
        if not self.options.test_joins or not self._degrees:
            return None
        n = sum(self._degrees.values())
        return {k: c / n for k, c in sorted(self._degrees.items())}

    def _mean_degree(self) -> float:
        n = sum(self._degrees.values())
        return sum(k * c for k, c in self._degrees.items()) / n if n else 0.0

    def _lbe(self, d: int) -> int:
        if d >= 3:
            return 1 if self.rng.random() < self.options.p else 2
        return 1 if d == 2 else 0

    def act(self, observation: Observation, belief: Any) -> Any:
        action, self.rule = self.decide(observation, belief)
        return action

    def decide(self, observation: Observation, belief: Any) -> tuple[Any, str]:
        """``act``'s move and the rule that chose it (kept in :attr:`rule`, read by the
        failure replays): opening, lbe (no belief), halt, patience, explore_below, refute
        (a known-edge or join-test plan with gain > 0), refute_crowded, crowded_lbe, gateway
        (the top model's nearest pending gateway), lbe_fallback."""
        d = observation.degree
        o = self.options
        self._degrees[d] = self._degrees.get(d, 0) + 1
        self._step += 1
        dense = o.dense <= 0 or self._mean_degree() >= o.dense
        if self._opening and dense:
            if self._step <= o.opening:
                return self._lbe(d), "opening"
            if (o.opening_held > 0 and self._step <= o.opening_max and belief is not None
                    and len(belief) >= o.opening_held * (o.n or 100)):
                return self._lbe(d), "opening"
            self._opening = False
        hyps = belief.top(o.top_k) if belief is not None and len(belief) else ()
        if not hyps:
            return self._lbe(d), "lbe"
        top = hyps[0]
        self._stable = self._stable + 1 if top.edges == self._top_edges else 0
        self._top_edges = top.edges
        models = [Model(h) for h in hyps]
        weights = model_weights(len(models), o.weight)
        if o.halt and top.closed and self._stable >= o.halt_after:
            # done when no held model's known edges disagree with another's within depth moves
            # (joins still to test are not counted here: wrong, larger models keep arriving)
            if best_plan(models, weights, o.depth)[0] <= 0.0:
                return HALT, "halt"
        prior = self._prior()
        if dense and o.rivals > 0 and self._rival_run < o.rivals:
            # the models that could be first when the walk ends: settle them before anything else
            rival = [1.0 if h.vertices <= top.vertices else 0.0 for h in hyps]
            if sum(rival) > 1.0:
                gain, plan = best_plan(models, rival, o.depth)
                if gain > 0.0:
                    self._rival_run += 1
                    self._since_explore += 1
                    return plan[0], "rival"
        self._rival_run = 0
        gateway = path_to_gateway(models[0])
        if gateway is not None and self._since_explore >= o.patience:
            # refuting has had its turn: make progress along the top model
            if outcomes(models[0], 1).get((gateway,), (UNKNOWN,))[-1] == UNKNOWN:
                self._since_explore = 0
            return gateway, "patience"
        self._since_explore += 1
        if gateway is not None and o.explore_below > 0:
            # explore while the next level is expected to stay under explore_below * N
            preds = [outcomes(m, 1).get((gateway,)) for m in models]
            growth = [m.growth(prior) for m in models]
            change = -score_sequence(preds, [1.0] * len(models), prior, 1.0, growth)
            if len(belief) + change <= o.explore_below * o.n:
                return gateway, "explore_below"
        room = None if o.n == 0 else float(o.n - len(belief))
        crowd = dense and o.crowded > 0 and len(belief) >= o.crowded * (o.n or 100)
        gain, plan = best_plan(models, weights, o.depth, None if crowd else prior,
                               o.branch_cost, room)
        if gain > 0.0:
            return plan[0], "refute_crowded" if crowd else "refute"
        if crowd:
            return self._lbe(d), "crowded_lbe"
        if gateway is not None:
            return gateway, "gateway"
        return self._lbe(d), "lbe_fallback"


@hookimpl
def register_strategies(register: Any) -> None:
    register("refute", Refute, options=RefuteOptions,
             description="refute held hypotheses (look-ahead over all of them) before exploring; halts when done")
