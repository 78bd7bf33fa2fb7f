"""The fast engine: all hypotheses as rows of numpy arrays, numba loops.

Row ``h`` of the store is one hypothesis; ``slot[i]`` is the row of the one
ranked ``i`` (rows persist from step to step, so rank order is not row order):

* ``nv[h]``, ``npend[h]`` — vertex and pending-gateway counts;
* ``posv[h]``, ``posr[h]`` — the robot's vertex and reference port;
* ``deg[h, v]`` — vertex degrees;
* ``part[h, v, p]`` — the port joined to ``(v, p)`` encoded ``w * STRIDE + s``,
  ``PENDING`` (-1) for a pending gateway, ``ABSENT`` (-2) past the degree
  (a reused row may hold stale entries past ``nv``: nothing reads them);
* ``tpd[h, k]`` — pending gateways at vertices of degree ``k``, so the number
  of join candidates of a row costs O(degree^2), not a pass over the model;
* with features: per-vertex ``cnt``, ``fsum``, ``fout`` (count, sum, sum of
  outer products), cached dispersions ``lam[h, i]`` and ``plam[h, i, j]``, and
  ``theta[h]``.

A level is expanded in three passes.  *Count*: each parent yields a few
*blocks* of candidates that share a score — the joined edge (one child), the
joins to existing vertices (without features all share ``(x, y - 2)``, so one
block per parent; with features one block per target vertex, since theta
depends only on which vertex the new observation is assigned to), and the new
vertex.  *Select*: blocks are stably sorted by weight and the policy takes
candidates from the front.  *Materialise*: only the kept candidates are
written, enumerated in candidate order within their block, each parent's first
one in the parent's own row.  The kept set and its order equal the reference
engine's exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import TopobenchError, TreeTooLargeError
from .policy import KEEP_DST, KEEP_TOP_N, Policy
from .theta import dispersion

STRIDE = 32
MAX_DEGREE = STRIDE - 1
PENDING = -1
ABSENT = -2
FOLLOW, JOIN, NEW = 0, 1, 2


@njit(cache=True)
def _pend(part: np.ndarray, h: int, u: int, du: int) -> int:
    c = 0
    for s in range(du):
        if part[h, u, s] == PENDING:
            c += 1
    return c


@njit(cache=True)
def _is_neighbour(part: np.ndarray, h: int, v: int, dv: int, w: int) -> bool:
    for q in range(dv):
        e = part[h, v, q]
        if e >= 0 and e // STRIDE == w:
            return True
    return False


@njit(cache=True)
def _theta_with(cnt, fsum, fout, lam, plam, h, nv, w, f, newlam, newpair, norm):
    """Theta of row ``h`` after observation ``f`` is assigned to vertex ``w``
    (``w == nv``: a new vertex), with dispersion ``norm``.  Fills ``newlam[0]`` and ``newpair[j]`` with the
    changed dispersions.  The order of additions matches the reference engine,
    which first adds ``f`` to the vertex's statistics."""
    m = f.shape[0]
    k = nv + 1 if w == nv else nv
    sw = np.empty(m)
    Sw = np.empty((m, m))
    if w == nv:
        nw = 1
        for a in range(m):
            sw[a] = f[a]
            for b in range(m):
                Sw[a, b] = f[a] * f[b]
    else:
        nw = cnt[h, w] + 1
        for a in range(m):
            sw[a] = fsum[h, w, a] + f[a]
            for b in range(m):
                Sw[a, b] = fout[h, w, a, b] + f[a] * f[b]
    newlam[0] = dispersion(nw, sw, Sw, norm)
    if k == 1:
        return 1.0
    su = np.empty(m)
    Su = np.empty((m, m))
    for j in range(nv):
        if j == w:
            continue
        for a in range(m):
            su[a] = sw[a] + fsum[h, j, a]
            for b in range(m):
                Su[a, b] = Sw[a, b] + fout[h, j, a, b]
        newpair[j] = dispersion(nw + cnt[h, j], su, Su, norm)
    best = newlam[0] / min_excluding(newpair, nv, w)
    for i in range(nv):
        if i == w:
            continue
        mn = newpair[i]
        for j in range(nv):
            if j != i and j != w and plam[h, i, j] < mn:
                mn = plam[h, i, j]
        val = lam[h, i] / mn
        if val > best:
            best = val
    return best


