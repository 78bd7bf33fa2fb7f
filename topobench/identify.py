"""Identifiability of a world, and whether a map predicts every observation.

The robot sees only degrees, so what a map *is* to it is the automaton it
walks.  Its states are ``(vertex, reference port)``; two inputs act on them,
*next port* ``N: (v, q) -> (v, q + 1 mod deg v)`` and *cross* ``X: (v, q) ->
target[v][q]``; the output of a state is the degree of its vertex.  Action
``r`` is ``N^r`` then ``X``, and a trailing ``N^k`` never changes the vertex,
so two states give the same observations under every action sequence exactly
when they give the same outputs under every word over ``{N, X}``.  Both inputs
are permutations (``N^deg = 1``, ``X`` an involution), so every state of a
connected map is reachable from every other.

**Minimisation** (:func:`minimise`).  Moore's partition refinement: start
from the partition by degree and split classes by the classes of their ``N``-
and ``X``-successors until nothing splits.  The fixpoint is the coarsest
partition stable under both inputs, i.e. observational equivalence, and the
classes with the induced ``N``, ``X`` and degree form the minimal automaton
``M`` of the world.  ``N`` and ``X`` stay permutations on classes.

**Which maps look like the world.**  A rotation-system map ``G`` is
observationally equivalent to the world from the anchored start (and then
from every pair of states the same walk leads to) exactly when its states map
onto ``M`` by a map ``phi`` that preserves degree and commutes with ``N`` and
``X``: such a map relates every state to an equivalent one (a bisimulation),
and conversely ``G``'s own minimisation is then ``M`` and its quotient map is
``phi`` (its anchor can be any state whose class is the world anchor's, after
relabelling that vertex's ports).  Read
``M`` as a map: its ``N``-orbits play vertices.  An orbit ``O`` of ``k``
classes whose degree is ``d`` has ``k | d``; a vertex of ``G`` over ``O`` has
its ``d`` ports labelled ``N^i c`` (``i = 0..d-1``), so every class of ``O``
labels ``a_O = d / k`` of its ports, and a port labelled ``c`` must be joined
to one labelled ``X c``.  With ``n_O`` vertices over ``O`` every class of
``O`` labels ``n_O a_O`` ports; joining needs equal counts on both sides of
every ``X``-pair and, since a port is never joined to itself, an even count
for a class with ``X c = c``.  ``M`` is connected, so ``T = n_O a_O`` is one
number for all orbits: ``T`` is a multiple of ``lcm(a_O)``, and of 2 when some
class is its own ``X``-image.  Conversely any joining of the labelled ports
that respects these counts is such a ``G``.  Every component of such a ``G``
maps onto all of ``M``, so is itself a smaller such ``G``: at the smallest
feasible ``T`` every solution is connected.

* **Multigraph hypotheses** (the engine's ``multigraph`` option: self-loops
  between two distinct ports of a vertex and parallel edges are allowed, as in
  :func:`topobench.mapping.reference.children`): any joining is allowed, so
  the smallest ``G`` has ``sum_O T_min / a_O`` vertices with ``T_min`` the
  least feasible ``T`` — a closed form, built by joining labelled ports in
  order (:func:`minimal_model`).
* **Simple hypotheses**: the joining must have no loop and no two edges
  between the same two vertices, and the smallest feasible ``T`` may be
  larger (a cycle's ``M`` is one class: a single vertex with a loop as a
  multigraph, C3 as a simple graph).  For each ``T = j T_min`` in turn we
  decide whether a simple joining exists, as a 0/1 feasibility problem solved
  exactly by branch and bound (``scipy.optimize.milp``, HiGHS): one variable
  per (``X``-pair of classes, ordered pair of distinct vertices over their
  orbits), each vertex's label counts as equalities, and at most one edge per
  vertex pair.  The first feasible ``T`` gives the smallest simple model; a
  simple world is itself a solution (at its own ``T``), so for simple worlds
  the search stops below the world's size.  For a world that is not simple
  the search is bounded by a cyclic-shift lift of the multigraph model
  (``2 * max degree + 1`` copies always make it simple).  The tests check
  every answer against a brute-force enumeration (:func:`realisations`).

A world is **identifiable** in a hypothesis class when it belongs to the class
and no smaller map of the class is equivalent to it: otherwise the truth can
be held but a smaller map that predicts the same observations always outranks
it (fewer vertices first).  Identifiable worlds can still have other
equivalent maps of the same size that differ from the truth (the 2x3 grid
looks exactly like two triangles joined by an edge; K4's toroidal rotation
system like its planar one): the truth and such a map tie, and either
predicts every observation.  The world is **unique** when it is identifiable
and the only map of its size that looks like it, decided by enumerating every
equivalent anchored map of that size (:func:`realisations`, stopping at the
second).  A world is *rigid* when its automaton is already minimal (one class
per state); then it is unique without a search (every vertex over its own
orbit, every port its own label: the joining is forced).

Degrees only: feature vectors are not part of this automaton (with distinct
feature means a smaller model merges vertices that θ tells apart).

**Predictive correctness** (:func:`top_equivalent`).  The top-ranked map
predicts every observation the world can produce when it is closed and its
position is equivalent to the robot's true ``(vertex, reference port)``:
decided by walking the product of the two automata from that pair of states
(every reachable pair must show equal degrees).  Since actions are
invertible, this is the same as equivalence from the anchored start.  It
judges any closed map, loops and parallel edges included: a map that predicts
everything is correct whatever class it came from.  The hypothesis class
matters only for ``identifiable``, which a trial reports for the class its
manager searched (``multigraph=true``: multigraph hypotheses).

How it relates to the truth ranked first: the truth is always equivalent, so
rank 1 implies ``top_equivalent``.  On a unique world the converse holds too,
except when the truth has been dropped and a larger equivalent map (a
covering of the world) is on top, or feature weights put one above it — both
maps that predict every observation.  On an identifiable world that is not
unique the top map may be a same-size look-alike ranked above the truth by
tie order.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from pydantic import TypeAdapter, ValidationError

from .worlds.world import World

Port = tuple[int, int]


@dataclass(frozen=True)
class PortGraph:
    """A rotation system as port pairings: ``target[v][p] = (w, q)``, plus an
    anchor state ``(vertex, port)``.  Loops and parallel edges are allowed."""

    degrees: tuple[int, ...]
    target: tuple[tuple[Port, ...], ...]
    anchor: Port = (0, 0)

    @property
    def n(self) -> int:
        return len(self.degrees)

    @property
    def simple(self) -> bool:
        for v, ports in enumerate(self.target):
            nbrs = [w for w, _ in ports]
            if v in nbrs or len(set(nbrs)) != len(nbrs):
                return False
        return True

    @classmethod
    def of_world(cls, world: World, anchor: Port = (0, 0)) -> "PortGraph":
        return cls(tuple(world.degrees), tuple(tuple(t) for t in world.target), anchor)


@dataclass(frozen=True)
class Quotient:
    """The minimal automaton: ``cls[v][q]`` is the class of state ``(v, q)``;
    ``nxt``, ``cross`` and ``degree`` are N, X and the output on classes."""

    cls: tuple[tuple[int, ...], ...]
    nxt: tuple[int, ...]
    cross: tuple[int, ...]
    degree: tuple[int, ...]

    @property
    def size(self) -> int:
        return len(self.degree)

    def orbits(self) -> list[list[int]]:
        """The N-orbits (the quotient's "vertices"), each in N order from its smallest class."""
        seen: set[int] = set()
        out = []
        for c in range(self.size):
            if c in seen:
                continue
            orbit = [c]
            seen.add(c)
            while self.nxt[orbit[-1]] != c:
                orbit.append(self.nxt[orbit[-1]])
                seen.add(orbit[-1])
            out.append(orbit)
        return out


def minimise(g: PortGraph) -> Quotient:
    """Moore partition refinement of ``g``'s automaton (see the module docstring)."""
    states = [(v, q) for v, d in enumerate(g.degrees) for q in range(d)]
    label = {s: g.degrees[s[0]] for s in states}
    count = len(set(label.values()))
    while True:
        sig = {(v, q): (label[(v, q)], label[(v, (q + 1) % g.degrees[v])], label[g.target[v][q]])
               for v, q in states}
        ids: dict[tuple[int, int, int], int] = {}
        new = {s: ids.setdefault(sig[s], len(ids)) for s in states}
        label = new
        if len(ids) == count:
            break
        count = len(ids)
    cls = tuple(tuple(label[(v, q)] for q in range(d)) for v, d in enumerate(g.degrees))
    nxt = [0] * count
    cross = [0] * count
    degree = [0] * count
    for v, q in states:
        c = label[(v, q)]
        nxt[c] = label[(v, (q + 1) % g.degrees[v])]
        cross[c] = label[g.target[v][q]]
        degree[c] = g.degrees[v]
    return Quotient(cls, tuple(nxt), tuple(cross), tuple(degree))


def equivalent(a: PortGraph, b: PortGraph) -> bool:
    """Whether ``a`` from its anchor and ``b`` from its anchor give the same
    degrees under every action sequence: the product automaton's reachable
    pairs all show equal degrees."""
    start = (a.anchor, b.anchor)
    seen = {start}
    queue = deque([start])
    while queue:
        (v, q), (w, s) = queue.popleft()
        d = a.degrees[v]
        if b.degrees[w] != d:
            return False
        for pair in (((v, (q + 1) % d), (w, (s + 1) % d)), (a.target[v][q], b.target[w][s])):
            if pair not in seen:
                seen.add(pair)
                queue.append(pair)
    return True


# -- the smallest equivalent map -------------------------------------------------------------

@dataclass(frozen=True)
class _Layout:
    """Vertices over the orbits for one ``T``: ``over[u]`` is vertex ``u``'s orbit
    index, ``copies[o]`` the vertices over orbit ``o``."""

    orbits: list[list[int]]
    over: list[int]
    copies: list[list[int]]

    def vertices_of(self, c: int) -> list[int]:
        """The vertices with ports labelled by class ``c``."""
        return next(self.copies[i] for i, o in enumerate(self.orbits) if c in o)


def _wrap(q: Quotient, orbit: list[int]) -> int:
    return q.degree[orbit[0]] // len(orbit)


def _t_min(q: Quotient) -> int:
    t = math.lcm(*(_wrap(q, o) for o in q.orbits()))
    if any(q.cross[c] == c for c in range(q.size)):
        t = math.lcm(t, 2)
    return t


def _layout(q: Quotient, t: int) -> _Layout:
    orbits = q.orbits()
    over: list[int] = []
    copies: list[list[int]] = []
    for i, o in enumerate(orbits):
        copies.append(list(range(len(over), len(over) + t // _wrap(q, o))))
        over.extend([i] * (t // _wrap(q, o)))
    return _Layout(orbits, over, copies)


def _size(q: Quotient, t: int) -> int:
    return sum(t // _wrap(q, o) for o in q.orbits())


def _x_pairs(q: Quotient) -> list[tuple[int, int]]:
    """Each ``{c, X c}`` once, as ``(c, X c)`` with ``c <= X c``."""
    return [(c, q.cross[c]) for c in range(q.size) if c <= q.cross[c]]


def _assemble(q: Quotient, lay: _Layout, edges: list[tuple[int, int, int, int]], anchor_class: int) -> PortGraph:
    """The port graph whose vertex ``u`` over orbit ``O`` labels port ``i`` with
    ``O[i mod k]`` and whose ``edges`` ``(c, u, c', v)`` join a free ``c``-port of
    ``u`` to a free ``c'``-port of ``v``; anchored at a port labelled ``anchor_class``."""
    degrees = tuple(q.degree[lay.orbits[o][0]] for o in lay.over)
    free: dict[tuple[int, int], deque[int]] = {}
    for u, o in enumerate(lay.over):
        orbit = lay.orbits[o]
        for i in range(degrees[u]):
            free.setdefault((u, orbit[i % len(orbit)]), deque()).append(i)
    target: list[list[Port]] = [[(-1, -1)] * d for d in degrees]
    for c, u, c2, v in edges:
        p, s = free[(u, c)].popleft(), free[(v, c2)].popleft()
        target[u][p], target[v][s] = (v, s), (u, p)
    assert all(not f for f in free.values()), "every labelled port is joined"
    u = next(x for x in range(len(degrees)) if anchor_class in lay.orbits[lay.over[x]])
    return PortGraph(degrees, tuple(tuple(t) for t in target), (u, lay.orbits[lay.over[u]].index(anchor_class)))


def _multigraph_model(q: Quotient, t: int, anchor_class: int) -> PortGraph:
    """Join labelled ports in order (any joining respects the counts)."""
    lay = _layout(q, t)
    stubs: dict[int, list[int]] = {c: [] for c in range(q.size)}
    for u, o in enumerate(lay.over):
        orbit = lay.orbits[o]
        for i in range(q.degree[orbit[0]]):
            stubs[orbit[i % len(orbit)]].append(u)
    edges = []
    for c, c2 in _x_pairs(q):
        if c == c2:
            edges += [(c, stubs[c][i], c, stubs[c][i + 1]) for i in range(0, len(stubs[c]), 2)]
        else:
            edges += [(c, u, c2, v) for u, v in zip(stubs[c], stubs[c2], strict=True)]
    return _assemble(q, lay, edges, anchor_class)


def _simple_model(q: Quotient, t: int, anchor_class: int) -> PortGraph | None:
    """A simple joining at ``T = t``, or None when none exists (exact 0/1 feasibility)."""
    import numpy as np
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import coo_matrix

    lay = _layout(q, t)
    wrap = {c: _wrap(q, o) for o in lay.orbits for c in o}
    var: list[tuple[int, int, int, int]] = []  # (c, u, c', v): a c-port of u joined to a c'-port of v
    rows: dict[tuple[Any, ...], int] = {}     # constraint key -> row
    lb: list[float] = []
    ub: list[float] = []
    entries: list[tuple[int, int]] = []

    def row(key: tuple[Any, ...], lo: float, hi: float) -> int:
        if key not in rows:
            rows[key] = len(lb)
            lb.append(lo)
            ub.append(hi)
        return rows[key]

    for c, c2 in _x_pairs(q):
        for u in lay.vertices_of(c):
            for v in lay.vertices_of(c2):
                if u == v or (c == c2 and u > v):
                    continue
                j = len(var)
                var.append((c, u, c2, v))
                entries.append((row(("ports", u, c), wrap[c], wrap[c]), j))
                entries.append((row(("ports", v, c2), wrap[c2], wrap[c2]), j))
                entries.append((row(("pair", min(u, v), max(u, v)), 0, 1), j))
    # a vertex whose labelled ports have no possible partner leaves its row unmet
    for u, o in enumerate(lay.over):
        for c in lay.orbits[o]:
            row(("ports", u, c), wrap[c], wrap[c])
    if not var:
        return None
    r, cidx = zip(*entries, strict=True)
    a = coo_matrix((np.ones(len(entries)), (r, cidx)), shape=(len(lb), len(var))).tocsr()
    res = milp(np.zeros(len(var)), constraints=LinearConstraint(a, lb, ub),
               integrality=np.ones(len(var)), bounds=Bounds(0, 1))
    if res.status == 2:  # proven infeasible
        return None
    if res.status != 0:
        raise RuntimeError(f"the simple-model search did not finish: {res.message}")
    chosen = [var[j] for j in np.flatnonzero(np.round(res.x) == 1)]
    return _assemble(q, lay, chosen, anchor_class)


def minimal_model(g: PortGraph, simple: bool) -> PortGraph:
    """The smallest map of the class equivalent to ``g`` from its anchor (one of
    them, when several exist), anchored at a state equivalent to ``g``'s anchor."""
    q = minimise(g)
    anchor_class = q.cls[g.anchor[0]][g.anchor[1]]
    t0 = _t_min(q)
    if not simple:
        return _multigraph_model(q, t0, anchor_class)
    if g.simple:
        limit = g.n - 1  # the world itself is a simple model of its own size
    else:
        limit = (2 * max(g.degrees) + 1) * _size(q, t0)
    t = t0
    while _size(q, t) <= limit:
        model = _simple_model(q, t, anchor_class)
        if model is not None:
            return model
        t += t0
    if g.simple:
        return g
    raise AssertionError("a cyclic-shift lift of the multigraph model is simple")  # pragma: no cover


# -- facts about a world -----------------------------------------------------------------------

CLASSES = ("simple", "multigraph")


#: the most partial maps :func:`world_facts` explores to decide ``unique`` (past it: None)
UNIQUE_SEARCH_NODES = 200_000


def world_facts(world: World) -> dict[str, Any]:
    """``identifiable``, ``minimal_vertices`` and ``unique`` per hypothesis class, plus the
    sizes of the world's automaton (``states``) and of its minimal one
    (``classes``); ``rigid`` when they are equal, and then the world is the only
    map of its size that predicts its observations (see the module docstring).
    ``unique`` is None when the enumeration that decides it would explore more
    than :data:`UNIQUE_SEARCH_NODES` partial maps."""
    n, states, classes, simple_graph, sizes = _sizes(world.rotation, world.multigraph)
    out: dict[str, Any] = {"vertices": n, "states": states, "classes": classes, "rigid": classes == states,
                           "simple_graph": simple_graph}
    for name, size in zip(CLASSES, sizes, strict=True):
        ident = identifiable(world, multigraph=name == "multigraph")
        unique = ident and (classes == states or _unique(world.rotation, world.multigraph, name == "simple",
                                                         UNIQUE_SEARCH_NODES))
        out[name] = {"identifiable": ident, "minimal_vertices": size, "unique": unique}
    return out


def identifiable(world: World, multigraph: bool) -> bool:
    """Whether ``world`` is in the hypothesis class and no smaller map of it looks the same."""
    n, _, _, simple_graph, (simple_size, multigraph_size) = _sizes(world.rotation, world.multigraph)
    return multigraph_size == n if multigraph else simple_graph and simple_size == n


def _port_graph(rotation: tuple[tuple[int, ...], ...], multigraph: bool) -> PortGraph:
    from .worlds.world import build_world

    return PortGraph.of_world(build_world("world", rotation, multigraph=multigraph))


@lru_cache(maxsize=4096)
def _sizes(rotation: tuple[tuple[int, ...], ...], multigraph: bool
           ) -> tuple[int, int, int, bool, tuple[int, int]]:
    """(vertices, states, classes, simple graph?, (simple, multigraph) minimal sizes), cached per world."""
    g = _port_graph(rotation, multigraph)
    sizes = tuple(minimal_model(g, simple=name == "simple").n for name in CLASSES)
    return g.n, sum(g.degrees), minimise(g).size, g.simple, sizes  # type: ignore[return-value]


@lru_cache(maxsize=4096)
def _unique(rotation: tuple[tuple[int, ...], ...], multigraph: bool, simple: bool, max_nodes: int) -> bool | None:
    g = _port_graph(rotation, multigraph)
    try:
        return len(realisations(g, g.n, simple, stop_after=2, max_nodes=max_nodes)) == 1
    except SearchTooLarge:
        return None


def source_identifiability(source: Any) -> list[dict[str, Any]]:
    """Per world of a suite (any :class:`~topobench.protocols.WorldSource`): the
    facts per hypothesis class, stored ones when the suite has them."""
    if hasattr(source, "identifiability"):
        return list(source.identifiability())
    return [{c: world_facts(source[i])[c] for c in CLASSES} for i in range(len(source))]


# -- predictive correctness of a trial's top map ---------------------------------------------

def hypothesis_ports(hyp: dict[str, Any]) -> PortGraph | None:
    """A closed hypothesis (the managers' export format) as a port graph anchored at
    its robot position; None when it is open or malformed."""
    try:
        if not hyp["closed"]:
            return None
        degrees = tuple(int(d) for d in hyp["degrees"])
        target: list[list[Port | None]] = [[None] * d for d in degrees]

        def port(v: int, p: int) -> bool:
            return 0 <= v < len(degrees) and 0 <= p < degrees[v]

        for v, p, w, s in hyp["edges"]:
            if not (port(v, p) and port(w, s)) or target[v][p] is not None or target[w][s] is not None \
                    or (v, p) == (w, s):
                return None
            target[v][p], target[w][s] = (w, s), (v, p)
        pv, pr = hyp["position"]
        if any(x is None for t in target for x in t) or not port(pv, pr):
            return None
        return PortGraph(degrees, tuple(tuple(t) for t in target), (int(pv), int(pr)))  # type: ignore[arg-type]
    except (KeyError, IndexError, TypeError, ValueError):
        return None


def top_equivalent(world: World, ranked: Sequence[dict[str, Any]], true_pos: Port) -> bool:
    """Whether the top-ranked map is closed and predicts every observation the
    world can produce from the robot's true state ``true_pos``."""
    if not ranked:
        return False
    model = hypothesis_ports(ranked[0])
    return model is not None and equivalent(PortGraph.of_world(world, true_pos), model)


def multigraph_option(manager_options: dict[str, Any]) -> bool:
    """The manager's ``multigraph`` option as a bool (absent or unreadable: simple graphs)."""
    try:
        return TypeAdapter(bool).validate_python(manager_options.get("multigraph", False))
    except ValidationError:
        return False


def predictive_scores(world: World, ranked: Sequence[dict[str, Any]] | None, true_pos: Port,
                      multigraph: bool) -> tuple[bool | None, bool]:
    """``(top_equivalent, identifiable)`` of a finished trial: ``ranked`` is the
    manager's final ranking (None when the trial failed, and then
    ``top_equivalent`` is None); ``identifiable`` is for the hypothesis class the
    manager searched."""
    return (None if ranked is None else top_equivalent(world, ranked, true_pos)), identifiable(world, multigraph)


# -- every equivalent map up to a size (exact enumeration) -----------------------------------

class SearchTooLarge(Exception):
    """:func:`realisations` went past its ``max_nodes``."""


def realisations(g: PortGraph, bound: int, simple: bool, stop_after: int | None = None,
                 max_nodes: int | None = None) -> list[PortGraph]:
    """Every anchored map of the class with at most ``bound`` vertices that is
    equivalent to ``g`` from its anchor, each exactly once (up to ``stop_after``).

    The exploration tree with ``M`` as oracle: vertex 0 is the anchor vertex
    (port 0 = the anchor port, labelled by the anchor's class); the lowest
    pending port, labelled ``c``, is joined either to a pending port labelled
    ``X c`` or to port 0 of a new vertex entered in class ``X c``.  Numbering
    vertices in creation order makes the branch of an anchored map unique, and
    every closed leaf maps onto ``M``.  A branch dies as soon as its vertex
    counts force a ``T`` whose size exceeds ``bound``.  Exponential in the
    worst case (``max_nodes`` bounds the partial maps explored; past it
    :class:`SearchTooLarge`); used to decide uniqueness and to cross-check
    :func:`minimal_model` by brute force."""
    q = minimise(g)
    orbits = q.orbits()
    orbit_of = {c: i for i, o in enumerate(orbits) for c in o}
    wrap = [_wrap(q, o) for o in orbits]
    t0 = _t_min(q)

    def fits(counts: list[int]) -> bool:
        need = max(m * a for m, a in zip(counts, wrap, strict=True))
        t = -(-need // t0) * t0
        return sum(t // a for a in wrap) <= bound

    def label(entry: list[int], v: int, p: int) -> int:
        c = entry[v]
        for _ in range(p):
            c = q.nxt[c]
        return c

    found: list[PortGraph] = []
    if bound < 1:
        return found
    a0 = q.cls[g.anchor[0]][g.anchor[1]]
    counts0 = [0] * len(orbits)
    counts0[orbit_of[a0]] = 1
    stack = [([a0], [[None] * q.degree[a0]], counts0)]
    nodes = 0
    while stack and (stop_after is None or len(found) < stop_after):
        entry, target, counts = stack.pop()
        nodes += 1
        if max_nodes is not None and nodes > max_nodes:
            raise SearchTooLarge(f"more than {max_nodes} partial maps")
        pend = next(((v, p) for v, ports in enumerate(target) for p, x in enumerate(ports) if x is None), None)
        if pend is None:
            found.append(PortGraph(tuple(len(t) for t in target), tuple(tuple(t) for t in target), (0, 0)))
            continue
        v, p = pend
        want = q.cross[label(entry, v, p)]
        nbrs = {w for w, _ in (x for x in target[v] if x is not None)}
        children = []
        for w, ports in enumerate(target):
            if simple and (w == v or w in nbrs):
                continue
            for s, x in enumerate(ports):
                if x is None and (w, s) != (v, p) and label(entry, w, s) == want:
                    t2 = [list(t) for t in target]
                    t2[v][p], t2[w][s] = (w, s), (v, p)
                    children.append((entry, t2, counts))
        c2 = list(counts)
        c2[orbit_of[want]] += 1
        if fits(c2):
            t2 = [list(t) for t in target] + [[None] * q.degree[want]]
            u = len(entry)
            t2[v][p], t2[u][0] = (u, 0), (v, p)
            children.append((entry + [want], t2, c2))
        stack.extend(reversed(children))
    return found
