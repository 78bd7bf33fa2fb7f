"""The feature agreement metric theta under each dispersion norm, against numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from topobench.mapping.managers import HMAOptions, make_manager, policy_for
from topobench.mapping.theta import DISPERSIONS, dispersion, dispersion_code, theta_from_stats
from topobench.protocols import Observation

#: the norm of a covariance matrix, as numpy computes it
NUMPY_NORM = {"trace": np.trace, "spectral": lambda c: np.linalg.norm(c, ord=2),
              "frobenius": lambda c: np.linalg.norm(c, "fro")}


def _stats(vectors: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    return len(vectors), vectors.sum(0), vectors.T @ vectors


def numpy_lambda(vectors: np.ndarray, norm: str) -> float:
    """The paper's lambda from the raw vectors: the norm of ``np.cov``, or M for a singleton."""
    if len(vectors) == 1:
        return float(vectors.shape[1])
    return float(NUMPY_NORM[norm](np.atleast_2d(np.cov(vectors, rowvar=False))))


def numpy_theta(clusters: list[np.ndarray], norm: str) -> float:
    k = len(clusters)
    if k == 1:
        return 1.0
    lam = [numpy_lambda(c, norm) for c in clusters]
    return max(lam[i] / min(numpy_lambda(np.vstack([clusters[i], clusters[j]]), norm) for j in range(k) if j != i)
               for i in range(k))


def test_dispersion_by_hand_on_three_points():
    """(0,0), (2,0), (0,2): covariance [[4/3, -2/3], [-2/3, 4/3]], eigenvalues 2 and 2/3."""
    n, s, S = _stats(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]))
    got = {name: dispersion(n, s, S, dispersion_code(name)) for name in DISPERSIONS}
    assert got == pytest.approx({"trace": 8 / 3, "spectral": 2.0, "frobenius": math.sqrt(40) / 3}, rel=1e-12)


@pytest.mark.parametrize("norm", DISPERSIONS)
@pytest.mark.parametrize("m", [1, 2, 4, 7])
def test_a_singleton_has_dispersion_m_under_every_norm(norm, m):
    f = np.random.default_rng(m).normal(size=(1, m)) * 100
    assert dispersion(*_stats(f), dispersion_code(norm)) == float(m)


@pytest.mark.parametrize("norm", DISPERSIONS)
@pytest.mark.parametrize("seed", range(40))
def test_dispersion_and_theta_agree_with_numpy_on_random_clusters(norm, seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 7))
    k = int(rng.integers(1, 7))
    centres = rng.normal(0.0, rng.choice([0.5, 2.0, 8.0]), size=(k, m))
    clusters = [c + rng.normal(size=(int(rng.integers(1, 9)), m)) for c in centres]
    code = dispersion_code(norm)
    for c in clusters:
        assert dispersion(*_stats(c), code) == pytest.approx(numpy_lambda(c, norm), rel=1e-9, abs=1e-12)
    counts, sums, outers = zip(*(_stats(c) for c in clusters))
    assert theta_from_stats(list(counts), list(sums), list(outers), code) == pytest.approx(
        numpy_theta(clusters, norm), rel=1e-9)


def test_theta_by_hand_on_two_clusters_on_a_line():
    """A = {(0,0), (2,0)}, B = {(10,0)}: every norm sees only x's variance, lambda_A = 2,
    lambda_B = M = 2, lambda_AB = var(0, 2, 10) = 28, so theta = 2/28."""
    a, b = np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([[10.0, 0.0]])
    for norm in DISPERSIONS:
        stats = [_stats(a), _stats(b)]
        counts, sums, outers = (list(x) for x in zip(*stats))
        assert theta_from_stats(counts, sums, outers, dispersion_code(norm)) == pytest.approx(1 / 14, rel=1e-12)


@pytest.mark.parametrize("engine", ["fast", "reference"])
@pytest.mark.parametrize("norm", DISPERSIONS)
def test_the_manager_option_sets_the_norm_of_the_held_models_theta(engine, norm):
    """Walk back and forth on one edge (degree 1 at both ends): the only model is two
    vertices, vertex 0 seen twice (f0, f2), vertex 1 once (f1); its theta is numpy's."""
    rng = np.random.default_rng(3)
    f = rng.normal(0.0, 3.0, size=(3, 4))
    mgr = make_manager("hma", HMAOptions(use_features=True, omega=1e9, dispersion=norm, engine=engine))
    mgr.start(Observation(degree=1, features=tuple(f[0])))
    for obs in f[1:]:
        mgr.update(0, Observation(degree=1, features=tuple(obs)))
    [top] = mgr.ranked()
    assert top["vertices"] == 2 and top["closed"]
    assert top["theta"] == pytest.approx(numpy_theta([f[[0, 2]], f[[1]]], norm), rel=1e-9)
    assert policy_for("hma", HMAOptions(dispersion=norm)).dispersion == norm


def test_the_default_dispersion_is_the_trace():
    assert HMAOptions().dispersion == "trace" and policy_for("hma", HMAOptions()).norm == dispersion_code("trace")