@njit(cache=True)
def _keep_dispersions(b_lam, b_pair, b, newlam, newpair, x):
    """Remember a candidate block's new dispersions so pass 3 copies them
    instead of recomputing them (the same numbers, bit for bit)."""
    b_lam[b] = newlam[0]
    for j in range(x):
        b_pair[b, j] = newpair[j]


@njit(cache=True)
def min_excluding(a: np.ndarray, n: int, skip: int) -> float:
    mn = np.inf
    for j in range(n):
        if j != skip and a[j] < mn:
            mn = a[j]
    return mn


@njit(cache=True)
def _count_blocks(slot, nv, npend, posv, posr, deg, part, tpd, r, d, multigraph, use_feat,
                  cnt, fsum, fout, lam, plam, f, w1, w2, omega, norm,
                  b_par, b_kind, b_w, b_s, b_count, b_x, b_y, b_theta, b_weight, b_lam, b_pair):
    """Pass 1: score every candidate of every parent as blocks; returns the block count.
    Parent ``h`` (its rank) lives in physical row ``slot[h]``; blocks name the rank."""
    H = slot.shape[0]
    vmax = deg.shape[1]
    newlam = np.empty(1)
    newpair = np.empty(vmax + 1)
    nb = 0
    for h in range(H):
        row = slot[h]
        v = posv[row]
        dv = deg[row, v]
        p = (posr[row] + r) % dv
        e = part[row, v, p]
        x = nv[row]
        y = npend[row]
        if e >= 0:
            w = e // STRIDE
            if deg[row, w] != d:
                continue
            b_par[nb] = h; b_kind[nb] = FOLLOW; b_w[nb] = w; b_s[nb] = e % STRIDE
            b_count[nb] = 1; b_x[nb] = x; b_y[nb] = y
            if use_feat:
                b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, row, x, w, f, newlam, newpair, norm)
                _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x)
            else:
                b_theta[nb] = 1.0
            nb += 1
            continue
        if use_feat:
            for w in range(x):
                if deg[row, w] != d:
                    continue
                if not multigraph and (w == v or _is_neighbour(part, row, v, dv, w)):
                    continue
                c = _pend(part, row, w, d) - (1 if w == v else 0)
                if c <= 0:
                    continue
                b_par[nb] = h; b_kind[nb] = JOIN; b_w[nb] = w; b_s[nb] = -1
                b_count[nb] = c; b_x[nb] = x; b_y[nb] = y - 2
                b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, row, x, w, f, newlam, newpair, norm)
                _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x)
                nb += 1
        else:
            c = tpd[row, d] if d < tpd.shape[1] else 0
            if multigraph:
                if dv == d:
                    c -= 1  # the port being left cannot join itself
            else:
                if dv == d:
                    c -= _pend(part, row, v, dv)
                for q in range(dv):
                    eq = part[row, v, q]
                    if eq >= 0:
                        u = eq // STRIDE
                        if deg[row, u] == d:
                            c -= _pend(part, row, u, d)
            if c > 0:
                b_par[nb] = h; b_kind[nb] = JOIN; b_w[nb] = -1; b_s[nb] = -1
                b_count[nb] = c; b_x[nb] = x; b_y[nb] = y - 2; b_theta[nb] = 1.0
                nb += 1
        b_par[nb] = h; b_kind[nb] = NEW; b_w[nb] = x; b_s[nb] = 0
        b_count[nb] = 1; b_x[nb] = x + 1; b_y[nb] = y + d - 2
        if use_feat:
            b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, row, x, x, f, newlam, newpair, norm)
            _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x)
        else:
            b_theta[nb] = 1.0
        nb += 1
    for b in range(nb):
        wt = w1 / b_x[b] + w2 / (b_y[b] + 1)
        if use_feat:
            if b_theta[b] > omega:
                wt = -np.inf
            else:
                wt = wt / b_theta[b]
        b_weight[b] = wt
    return nb


