"""The feature-vector agreement metric theta (paper §IV-B).

A hypothesis assigns each observation to a vertex, giving per-vertex sets
``Gamma_i``.  Dispersion ``lambda(Gamma)`` is the spectral norm (largest
eigenvalue) of the sample covariance for ``|Gamma| > 1`` and ``M`` for a
singleton.  ``Lambda_i = lambda_i / min_{j != i} lambda(Gamma_i U Gamma_j)`` and
``theta = max_i Lambda_i``.  A one-vertex hypothesis has no pairs; its theta is
defined as 1 (neutral).

Everything is computed from per-vertex sufficient statistics — count ``n``,
sum ``s`` and sum of outer products ``S`` — so a union's dispersion costs
O(M^2 + M^3) however many observations it holds.  :func:`dispersion` is the
single implementation both engines call, so their thetas agree to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def dispersion(n: int, s: np.ndarray, S: np.ndarray) -> float:
    m = s.shape[0]
    if n <= 1:
        return float(m)
    cov = np.empty((m, m))
    for a in range(m):
        for b in range(m):
            cov[a, b] = (S[a, b] - s[a] * s[b] / n) / (n - 1)
    return np.linalg.eigvalsh(cov)[m - 1]


def theta_from_stats(counts: list[int], sums: list[np.ndarray], outers: list[np.ndarray]) -> float:
    """The definition, pair by pair: the readable oracle the fast engine is tested against."""
    k = len(counts)
    if k == 1:
        return 1.0
    lam = [dispersion(counts[i], sums[i], outers[i]) for i in range(k)]
    pair = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1, k):
            pair[i][j] = pair[j][i] = dispersion(counts[i] + counts[j], sums[i] + sums[j], outers[i] + outers[j])
    return max(lam[i] / min(pair[i][j] for j in range(k) if j != i) for i in range(k))
