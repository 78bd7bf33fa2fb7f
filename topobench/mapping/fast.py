"""The fast engine: all hypotheses as rows of numpy arrays, numba loops.

Row ``h`` of the store is one hypothesis; ``slot[i]`` is the row of the one
ranked ``i`` (rows persist from step to step, so rank order is not row order):

* ``hdr[h]`` — vertex and pending-gateway counts, the robot's vertex and
  reference port, then ``tpd[k]``: the pending gateways at vertices of degree
  ``k``, so the number of join candidates of a row costs O(degree^2), not a
  pass over the model; then a copy of the robot vertex's record
  (:func:`_load_rec`); a row is a 64-byte cache line at degrees up to 5;
* the model's ports live in *chunks* of eight vertex records shared between
  rows (copy on write): ``ctab[h, k]`` names the chunk that holds vertices
  ``8k .. 8k+7`` of row ``h``; a record is the vertex's degree, then for each
  port the one joined to it encoded ``w * STRIDE + s``, ``PENDING`` (-1) for a
  pending gateway, ``ABSENT`` (-2) past the degree.  ``pmask[h]`` marks the
  vertices of row ``h`` with a pending port (:data:`PBITS` vertices a word, in
  the row: a copy takes its parent's), and finding join targets reads it, so it
  skips the (most) vertices that have none without touching their chunks, which
  at N = 100 000 were a cache miss each (the chunks no longer carry a mask of
  their own: nothing read it).  A copied child shares all
  its parent's chunks and pays only for the one or two it changes, so the
  bytes held per hypothesis follow what the hypotheses do not share, not
  their size (at N = 1000 on a 50-node world, models of 200 vertices at the
  peak: 3.1 KB a row when every row held its whole model, see
  ``benchmarks/engine.py`` for today's figure).  A ``ctab`` entry's
  :data:`OWNED` bit says that no other row names the chunk, so the row may
  write it in place; a row without it copies the chunk first.  Chunks carry no
  reference counts: ``cm[1]`` is the stack of free ones, and chunks that no
  row names any more are given back all at once when it runs short (a sweep,
  :func:`_sweep`, marking a bit a chunk in ``cm[0]``).  A reused row may hold stale entries
  past its vertex count: nothing reads them;
* with features: per-vertex ``cnt``, ``fsum``, ``fout`` (count, sum, sum of
  outer products), cached dispersions ``lam[h, 0, i]`` and ``plam[h, i, j]``
  (with each vertex's two smallest pair dispersions and where the smallest is,
  ``lam[h, 1:, i]``), and ``theta[h]``, row by row (a new observation changes a whole row of ``plam``,
  so sharing would not pay).

A level is expanded in three passes.  *Count*: each parent yields a few
*blocks* of candidates that share a score — the joined edge (one child), the
joins to existing vertices (without features all share ``(x, y - 2)``, so one
block per parent; with features one block per target vertex, since theta
depends only on which vertex the new observation is assigned to), and the new
vertex.  *Select*: blocks are stably ordered by weight (without features the
weight takes few values, so by a counting sort over them) and the policy takes
candidates from the front.  *Materialise*: only the kept candidates are
written, enumerated in candidate order within their block, each parent's first
one in the parent's own row.  The kept set and its order equal the reference
engine's exactly.

One compiled call does a whole step (:func:`_step`), and one call replays a
whole log (:func:`_replay`): both return to Python only when the store needs
room (more rows or chunks, a wider or higher-degree layout), which Python
allocates before calling again.  The call takes few arguments — the store
is three buffers (int64: the state ``ip`` and ``slots``; int32; float64) besides
``pool`` and ``pmask``, the blocks two (with the policy's real settings
``fp``), each array of the kernels a view of one by a layout kept in ``ip``
(:func:`_store_shapes`, :func:`_block_shapes`) — since numba's argument
checks cost ~85 ns per array: 19 arrays were 1.6 us of a 3.5 us step at N = 1.
The views are carved without reference counts (:mod:`.carve`), the passes
take the buffers and carve their own, and ``step`` calls ``_step``'s compiled
entry point, past numba's type dispatch (:func:`~.jit.entry_point`): the
counts' atomic instructions had been most of a step's compiled time at N = 1,
where a step now costs ~0.6 us compiled, ~1.2 us from Python.

Levels of :data:`FAR` parents or more do not fit in cache (at N = 100 000 the
store is tens of megabytes), and each parent is a chain of dependent reads:
there the loops prefetch the rows and chunks of the parents a few iterations
ahead (:mod:`.prefetch`): at N = 100 000 a replay took 114 s of CPU without it, 64 s with it.  The store is
grown geometrically, and compacted only once it has been far larger than its
set for :data:`OVERSIZED_STEPS` steps in a row; a top-N store keeps its rows
(never more than N).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..errors import TopobenchError, TreeTooLargeError
from .carve import borrow, carve
from .jit import entry_point
from .policy import KEEP_DST, KEEP_TOP_N, Policy
from .prefetch import prefetch
from .theta import TRACE, dispersion, dispersion_into

STRIDE = 32
MAX_DEGREE = STRIDE - 1
PENDING = -1
ABSENT = -2
FOLLOW, JOIN, NEW = 0, 1, 2
CHUNK = 8  #: vertex records per chunk
AHEAD = 8  #: parents between the stages of a prefetched chain (see :mod:`.prefetch`)
FAR = 4096  #: levels of fewer parents are read from cache: prefetching them only costs instructions
#: the bit of a ``ctab`` entry that says the row is the only one naming the chunk (it may write it in place);
#: the chunk's number is the entry's low bits (``& CHUNK_ID``).  One bit in place of a reference count per
#: chunk: a copied row clears it in both rows (its chunk table is read for the copy anyway), a dropped row
#: touches nothing, and chunks no row names any more go back to the free stack at the next sweep
#: (:func:`_sweep`) — at N = 100 000 the counts' increments and decrements had been a read and a write of
#: a random cache line per chunk of every copied and every dropped row
OWNED = 1 << 30
CHUNK_ID = OWNED - 1
PBITS = 32  #: vertices per word of a row's pending mask (``pmask``, uint32 words: 4 bytes a row per 32 vertices)
#: columns of ``hdr``; ``tpd[k]`` is column ``H_TPD + k``, then the robot vertex's record (``rs`` columns from
#: ``H_TPD + rs``, see :func:`_load_rec`)
H_NV, H_NP, H_PV, H_PR, H_TPD = 0, 1, 2, 3, 4

# ``ip``: the engine's integer state and the policy's integer settings, read and written by the kernels
(IP_R, IP_D, IP_MULTI, IP_FEAT, IP_KEEP, IP_N, IP_DSTHELD, IP_CAP, IP_NORM, IP_H, IP_CUR, IP_NFREE,
 IP_WIDEST, IP_NCAND, IP_TOTAL, IP_COPIES, IP_NB, IP_PHASE, IP_STEP, IP_NEED, IP_PLANAR, IP_PRUNED,
 # the layout of the store's and the blocks' buffers (see :func:`_store_shapes`, :func:`_block_shapes`)
 IP_ROWS, IP_VCAP, IP_DCAP, IP_CHUNKS, IP_M, IP_BSIZE, IP_BWIDTH, IP_SCRATCH,
 IP_OVERSIZED, IP_SWEEPS) = range(32)
IP_SIZE = 32
#: steps in a row a store must be far larger than its set (rows, chunks or width) before it is compacted: a
#: top-N set swings between N and a tenth of it, and its widest model between 300 vertices and 90, within a
#: few steps, and compacting at each dip (and growing back at each rise) was a fifth of the engine's time at
#: N = 1000
OVERSIZED_STEPS = 64
FP_W1, FP_W2, FP_OMEGA, FP_GAMMA, FP_C = range(5)  #: ``fp``: the policy's real settings
FP_SIZE = 5
# what a kernel call returns
DONE, ROOM, OVER_CAP, WIDEN, COMPACT = 0, 1, 2, 3, 4


@njit(cache=True, inline="always")
def _rec(ctab, h, v, rs):
    """(chunk, offset of the record) of vertex ``v`` of row ``h``; ``rs`` the record size."""
    return ctab[h, v >> 3] & CHUNK_ID, (v & 7) * rs


@njit(cache=True, inline="always")
def _port(pr, r, dv):
    """``(pr + r) % dv``, the port ``r`` clockwise from ``pr`` at a vertex of degree
    ``dv``, mostly without a division (~4 ns, twice per parent in pass 1): an
    action is less than the robot's degree, which every held vertex has, so
    one subtraction does; anything else takes the remainder."""
    t = pr + r
    if t >= dv:
        t -= dv
    if t < 0 or t >= dv:
        t %= dv
    return t


@njit(cache=True, inline="always")
def _pending_in(arr, i, o, du):
    """The pending ports of the record of degree ``du`` at ``arr[i, o:]`` (a chunk's, or a header's copy)."""
    n = 0
    for s in range(du):
        if arr[i, o + 1 + s] == PENDING:
            n += 1
    return n


@njit(cache=True, inline="always")
def _pend(pool, ctab, h, u, du, rs):
    c, o = _rec(ctab, h, u, rs)
    return _pending_in(pool, c, o, du)


@njit(cache=True, inline="always")
def _is_neighbour(hdr, h, rs, dv, w):
    """Whether ``w`` is a neighbour of row ``h``'s robot vertex (of degree ``dv``), from the row's copy of
    that vertex's record (:func:`_load_rec`)."""
    for q in range(dv):
        e = hdr[h, H_TPD + rs + 1 + q]
        if e >= 0 and e // STRIDE == w:
            return True
    return False


@njit(cache=True, inline="always")
def _prefetch_vertex(pool, ctab, h, u, rs, table):
    """Prefetch vertex ``u`` of row ``h``: its chunk-table entry (``table``), or its record (the entry read)."""
    if table:
        prefetch(ctab, h, u >> 3)
    else:
        prefetch(pool, ctab[h, u >> 3] & CHUNK_ID, (u & 7) * rs)


@njit(cache=True, inline="always")
def _prefetch_tables(ctab, pmask, h):
    """Prefetch the two ends of row ``h``'s chunk table and its pending mask: what finding a join's
    targets reads of the row besides its header."""
    prefetch(ctab, h, 0)
    prefetch(ctab, h, ctab.shape[1] - 1)
    prefetch(pmask, h, 0)


@njit(cache=True, inline="always")
def _prefetch_row(hdr, ctab, pmask, h):
    """Prefetch row ``h``'s header and its tables (:func:`_prefetch_tables`): what a copy reads from its
    parent's row or writes into a free one."""
    prefetch(hdr, h, 0)
    _prefetch_tables(ctab, pmask, h)