@njit(cache=True)
def _select(nb, b_x, b_count, b_weight, keep, n, gamma, c, held_smallest):
    """Pass 2: the block order and how many candidates to take from each.
    DST's s is ``held_smallest`` (the smallest model held before the step) when
    it is >= 0, else the smallest surviving candidate."""
    order = np.argsort(-b_weight[:nb], kind="mergesort")
    take = np.zeros(nb, dtype=np.int64)
    limit_x = np.inf
    if keep == 1:
        if held_smallest >= 0:
            smallest = float(held_smallest)
        else:
            smallest = np.inf
            for b in range(nb):
                if b_weight[b] > -np.inf and b_x[b] < smallest:
                    smallest = b_x[b]
        limit_x = gamma * smallest + c
    total = 0
    for i in range(nb):
        b = order[i]
        if b_weight[b] == -np.inf or b_x[b] > limit_x:
            continue
        k = b_count[b]
        if keep == 0:
            k = min(k, n - total)
            if k <= 0:
                break
        take[b] = k
        total += k
    return order, take, total


@njit(cache=True)
def _assign_features(h, w, f, th, lam_w, pair_w, nv, cnt, fsum, fout, lam, plam, theta):
    """Add observation ``f`` to vertex ``w`` of row ``h``; its new dispersions
    ``lam_w`` and ``pair_w[j]`` were computed in pass 1."""
    m = f.shape[0]
    cnt[h, w] += 1
    for a in range(m):
        fsum[h, w, a] += f[a]
        for b in range(m):
            fout[h, w, a, b] += f[a] * f[b]
    lam[h, w] = lam_w
    for j in range(nv[h]):
        if j == w:
            continue
        plam[h, w, j] = pair_w[j]
        plam[h, j, w] = pair_w[j]
    theta[h] = th


