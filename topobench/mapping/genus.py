"""The genus of a partial map's known part, in full and one join at a time.

A hypothesis is a partial rotation system: each vertex's ports in cyclic order,
some joined in pairs (edges), the rest pending.  Its **known part** keeps the
joined ports only, each vertex's cyclic order kept — the rotation at a vertex
*skips* its pending ports.  That is an embedded graph with a genus: faces are
traced by the rotation system and Euler's formula

    V - E + F = 2 * C - 2 * g

gives ``g`` (``C`` connected components).  Deleting edges (or pending
half-edges) from an embedded map never raises its genus, so a hypothesis whose
known part has ``g > 0`` can never be completed to a planar map (Savelli &
Kuipers 2004): in a world known to be planar it can be pruned without ever
losing the truth.  The managers' ``planar`` option does that.

**Faces.**  A *dart* is a joined port ``(u, q)``; ``alpha`` maps it to the port
it is joined to, ``sigma`` to the next joined port of ``u`` after ``q``
(increasing port numbers, cyclically, pending ports skipped; ``sigma(u, q) =
(u, q)`` when ``q`` is ``u``'s only joined port).  A face is an orbit of
``phi = sigma . alpha``: cross the edge, then turn to the next joined port.  The
step from ``alpha(u, a)`` to ``(u, b) = sigma(u, a)`` passes the **corner**
``a -> b`` of ``u``; every corner lies on exactly one face, and a face is
named by any dart on it.  A pending port ``p`` of ``u`` sits in the corner
``a -> b`` where ``b`` is the first joined port after ``p``: the face through
that corner is the one containing the dart ``(u, b)``.

**Vertices without joined ports** (the root before its first move) have no
darts and no corner.  They are left out of ``V``, ``F`` and ``C`` alike: a lone
point is a sphere of its own and contributes genus 0 either way.

**One join.**  Joining pending ``(v, p)`` to pending ``(w, s)`` adds one edge:

* between two corners on the same face: the face splits in two (``F + 1``),
  genus unchanged;
* between corners on different faces of the same component: they merge into
  one (``F - 1``), genus + 1;
* between different components (or to a vertex without joined ports, such as
  a new vertex): genus unchanged.

A hypothesis's known part is connected (every vertex but the root enters the
model joined to an earlier one), so for a model of genus 0 the join keeps
genus 0 exactly when both corners lie on one face.  :func:`join_keeps_planar`
decides that by tracing the one face through ``(v, p)``'s corner: cost
O(face length x degree), not a retrace of the model.  A *follow* (leaving by a
port already joined) adds no edge and never changes the genus; nor does a new
vertex.

**Array interface** (the one :func:`genus` and :func:`join_keeps_planar` read,
so the fast engine can compile the latter with numba on its own rows):

* ``partner[u][q]`` (``u`` a vertex, ``q < deg[u]``): an integer, the port
  ``(w, s)`` joined to ``(u, q)`` encoded ``w * stride + s``, or any negative
  number when ``(u, q)`` is pending.  Entries at ``q >= deg[u]`` are never
  read.  A 2-D integer numpy array (numba) or a list of int lists (Python).
* ``deg[u]``: the degree of ``u`` (1-D integer array or list).
* ``stride``: the encoding base, greater than every port number.
* :func:`genus` also takes ``n``, the number of vertices (rows past it are
  never read).

:func:`join_keeps_planar` and :func:`next_joined` are plain integer indexing
and loops, marked with numba's ``register_jitable``: called from Python (the
reference engine) they are ordinary functions; called from an ``njit`` kernel
they are compiled into it, so the fast engine's hook is a call such as
``join_keeps_planar(part[h], deg[h], STRIDE, v, p, w, s)`` inside its count
and materialise loops (its ``PENDING`` and ``ABSENT`` are both negative).  A
test compiles them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from numba.extending import register_jitable

Port = tuple[int, int]


@register_jitable
def next_joined(partner: Any, deg: Any, u: int, q: int) -> int:
    """The first joined port of ``u`` after ``q`` (cyclically, ``q`` itself last),
    or -1 when ``u`` has no joined port.  ``q`` may be pending."""
    du = deg[u]
    for k in range(1, du + 1):
        t = (q + k) % du
        if partner[u][t] >= 0:
            return t
    return -1


@register_jitable
def join_keeps_planar(partner: Any, deg: Any, stride: int, v: int, p: int, w: int, s: int) -> bool:
    """Whether joining pending ``(v, p)`` to pending ``(w, s)`` keeps a known part of
    genus 0 at genus 0 (the module docstring: both corners on one face).

    Precondition: the known part (``partner``, before the join) has genus 0 and
    is connected apart from vertices without joined ports — true of every held
    hypothesis under the ``planar`` option.  Cost: the length of the face
    through ``(v, p)``'s corner, times the degree (pending ports are skipped)."""
    b = next_joined(partner, deg, v, p)
    if b < 0:
        return True  # v has no joined port: the join connects it, no cycle closes
    d = next_joined(partner, deg, w, s)
    if d < 0:
        return True
    if v == w and b == d:
        return True  # both ports in the same corner of one vertex
    u, q = v, b
    while True:  # phi: cross the edge, turn to the next joined port
        e = partner[u][q]
        u = e // stride
        q = next_joined(partner, deg, u, e % stride)
        if u == w and q == d:
            return True
        if u == v and q == b:
            return False


