"""Per-vertex feature vectors (paper §V-B).

Each vertex gets a feature mean drawn from ``N(0, sigma * I_M)`` (the paper's
*separation metric* sigma is a variance: larger sigma, better separated
vertices).  Each visit observes ``mean + N(0, I_M)``.  Both draws come from the
trial's generator, so a trial's seed fixes the means and every noisy
observation.
"""

from __future__ import annotations

import numpy as np

DEFAULT_M = 4


def draw_feature_means(n: int, sigma: float, rng: np.random.Generator, m: int = DEFAULT_M) -> np.ndarray:
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0, got {sigma}")
    return rng.normal(0.0, np.sqrt(sigma), size=(n, m))


def observe_features(mean: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return mean + rng.normal(0.0, 1.0, size=mean.shape)