@njit(cache=True)
def _materialise(order, take, nb, b_par, b_kind, b_w, b_s, b_theta, b_lam, b_pair, r, d, multigraph, use_feat, f,
                 slot, new_slot, nv, npend, posv, posr, deg, part, tpd, cnt, fsum, fout, lam, plam, theta):
    """Pass 3: write the kept candidates, in rank order; ``new_slot[i]`` is the row of the
    i-th.  Returns (candidates written, rows copied, vertices of the largest child).

    The first kept child of each parent takes over the parent's row in place (a
    follow, three in four kept children, is then two integers instead of a row
    copy); its other children are copies in rows that no parent of a kept child
    uses.  All copies are made first, then every child row is changed from its
    own contents (a copy's are its parent's; a parent is unchanged until its
    own child's turn).  The store must have at least as many rows as kept
    candidates.  Helpers with many array arguments cost ~160 ns a call here
    (reference counts), so the per-child work is written out in the loops.
    """
    H = slot.shape[0]
    cap = nv.shape[0]
    busy = np.zeros(cap, np.bool_)
    for b in range(nb):
        if take[b] > 0:
            busy[slot[b_par[b]]] = True
    free = np.empty(cap, np.int64)
    nfree = 0
    for q in range(cap - 1, -1, -1):  # popped from the end: rows in ascending order
        if not busy[q]:
            free[nfree] = q
            nfree += 1
    taken = np.zeros(H, np.bool_)
    dcap = part.shape[2]
    flat = part.reshape((cap, part.shape[1] * dcap))  # a row's first x vertices are one contiguous run
    total = new_slot.shape[0]
    c_b = np.empty(total, np.int64)
    c_w = np.empty(total, np.int64)
    c_s = np.empty(total, np.int64)
    out = 0
    copies = 0
    for i in range(nb):  # pass 3a: where each child goes; copies
        b = order[i]
        k = take[b]
        if k == 0:
            continue
        h = b_par[b]
        src = slot[h]
        v = posv[src]
        dv = deg[src, v]
        p = (posr[src] + r) % dv
        kind = b_kind[b]
        w_lo = b_w[b]
        w_hi = b_w[b] + 1
        if kind == JOIN and b_w[b] < 0:
            w_lo = 0
            w_hi = nv[src]
        for w in range(w_lo, w_hi):
            if k == 0:
                break
            if kind == JOIN:
                if deg[src, w] != d:
                    continue
                if not multigraph and (w == v or _is_neighbour(part, src, v, dv, w)):
                    continue
            for s in range(d if kind == JOIN else 1):
                if k == 0:
                    break
                if kind == JOIN:
                    if part[src, w, s] != PENDING or (w == v and s == p):
                        continue
                else:
                    s = b_s[b]
                if not taken[h]:
                    taken[h] = True
                    dst = src
                else:
                    nfree -= 1
                    dst = free[nfree]
                    copies += 1
                    x = nv[src]  # the parent's real vertices: a reused row's stale tail is never read
                    nv[dst] = x
                    npend[dst] = npend[src]
                    posv[dst] = posv[src]
                    posr[dst] = posr[src]
                    deg[dst, :x] = deg[src, :x]
                    flat[dst, :x * dcap] = flat[src, :x * dcap]  # one run: a third faster than 2-D
                    tpd[dst] = tpd[src]
                    if use_feat:
                        cnt[dst, :x] = cnt[src, :x]
                        fsum[dst, :x] = fsum[src, :x]
                        fout[dst, :x] = fout[src, :x]
                        lam[dst, :x] = lam[src, :x]
                        plam[dst, :x, :x] = plam[src, :x, :x]
                        theta[dst] = theta[src]
                new_slot[out] = dst
                c_b[out] = b
                c_w[out] = w
                c_s[out] = s
                out += 1
                k -= 1
    widest = 0
    for i in range(out):  # pass 3b: each child from its row's own (its parent's) contents
        h = new_slot[i]
        b = c_b[i]
        kind = b_kind[b]
        w = c_w[i]
        s = c_s[i]
        v = posv[h]
        dv = deg[h, v]
        p = (posr[h] + r) % dv
        if kind == NEW:
            x = nv[h]
            deg[h, x] = d
            part[h, x, 0] = v * STRIDE + p
            for q in range(1, d):
                part[h, x, q] = PENDING
            for q in range(d, part.shape[2]):
                part[h, x, q] = ABSENT
            part[h, v, p] = x * STRIDE
            nv[h] = x + 1
            npend[h] += d - 2
            tpd[h, dv] -= 1
            tpd[h, d] += d - 1
            w = x
            s = 0
            if use_feat:
                cnt[h, x] = 0
                fsum[h, x] = 0.0
                fout[h, x] = 0.0
        elif kind == JOIN:
            part[h, v, p] = w * STRIDE + s
            part[h, w, s] = v * STRIDE + p
            npend[h] -= 2
            tpd[h, dv] -= 1
            tpd[h, d] -= 1
        posv[h] = w
        posr[h] = s
        if nv[h] > widest:
            widest = nv[h]
        if use_feat:
            _assign_features(h, w, f, b_theta[b], b_lam[b], b_pair[b], nv, cnt, fsum, fout, lam, plam, theta)
    return out, copies, widest