@njit(cache=True, inline="always")
def _load_rec(hdr, h, pool, c, o, rs):
    """Copy the record at ``pool[c, o : o + rs]`` (the robot's new vertex) into row ``h``'s header.

    Every parent of every step starts from the robot's vertex: its degree, the
    port it leaves by and where that leads.  Held in the header, they are read
    with the row's counts, one cache line, where the record itself is in a
    chunk named by the chunk table: two more random lines per parent at
    N = 100 000 (a follow then reads only the chunk of the vertex it reaches,
    to check its degree and copy its record here).  The pool stays the model;
    the copy is written wherever the robot moves or its vertex's record
    changes, and the tests check that it equals the pool's."""
    b = H_TPD + rs
    for q in range(rs):
        hdr[h, b + q] = pool[c, o + q]


@njit(cache=True, inline="always")
def _mark(pool, pmask, h, c, v, rs):
    """Set or clear vertex ``v``'s bit in row ``h``'s pending mask (``pmask[h]``);
    ``c`` is the chunk that holds ``v``."""
    o = (v & 7) * rs
    pending = False
    for q in range(pool[c, o]):
        if pool[c, o + 1 + q] == PENDING:
            pending = True
    rbit = 1 << (v % PBITS)
    m = pmask[h, v // PBITS]
    pmask[h, v // PBITS] = (m | rbit) if pending else (m & ~rbit)


@njit(cache=True)
def _next_joined(pool, ctab, h, rs, u, q):
    """:func:`~.genus.next_joined` on row ``h``'s chunks."""
    c, o = _rec(ctab, h, u, rs)
    du = pool[c, o]
    for k in range(1, du + 1):
        t = (q + k) % du
        if pool[c, o + 1 + t] >= 0:
            return t
    return -1


@njit(cache=True)
def _keeps_planar(pool, ctab, h, rs, v, p, w, s):
    """:func:`~.genus.join_keeps_planar` on row ``h``'s chunks: whether joining
    pending ``(v, p)`` to pending ``(w, s)`` keeps the known part at genus 0
    (both corners on the one face it traces; O(face length x degree)).  The
    same steps as the reference engine's test, on this engine's layout; the
    engines' ranked sets are compared under ``planar`` in the tests."""
    b = _next_joined(pool, ctab, h, rs, v, p)
    if b < 0:
        return True
    e_ = _next_joined(pool, ctab, h, rs, w, s)
    if e_ < 0:
        return True
    if v == w and b == e_:
        return True
    u, q = v, b
    while True:
        c, o = _rec(ctab, h, u, rs)
        e = pool[c, o + 1 + q]
        u = e // STRIDE
        q = _next_joined(pool, ctab, h, rs, u, e % STRIDE)
        if u == w and q == e_:
            return True
        if u == v and q == b:
            return False


@njit(cache=True, inline="always")
def _own(pool, ctab, cm, ip, h, k):
    """The chunk ``k`` of row ``h``, made the row's own first (a copy from the
    free stack) unless the row owns it already (:data:`OWNED`)."""
    e = ctab[h, k]
    if e & OWNED:
        return e & CHUNK_ID
    ip[IP_NFREE] -= 1
    n = cm[1, ip[IP_NFREE]]
    for q in range(pool.shape[1]):  # a loop, not a slice assignment: see _copy_features
        pool[n, q] = pool[e, q]
    ctab[h, k] = n | OWNED
    return n


@njit(cache=True)
def _sweep(s64, s32, sf, bl_i, bl_f):
    """Give back every chunk that no kept parent names (``scr[0][h]`` set for a
    parent with a kept child): mark the named ones in ``cm[0]``, then stack the
    rest on ``cm[1]`` in descending order, so that they are popped in ascending
    order (new chunks are written one after another in memory).  Chunks carry
    no reference counts (see :data:`OWNED`): a dropped row or an abandoned
    shared chunk costs nothing until the free stack runs short, and then one
    pass over the kept rows' chunk tables returns all of them at once."""
    s64, s32, sf, bl_i, bl_f = borrow(s64), borrow(s32), borrow(sf), borrow(bl_i), borrow(bl_f)
    ip, slots, hdr, ctab, cm, _cnt, _fsum, _fout, _lam, _plam, _theta = _store_views(s64, s32, sf)
    _bi, scr, _fp, _wk, _bf, _pair = _block_views(bl_i, bl_f, ip)
    kept = scr[0]
    slot = slots[ip[IP_CUR]]
    H = ip[IP_H]
    chunks = cm.shape[1]
    words = (chunks + 31) >> 5  # the marks a bit a chunk: 50 KB at N = 100 000, in cache (a word each was 1.6 MB)
    for c in range(words):
        cm[0, c] = 0
    far = H >= FAR
    for h in range(H):
        if far and h + 2 * AHEAD < H and kept[h + 2 * AHEAD] != 0:  # the rows ahead (see .prefetch)
            prefetch(hdr, slot[h + 2 * AHEAD], 0)
        if far and h + AHEAD < H and kept[h + AHEAD] != 0:  # the chunk table, to its last entry in use
            r1 = slot[h + AHEAD]
            prefetch(ctab, r1, 0)
            prefetch(ctab, r1, max((hdr[r1, H_NV] + CHUNK - 1) >> 3, 1) - 1)
        if kept[h] == 0:
            continue
        row = slot[h]
        for k in range((hdr[row, H_NV] + CHUNK - 1) >> 3):
            c = ctab[row, k] & CHUNK_ID
            cm[0, c >> 5] |= 1 << (c & 31)
    nfree = 0
    for wd in range(words - 1, -1, -1):
        m = cm[0, wd]
        if m == -1:  # all 32 named
            continue
        for c in range(min(chunks, 32 * wd + 32) - 1, 32 * wd - 1, -1):
            if (m >> (c & 31)) & 1 == 0:
                cm[1, nfree] = c
                nfree += 1
    ip[IP_NFREE] = nfree
    ip[IP_SWEEPS] += 1


@njit(cache=True)
def _theta_with(cnt, fsum, fout, lam, plam, h, nv, w, f, newlam, newpair, norm, sw, Sw, su, Su, cov, omega):
    """Theta of row ``h`` after observation ``f`` is assigned to vertex ``w``
    (``w == nv``: a new vertex), with dispersion ``norm``.  Fills ``newlam[0]`` and ``newpair[j]`` with the
    changed dispersions.  The order of additions matches the reference engine,
    which first adds ``f`` to the vertex's statistics.  ``sw`` .. ``cov`` are
    working space (M and M x M); with the trace only their diagonals are
    computed, all the trace reads.  Each vertex's smallest and second smallest
    pair dispersions are kept with the row (``lam[h, 1:]``, see
    :func:`_assign_features`), so the minimum without ``w`` costs O(1), not
    O(nv): theta of a candidate is O(nv) instead of O(nv^2), in one pass over
    the other vertices (their new pair dispersions, ``w``'s smallest and the
    largest ``Lambda_j`` together: each vertex's statistics are read once).
    The minimum and maximum of a set of floats do not depend on the order they
    are taken in, so they are the same numbers as the reference engine's loops
    over the pairs.

    A candidate with theta over ``omega`` is pruned whatever its theta, so the
    pass stops as soon as theta must exceed it (returning a number over
    ``omega``, and leaving ``newpair`` part filled: a pruned candidate is never
    written): the largest ``Lambda_j`` only grows along the pass and ``w``'s
    smallest pair dispersion only shrinks.  Only when ``w``'s own dispersion is
    a positive finite number, since then theta cannot come out NaN (which would
    not count as over ``omega``)."""
    m = f.shape[0]
    full = norm != TRACE
    k = nv + 1 if w == nv else nv
    if w == nv:
        nw = 1
        for a in range(m):
            sw[a] = f[a]
            for b in range(m):
                if full or a == b:
                    Sw[a, b] = f[a] * f[b]
    else:
        nw = cnt[h, w] + 1
        for a in range(m):
            sw[a] = fsum[h, w, a] + f[a]
            for b in range(m):
                if full or a == b:
                    Sw[a, b] = fout[h, w, a, b] + f[a] * f[b]
    newlam[0] = dispersion_into(nw, sw, Sw, norm, cov)
    if k == 1:
        return 1.0
    mw = np.inf  # w's smallest pair dispersion
    mv = -np.inf  # the largest Lambda_i over the other vertices
    lw = newlam[0]
    may_stop = 0.0 < lw < np.inf
    for j in range(nv):
        if j == w:
            continue
        for a in range(m):
            su[a] = sw[a] + fsum[h, j, a]
            if full:
                for b in range(m):
                    Su[a, b] = Sw[a, b] + fout[h, j, a, b]
            else:
                Su[a, a] = Sw[a, a] + fout[h, j, a, a]
        pj = dispersion_into(nw + cnt[h, j], su, Su, norm, cov)
        newpair[j] = pj
        if pj < mw:
            mw = pj
        other = lam[h, 2, j] if lam[h, 3, j] == w else lam[h, 1, j]  # the smallest over j's pairs but w's
        val = lam[h, 0, j] / (other if other < pj else pj)
        if val > mv:
            mv = val
        if may_stop and (mv > omega or lw / mw > omega):
            return mv if mv > omega else lw / mw
    best = newlam[0] / mw
    return mv if mv > best else best


@njit(cache=True, inline="always")
def _vertex_minima(plam, lam, h, nv, i):
    """Vertex ``i``'s smallest pair dispersion ``plam[h, i, j]`` over ``j != i``
    (``lam[h, 1, i]``, at ``j = lam[h, 3, i]``) and the second smallest
    (``lam[h, 2, i]``, equal to the first on a tie), from scratch."""
    m1 = np.inf
    m2 = np.inf
    a1 = -1
    for j in range(nv):
        if j == i:
            continue
        v = plam[h, i, j]
        if v < m1:
            m2 = m1
            m1 = v
            a1 = j
        elif v < m2:
            m2 = v
    lam[h, 1, i] = m1
    lam[h, 2, i] = m2
    lam[h, 3, i] = a1


@njit(cache=True, inline="always")
def _keep_dispersions(b_lam, b_pair, b, newlam, newpair, x, theta, omega):
    """Remember a candidate block's new dispersions so pass 3 copies them
    instead of recomputing them (the same numbers, bit for bit); not those of
    a block ``theta > omega`` prunes (never written; a NaN theta is kept)."""
    if theta > omega:
        return
    b_lam[b] = newlam[0]
    for j in range(x):
        b_pair[b, j] = newpair[j]


@njit(cache=True, inline="always")
def _weight(w1, w2, x, y, use_feat, theta, omega):
    """A block's weight: ``w1 / x + w2 / (y + 1)``, over theta with features (``-inf`` past ``omega``).
    Written with the block, while its counts are in registers (a pass of its own over ~200 000 blocks
    a step at N = 100 000 read them back)."""
    wt = w1 / x + w2 / (y + 1)
    if use_feat:
        if theta > omega:
            return -np.inf
        return wt / theta
    return wt


@njit(cache=True)
def _count_blocks(s64, s32, pool, pmask, sf, bl_i, bl_f, f):
    """Pass 1: score every candidate of every parent as blocks; returns the block count.
    Parent ``h`` (its rank) lives in physical row ``slot[h]``; blocks name the rank.
    Theta's working space is carved from ``wk`` (seven allocations a step
    were ~0.3 us, a tenth of a step at N = 1).  Like each pass, it takes the
    buffers and carves its own views (see :func:`_step`)."""
    ip, slots, hdr, ctab, _cm, cnt, fsum, fout, lam, plam, _theta = _store_views(s64, s32, sf)
    bi, _scr, fp, wk, bf, b_pair = _block_views(bl_i, bl_f, ip)
    slot = slots[ip[IP_CUR]]
    b_par, b_kind, b_w, b_s, b_count, b_x, b_y = bi[0], bi[1], bi[2], bi[3], bi[4], bi[5], bi[6]
    b_theta, b_weight, b_lam = bf[0], bf[1], bf[2]
    H = ip[IP_H]
    r, d = ip[IP_R], ip[IP_D]
    multigraph, use_feat, norm = ip[IP_MULTI] != 0, ip[IP_FEAT] != 0, ip[IP_NORM]
    planar = ip[IP_PLANAR] != 0
    top_n = ip[IP_KEEP] == KEEP_TOP_N
    omega = fp[FP_OMEGA]
    w1, w2 = fp[FP_W1], fp[FP_W2]
    pruned = 0
    ncand = 0
    rs = pool.shape[1] // CHUNK
    vmax = ctab.shape[1] * CHUNK
    m = f.shape[0] if use_feat else 0
    np_ = vmax + 1 if use_feat else 0
    newlam, o = _cut(wk, 0, (1,))
    newpair, o = _cut(wk, o, (np_,))
    sw, o = _cut(wk, o, (m,))
    su, o = _cut(wk, o, (m,))
    Sw, o = _cut(wk, o, (m, m))
    Su, o = _cut(wk, o, (m, m))
    cov, _ = _cut(wk, o, (m, m))
    nb = 0
    far = H >= FAR
    R = H_TPD + rs  # the robot vertex's record in the header (see _load_rec)
    for h in range(H):
        if far and h + 3 * AHEAD < H:  # the chain of parents ahead, a stage each (see .prefetch)
            prefetch(hdr, slot[h + 3 * AHEAD], 0)
        for a in (2, 1):  # the chunk-table entries (2A), then the records (A), of the vertex the robot's port
            if far and h + a * AHEAD < H:  # leads to, or of its neighbours
                r1 = slot[h + a * AHEAD]
                d1 = hdr[r1, R]
                e1 = hdr[r1, R + 1 + _port(hdr[r1, H_PR], r, d1)]
                if e1 >= 0:
                    _prefetch_vertex(pool, ctab, r1, e1 // STRIDE, rs, a == 2)
                elif not (use_feat or multigraph):  # (a multigraph's join count reads no neighbour)
                    for q in range(d1):
                        e1 = hdr[r1, R + 1 + q]
                        if e1 >= 0:
                            _prefetch_vertex(pool, ctab, r1, e1 // STRIDE, rs, a == 2)
        row = slot[h]
        v = hdr[row, H_PV]
        dv = hdr[row, R]
        p = _port(hdr[row, H_PR], r, dv)
        e = hdr[row, R + 1 + p]
        x = hdr[row, H_NV]
        y = hdr[row, H_NP]
        if e >= 0:
            w = e // STRIDE
            cw, ow = _rec(ctab, row, w, rs)
            if pool[cw, ow] != d:
                continue
            b_par[nb] = h; b_kind[nb] = FOLLOW; b_w[nb] = w; b_s[nb] = e % STRIDE
            b_count[nb] = 1; b_x[nb] = x; b_y[nb] = y
            if top_n:  # the follow's position, written while the row is in cache (see _materialise)
                hdr[row, H_PV] = w
                hdr[row, H_PR] = e % STRIDE
                _load_rec(hdr, row, pool, cw, ow, rs)
            if use_feat:
                b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, row, x, w, f, newlam, newpair, norm, sw, Sw, su,
                                          Su, cov, omega)
                _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x, b_theta[nb], omega)
            b_weight[nb] = _weight(w1, w2, x, y, use_feat, b_theta[nb] if use_feat else 1.0, omega)
            ncand += 1
            nb += 1
            continue
        if use_feat:
            for w in range(x):
                if not _join_target(pool, pmask, ctab, hdr, row, rs, v, dv, w, d, multigraph):
                    continue
                if planar:
                    c = _planar_ports(pool, ctab, row, rs, v, p, w, d)
                    pruned += _pend(pool, ctab, row, w, d, rs) - (1 if w == v else 0) - c
                else:
                    c = _pend(pool, ctab, row, w, d, rs) - (1 if w == v else 0)
                if c <= 0:
                    continue
                b_par[nb] = h; b_kind[nb] = JOIN; b_w[nb] = w; b_s[nb] = -1
                b_count[nb] = c; b_x[nb] = x; b_y[nb] = y - 2
                b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, row, x, w, f, newlam, newpair, norm, sw, Sw, su,
                                          Su, cov, omega)
                _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x, b_theta[nb], omega)
                b_weight[nb] = _weight(w1, w2, x, y - 2, True, b_theta[nb], omega)
                ncand += c
                nb += 1
        else:
            c = hdr[row, H_TPD + d] if d < rs else 0
            if multigraph:
                if dv == d:
                    c -= 1  # the port being left cannot join itself
            else:
                if dv == d:
                    c -= _pending_in(hdr, row, R, dv)
                for q in range(dv):
                    eq = hdr[row, R + 1 + q]
                    if eq >= 0:
                        u = eq // STRIDE
                        cu, ou = _rec(ctab, row, u, rs)
                        if pool[cu, ou] == d:
                            c -= _pend(pool, ctab, row, u, d, rs)
            if planar and c > 0:  # each join tested: the block keeps those that stay planar
                ok = _planar_joins(pool, pmask, ctab, hdr, row, rs, v, p, dv, d, x, multigraph)
                pruned += c - ok
                c = ok
            if c > 0:
                b_par[nb] = h; b_kind[nb] = JOIN; b_w[nb] = -1; b_s[nb] = -1
                b_count[nb] = c; b_x[nb] = x; b_y[nb] = y - 2
                b_weight[nb] = _weight(w1, w2, x, y - 2, False, 1.0, omega)
                ncand += c
                nb += 1
        b_par[nb] = h; b_kind[nb] = NEW; b_w[nb] = x; b_s[nb] = 0
        b_count[nb] = 1; b_x[nb] = x + 1; b_y[nb] = y + d - 2
        if use_feat:
            b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, row, x, x, f, newlam, newpair, norm, sw, Sw, su,
                                      Su, cov, omega)
            _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x, b_theta[nb], omega)
        b_weight[nb] = _weight(w1, w2, x + 1, y + d - 2, use_feat, b_theta[nb] if use_feat else 1.0, omega)
        ncand += 1
        nb += 1
    ip[IP_PRUNED] = pruned
    ip[IP_NCAND] = pruned + ncand  # joins dropped for the genus count as candidates, as theta's do
    return nb


