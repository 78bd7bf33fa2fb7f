"""The feature-vector agreement metric theta (paper §IV-B).

A hypothesis assigns each observation to a vertex, giving per-vertex sets
``Gamma_i``.  Dispersion ``lambda(Gamma)`` is a norm of the sample covariance
for ``|Gamma| > 1`` and ``M`` (the feature length) for a singleton.
``Lambda_i = lambda_i / min_{j != i} lambda(Gamma_i U Gamma_j)`` and
``theta = max_i Lambda_i``.  A one-vertex hypothesis has no pairs; its theta is
defined as 1 (neutral).

The paper does not say which norm.  Three are offered (the manager option
``dispersion``), by code so the compiled loops can branch on an integer:

* ``trace`` (default) — the sum of the variances.  The paper's reason for the
  singleton value, "a fair weighting for nodes visited only once", holds for
  it: a well-sampled true vertex with unit noise has trace ``M``, the same as
  a singleton.  It is also the only norm under which the reproduction of
  Table IV and Fig. 14 (``topobench reproduce table4 fig14``, with sigma a
  standard deviation) matches the paper's numbers.
* ``spectral`` — the largest eigenvalue (the 2-norm of a covariance); 1 for a
  well-sampled true vertex, so a singleton weighs ``M`` times more.
* ``frobenius`` — the root of the sum of squared entries; ``sqrt(M)`` for a
  well-sampled true vertex.

Everything is computed from per-vertex sufficient statistics — count ``n``,
sum ``s`` and sum of outer products ``S`` — so a union's dispersion costs
O(M^2 + M^3) however many observations it holds.  :func:`dispersion` is the
single implementation both engines call, so their thetas agree to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .options import DISPERSIONS


@njit(cache=True)
def largest_eigenvalue(a: np.ndarray) -> float:
    """Largest eigenvalue of a small symmetric matrix by cyclic Jacobi rotations.

    For the 4x4 covariances of the default feature length this is ~4x faster
    than a LAPACK call from compiled code, and it converges quadratically to
    machine precision (tested against ``numpy.linalg.eigvalsh``).  ``a`` is
    overwritten."""
    m = a.shape[0]
    for _sweep in range(50):
        off = 0.0
        scale = 0.0
        for p in range(m):
            scale += a[p, p] * a[p, p]
            for q in range(p + 1, m):
                off += a[p, q] * a[p, q]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(m - 1):
            for q in range(p + 1, m):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                tau = (a[q, q] - a[p, p]) / (2.0 * apq)
                t = (1.0 if tau >= 0 else -1.0) / (abs(tau) + np.sqrt(1.0 + tau * tau))
                c = 1.0 / np.sqrt(1.0 + t * t)
                sn = t * c
                for k in range(m):
                    akp = a[k, p]
                    akq = a[k, q]
                    a[k, p] = c * akp - sn * akq
                    a[k, q] = sn * akp + c * akq
                for k in range(m):
                    apk = a[p, k]
                    aqk = a[q, k]
                    a[p, k] = c * apk - sn * aqk
                    a[q, k] = sn * apk + c * aqk
    best = a[0, 0]
    for p in range(1, m):
        if a[p, p] > best:
            best = a[p, p]
    return best


TRACE, SPECTRAL, FROBENIUS = 0, 1, 2


def dispersion_code(name: str) -> int:
    """The integer the compiled loops branch on, for a norm's name."""
    return DISPERSIONS.index(name)


@njit(cache=True)
def dispersion(n: int, s: np.ndarray, S: np.ndarray, norm: int) -> float:
    """``lambda`` of a set of ``n`` vectors with sum ``s`` and sum of outer products
    ``S``: norm ``norm`` (a code of :data:`DISPERSIONS`) of the sample covariance
    (``n - 1`` denominator, as ``numpy.cov``), or ``M`` for a singleton."""
    m = s.shape[0]
    return dispersion_into(n, s, S, norm, np.empty((m, m)))


@njit(cache=True, inline="always")
def dispersion_into(n: int, s: np.ndarray, S: np.ndarray, norm: int, cov: np.ndarray) -> float:
    """:func:`dispersion` with ``cov`` (``M x M``, overwritten) as its working
    space, so that the fast engine's inner loop allocates nothing.  The trace
    reads the diagonal only (and ``S``'s diagonal only): the same operations on
    the same numbers as the whole matrix would give it."""
    m = s.shape[0]
    if n <= 1:
        return float(m)
    if norm == TRACE:
        tr = 0.0
        for a in range(m):
            tr += (S[a, a] - s[a] * s[a] / n) / (n - 1)
        return tr
    for a in range(m):
        for b in range(m):
            cov[a, b] = (S[a, b] - s[a] * s[b] / n) / (n - 1)
    if norm == FROBENIUS:
        sq = 0.0
        for a in range(m):
            for b in range(m):
                sq += cov[a, b] * cov[a, b]
        return np.sqrt(sq)
    return largest_eigenvalue(cov)  # a covariance is positive semidefinite: its 2-norm


def theta_from_stats(counts: list[int], sums: list[np.ndarray], outers: list[np.ndarray], norm: int) -> float:
    """The definition, pair by pair: the readable oracle the fast engine is tested against."""
    k = len(counts)
    if k == 1:
        return 1.0
    lam = [dispersion(counts[i], sums[i], outers[i], norm) for i in range(k)]
    pair = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1, k):
            pair[i][j] = pair[j][i] = dispersion(counts[i] + counts[j], sums[i] + sums[j], outers[i] + outers[j],
                                                 norm)
    return max(lam[i] / min(pair[i][j] for j in range(k) if j != i) for i in range(k))