class Store:
    """The held hypotheses as rows of arrays, kept from step to step.

    ``slot[i]`` is the row of the hypothesis ranked ``i`` (rank order is not
    row order: children take over their parents' rows).  Rows are allocated
    once and grown geometrically; rows past ``len(slot)`` or not in it are free.
    """

    FIELDS = ("nv", "npend", "posv", "posr", "deg", "part", "tpd", "cnt", "fsum", "fout", "lam", "plam", "theta")

    def __init__(self, rows: int, vcap: int, dcap: int, m: int) -> None:
        self.vcap, self.dcap, self.m = vcap, dcap, m
        pdt = np.int16 if vcap * STRIDE < np.iinfo(np.int16).max else np.int32
        self.nv = np.zeros(rows, np.int32)
        self.npend = np.zeros(rows, np.int32)
        self.posv = np.zeros(rows, np.int32)
        self.posr = np.zeros(rows, np.int32)
        self.deg = np.zeros((rows, vcap), np.int8)
        self.part = np.full((rows, vcap, dcap), ABSENT, pdt)
        self.tpd = np.zeros((rows, dcap + 1), np.int16)
        fv = vcap if m else 1
        mm = max(m, 1)
        fr = rows if m else 1
        self.cnt = np.zeros((fr, fv), np.int32)
        self.fsum = np.zeros((fr, fv, mm))
        self.fout = np.zeros((fr, fv, mm, mm))
        self.lam = np.zeros((fr, fv))
        self.plam = np.zeros((fr, fv, fv))
        self.theta = np.ones(fr)
        self.slot = np.zeros(0, np.int64)  # nothing held yet
        self._arrays = tuple(getattr(self, k) for k in self.FIELDS)  # the fields are filled in place, never replaced

    def __len__(self) -> int:
        return int(self.slot.shape[0])

    @property
    def rows(self) -> int:
        return int(self.nv.shape[0])

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The row arrays in the kernels' argument order."""
        return self._arrays

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays()) + self.slot.nbytes

    def held(self, field: str) -> np.ndarray:
        """``field`` of the held hypotheses, in rank order."""
        return getattr(self, field)[self.slot]

    def resized(self, rows: int, vcap: int, dcap: int, compact: bool = False) -> "Store":
        """A copy with ``rows`` rows of room for ``vcap`` vertices of degree up to
        ``dcap``.  ``compact``: the held rows only, gathered in rank order (so
        ``rows`` may be as few as the held ones); else every row where it was."""
        new = Store(rows, vcap, dcap, self.m)
        src = self.slot if compact else slice(None)
        n = len(self) if compact else self.rows
        ov, od = min(self.vcap, vcap), self.dcap
        new.nv[:n], new.npend[:n], new.posv[:n], new.posr[:n] = (self.nv[src], self.npend[src], self.posv[src],
                                                                 self.posr[src])
        new.deg[:n, :ov] = self.deg[src, :ov]
        new.part[:n, :ov, :od] = self.part[src, :ov]
        new.tpd[:n, : od + 1] = self.tpd[src]
        if self.m:
            new.cnt[:n, :ov] = self.cnt[src, :ov]
            new.fsum[:n, :ov] = self.fsum[src, :ov]
            new.fout[:n, :ov] = self.fout[src, :ov]
            new.lam[:n, :ov] = self.lam[src, :ov]
            new.plam[:n, :ov, :ov] = self.plam[src, :ov, :ov]
            new.theta[:n] = self.theta[src]
        new.slot = np.arange(n, dtype=np.int64) if compact else self.slot.copy()
        return new


def _round_up(x: int, k: int = 8) -> int:
    return (x + k - 1) // k * k


class _Blocks:
    """Pass 1's block arrays, kept and grown geometrically (not allocated per step),
    packed by type so the step kernel takes four arguments for them, not eleven:
    ``i`` rows are parent, kind, w, s, count, x, y; ``f`` rows theta, weight."""

    def __init__(self) -> None:
        self.size, self.width, self.feat = 0, 0, False

    def ensure(self, size: int, width: int, feat: bool) -> "_Blocks":
        if size > self.size or (feat and width > self.width) or feat != self.feat:
            size = max(size, 2 * self.size, 64) if size > self.size else self.size
            width = max(width, self.width) if feat else 1  # the store's width, itself grown geometrically
            self.size, self.width, self.feat = size, width, feat
            self.i = np.empty((7, size), np.int64)
            self.f = np.empty((2, size))
            self.lam = np.empty(size if feat else 1)
            self.pair = np.empty((size, width) if feat else (1, 1))
        return self


