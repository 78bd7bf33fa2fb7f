"""The fast engine: all hypotheses as rows of numpy arrays, numba loops.

Row ``h`` of the store is one hypothesis:

* ``nv[h]``, ``npend[h]`` — vertex and pending-gateway counts;
* ``posv[h]``, ``posr[h]`` — the robot's vertex and reference port;
* ``deg[h, v]`` — vertex degrees (0 past ``nv``);
* ``part[h, v, p]`` — the port joined to ``(v, p)`` encoded ``w * STRIDE + s``,
  ``PENDING`` (-1) for a pending gateway, ``ABSENT`` (-2) past the degree;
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
written, enumerated in candidate order within their block.  The kept set and
its order equal the reference engine's exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import TopobenchError, TreeTooLargeError
from .policy import KEEP_ALL, KEEP_DST, KEEP_TOP_N, Policy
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
def _count_blocks(nv, npend, posv, posr, deg, part, tpd, r, d, multigraph, use_feat,
                  cnt, fsum, fout, lam, plam, f, w1, w2, omega, norm,
                  b_par, b_kind, b_w, b_s, b_count, b_x, b_y, b_theta, b_weight, b_lam, b_pair):
    """Pass 1: score every candidate of every parent as blocks; returns the block count."""
    H = nv.shape[0]
    vmax = deg.shape[1]
    newlam = np.empty(1)
    newpair = np.empty(vmax + 1)
    nb = 0
    for h in range(H):
        v = posv[h]
        dv = deg[h, v]
        p = (posr[h] + r) % dv
        e = part[h, v, p]
        x = nv[h]
        y = npend[h]
        if e >= 0:
            w = e // STRIDE
            if deg[h, w] != d:
                continue
            b_par[nb] = h; b_kind[nb] = FOLLOW; b_w[nb] = w; b_s[nb] = e % STRIDE
            b_count[nb] = 1; b_x[nb] = x; b_y[nb] = y
            if use_feat:
                b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, h, x, w, f, newlam, newpair, norm)
                _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x)
            else:
                b_theta[nb] = 1.0
            nb += 1
            continue
        if use_feat:
            for w in range(x):
                if deg[h, w] != d:
                    continue
                if not multigraph and (w == v or _is_neighbour(part, h, v, dv, w)):
                    continue
                c = _pend(part, h, w, d) - (1 if w == v else 0)
                if c <= 0:
                    continue
                b_par[nb] = h; b_kind[nb] = JOIN; b_w[nb] = w; b_s[nb] = -1
                b_count[nb] = c; b_x[nb] = x; b_y[nb] = y - 2
                b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, h, x, w, f, newlam, newpair, norm)
                _keep_dispersions(b_lam, b_pair, nb, newlam, newpair, x)
                nb += 1
        else:
            c = tpd[h, d] if d < tpd.shape[1] else 0
            if multigraph:
                if dv == d:
                    c -= 1  # the port being left cannot join itself
            else:
                if dv == d:
                    c -= _pend(part, h, v, dv)
                for q in range(dv):
                    eq = part[h, v, q]
                    if eq >= 0:
                        u = eq // STRIDE
                        if deg[h, u] == d:
                            c -= _pend(part, h, u, d)
            if c > 0:
                b_par[nb] = h; b_kind[nb] = JOIN; b_w[nb] = -1; b_s[nb] = -1
                b_count[nb] = c; b_x[nb] = x; b_y[nb] = y - 2; b_theta[nb] = 1.0
                nb += 1
        b_par[nb] = h; b_kind[nb] = NEW; b_w[nb] = x; b_s[nb] = 0
        b_count[nb] = 1; b_x[nb] = x + 1; b_y[nb] = y + d - 2
        if use_feat:
            b_theta[nb] = _theta_with(cnt, fsum, fout, lam, plam, h, x, x, f, newlam, newpair, norm)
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
def _copy_row(src_h, dst_h, nv, npend, posv, posr, deg, part, tpd, use_feat, cnt, fsum, fout, lam, plam, theta,
              o_nv, o_npend, o_posv, o_posr, o_deg, o_part, o_tpd, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta):
    o_nv[dst_h] = nv[src_h]; o_npend[dst_h] = npend[src_h]
    o_posv[dst_h] = posv[src_h]; o_posr[dst_h] = posr[src_h]
    vc = min(o_deg.shape[1], deg.shape[1])
    o_deg[dst_h, :vc] = deg[src_h, :vc]
    o_part[dst_h, :vc] = part[src_h, :vc]
    o_tpd[dst_h] = tpd[src_h]
    if use_feat:
        k = nv[src_h]
        o_cnt[dst_h, :k] = cnt[src_h, :k]
        o_fsum[dst_h, :k] = fsum[src_h, :k]
        o_fout[dst_h, :k] = fout[src_h, :k]
        o_lam[dst_h, :k] = lam[src_h, :k]
        o_plam[dst_h, :k, :k] = plam[src_h, :k, :k]
        o_theta[dst_h] = theta[src_h]


@njit(cache=True)
def _assign_features(h, w, f, th, lam_w, pair_w, o_nv, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta):
    """Add observation ``f`` to vertex ``w`` of output row ``h``; its new dispersions
    ``lam_w`` and ``pair_w[j]`` were computed in pass 1."""
    m = f.shape[0]
    o_cnt[h, w] += 1
    for a in range(m):
        o_fsum[h, w, a] += f[a]
        for b in range(m):
            o_fout[h, w, a, b] += f[a] * f[b]
    o_lam[h, w] = lam_w
    for j in range(o_nv[h]):
        if j == w:
            continue
        o_plam[h, w, j] = pair_w[j]
        o_plam[h, j, w] = pair_w[j]
    o_theta[h] = th


@njit(cache=True)
def _materialise(order, take, nb, b_par, b_kind, b_w, b_s, b_theta, b_lam, b_pair, r, d, multigraph, use_feat, f,
                 nv, npend, posv, posr, deg, part, tpd, cnt, fsum, fout, lam, plam, theta,
                 o_nv, o_npend, o_posv, o_posr, o_deg, o_part, o_tpd, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta):
    """Pass 3: write the kept candidates, in rank order, into the output rows."""
    out = 0
    for i in range(nb):
        b = order[i]
        k = take[b]
        if k == 0:
            continue
        h = b_par[b]
        v = posv[h]
        dv = deg[h, v]
        p = (posr[h] + r) % dv
        kind = b_kind[b]
        if kind == FOLLOW:
            _copy_row(h, out, nv, npend, posv, posr, deg, part, tpd, use_feat, cnt, fsum, fout, lam, plam, theta,
                      o_nv, o_npend, o_posv, o_posr, o_deg, o_part, o_tpd, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta)
            o_posv[out] = b_w[b]; o_posr[out] = b_s[b]
            if use_feat:
                _assign_features(out, b_w[b], f, b_theta[b], b_lam[b], b_pair[b], o_nv, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta)
            out += 1
        elif kind == NEW:
            _copy_row(h, out, nv, npend, posv, posr, deg, part, tpd, use_feat, cnt, fsum, fout, lam, plam, theta,
                      o_nv, o_npend, o_posv, o_posr, o_deg, o_part, o_tpd, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta)
            x = nv[h]
            o_deg[out, x] = d
            o_part[out, x, 0] = v * STRIDE + p
            for s in range(1, d):
                o_part[out, x, s] = PENDING
            o_part[out, v, p] = x * STRIDE
            o_nv[out] = x + 1
            o_npend[out] = npend[h] + d - 2
            o_tpd[out, dv] -= 1
            o_tpd[out, d] += d - 1
            o_posv[out] = x; o_posr[out] = 0
            if use_feat:
                o_cnt[out, x] = 0
                o_fsum[out, x] = 0.0
                o_fout[out, x] = 0.0
                _assign_features(out, x, f, b_theta[b], b_lam[b], b_pair[b], o_nv, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta)
            out += 1
        else:
            w_lo = 0
            w_hi = nv[h]
            if b_w[b] >= 0:
                w_lo = b_w[b]
                w_hi = b_w[b] + 1
            for w in range(w_lo, w_hi):
                if k == 0:
                    break
                if deg[h, w] != d:
                    continue
                if not multigraph and (w == v or _is_neighbour(part, h, v, dv, w)):
                    continue
                for s in range(d):
                    if k == 0:
                        break
                    if part[h, w, s] != PENDING or (w == v and s == p):
                        continue
                    _copy_row(h, out, nv, npend, posv, posr, deg, part, tpd, use_feat, cnt, fsum, fout, lam, plam,
                              theta, o_nv, o_npend, o_posv, o_posr, o_deg, o_part, o_tpd, o_cnt, o_fsum, o_fout,
                              o_lam, o_plam, o_theta)
                    o_part[out, v, p] = w * STRIDE + s
                    o_part[out, w, s] = v * STRIDE + p
                    o_npend[out] = npend[h] - 2
                    o_tpd[out, dv] -= 1
                    o_tpd[out, d] -= 1
                    o_posv[out] = w; o_posr[out] = s
                    if use_feat:
                        _assign_features(out, w, f, b_theta[b], b_lam[b], b_pair[b], o_nv, o_cnt, o_fsum, o_fout, o_lam, o_plam, o_theta)
                    out += 1
                    k -= 1
    return out


class Store:
    """The held hypotheses of one level as arrays (row order = rank order)."""

    FIELDS = ("nv", "npend", "posv", "posr", "deg", "part", "tpd", "cnt", "fsum", "fout", "lam", "plam", "theta")

    def __init__(self, h: int, vcap: int, dcap: int, m: int) -> None:
        self.vcap, self.dcap, self.m = vcap, dcap, m
        pdt = np.int16 if vcap * STRIDE < np.iinfo(np.int16).max else np.int32
        self.nv = np.zeros(h, np.int32)
        self.npend = np.zeros(h, np.int32)
        self.posv = np.zeros(h, np.int32)
        self.posr = np.zeros(h, np.int32)
        self.deg = np.zeros((h, vcap), np.int8)
        self.part = np.full((h, vcap, dcap), ABSENT, pdt)
        self.tpd = np.zeros((h, dcap + 1), np.int16)
        fv = vcap if m else 1
        mm = max(m, 1)
        self.cnt = np.zeros((h if m else 1, fv), np.int32)
        self.fsum = np.zeros((h if m else 1, fv, mm))
        self.fout = np.zeros((h if m else 1, fv, mm, mm))
        self.lam = np.zeros((h if m else 1, fv))
        self.plam = np.zeros((h if m else 1, fv, fv))
        self.theta = np.ones(h if m else 1)

    def __len__(self) -> int:
        return int(self.nv.shape[0])

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, k) for k in self.FIELDS)

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays())

    def grown(self, vcap: int, dcap: int) -> "Store":
        """A copy with room for ``vcap`` vertices of degree up to ``dcap``."""
        new = Store(len(self), vcap, dcap, self.m)
        ov, od = self.vcap, self.dcap
        new.nv[:], new.npend[:], new.posv[:], new.posr[:] = self.nv, self.npend, self.posv, self.posr
        new.deg[:, :ov] = self.deg
        new.part[:, :ov, :od] = self.part
        new.tpd[:, : od + 1] = self.tpd
        if self.m:
            new.cnt[:, :ov] = self.cnt
            new.fsum[:, :ov] = self.fsum
            new.fout[:, :ov] = self.fout
            new.lam[:, :ov] = self.lam
            new.plam[:, :ov, :ov] = self.plam
            new.theta[:] = self.theta
        return new


def _round_up(x: int, k: int = 8) -> int:
    return (x + k - 1) // k * k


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
        self.store = st

    @staticmethod
    def _check_degree(d: int) -> None:
        if d > MAX_DEGREE:
            raise TopobenchError(f"degree {d} is over the fast engine's limit of {MAX_DEGREE}; use engine=reference")

    def step(self, r: int, d: int, f: np.ndarray | None) -> int:
        self._check_degree(d)
        pol = self.policy
        st = self.store
        use_feat = bool(st.m)
        need_v = int(st.nv.max(initial=0)) + 1
        if need_v > st.vcap or d > st.dcap:
            st = st.grown(max(st.vcap, _round_up(need_v + 4)), max(st.dcap, d))
        H = len(st)
        maxb = H * ((st.vcap + 1) if use_feat else 2)
        b_par = np.empty(maxb, np.int64)
        b_kind = np.empty(maxb, np.int8)
        b_w = np.empty(maxb, np.int64)
        b_s = np.empty(maxb, np.int64)
        b_count = np.empty(maxb, np.int64)
        b_x = np.empty(maxb, np.int64)
        b_y = np.empty(maxb, np.int64)
        b_theta = np.empty(maxb)
        b_weight = np.empty(maxb)
        b_lam = np.empty(maxb if use_feat else 1)
        b_pair = np.empty((maxb, st.vcap + 1) if use_feat else (1, 1))
        fv = np.zeros(max(st.m, 1)) if f is None or not use_feat else np.asarray(f, dtype=float)
        nb = _count_blocks(st.nv, st.npend, st.posv, st.posr, st.deg, st.part, st.tpd, r, d, pol.multigraph,
                           use_feat, st.cnt, st.fsum, st.fout, st.lam, st.plam, fv, pol.w1, pol.w2, pol.omega, pol.norm,
                           b_par, b_kind, b_w, b_s, b_count, b_x, b_y, b_theta, b_weight, b_lam, b_pair)
        n_cand = int(b_count[:nb].sum())
        held_smallest = int(st.nv[:H].min()) if pol.dst_smallest == "held" and H else -1
        order, take, total = _select(nb, b_x, b_count, b_weight, pol.keep, pol.n, pol.gamma, pol.c, held_smallest)
        if pol.keep in (KEEP_ALL, KEEP_DST) and total > pol.cap:
            raise TreeTooLargeError(
                f"the tree level holds {total} hypotheses, over the cap of {pol.cap}; "
                "raise cap or use the hma manager with a bounded n"
            )
        # Rows are as wide as the largest kept model plus one vertex (room for the
        # next step's new vertex), so memory per hypothesis tracks the models held,
        # not the largest model ever seen.
        kept = take[:nb] > 0
        vcap = int(b_x[:nb][kept].max()) + 1 if total else st.vcap
        out = Store(int(total), vcap, st.dcap, st.m)
        written = _materialise(order, take, nb, b_par, b_kind, b_w, b_s, b_theta, b_lam, b_pair, r, d, pol.multigraph,
                               use_feat, fv,
                               *st.arrays(), *out.arrays())
        assert written == total, (written, total)
        self.store = out
        return n_cand

    def __len__(self) -> int:
        return len(self.store)

    def nbytes(self) -> int:
        return self.store.nbytes()

    def rank_of(self, hyp: dict) -> int | None:
        return rank_of_row(self.store, hyp)

    def has_closed(self) -> bool:
        return bool((self.store.npend == 0).any())

    def export(self, limit: int | None = None) -> list[dict]:
        st = self.store
        rows = range(len(st) if limit is None else min(limit, len(st)))
        return [export_row(st, h) for h in rows]


def rank_of_row(st: Store, hyp: dict) -> int | None:
    """1-based rank of the row equal to ``hyp`` (export format), or None.  Rows are
    pre-filtered on their counts and position so only a few are exported."""
    from ..harness.lineage import same_map

    v, r = hyp["position"]
    cand = np.flatnonzero((st.nv == hyp["vertices"]) & (st.npend == hyp["pending"]) & (st.posv == v)
                          & (st.posr == r))
    for h in cand:
        if same_map(hyp, export_row(st, int(h))):
            return int(h) + 1
    return None


def export_row(st: Store, h: int) -> dict:
    """One row in the reference engine's export format (see ``reference.export_hyp``)."""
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
        for f in noisy[1:]:  # around a cycle: follow, join and new-vertex candidates
            engine.step(0, 2, f)


#: the kernels called from Python; the others are compiled as part of them
ENTRY_KERNELS = (_count_blocks, _select, _materialise)

from .jit import ensure_compiled  # noqa: E402 - needs the kernels above

ensure_compiled(ENTRY_KERNELS, _exercise_kernels)