def faces(partner: Any, deg: Any, n: int, stride: int) -> list[list[Port]]:
    """Every face of the known part, each as its darts in tracing order."""
    seen: set[Port] = set()
    out = []
    for v in range(n):
        for p in range(deg[v]):
            if partner[v][p] < 0 or (v, p) in seen:
                continue
            face = []
            u, q = v, p
            while (u, q) not in seen:
                seen.add((u, q))
                face.append((u, q))
                e = partner[u][q]
                u = e // stride
                q = next_joined(partner, deg, u, e % stride)
            out.append(face)
    return out


def genus(partner: Any, deg: Any, n: int, stride: int) -> int:
    """The genus of the known part by a full retrace: ``(2C - V + E - F) / 2`` over
    the vertices with at least one joined port (see the module docstring).

    Raises ValueError when ``partner`` is not an involution on joined ports (a
    port joined to one that is not joined back): then it is no rotation system."""
    darts = [(v, p) for v in range(n) for p in range(deg[v]) if partner[v][p] >= 0]
    for v, p in darts:
        e = partner[v][p]
        w, s = e // stride, e % stride
        if not (0 <= w < n and 0 <= s < deg[w]) or partner[w][s] != v * stride + p or (w, s) == (v, p):
            raise ValueError(f"port ({v}, {p}) is joined to ({w}, {s}), which is not joined back")
    touched = sorted({v for v, _ in darts})
    root = {v: v for v in touched}

    def find(x: int) -> int:
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    for v, p in darts:
        a, b = find(v), find(partner[v][p] // stride)
        if a != b:
            root[a] = b
    c = len({find(v) for v in touched})
    twice = 2 * c - len(touched) + len(darts) // 2 - len(faces(partner, deg, n, stride))
    assert twice >= 0 and twice % 2 == 0, twice  # Euler's formula holds for every rotation system
    return twice // 2


# -- adapters: the arrays of a hypothesis or a world -----------------------------------------------

def encode(degrees: Sequence[int], joined: Sequence[Sequence[Port | None]]) -> tuple[list[list[int]], int]:
    """``joined[v][p]`` (a port or None: pending) as the integer ``partner`` lists of
    the array interface, with their stride."""
    stride = max(degrees, default=0) + 1
    return [[-1 if x is None else x[0] * stride + x[1] for x in ports] for ports in joined], stride


def genus_of(degrees: Sequence[int], joined: Sequence[Sequence[Port | None]]) -> int:
    """The genus of a partial rotation system given as ``joined[v][p]`` = the port
    joined to ``(v, p)``, None when pending (the reference engine's form)."""
    partner, stride = encode(degrees, joined)
    return genus(partner, degrees, len(degrees), stride)


def export_genus(hyp: dict[str, Any]) -> int:
    """The genus of a hypothesis in the managers' export format (docs/managers.md)."""
    degrees = [int(d) for d in hyp["degrees"]]
    joined: list[list[Port | None]] = [[None] * d for d in degrees]
    for v, p, w, s in hyp["edges"]:
        joined[v][p], joined[w][s] = (w, s), (v, p)
    return genus_of(degrees, joined)


def world_genus(world: Any) -> int:
    """The genus of a world's rotation system (a :class:`~topobench.worlds.world.World`):
    0 when it is a planar embedding.  Linear in the world's size."""
    return genus_of(world.degrees, world.target)


def rotation_genus(rotation: Sequence[Sequence[int]], multigraph: bool = False) -> int:
    """The genus of a rotation system given as each vertex's neighbours in port order
    (the world file's ``rotation``; parallel edges and loops paired by occurrence)."""
    from ..worlds.world import build_world

    return world_genus(build_world("rotation", rotation, multigraph=multigraph))