@njit(cache=True)
def _step(slot, nv, npend, posv, posr, deg, part, tpd, cnt, fsum, fout, lam, plam, theta, bi, bf, b_lam, b_pair,
          r, d, f, multigraph, use_feat, w1, w2, omega, norm, keep, n, gamma, c, held_smallest, cap):
    """One observation in one call: score (pass 1), select (pass 2) and, when
    the store has the rows, materialise (pass 3).  Returns (status, candidates,
    kept, rows copied, widest kept model, new slots, order, take, blocks);
    status 0 done, 1 the store needs ``kept`` rows first (the caller grows it and
    calls :func:`_materialise`), 2 the level is over ``cap`` (full and DST)."""
    b_par, b_kind, b_w, b_s, b_count, b_x, b_y = bi[0], bi[1], bi[2], bi[3], bi[4], bi[5], bi[6]
    b_theta, b_weight = bf[0], bf[1]
    nb = _count_blocks(slot, nv, npend, posv, posr, deg, part, tpd, r, d, multigraph, use_feat,
                       cnt, fsum, fout, lam, plam, f, w1, w2, omega, norm,
                       b_par, b_kind, b_w, b_s, b_count, b_x, b_y, b_theta, b_weight, b_lam, b_pair)
    n_cand = 0
    for b in range(nb):
        n_cand += b_count[b]
    order, take, total = _select(nb, b_x, b_count, b_weight, keep, n, gamma, c, held_smallest)
    new_slot = np.empty(total, np.int64)
    if keep != KEEP_TOP_N and total > cap:
        return 2, n_cand, total, 0, 0, new_slot, order, take, nb
    if total > nv.shape[0]:
        return 1, n_cand, total, 0, 0, new_slot, order, take, nb
    out, copies, widest = _materialise(order, take, nb, b_par, b_kind, b_w, b_s, b_theta, b_lam, b_pair, r, d,
                                       multigraph, use_feat, f, slot, new_slot, nv, npend, posv, posr, deg, part,
                                       tpd, cnt, fsum, fout, lam, plam, theta)
    return 0, n_cand, out, copies, widest, new_slot, order, take, nb