@njit(cache=True)
def _planar_joins(pool, pmask, ctab, hdr, h, rs, v, p, dv, d, x, multigraph):
    """How many of row ``h``'s joins of ``(v, p)`` to a pending port of degree ``d``
    keep the known part planar (the candidates pass 3 enumerates, in its order)."""
    ok = 0
    for w in range(x):
        if _join_target(pool, pmask, ctab, hdr, h, rs, v, dv, w, d, multigraph):
            ok += _planar_ports(pool, ctab, h, rs, v, p, w, d)
    return ok


@njit(cache=True, inline="always")
def _join_target(pool, pmask, ctab, hdr, h, rs, v, dv, w, d, multigraph):
    """Whether vertex ``w`` of row ``h`` may take a join from the robot's vertex ``v``
    (degree ``dv``): it has a pending port, degree ``d``, and (without multigraphs) is
    neither ``v`` nor one of its neighbours.  The row's own mask answers the first
    test without reading ``w``'s chunk."""
    if (pmask[h, w // PBITS] >> (w % PBITS)) & 1 == 0:
        return False
    cw, ow = _rec(ctab, h, w, rs)
    if pool[cw, ow] != d:
        return False
    return multigraph or not (w == v or _is_neighbour(hdr, h, rs, dv, w))


@njit(cache=True, inline="always")
def _open_port(pool, cw, ow, v, p, w, s):
    """Whether port ``s`` of vertex ``w`` (its record at ``pool[cw, ow:]``) is pending and not the robot's own
    ``(v, p)``: a port ``(v, p)`` may join."""
    return pool[cw, ow + 1 + s] == PENDING and not (w == v and s == p)


@njit(cache=True, inline="always")
def _planar_ports(pool, ctab, h, rs, v, p, w, d):
    """How many of ``w``'s pending ports (``(v, p)`` itself excluded) ``(v, p)`` can join keeping genus 0."""
    cw, ow = _rec(ctab, h, w, rs)
    ok = 0
    for s in range(d):
        if _open_port(pool, cw, ow, v, p, w, s):
            if _keeps_planar(pool, ctab, h, rs, v, p, w, s):
                ok += 1
    return ok


@njit(cache=True, inline="always")
def _next_join(pool, pmask, ctab, hdr, h, rs, v, dv, p, d, w, s, w_hi, multigraph, planar):
    """The first join of row ``h``'s ``(v, p)`` (``v`` of degree ``dv``) at or after port ``s`` of vertex
    ``w``, below vertex ``w_hi``: ``(w, s)`` of the next pending port a join block's enumeration takes,
    ``(-1, 0)`` if none (pass 1 counted the block's joins, so a kept child always has one).  The order is
    the candidates' within their block, as the reference engine ranks them: vertices ascending (those
    without a pending port skipped by the row's mask), then ports ascending."""
    while w < w_hi:
        mask = pmask[h, w // PBITS] >> (w % PBITS)
        if mask == 0:  # none in the rest of this word
            w = (w | (PBITS - 1)) + 1
            s = 0
            continue
        if mask & 1 == 0:
            while mask & 1 == 0:
                mask >>= 1
                w += 1
            s = 0
            continue  # (a stale bit past the model ends the loop)
        if _join_target(pool, pmask, ctab, hdr, h, rs, v, dv, w, d, multigraph):
            cw, ow = _rec(ctab, h, w, rs)
            while s < d:
                if (_open_port(pool, cw, ow, v, p, w, s)
                        and (not planar or _keeps_planar(pool, ctab, h, rs, v, p, w, s))):
                    return w, s
                s += 1
        w += 1
        s = 0
    return -1, 0


@njit(cache=True)
def _order(nb, b_x, b_y, b_weight, use_feat, order, tmp):
    """``order[:nb]``: the blocks stably sorted by weight, heaviest first (``tmp[:nb]``: working space).

    Without features a block's weight is a function of its ``(x, y)``, and a
    level's blocks span a few values of each: the distinct weights are sorted
    (equal floats from different pairs are one class, as in a stable sort) and
    the blocks placed by a counting sort, O(blocks) instead of a merge sort's
    O(blocks log blocks) — a merge sort of 2 000 blocks costs ~50 us, which was
    half a step at N = 1000."""
    for b in range(1, nb):  # already in order (a step of follows keeps its parents' order): nothing to sort
        if not b_weight[b] <= b_weight[b - 1]:  # (a NaN is left to the sort, as before)
            break
    else:
        for b in range(nb):
            order[b] = b
        return
    if nb <= 16:  # a handful (one row's): a stable insertion sort, nothing allocated
        for i in range(nb):
            b = i
            j = i
            while j > 0 and b_weight[order[j - 1]] < b_weight[b]:
                order[j] = order[j - 1]
                j -= 1
            order[j] = b
        return
    if not use_feat:
        xmin, xmax, ymin, ymax = b_x[0], b_x[0], b_y[0], b_y[0]
        for b in range(1, nb):
            xmin = min(xmin, b_x[b]); xmax = max(xmax, b_x[b])
            ymin = min(ymin, b_y[b]); ymax = max(ymax, b_y[b])
        X, Y = xmax - xmin + 1, ymax - ymin + 1
        if X * Y <= 4 * nb + 64:
            key_of = np.full(X * Y, -1, np.int64)
            kw = np.empty(nb)
            nk = 0
            for b in range(nb):
                k = (b_x[b] - xmin) * Y + (b_y[b] - ymin)
                if key_of[k] < 0:
                    key_of[k] = nk
                    kw[nk] = b_weight[b]
                    nk += 1
                tmp[b] = key_of[k]  # the block's key, then its class: its (x, y) read once
            korder = np.argsort(-kw[:nk], kind="mergesort")
            cls = np.empty(nk, np.int64)
            ncls = 0
            for i in range(nk):
                if i > 0 and kw[korder[i]] != kw[korder[i - 1]]:
                    ncls += 1
                cls[korder[i]] = ncls
            start = np.zeros(ncls + 2, np.int64)
            for b in range(nb):
                c = cls[tmp[b]]
                tmp[b] = c
                start[c + 1] += 1
            for i in range(ncls + 1):
                start[i + 1] += start[i]
            for b in range(nb):
                c = tmp[b]
                order[start[c]] = b
                start[c] += 1
            return
    order[:nb] = np.argsort(-b_weight[:nb], kind="mergesort")


@njit(cache=True)
def _select(nb, s64, bl_i, bl_f, held_smallest):
    """Pass 2: the block order and how many candidates to take from each; returns the total,
    and leaves in ``ip[IP_NEED]`` the chunks the kept children may make their own (two for a join
    or a new vertex, none for a follow: so a level of follows is one with ``need == 0``).
    DST's s is ``held_smallest`` (the smallest model held before the step) when
    it is >= 0, else the smallest surviving candidate."""
    ip, _ = _cut(s64, 0, (IP_SIZE,))
    bi, scr, fp, _wk, bf, _pair = _block_views(bl_i, bl_f, ip)
    order, take = scr[6], scr[7]
    b_kind, b_count, b_x, b_y = bi[1], bi[4], bi[5], bi[6]
    b_weight = bf[1]
    keep, n = ip[IP_KEEP], ip[IP_N]
    _order(nb, b_x, b_y, b_weight, ip[IP_FEAT] != 0, order, take)
    take[:nb] = 0
    limit_x = np.inf
    if keep == KEEP_DST:
        if held_smallest >= 0:
            smallest = float(held_smallest)
        else:
            smallest = np.inf
            for b in range(nb):
                if b_weight[b] > -np.inf and b_x[b] < smallest:
                    smallest = b_x[b]
        limit_x = fp[FP_GAMMA] * smallest + fp[FP_C]
    total = 0
    need = 0
    for i in range(nb):
        b = order[i]
        if b_weight[b] == -np.inf or b_x[b] > limit_x:
            continue
        k = b_count[b]
        if keep == KEEP_TOP_N:
            k = min(k, n - total)
            if k <= 0:
                break
        take[b] = k
        total += k
        if b_kind[b] != FOLLOW:
            need += 2 * k
    ip[IP_NEED] = need
    return total


@njit(cache=True)
def _assign_features(h, w, f, th, lam_w, pair_w, nv, new, cnt, fsum, fout, lam, plam, theta):
    """Add observation ``f`` to vertex ``w`` of row ``h`` (``nv`` vertices, ``w``
    among them; ``new``: a vertex just made); its new dispersions ``lam_w`` and
    ``pair_w[j]`` were computed in pass 1.

    Each other vertex's two smallest pair dispersions are updated for the one
    that changed, in O(1) unless the changed one held a minimum and grew (then
    that vertex's are found again, O(nv)); ``w``'s own from scratch."""
    m = f.shape[0]
    cnt[h, w] += 1
    for a in range(m):
        fsum[h, w, a] += f[a]
        for b in range(m):
            fout[h, w, a, b] += f[a] * f[b]
    lam[h, 0, w] = lam_w
    for j in range(nv):
        if j == w:
            continue
        o = np.inf if new else plam[h, j, w]  # a new vertex's column holds stale numbers
        n = pair_w[j]
        plam[h, w, j] = n
        plam[h, j, w] = n
        m1, m2 = lam[h, 1, j], lam[h, 2, j]
        if lam[h, 3, j] == w:  # w held j's minimum
            if n <= m2:
                lam[h, 1, j] = n
            else:
                _vertex_minima(plam, lam, h, nv, j)
        elif n < m1:
            lam[h, 2, j] = m1
            lam[h, 1, j] = n
            lam[h, 3, j] = w
        elif o > m2:
            if n < m2:
                lam[h, 2, j] = n
        elif n <= o:  # w may have held the second smallest: it is n now
            lam[h, 2, j] = n
        else:
            _vertex_minima(plam, lam, h, nv, j)
    _vertex_minima(plam, lam, h, nv, w)
    theta[h] = th


@njit(cache=True, inline="always")
def _copy_features(src, dst, x, cnt, fsum, fout, lam, plam, theta):
    """Row ``src``'s statistics of its ``x`` vertices into row ``dst``, as loops:
    numba's slice assignments walk a generic index nest (and check the
    operands for overlap), which made the ``x * x`` pair dispersions a fifth of
    a step with features; a plain inner loop is vectorised."""
    m = fsum.shape[2]
    for i in range(x):
        cnt[dst, i] = cnt[src, i]
        for a in range(m):
            fsum[dst, i, a] = fsum[src, i, a]
            for b in range(m):
                fout[dst, i, a, b] = fout[src, i, a, b]
        for j in range(x):
            plam[dst, i, j] = plam[src, i, j]
    for k in range(4):
        for i in range(x):
            lam[dst, k, i] = lam[src, k, i]
    theta[dst] = theta[src]


@njit(cache=True)
def _materialise(nb, s64, s32, pool, pmask, sf, bl_i, bl_f, f):
    """Pass 3: write the kept candidates, in rank order, into ``slots[1 - cur]``
    (the row of each); sets the held count, the copies and the widest model.
    Parents without kept children are left as they are: their rows are free,
    and their chunks garbage for the next sweep unless a kept row names them.

    The first kept child of each parent takes over the parent's row in place (a
    follow, three in four kept children, is then two integers instead of a row
    copy); its other children are copies in rows that no parent of a kept child
    uses, sharing the parent's chunks.  Pass 3a places every child and makes
    the copies; a follow, its parent's only candidate, is written there at once
    (no copy will read its parent's row).  Pass 3b then changes every other
    child row from its own contents (a copy's are its parent's; a parent is
    unchanged until its own child's turn), a shared chunk made the row's own
    before it is written.  A join's target is found there too, from the
    child's own row (:func:`_next_join`, going on from the child before it in
    its block: a block's children are consecutive), so each kept join
    block's pending vertices are read once, where they are written, and not
    also in pass 3a to place its children (at N = 100 000 that scan had been
    2.5 s of pass 3a's 5).  The caller has checked that the store has a row per
    kept candidate and two free chunks for each.  Helpers with many array
    arguments cost ~160 ns a call here when views counted references (see
    :mod:`.carve`), so the per-child work is written out in the loops or
    inlined.  From :data:`FAR` parents on,
    both passes prefetch the rows and chunks of the children ahead.

    Under top-N, pass 1 has written each follow's position already, while it
    had the row in cache (a random row's header here was a cache miss per
    follow at N = 100 000): a follow is its parent's only candidate, so if
    the policy drops it, the parent's row is dropped with it, and nothing
    reads it again.  A full or DST level may end over its cap instead, and
    must leave the parents as they were, so there this pass writes them.

    Tried and slower (N = 20 000, 12.4 s against 10.6 s): one pass, parent by
    parent, each parent's copies made and written while its row is in cache.
    """
    ip, slots, hdr, ctab, cm, cnt, fsum, fout, lam, plam, theta = _store_views(s64, s32, sf)
    bi, scr, _fp, _wk, bf, b_pair = _block_views(bl_i, bl_f, ip)
    r, d = ip[IP_R], ip[IP_D]
    multigraph, use_feat, planar = ip[IP_MULTI] != 0, ip[IP_FEAT] != 0, ip[IP_PLANAR] != 0
    top_n = ip[IP_KEEP] == KEEP_TOP_N
    cur = ip[IP_CUR]
    slot = slots[cur]
    new_slot = slots[1 - cur]
    H = ip[IP_H]
    b_par, b_kind, b_w, b_s, b_x = bi[0], bi[1], bi[2], bi[3], bi[5]
    b_theta, b_lam = bf[0], bf[2]
    busy, free, taken, c_b, c_w, c_s, order, take = scr[0], scr[1], scr[2], scr[3], scr[4], scr[5], scr[6], scr[7]
    rows = hdr.shape[0]
    rs = pool.shape[1] // CHUNK
    # whether a kept child is a join or a new vertex (those need chunks, see _select): a level of follows
    # has no pass 3b (at N = 100 000 more than half the steps, whose pass 3 had been a third of their time)
    writes = ip[IP_NEED] > 0
    copying = False  # whether a parent keeps two children or more (a parent's blocks are consecutive; a
    last = -1  # follow is its parent's only candidate, so a level of follows copies nothing)
    for b in range(nb if writes else 0):
        if take[b] > 0:
            if take[b] > 1 or b_par[b] == last:
                copying = True
            last = b_par[b]
    nfree = 0
    if copying:  # the rows no parent of a kept child holds, for the copies (a random write per parent)
        busy[:rows] = 0
        for b in range(nb):
            if take[b] > 0:
                busy[slot[b_par[b]]] = 1
        for q in range(rows - 1, -1, -1):  # popped from the end: rows in ascending order
            if busy[q] == 0:
                free[nfree] = q
                nfree += 1
    if writes:  # (a follow is its parent's only child: it takes no count)
        taken[:H] = 0
    out = 0
    copies = 0
    widest = 0
    far = H >= FAR
    far_joins = far and writes
    for i in range(nb):  # pass 3a: where each child goes; copies
        if far_joins and i + 2 * AHEAD < nb:  # the joins' parents ahead (see .prefetch)
            b2 = order[i + 2 * AHEAD]
            if take[b2] > 0 and b_kind[b2] == JOIN:
                _prefetch_row(hdr, ctab, pmask, slot[b_par[b2]])
        b = order[i]
        k = take[b]
        if k == 0:
            continue
        h = b_par[b]
        src = slot[h]
        kind = b_kind[b]
        if b_x[b] > widest:  # the block's vertex count is its children's
            widest = b_x[b]
        if kind == FOLLOW:  # its parent's one child: written now, in the parent's row, that no copy reads
            if not top_n:  # (a top-N step wrote its position when it scored it)
                hdr[src, H_PV] = b_w[b]
                hdr[src, H_PR] = b_s[b]
                cw, ow = _rec(ctab, src, b_w[b], rs)
                _load_rec(hdr, src, pool, cw, ow, rs)
            if use_feat:
                _assign_features(src, b_w[b], f, b_theta[b], b_lam[b], b_pair[b], hdr[src, H_NV], False, cnt, fsum,
                                 fout, lam, plam, theta)
            new_slot[out] = src
            c_b[out] = -1
            out += 1
            continue
        for _j in range(k):  # a join's targets are found in pass 3b, child by child (see there)
            if taken[h] == 0:
                taken[h] = 1
                dst = src
            else:
                nfree -= 1
                dst = free[nfree]
                copies += 1
                if far and nfree >= AHEAD:  # the row the copy AHEAD copies from now will write: a random
                    _prefetch_row(hdr, ctab, pmask, free[nfree - AHEAD])  # row, each line read before written
                x = hdr[src, H_NV]  # the parent's real vertices: a reused row's stale tail is never read
                for q in range(hdr.shape[1]):
                    hdr[dst, q] = hdr[src, q]
                for q in range((x + CHUNK - 1) >> 3):  # shared now: owned by neither row
                    c = ctab[src, q] & CHUNK_ID
                    ctab[src, q] = c
                    ctab[dst, q] = c
                for q in range((x + PBITS - 1) // PBITS):
                    pmask[dst, q] = pmask[src, q]
                if use_feat:
                    _copy_features(src, dst, x, cnt, fsum, fout, lam, plam, theta)
            new_slot[out] = dst
            c_b[out] = b
            out += 1
    for i in range(out if writes else 0):  # pass 3b: each join or new vertex from its row's own (its parent's) contents
        if far and i + 3 * AHEAD < out and c_b[i + 3 * AHEAD] >= 0:  # the rows, chunk tables and chunks of the
            prefetch(hdr, new_slot[i + 3 * AHEAD], 0)  # children ahead, a stage each (see .prefetch)
        if far and i + 2 * AHEAD < out and c_b[i + 2 * AHEAD] >= 0:
            h2 = new_slot[i + 2 * AHEAD]
            v2 = hdr[h2, H_PV]
            prefetch(ctab, h2, v2 >> 3)
            prefetch(pmask, h2, v2 // PBITS)
            if b_kind[c_b[i + 2 * AHEAD]] == JOIN:  # the row's mask and table, that its join's targets are found by
                _prefetch_tables(ctab, pmask, h2)  # (its header was a stage before)
            else:  # a new vertex's
                w2 = hdr[h2, H_NV]
                prefetch(ctab, h2, w2 >> 3)
                prefetch(pmask, h2, w2 // PBITS)
        if far and i + AHEAD < out and c_b[i + AHEAD] >= 0:
            h1 = new_slot[i + AHEAD]
            v1 = hdr[h1, H_PV]
            c1 = ctab[h1, v1 >> 3] & CHUNK_ID
            prefetch(pool, c1, 0)  # the whole chunk: a shared one is copied
            prefetch(pool, c1, pool.shape[1] - 1)
            b1 = c_b[i + AHEAD]
            if b_kind[b1] == JOIN:
                if c_b[i + AHEAD - 1] != b1:  # the first of its block's children: the chunks of the parent's
                    for q in range((hdr[h1, H_NV] + CHUNK - 1) >> 3):  # pending vertices (the others share them)
                        if (pmask[h1, q >> 2] >> ((q & 3) * CHUNK)) & 0xFF:
                            c1 = ctab[h1, q] & CHUNK_ID
                            prefetch(pool, c1, 0)
                            prefetch(pool, c1, pool.shape[1] - 1)
            else:
                w1 = hdr[h1, H_NV]  # the new vertex (at 8k: a fresh chunk)
                if w1 >> 3 != v1 >> 3 and w1 & 7 != 0:
                    c1 = ctab[h1, w1 >> 3] & CHUNK_ID
                    prefetch(pool, c1, 0)
                    prefetch(pool, c1, pool.shape[1] - 1)
            n1 = ip[IP_NFREE] - 1 - AHEAD  # a chunk the children ahead may be given (the stack's top)
            if n1 >= 0:
                prefetch(pool, cm[1, n1], 0)
                prefetch(pool, cm[1, n1], pool.shape[1] - 1)
        b = c_b[i]
        if b < 0:  # a follow, written in pass 3a
            continue
        h = new_slot[i]
        kind = b_kind[b]
        v = hdr[h, H_PV]
        dv = hdr[h, H_TPD + rs]
        p = _port(hdr[h, H_PR], r, dv)
        w, s = 0, 0
        if kind == JOIN:  # its target: the next after that of the child before it in its block, from its row's
            if i > 0 and c_b[i - 1] == b:  # own contents (the parent's, unchanged: a block's children are
                w, s = c_w[i - 1], c_s[i - 1] + 1  # consecutive, the one in the parent's row first, and a copy
            elif b_w[b] >= 0:  # shares the parent's chunks, made its own only when written)
                w = b_w[b]
            w, s = _next_join(pool, pmask, ctab, hdr, h, rs, v, dv, p, d, w, s,
                              hdr[h, H_NV] if b_w[b] < 0 else b_w[b] + 1, multigraph, planar)
            c_w[i] = w
            c_s[i] = s
        cv = _own(pool, ctab, cm, ip, h, v >> 3)
        ov = (v & 7) * rs
        if kind == NEW:
            x = hdr[h, H_NV]
            if (x & 7) == 0:  # the first vertex of a chunk: a fresh one
                ip[IP_NFREE] -= 1
                cx = cm[1, ip[IP_NFREE]]
                ctab[h, x >> 3] = cx | OWNED
            else:
                cx = _own(pool, ctab, cm, ip, h, x >> 3)
            ox = (x & 7) * rs
            pool[cx, ox] = d
            pool[cx, ox + 1] = v * STRIDE + p
            for q in range(1, d):
                pool[cx, ox + 1 + q] = PENDING
            for q in range(d, rs - 1):
                pool[cx, ox + 1 + q] = ABSENT
            pool[cv, ov + 1 + p] = x * STRIDE
            _mark(pool, pmask, h, cx, x, rs)
            _mark(pool, pmask, h, cv, v, rs)
            _load_rec(hdr, h, pool, cx, ox, rs)
            hdr[h, H_NV] = x + 1
            hdr[h, H_NP] += d - 2
            hdr[h, H_TPD + dv] -= 1
            hdr[h, H_TPD + d] += d - 1
            w = x
            s = 0
            if use_feat:
                cnt[h, x] = 0
                fsum[h, x] = 0.0
                fout[h, x] = 0.0
        else:
            cw = _own(pool, ctab, cm, ip, h, w >> 3)
            pool[cv, ov + 1 + p] = w * STRIDE + s
            pool[cw, (w & 7) * rs + 1 + s] = v * STRIDE + p
            _mark(pool, pmask, h, cv, v, rs)
            _mark(pool, pmask, h, cw, w, rs)
            _load_rec(hdr, h, pool, cw, (w & 7) * rs, rs)
            hdr[h, H_NP] -= 2
            hdr[h, H_TPD + dv] -= 1
            hdr[h, H_TPD + d] -= 1
        hdr[h, H_PV] = w
        hdr[h, H_PR] = s
        if use_feat:
            _assign_features(h, w, f, b_theta[b], b_lam[b], b_pair[b], hdr[h, H_NV], kind == NEW, cnt, fsum, fout,
                             lam, plam, theta)
    ip[IP_H] = out
    ip[IP_COPIES] = copies
    ip[IP_WIDEST] = widest
    ip[IP_CUR] = 1 - cur


@njit(cache=True, inline="always")
def _size(shape):
    """The number of entries of an array of ``shape``."""
    n = 1
    for k in shape:
        n *= k
    return n


@njit(cache=True, inline="always")
def _hdr_width(dcap):
    """Columns of ``hdr`` for degrees up to ``dcap``: the counts, ``tpd`` and the
    robot vertex's record (:func:`_load_rec`), rounded up to a 64-byte cache
    line (the store's int32 buffer starts on one, see :func:`_aligned`), so
    that reading a row's header is one line, not two half the time."""
    return (H_TPD + 2 * (dcap + 1) + 15) // 16 * 16


@njit(cache=True)
def _store_shapes(ip):
    """The shapes of the store's arrays, by buffer: ``slots`` (int64, after
    ``ip`` itself); ``hdr``, ``ctab``, ``cm``, ``cnt`` (int32); ``fsum``,
    ``fout``, ``lam``, ``plam``, ``theta`` (float64).  The one layout that the
    kernels and :class:`Store` read views by (:func:`_store_views`)."""
    rows, vcap, dcap, chunks, m = ip[IP_ROWS], ip[IP_VCAP], ip[IP_DCAP], ip[IP_CHUNKS], ip[IP_M]
    fr, fv, mm = (rows, vcap, m) if m else (1, 1, 1)
    return (((2, rows),),
            ((rows, _hdr_width(dcap)), (rows, vcap // CHUNK), (2, chunks), (fr, fv)),
            ((fr, fv, mm), (fr, fv, mm, mm), (fr, 4, fv), (fr, fv, fv), (fr,)))


@njit(cache=True, inline="always")
def _cut(buf, off, shape):
    """The array of ``shape`` at item ``off`` of ``buf`` (a view, :func:`~.carve.carve`), and the item after it;
    an ``IndexError`` if it would run past the buffer (the layout and the buffer disagree)."""
    end = off + _size(shape)
    if off < 0 or end > buf.shape[0]:
        raise IndexError("an array of the fast engine's store runs past its buffer")
    return carve(buf, off, shape), end


@njit(cache=True, inline="always")
def _store_views(s64, s32, sf):
    """``ip`` (the first :data:`IP_SIZE` of ``s64``) and the store's arrays as
    views of its three buffers.  Three buffers, not twelve arrays, because
    each array argument of a kernel call costs ~85 ns of numba's checks, a
    quarter of a step at N = 1; the views are carved (:mod:`.carve`), ~1 ns
    each where a slice and ``reshape`` were ~17."""
    ip, o = _cut(s64, 0, (IP_SIZE,))
    sh64, sh32, shf = _store_shapes(ip)
    slots, _ = _cut(s64, o, sh64[0])
    hdr, o = _cut(s32, 0, sh32[0])
    ctab, o = _cut(s32, o, sh32[1])
    cm, o = _cut(s32, o, sh32[2])
    cnt, _ = _cut(s32, o, sh32[3])
    fsum, o = _cut(sf, 0, shf[0])
    fout, o = _cut(sf, o, shf[1])
    lam, o = _cut(sf, o, shf[2])
    plam, o = _cut(sf, o, shf[3])
    theta, _ = _cut(sf, o, shf[4])
    return ip, slots, hdr, ctab, cm, cnt, fsum, fout, lam, plam, theta


@njit(cache=True)
def _block_shapes(ip):
    """The shapes of the blocks' arrays, by buffer: ``bi``, ``scr`` (int32);
    ``fp``, theta's working space ``wk``, ``bf``, ``b_pair`` (float64)."""
    size, width, scratch, m = ip[IP_BSIZE], ip[IP_BWIDTH], ip[IP_SCRATCH], ip[IP_M]
    pr = size if m else 1
    return (((7, size), (8, scratch)),
            ((FP_SIZE,), (1 + width + 2 * m + 3 * m * m,), (3, size), (pr, width)))


@njit(cache=True, inline="always")
def _block_views(bl_i, bl_f, ip):
    """The blocks' arrays as views of their two buffers (see :func:`_store_views`)."""
    shi, shf = _block_shapes(ip)
    bi, o = _cut(bl_i, 0, shi[0])
    scr, _ = _cut(bl_i, o, shi[1])
    fp, o = _cut(bl_f, 0, shf[0])
    wk, o = _cut(bl_f, o, shf[1])
    bf, o = _cut(bl_f, o, shf[2])
    b_pair, _ = _cut(bl_f, o, shf[3])
    return bi, scr, fp, wk, bf, b_pair


@njit(cache=True)
def _step(s64, s32, pool, pmask, sf, bl_i, bl_f, f):
    """One observation (see :func:`_step_in`) from the store's and the blocks' buffers.

    The buffers are borrowed (:mod:`.carve`) and handed to the passes, which
    carve their own views: eight borrowed buffers are cheaper to pass to a
    compiled function than the twenty arrays cut from them (each a struct of
    up to eleven words, with a reference count to check): a compiled step at
    N = 1 went from 0.80 to 0.60 us.  Inlining the passes instead made it
    0.33 us but doubled the kernels' compile (~75 s to ~155 s of CPU)."""
    return _step_in(borrow(s64), borrow(s32), borrow(pool), borrow(pmask), borrow(sf), borrow(bl_i), borrow(bl_f),
                    borrow(f))


@njit(cache=True, inline="always")
def _step_in(s64, s32, pool, pmask, sf, bl_i, bl_f, f):
    """One observation (``ip[IP_R]``, ``ip[IP_D]``, features ``f``) in one call:
    score (pass 1), select (pass 2) and materialise (pass 3).  Returns
    ``DONE``; ``WIDEN`` before scoring when the layout cannot take the step
    (a model about to outgrow the width, a degree over the records', block or
    scratch arrays too small); ``ROOM`` after selecting when the store lacks
    rows or chunks for the kept candidates, after a sweep (:func:`_sweep`)
    if chunks were short (``ip[IP_PHASE]`` is then 1: the next call only
    materialises); ``OVER_CAP`` when a full or DST level is over
    ``cap``; ``COMPACT`` after a step that left the store far larger than the
    held set (Python shrinks it).  The counts are left in ``ip``."""
    ip, slots, hdr, ctab, _cm, _cnt, _fsum, _fout, _lam, _plam, _theta = _store_views(s64, s32, sf)
    bi, scr, _fp, _wk, _bf, b_pair = _block_views(bl_i, bl_f, ip)
    H = ip[IP_H]
    use_feat = ip[IP_FEAT] != 0
    vcap = ctab.shape[1] * CHUNK
    if ip[IP_PHASE] == 0:
        maxb = H * ((vcap + 1) if use_feat else 2)
        if (ip[IP_WIDEST] + 1 > vcap or ip[IP_D] > pool.shape[1] // CHUNK - 1 or maxb > bi.shape[1]
                or max(maxb, hdr.shape[0]) > scr.shape[1] or (use_feat and vcap + 1 > b_pair.shape[1])):
            return WIDEN
        slot = slots[ip[IP_CUR]]
        held_smallest = -1
        if ip[IP_KEEP] == KEEP_DST and ip[IP_DSTHELD] != 0 and H > 0:
            held_smallest = hdr[slot[0], H_NV]
            for h in range(1, H):
                held_smallest = min(held_smallest, hdr[slot[h], H_NV])
        nb = _count_blocks(s64, s32, pool, pmask, sf, bl_i, bl_f, f)
        take = scr[7]
        total = _select(nb, s64, bl_i, bl_f, held_smallest)
        ip[IP_TOTAL], ip[IP_NB] = total, nb
        if ip[IP_KEEP] != KEEP_TOP_N and total > ip[IP_CAP]:
            return OVER_CAP
        if ip[IP_NEED] > ip[IP_NFREE]:  # the chunks no kept parent names back on the free stack (the store
            # grows only if that is still too few: when it would have with counted chunks)
            kept = scr[0]
            kept[:H] = 0
            for b in range(nb):
                if take[b] > 0:
                    kept[bi[0, b]] = 1
            _sweep(s64, s32, sf, bl_i, bl_f)
    total, nb = ip[IP_TOTAL], ip[IP_NB]
    if total > hdr.shape[0] or ip[IP_NEED] > ip[IP_NFREE]:
        ip[IP_PHASE] = 1
        return ROOM
    ip[IP_PHASE] = 0
    _materialise(nb, s64, s32, pool, pmask, sf, bl_i, bl_f, f)
    ip[IP_STEP] += 1
    if ip[IP_STEP] % OVERSIZED_STEPS == 0:  # garbage counts as live until a sweep: one every so often keeps
        kept = scr[0]  # the test below true, so the chunks follow the held set down as they did when counted
        kept[: ip[IP_H]] = 1
        _sweep(s64, s32, sf, bl_i, bl_f)
    width = ((ip[IP_WIDEST] + 5 + 7) // 8) * 8  # the widest model, room for its next vertex, rounded
    chunks = pool.shape[0]
    live = chunks - ip[IP_NFREE]
    rows_sized = total if ip[IP_KEEP] != KEEP_TOP_N else ip[IP_N]  # what the rows are for: a top-N store keeps N
    if vcap > 2 * width or hdr.shape[0] > 4 * max(rows_sized, 64) or chunks > 4 * max(live + ip[IP_NEED], 256):
        ip[IP_OVERSIZED] += 1
    else:
        ip[IP_OVERSIZED] = 0
    if ip[IP_OVERSIZED] >= OVERSIZED_STEPS:
        ip[IP_OVERSIZED] = 0
        return COMPACT
    return DONE


@njit(cache=True)
def _replay(s64, s32, pool, pmask, sf, bl_i, bl_f, feats, actions, degrees, sizes, cands, pruned):
    """Steps ``ip[IP_STEP]`` onwards of a whole log in one call: observation
    ``t + 1`` is ``degrees[t + 1]``, ``feats[t + 1]`` after action
    ``actions[t]``.  Fills ``sizes[t + 1]``, ``cands[t + 1]`` and ``pruned[t + 1]``; returns as
    :func:`_step` does whenever Python must act (``DONE`` at the end of the log
    or when the set has died out)."""
    s64, s32, pool, pmask, sf, bl_i, bl_f = (borrow(s64), borrow(s32), borrow(pool), borrow(pmask), borrow(sf),
                                             borrow(bl_i), borrow(bl_f))
    feats = borrow(feats)
    ip, _ = _cut(s64, 0, (IP_SIZE,))
    while ip[IP_STEP] < actions.shape[0]:
        t = ip[IP_STEP]
        if ip[IP_H] == 0:
            return DONE
        ip[IP_R] = actions[t]
        ip[IP_D] = degrees[t + 1]
        status = _step_in(s64, s32, pool, pmask, sf, bl_i, bl_f, feats[t + 1])
        if ip[IP_STEP] > t:
            sizes[t + 1] = ip[IP_H]
            cands[t + 1] = ip[IP_NCAND]
            pruned[t + 1] = ip[IP_PRUNED]
        if status != DONE:
            return status
    return DONE


def _round_up(x: int, k: int = 8) -> int:
    return (x + k - 1) // k * k


def _aligned(n: int, dtype: type, line: int = 64) -> np.ndarray:
    """``n`` zeros of ``dtype`` starting on a ``line``-byte boundary (numpy aligns to 16 bytes): the headers'
    rows are cache lines only if the buffer starts on one."""
    size = np.dtype(dtype).itemsize
    buf = np.zeros(n + line // size, dtype)
    k = (-buf.ctypes.data % line) // size
    return buf[k : k + n]


def _words(vcap: int) -> int:
    """Words of a pending mask for ``vcap`` vertices."""
    return (vcap + PBITS - 1) // PBITS


class Store:
    """The held hypotheses as rows of arrays, kept from step to step.

    ``slot[i]`` is the row of the hypothesis ranked ``i`` (rank order is not
    row order: children take over their parents' rows).  Rows and chunks are
    allocated once and grown geometrically; rows not in ``slot`` are free.
    ``rows`` rows of room for models of ``vcap`` vertices (a multiple of
    :data:`CHUNK`) of degree up to ``dcap``, ``chunks`` chunks.
    """

    def __init__(self, rows: int, vcap: int, dcap: int, m: int, chunks: int, sf: np.ndarray | None = None) -> None:
        """``sf``: the feature statistics' buffer of a store of the same rows, width and ``m``, taken over as
        it is (a store that grows only chunks or degrees need not copy tens of megabytes of pair dispersions)."""
        self.vcap, self.dcap, self.m = vcap, dcap, m
        pdt = np.int16 if vcap * STRIDE < np.iinfo(np.int16).max else np.int32
        self.pmask = np.zeros((rows, _words(vcap)), np.uint32)
        self.pool = np.full((chunks, CHUNK * (dcap + 1)), ABSENT, pdt)  # eight vertex records
        ip = np.zeros(IP_SIZE, np.int64)
        ip[IP_ROWS], ip[IP_VCAP], ip[IP_DCAP], ip[IP_CHUNKS], ip[IP_M] = rows, vcap, dcap, chunks, m
        sh64, sh32, shf = _store_shapes(ip)
        self.s64 = np.zeros(IP_SIZE + sum(_count(s) for s in sh64), np.int64)
        self.s32 = _aligned(sum(_count(s) for s in sh32), np.int32)
        size = sum(_count(s) for s in shf)
        assert sf is None or sf.shape == (size,), "a features buffer of another layout"
        self.sf = np.zeros(size) if sf is None else sf
        self.s64[:IP_SIZE] = ip
        #: ``ip``: the engine's state (held count, current slots, free chunks...) and the layout
        self.ip = self.s64[:IP_SIZE]
        (self.slots,) = _cut_all(self.s64[IP_SIZE:], sh64)
        self.hdr, self.ctab, self.cm, self.cnt = _cut_all(self.s32, sh32)
        self.fsum, self.fout, self.lam, self.plam, self.theta = _cut_all(self.sf, shf)
        # per vertex ``lam``: dispersion, two smallest pair dispersions, the argmin
        self.cm[1] = np.arange(chunks)[::-1]  # every chunk free, the lowest popped first
        if sf is None:
            self.theta[:] = 1.0
        self._count_bytes()

    @property
    def slot(self) -> np.ndarray:
        """The rows of the held hypotheses, in rank order."""
        return self.slots[self.ip[IP_CUR], : self.ip[IP_H]]

    @property
    def rows(self) -> int:
        return int(self.hdr.shape[0])

    @property
    def chunks(self) -> int:
        return int(self.pool.shape[0])

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The store's buffers in the kernels' argument order."""
        return self.s64, self.s32, self.pool, self.pmask, self.sf

    def nbytes(self) -> int:
        return self._nbytes

    def _count_bytes(self) -> None:
        self._nbytes = sum(a.nbytes for a in self.arrays())  # the arrays' sizes are fixed: counted once

    def records(self, h: int, nv: int) -> np.ndarray:
        """Row ``h``'s first ``nv`` vertex records (degree, then the ports), gathered from its chunks."""
        k = (nv + CHUNK - 1) // CHUNK
        return self.pool[self.ctab[h, :k] & CHUNK_ID, : CHUNK * (self.dcap + 1)].reshape(k * CHUNK, self.dcap + 1)[:nv]

    def named(self, held: np.ndarray) -> np.ndarray:
        """The chunks that the rows ``held`` name, ascending (the live ones: the
        others are free or garbage that the next sweep gives back)."""
        k = (self.hdr[held, H_NV].astype(np.int64) + CHUNK - 1) // CHUNK
        ids = self.ctab[held] & CHUNK_ID
        return np.unique(ids[np.arange(ids.shape[1]) < k[:, None]])

    def _grown_free(self, chunks: int) -> np.ndarray:
        """The free stack of a copy of ``chunks`` chunks that keeps every chunk
        where it was: the new ones (popped first), then this store's stack."""
        return np.concatenate([np.arange(chunks - 1, self.chunks - 1, -1), self.cm[1, : self.ip[IP_NFREE]]])

    def resized(self, rows: int, vcap: int, dcap: int, held: np.ndarray, compact: bool,
                chunks: int | None = None) -> tuple["Store", int]:
        """A copy with ``rows`` rows of room for ``vcap`` vertices of degree up
        to ``dcap`` and ``chunks`` chunks (default: as many); returns it and its
        free chunk count.  ``held``: the rows in rank order.  ``compact``: the
        held rows only, gathered in rank order (``rows`` may be as few as the
        held ones), and the live chunks only (those the held rows name),
        renumbered, with room for a quarter more; else every row and chunk
        where it was."""
        n = len(held) if compact else self.rows
        src = held if compact else slice(None)
        ov, od = min(self.vcap, vcap), self.dcap
        same_rows = not compact and rows == self.rows and vcap == self.vcap  # the features' buffer taken over
        sf = self.sf if same_rows else None
        if compact or dcap != od:
            live = self.named(held) if compact else np.arange(self.chunks)
            if compact:  # the free stack does not hold the garbage since the last sweep: the named ones are live
                chunks = max(chunks or 0, len(live) + len(live) // 4 + 2)
            else:
                chunks = max(chunks or self.chunks, self.chunks)
            new = Store(rows, vcap, dcap, self.m, chunks, sf)
            renumber = np.zeros(self.chunks, np.int32)
            renumber[live] = np.arange(len(live), dtype=np.int32)
            ids = self.ctab[src, : ov // CHUNK]
            new.ctab[:n, : ov // CHUNK] = renumber[ids & CHUNK_ID] | (ids & OWNED)
            recs = np.full((len(live), CHUNK, dcap + 1), ABSENT, new.pool.dtype)
            recs[:, :, : od + 1] = self.pool[live, : CHUNK * (od + 1)].reshape(len(live), CHUNK, od + 1)
            new.pool[: len(live), : CHUNK * (dcap + 1)] = recs.reshape(len(live), CHUNK * (dcap + 1))
            new_free = np.arange(chunks - 1, len(live) - 1, -1) if compact else self._grown_free(chunks)
        else:  # growth in place: every row and chunk where it was
            chunks = max(chunks or self.chunks, self.chunks)
            new = Store(rows, vcap, dcap, self.m, chunks, sf)
            new.ctab[:n, : ov // CHUNK] = self.ctab[:, : ov // CHUNK]
            new.pool[: self.chunks] = self.pool
            new_free = self._grown_free(chunks)
        new.hdr[:n, : H_TPD + od + 1] = self.hdr[src, : H_TPD + od + 1]  # counts and tpd
        nr, orr = H_TPD + dcap + 1, H_TPD + od + 1  # the robot's records, ports past the old degrees absent
        new.hdr[:n, nr : nr + od + 1] = self.hdr[src, orr : orr + od + 1]
        new.hdr[:n, nr + od + 1 : nr + dcap + 1] = ABSENT
        new.pmask[:n, : _words(ov)] = self.pmask[src, : _words(ov)]
        new.cm[1, : len(new_free)] = new_free
        if self.m:
            new.cnt[:n, :ov] = self.cnt[src, :ov]
        if self.m and sf is None:
            new.fsum[:n, :ov] = self.fsum[src, :ov]
            new.fout[:n, :ov] = self.fout[src, :ov]
            new.lam[:n, :, :ov] = self.lam[src, :, :ov]
            new.plam[:n, :ov, :ov] = self.plam[src, :ov, :ov]
            new.theta[:n] = self.theta[src]
        return new, len(new_free)


class _Blocks:
    """Pass 1's block arrays and pass 3's scratch rows, kept and grown
    geometrically (not allocated per step), in two buffers (see
    :func:`_block_shapes`) whose sizes live in the engine's ``ip``: ``bi``
    rows are parent, kind, w, s, count, x, y; ``bf`` rows theta, weight, the
    block's new dispersion; ``b_pair`` its new pair dispersions (features
    only); ``scr`` rows busy, free, taken, child block, w, s, order, take; the
    policy's real settings ``fp`` and theta's working space travel with them."""

    def __init__(self, fp: np.ndarray, m: int) -> None:
        self.size, self.width, self.feat, self.scratch, self.m = 0, 0, False, 0, m
        self.fp = fp
        self.i = np.empty(0, np.int32)  # int32: at N = 100 000 a step writes and reads back ~100 000 blocks
        self.f = np.empty(0)
        self.views: tuple[np.ndarray, ...] | None = None  #: bi, scr, fp, wk, bf, b_pair

    def ensure(self, ip: np.ndarray, size: int, width: int, feat: bool, scratch: int) -> None:
        """Room for ``size`` blocks of ``width`` pair dispersions and ``scratch``
        scratch entries; the layout written to ``ip``."""
        grow = size > self.size or (feat and width > self.width) or feat != self.feat
        if grow:
            size = max(size, 2 * self.size, 64) if size > self.size else self.size
            width = max(width, self.width) if feat else 1  # the store's width, itself grown geometrically
            self.size, self.width, self.feat = size, width, feat
        scratch = max(scratch, self.size)
        more = scratch > self.scratch
        if more:
            self.scratch = max(scratch, self.scratch + self.scratch // 8)
        ip[IP_BSIZE], ip[IP_BWIDTH], ip[IP_SCRATCH], ip[IP_M] = self.size, self.width, self.scratch, self.m
        if grow or more:
            old = self.views
            shi, shf = _block_shapes(ip)
            self.i = np.empty(sum(_count(s) for s in shi), np.int32)
            self.f = np.empty(sum(_count(s) for s in shf))
            self.views = bi, scr, fp, _, bf, pair = (*_cut_all(self.i, shi), *_cut_all(self.f, shf))
            fp[:] = self.fp
            if old is not None:  # kept: a step that asked for room resumes from its order and take
                scr[:, : old[1].shape[1]] = old[1]
                if not grow:
                    bi[:], bf[:], pair[:] = old[0], old[4], old[5]


def _count(shape: tuple[int, ...]) -> int:
    """The number of entries of an array of ``shape``."""
    return int(np.prod(shape, dtype=np.int64))


def _cut_all(buf: np.ndarray, shapes: tuple[tuple[int, ...], ...]) -> list[np.ndarray]:
    """``buf`` cut into consecutive arrays of ``shapes``, as the kernels cut it (:func:`_store_views`), for
    Python: numpy views, which keep ``buf`` alive (the kernels' carved ones do not)."""
    out, o = [], 0
    for shape in shapes:
        n = _count(shape)
        out.append(buf[o : o + n].reshape(shape))
        o += n
    return out


class FastEngine:
    """Same interface and results as :class:`~topobench.mapping.reference.ReferenceEngine`."""

    def __init__(self, policy: Policy, degree: int, features: np.ndarray | None) -> None:
        self.policy = policy
        self._top_n = policy.keep == KEEP_TOP_N  #: a top-N store keeps its rows, at most N (see _room)
        self._check_degree(degree)
        m = 0 if features is None or not policy.use_features else int(features.shape[0])
        st = Store(1, CHUNK, max(degree, 2), m, 64)
        rec = np.full(st.dcap + 1, ABSENT, st.pool.dtype)
        rec[0] = degree
        rec[1 : degree + 1] = PENDING
        st.pool[0, : st.dcap + 1] = rec
        st.pmask[0, 0] = 1
        st.ctab[0, 0] = OWNED  # chunk 0, the root's
        st.hdr[0, H_NV], st.hdr[0, H_NP], st.hdr[0, H_TPD + degree] = 1, degree, degree
        st.hdr[0, H_TPD + st.dcap + 1 : H_TPD + 2 * (st.dcap + 1)] = rec  # the robot's record (see _load_rec)
        if m:
            f = np.asarray(features, dtype=float)
            st.cnt[0, 0] = 1
            st.fsum[0, 0] = f
            st.fout[0, 0] = np.outer(f, f)
            st.lam[0, :, 0] = dispersion(1, st.fsum[0, 0], st.fout[0, 0], policy.norm), np.inf, np.inf, -1
            st.theta[0] = 1.0
        self.store = st
        p = policy
        self._blocks = _Blocks(np.array([p.w1, p.w2, p.omega, p.gamma, p.c]), m)
        self._no_features = np.zeros(max(m, 1))
        ip = st.ip
        ip[IP_MULTI], ip[IP_FEAT], ip[IP_KEEP], ip[IP_N] = p.multigraph, bool(m), p.keep, p.n
        ip[IP_DSTHELD], ip[IP_CAP], ip[IP_NORM], ip[IP_PLANAR] = p.dst_smallest == "held", p.cap, p.norm, p.planar
        ip[IP_H], ip[IP_NFREE], ip[IP_WIDEST] = 1, st.chunks - 1, 1
        st.cm[1, : st.chunks - 1] = np.arange(st.chunks - 1, 0, -1)  # chunk 0 is the root's
        self._bind(ip)
        self._args: tuple[np.ndarray, ...] = ()
        #: the largest the store has been (it changes size only when it is replaced)
        self.peak_nbytes = st.nbytes()
        self._room(0)

    @staticmethod
    def _check_degree(d: int) -> None:
        if d > MAX_DEGREE:
            raise TopobenchError(f"degree {d} is over the fast engine's limit of {MAX_DEGREE}; use engine=reference")

    @property
    def copies(self) -> int:
        """Rows the last step copied (its other kept children took over their parents' rows)."""
        return int(self._ip[IP_COPIES])

    @property
    def slot(self) -> np.ndarray:
        return self.store.slot

    @property
    def planar_pruned(self) -> int:
        """Join candidates the last step dropped for raising the genus (``planar``)."""
        return int(self._ip[IP_PRUNED])

    def _room(self, status: int, degree: int = 0) -> None:
        """Make what the kernel asked for (``status``) and refresh its arguments.
        Geometric growth by an eighth: amortised O(1) per row, little slack at the peak."""
        ip, st = self._ip, self.store
        H = int(ip[IP_H])
        if status == WIDEN:
            need_v = int(ip[IP_WIDEST]) + 1
            vcap = st.vcap
            if need_v > vcap:  # wider by a quarter: models grow a vertex at a time (a width costs a row
                vcap = max(_round_up(vcap + vcap // 4), _round_up(need_v + 4))  # 5 bits a vertex)
            dcap = max(st.dcap, degree)
            if vcap != st.vcap or dcap != st.dcap:
                self._resize(st.rows, vcap, dcap, compact=False)
        elif status == ROOM:
            total = int(ip[IP_TOTAL])
            rows = st.rows
            if total > rows:  # a top-N set never needs more than N rows: there, doubled (few resizes as it fills)
                rows = max(total, min(self.policy.n, 2 * rows) if self._top_n else rows + rows // 8)
            chunks, need, nfree = st.chunks, int(ip[IP_NEED]), int(ip[IP_NFREE])
            if need > nfree:
                chunks = max(chunks + chunks // 4, chunks + need - nfree)
            self._resize(rows, st.vcap, st.dcap, compact=False, chunks=chunks)
        elif status == COMPACT:
            # Give memory back when the held set has been far smaller than the
            # store for OVERSIZED_STEPS steps: rows (fewer than a quarter are
            # held), width (the widest held model fills less than half a row) or
            # chunks (fewer than a quarter live), so memory follows the models
            # held as the set changes; the margins and the delay keep a set whose
            # size swings from step to step (top-N levels do) from being copied
            # back and forth.  A top-N store keeps its rows, at most N: its set
            # collapses and fills again within tens of steps, and with features a
            # row is kilobytes of pair dispersions to copy each time it regrows.
            width = _round_up(int(ip[IP_WIDEST]) + 5)
            vcap = width if st.vcap > 2 * width else st.vcap
            rows = st.rows if self._top_n else max(H + H // 4, 1)
            self._resize(rows, vcap, st.dcap, compact=True)  # chunks: those the held rows name, and a quarter
        st = self.store
        use_feat = bool(st.m)
        maxb = H * ((st.vcap + 1) if use_feat else 2)
        bl = self._blocks
        bl.ensure(self._ip, maxb, st.vcap + 1, use_feat, max(maxb, st.rows))
        self._args = (*st.arrays(), bl.i, bl.f)
        self._step_args = (*self._args, self._no_features)  # a step without features
        self._step_fn = entry_point(_step, self._step_args)  # its types fixed: no dispatch (see .jit)

    def _collect(self) -> None:
        """Sweep now (:func:`_sweep`): every chunk that no held row names goes back
        on the free stack.  The kernels sweep when the stack runs short; the
        tests call this to check that a sweep loses nothing named and keeps
        nothing else."""
        H = int(self._ip[IP_H])
        self._blocks.views[1][0, :H] = 1  # every held row counts as kept
        _sweep(self.store.s64, self.store.s32, self.store.sf, self._blocks.i, self._blocks.f)

    def _bind(self, ip: np.ndarray) -> None:
        """Take ``ip`` (a new store's) as the engine's state, and a ``memoryview`` of it, through which
        ``step`` reads and writes items from Python at a third of a numpy item's cost."""
        self._ip = ip
        self._ipv = memoryview(ip)

    def _resize(self, rows: int, vcap: int, dcap: int, compact: bool, chunks: int | None = None) -> None:
        old = self._ip
        held = self.slot.copy()
        self.store, nfree = self.store.resized(rows, vcap, dcap, held, compact, chunks)
        self.peak_nbytes = max(self.peak_nbytes, self.store.nbytes())
        ip = self.store.ip  # the state carried over, the new store's layout kept
        self._bind(ip)
        layout = ip[IP_ROWS : IP_M + 1].copy()
        ip[:] = old
        ip[IP_ROWS : IP_M + 1] = layout
        self.store.slots[0, : len(held)] = np.arange(len(held)) if compact else held  # compact: gathered in rank order
        ip[IP_CUR] = 0
        ip[IP_NFREE] = nfree

    def _run(self, kernel: Any, *extra: np.ndarray, degree: int, status: int | None = None) -> None:
        """Call ``kernel`` until it is done, making room whenever it asks
        (``status``: what a first call, made by the caller, returned)."""
        while True:
            if status is None:
                status = kernel(*self._args, *extra)
            if status == DONE:
                return
            if status == OVER_CAP:
                raise TreeTooLargeError(
                    f"the tree level holds {int(self._ip[IP_TOTAL])} hypotheses, over the cap of "
                    f"{self.policy.cap}; raise cap or use the hma manager with a bounded n"
                )
            if status == COMPACT:
                self._room(COMPACT)
                if kernel is _step:
                    return
                status = None
                continue
            self._room(status, degree)
            status = None

    def step(self, r: int, d: int, f: np.ndarray | None) -> int:
        if d > MAX_DEGREE:
            self._check_degree(d)
        ipv = self._ipv
        ipv[IP_R] = r
        ipv[IP_D] = d
        if f is None or not self.store.m:  # the common case, without building the arguments again
            status = self._step_fn(*self._step_args)
            if status != DONE:
                self._run(_step, self._no_features, degree=d, status=status)
        else:
            self._run(_step, np.asarray(f, dtype=float), degree=d)
        return self._ipv[IP_NCAND]  # (the store, and with it ip, may have been replaced)

    def replay(self, actions: list[int], degrees: list[int], features: np.ndarray | None
               ) -> tuple[list[int], list[int], list[int]]:
        """Every step of a log in one compiled call (more only when the store
        must grow): observation ``t + 1`` is ``degrees[t + 1]`` (and
        ``features[t + 1]``) after ``actions[t]``; ``degrees[0]`` was the
        engine's first.  Returns (level sizes, candidate counts, joins dropped
        for the genus) as :func:`~topobench.mapping.managers.replay` does,
        zeros after a die-out."""
        for d in degrees:
            self._check_degree(int(d))
        T = len(actions)
        acts = np.asarray(actions, np.int64).reshape(T)
        degs = np.asarray(degrees, np.int64).reshape(T + 1)
        if features is None or not self.store.m:
            feats = np.zeros((T + 1, max(self.store.m, 1)))
        else:
            feats = np.ascontiguousarray(features, dtype=float).reshape(T + 1, self.store.m)
        sizes = np.zeros(T + 1, np.int64)
        cands = np.zeros(T + 1, np.int64)
        pruned = np.zeros(T + 1, np.int64)
        sizes[0] = cands[0] = 1
        self._ip[IP_STEP] = 0
        self._run(_replay, feats, acts, degs, sizes, cands, pruned, degree=int(degs.max()))
        return sizes.tolist(), cands.tolist(), pruned.tolist()

    def __len__(self) -> int:
        return self._ipv[IP_H]

    def nbytes(self) -> int:
        return self.store.nbytes()

    def held(self, field: str) -> np.ndarray:
        """``field`` (nv, npend, posv or posr) of the held hypotheses, in rank order."""
        return self.store.hdr[self.slot, _COLUMNS[field]]

    def rank_of(self, hyp: dict) -> int | None:
        """1-based rank of the hypothesis equal to ``hyp`` (export format), or None.
        Hypotheses are pre-filtered on their counts and position so only a few are exported."""
        from ..harness.lineage import same_map

        v, r = hyp["position"]
        cand = np.flatnonzero((self.held("nv") == hyp["vertices"]) & (self.held("npend") == hyp["pending"])
                              & (self.held("posv") == v) & (self.held("posr") == r))
        for h in cand:
            if same_map(hyp, self.export_rank(int(h))):
                return int(h) + 1
        return None

    def has_closed(self) -> bool:
        return bool((self.held("npend") == 0).any())

    def export(self, limit: int | None = None) -> list[dict]:
        n = len(self) if limit is None else min(limit, len(self))
        return [self.export_rank(i) for i in range(n)]

    def export_rank(self, rank: int) -> dict:
        """The hypothesis ranked ``rank`` (0-based) in the reference engine's export format
        (see ``reference.export_hyp``)."""
        st = self.store
        h = int(self.slot[rank])
        nv = int(st.hdr[h, H_NV])
        recs = st.records(h, nv).tolist()  # Python ints at once: indexing the array per port cost ~20x
        degrees = [r[0] for r in recs]
        edges, pending = [], []
        for v, r in enumerate(recs):
            for p in range(r[0]):
                e = r[1 + p]
                if e == PENDING:
                    pending.append([v, p])
                elif e >= 0:
                    w, s = divmod(e, STRIDE)
                    if (v, p) <= (w, s):
                        edges.append([v, p, w, s])
        edges.sort()
        return {
            "vertices": nv, "pending": len(pending), "closed": not pending, "degrees": degrees, "edges": edges,
            "pending_ports": pending, "position": [int(st.hdr[h, H_PV]), int(st.hdr[h, H_PR])],
            "theta": float(st.theta[h]) if st.m else None,
        }


_COLUMNS = {"nv": H_NV, "npend": H_NP, "posv": H_PV, "posr": H_PR}

__all__ = ["FastEngine", "KEEP_TOP_N", "Store"]


def _exercise_kernels() -> None:
    """Call the kernels with every argument type a trial passes them (features
    off and on; the policies differ only in values), so all are compiled before
    anything is timed — a test checks that trials add no new signature."""
    noisy = np.random.default_rng(0).normal(size=(5, 2))  # feature vectors as a trial observes them
    for use_features in (False, True):
        pol = Policy(keep=KEEP_TOP_N, n=4, use_features=use_features)
        engine = FastEngine(pol, 2, noisy[0])
        for f in noisy[1:]:  # round a cycle (r = 1): new vertices, then a join and a follow; the store grows
            engine.step(1, 2, f)
        FastEngine(pol, 2, noisy[0]).replay([1] * 4, [2] * 5, noisy)


#: the kernels called from Python (the layouts by :class:`Store` and :class:`_Blocks`); the others are
#: compiled as part of them
ENTRY_KERNELS = (_step, _replay, _store_shapes, _block_shapes)

from .jit import ensure_compiled  # noqa: E402 - needs the kernels above

ensure_compiled(ENTRY_KERNELS, _exercise_kernels)
