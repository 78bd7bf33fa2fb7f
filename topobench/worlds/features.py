"""Per-vertex feature vectors (paper §V-B).

Each vertex gets a feature mean drawn from a zero-mean Gaussian whose spread is
the paper's *separation metric* sigma (larger sigma, better separated
vertices); each visit observes ``mean + N(0, I_M)``.  Both draws come from the
trial's generator, so a trial's seed fixes the means and every noisy
observation.

The paper's text sets "each diagonal element of the covariance matrix" to
sigma, which reads as a variance; its numbers (Table IV, Fig. 17, Fig. 14) fit
sigma as a standard deviation instead.  ``sigma_is`` chooses: ``"std"`` (the
default, the reading the numbers support) draws means from
``N(0, sigma^2 I_M)``, ``"variance"`` from ``N(0, sigma I_M)``.
"""

from __future__ import annotations

from typing import get_args

import numpy as np

from ..protocols import SigmaIs

DEFAULT_M = 4


def draw_feature_means(n: int, sigma: float, rng: np.random.Generator, m: int = DEFAULT_M,
                       sigma_is: SigmaIs = "std") -> np.ndarray:
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0, got {sigma}")
    if sigma_is not in get_args(SigmaIs):
        raise ValueError(f"sigma_is must be one of {get_args(SigmaIs)}, got {sigma_is!r}")
    return rng.normal(0.0, sigma if sigma_is == "std" else np.sqrt(sigma), size=(n, m))


def observe_features(mean: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return mean + rng.normal(0.0, 1.0, size=mean.shape)