class FastEngine:
    """Same interface and results as :class:`~topobench.mapping.reference.ReferenceEngine`."""

    def __init__(self, policy: Policy, degree: int, features: np.ndarray | None) -> None:
        self.policy = policy
        self._check_degree(degree)
        m = 0 if features is None or not policy.use_features else int(features.shape[0])
        st = Store(1, 8, max(degree, 2), m)
        st.nv[0] = 1
        st.npend[0] = degree
        st.deg[0, 0] = degree
        st.part[0, 0, :degree] = PENDING
        st.tpd[0, degree] = degree
        if m:
            f = np.asarray(features, dtype=float)
            st.cnt[0, 0] = 1
            st.fsum[0, 0] = f
            st.fout[0, 0] = np.outer(f, f)
            st.lam[0, 0] = dispersion(1, st.fsum[0, 0], st.fout[0, 0], policy.norm)
            st.theta[0] = 1.0
        st.slot = np.zeros(1, np.int64)  # the root, in row 0
        self.store = st
        self._blocks = _Blocks()
        self.copies = 0  #: rows the last step copied (its other kept children took over their parents' rows)
        self._widest = 1  #: vertices of the largest held model
        self._no_features = np.zeros(max(m, 1))
        p = policy
        #: the policy's scoring arguments of the step kernel, in its order (read once: ``norm`` is a lookup)
        self._scoring = (p.multigraph, bool(m), p.w1, p.w2, p.omega, p.norm, p.keep, p.n, p.gamma, p.c)

    @staticmethod
    def _check_degree(d: int) -> None:
        if d > MAX_DEGREE:
            raise TopobenchError(f"degree {d} is over the fast engine's limit of {MAX_DEGREE}; use engine=reference")

    def step(self, r: int, d: int, f: np.ndarray | None) -> int:
        self._check_degree(d)
        pol = self.policy
        st = self.store
        use_feat = bool(st.m)
        H = len(st)
        need_v = self._widest + 1
        if need_v > st.vcap or d > st.dcap:  # wider by an eighth: models grow a vertex at a time
            st = self.store = st.resized(st.rows, max(_round_up(st.vcap + st.vcap // 8), _round_up(need_v + 4)),
                                         max(st.dcap, d))
        maxb = H * ((st.vcap + 1) if use_feat else 2)
        bl = self._blocks.ensure(maxb, st.vcap + 1, use_feat)
        fv = self._no_features if f is None or not use_feat else np.asarray(f, dtype=float)
        held_smallest = int(st.held("nv").min()) if pol.keep == KEEP_DST and pol.dst_smallest == "held" and H else -1
        status, n_cand, total, copies, widest, new_slot, order, take, nb = _step(
            st.slot, *st.arrays(), bl.i, bl.f, bl.lam, bl.pair, r, d, fv, *self._scoring, held_smallest, pol.cap)
        if status == 2:
            raise TreeTooLargeError(
                f"the tree level holds {total} hypotheses, over the cap of {pol.cap}; "
                "raise cap or use the hma manager with a bounded n"
            )
        if status == 1:  # geometric growth by an eighth: amortised O(1) per row, little slack at the peak
            st = self.store = st.resized(max(total, st.rows + st.rows // 8), st.vcap, st.dcap)
            bi = bl.i
            total, copies, widest = _materialise(order, take, nb, bi[0], bi[1], bi[2], bi[3], bl.f[0], bl.lam, bl.pair,
                                                 r, d, pol.multigraph, use_feat, fv, st.slot, new_slot, *st.arrays())
        self.copies, self._widest = copies, widest
        st.slot = new_slot
        # Give memory back when the held set is far smaller than the store: rows
        # (fewer than a quarter are held) or width (the widest held model fills less
        # than half a row), so memory follows the models held as the set changes;
        # the margins keep a set whose size swings from step to step (top-N levels
        # often do) from being copied back and forth.
        width = _round_up(widest + 5)  # the widest model, room for its next vertex, rounded
        width_slack = st.vcap > 2 * width
        if width_slack or st.rows > 4 * max(total, 64):
            self.store = st.resized(max(total + total // 4, 1), width if width_slack else st.vcap, st.dcap,
                                    compact=True)
        return n_cand

    def __len__(self) -> int:
        return len(self.store)

    def nbytes(self) -> int:
        return self.store.nbytes()

    def rank_of(self, hyp: dict) -> int | None:
        return rank_of_row(self.store, hyp)

    def has_closed(self) -> bool:
        return bool((self.store.held("npend") == 0).any())

    def export(self, limit: int | None = None) -> list[dict]:
        st = self.store
        rows = range(len(st) if limit is None else min(limit, len(st)))
        return [export_row(st, h) for h in rows]


def rank_of_row(st: Store, hyp: dict) -> int | None:
    """1-based rank of the hypothesis equal to ``hyp`` (export format), or None.
    Hypotheses are pre-filtered on their counts and position so only a few are exported."""
    from ..harness.lineage import same_map

    v, r = hyp["position"]
    cand = np.flatnonzero((st.held("nv") == hyp["vertices"]) & (st.held("npend") == hyp["pending"])
                          & (st.held("posv") == v) & (st.held("posr") == r))
    for h in cand:
        if same_map(hyp, export_row(st, int(h))):
            return int(h) + 1
    return None


def export_row(st: Store, rank: int) -> dict:
    """The hypothesis ranked ``rank`` in the reference engine's export format (see ``reference.export_hyp``)."""
    h = int(st.slot[rank])
    nv = int(st.nv[h])
    degrees = [int(x) for x in st.deg[h, :nv]]
    edges, pending = [], []
    for v in range(nv):
        for p in range(degrees[v]):
            e = int(st.part[h, v, p])
            if e == PENDING:
                pending.append([v, p])
            elif e >= 0:
                w, s = divmod(e, STRIDE)
                if (v, p) <= (w, s):
                    edges.append([v, p, w, s])
    edges.sort()
    return {
        "vertices": nv, "pending": len(pending), "closed": not pending, "degrees": degrees, "edges": edges,
        "pending_ports": pending, "position": [int(st.posv[h]), int(st.posr[h])],
        "theta": float(st.theta[h]) if st.m else None,
    }


__all__ = ["FastEngine", "KEEP_TOP_N", "Store", "export_row"]


def _exercise_kernels() -> None:
    """Call the kernels with every argument type a trial passes them (features
    off and on; the policies differ only in values), so all are compiled before
    anything is timed — a test checks that trials add no new signature."""
    noisy = np.random.default_rng(0).normal(size=(5, 2))  # feature vectors as a trial observes them
    for use_features in (False, True):
        engine = FastEngine(Policy(keep=KEEP_TOP_N, n=4, use_features=use_features), 2, noisy[0])
        for f in noisy[1:]:  # round a cycle (r = 1): new vertices, then a join and a follow; the store grows
            engine.step(1, 2, f)


#: the kernels called from Python; the others are compiled as part of them
ENTRY_KERNELS = (_step, _materialise)

from .jit import ensure_compiled  # noqa: E402 - needs the kernels above

ensure_compiled(ENTRY_KERNELS, _exercise_kernels)
