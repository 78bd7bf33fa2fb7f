"""95% confidence intervals for the leaderboards and the reproduction report.

Why these methods and not one percentile bootstrap for everything: a percentile
bootstrap of a proportion is zero-width whenever every trial agrees (15 of 15
solved gives ``[1.00, 1.00]``), which claims a certainty 15 trials cannot give;
and trials that share a world (several seeds per world) are not independent, so
counting them as independent makes an interval too narrow.  Hence:

* **a proportion, one trial per world** — the exact binomial (Clopper–Pearson)
  interval, ``scipy.stats.binomtest(k, n).proportion_ci("exact")``; 15/15 gives
  [0.78, 1.00].  Exact rather than Wilson: it never undercovers, and at the
  boards' sizes (6-100 trials) the extra width is small.
* **a proportion whose trials share worlds**, and **a mean of per-suite
  proportions** (a track's overall standing) — Clopper–Pearson on the *effective
  sample size* ``p(1-p) / v`` (Korn & Graubard 1998, the survey-statistics
  interval for clustered binary data), where ``v`` is the variance of the
  estimate under a bootstrap that resamples whole worlds (within each suite, for
  a standing: a stratified bootstrap).  Correlated trials within a world raise
  ``v`` and so shrink the effective size and widen the interval; the effective
  size is capped at the number of trials.  When the estimate is 0 or 1, or
  there is one world, the data cannot show how alike a world's trials are, and
  the effective size is the number of worlds (each world one observation).
* **a median or a mean of numbers** — a 95% percentile bootstrap
  (``scipy.stats.bootstrap``, 2000 resamples, seeded, so a board renders the
  same every time), resampling worlds rather than trials when several trials
  share a world.

Every function takes an optional ``worlds`` sequence (one label per value;
values with the same label share a world); without it each value is its own
world.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
N_RESAMPLES = 2000
SEED = 0

#: One sentence per method, printed under every table that uses it.
METHODS: dict[str, str] = {
    "exact": "exact binomial (Clopper-Pearson) interval, one trial per world",
    "clustered": "Clopper-Pearson on the effective sample size from a bootstrap over worlds (Korn-Graubard), "
                 "as trials share worlds",
    "stratified": "Clopper-Pearson on the effective sample size from a bootstrap over worlds within each suite "
                  "(Korn-Graubard)",
    "bootstrap": f"percentile bootstrap ({N_RESAMPLES} resamples, seeded) over trials",
    "world-bootstrap": f"percentile bootstrap ({N_RESAMPLES} resamples, seeded) over worlds, as trials share worlds",
}


@dataclass(frozen=True)
class Interval:
    """A 95% interval ``[low, high]`` and the key of the method (:data:`METHODS`) that made it."""

    low: float
    high: float
    method: str

    def pair(self) -> list[float]:
        return [self.low, self.high]

    def known(self) -> list[float] | None:
        """``[low, high]``, or None when there is no interval (too few values: NaN bounds),
        so that boards and reports print "-" rather than ``[nan, nan]``."""
        return None if math.isnan(self.low) or math.isnan(self.high) else self.pair()


def clopper_pearson(successes: float, n: float) -> tuple[float, float]:
    """The exact binomial interval from beta quantiles, defined for a non-integral
    (effective) count too; for whole numbers it equals ``binomtest(k, n).proportion_ci("exact")``."""
    from scipy.stats import beta  # imported late: trial processes re-import a caller's __main__

    alpha = 1 - CONFIDENCE
    lo = 0.0 if successes <= 0 else float(beta.ppf(alpha / 2, successes, n - successes + 1))
    hi = 1.0 if successes >= n else float(beta.ppf(1 - alpha / 2, successes + 1, n - successes))
    return lo, hi


def _clusters(values: Sequence[float], worlds: Sequence[Hashable] | None) -> list[np.ndarray]:
    """The values grouped by world, in first-seen order (each its own world without labels)."""
    if worlds is None:
        return [np.array([v], dtype=float) for v in values]
    if len(worlds) != len(values):
        raise ValueError("one world label per value")
    groups: dict[Hashable, list[float]] = {}
    for v, w in zip(values, worlds):
        groups.setdefault(w, []).append(float(v))
    return [np.array(g) for g in groups.values()]


def _ratio_bootstrap(strata: Sequence[list[np.ndarray]]) -> np.ndarray:
    """Bootstrap distribution of the mean over strata of each stratum's pooled mean,
    resampling whole worlds within each stratum (scipy.stats.bootstrap, vectorised).
    A stratum of one world has nothing to resample and adds no variance."""
    from scipy.stats import bootstrap

    sums = [np.array([g.sum() for g in s]) for s in strata]
    counts = [np.array([len(g) for g in s], dtype=float) for s in strata]
    fixed = [i for i, s in enumerate(strata) if len(s) < 2]  # one world: nothing to resample
    moving = [i for i in range(len(strata)) if i not in fixed]
    const = sum(sums[i].sum() / counts[i].sum() for i in fixed)
    if not moving:
        return np.full(1, const / len(strata))

    def stat(*idx: np.ndarray, axis: int = -1) -> np.ndarray:
        parts = [sums[i][ix].sum(axis=axis) / counts[i][ix].sum(axis=axis) for i, ix in zip(moving, idx)]
        return (sum(parts) + const) / len(strata)

    res = bootstrap(tuple(np.arange(len(strata[i])) for i in moving), stat, vectorized=True, paired=False,
                    n_resamples=N_RESAMPLES, method="percentile", confidence_level=CONFIDENCE,
                    random_state=np.random.default_rng(SEED))
    return np.asarray(res.bootstrap_distribution)


def _effective_cp(p: float, strata: Sequence[list[np.ndarray]]) -> tuple[float, float]:
    """Korn-Graubard: Clopper-Pearson at the effective size p(1-p)/v (v from the world bootstrap)."""
    n = sum(len(g) for s in strata for g in s)
    n_worlds = sum(len(s) for s in strata)
    if p <= 0 or p >= 1 or n_worlds < 2:  # nothing shows how alike a world's trials are: count worlds
        n_eff = float(n_worlds)
    else:  # v = 0: every world has the same fraction, so its trials count in full
        v = float(np.var(_ratio_bootstrap(strata), ddof=1))
        n_eff = min(float(n), p * (1 - p) / v) if v > 0 else float(n)
    n_eff = max(n_eff, 1.0)
    return clopper_pearson(p * n_eff, n_eff)


def proportion(flags: Sequence[bool], worlds: Sequence[Hashable] | None = None) -> Interval:
    """The interval of the fraction of true ``flags``: exact when each world has one
    trial, else Clopper-Pearson on the world-bootstrap effective size."""
    if not flags:
        return Interval(float("nan"), float("nan"), "exact")
    groups = _clusters([float(f) for f in flags], worlds)
    k, n = sum(bool(f) for f in flags), len(flags)
    if all(len(g) == 1 for g in groups):
        from scipy.stats import binomtest

        ci = binomtest(k, n).proportion_ci(confidence_level=CONFIDENCE, method="exact")
        return Interval(float(ci.low), float(ci.high), "exact")
    return Interval(*_effective_cp(k / n, [groups]), "clustered")


def mean_of_proportions(strata: Sequence[tuple[Sequence[bool], Sequence[Hashable] | None]]) -> tuple[float, Interval]:
    """The mean over strata (suites) of each stratum's fraction, each stratum weighing the
    same, with Clopper-Pearson on the effective size from a stratified world bootstrap."""
    if not strata or any(not flags for flags, _ in strata):
        raise ValueError("every stratum needs at least one value")
    groups = [_clusters([float(f) for f in flags], w) for flags, w in strata]
    p = float(np.mean([np.mean([bool(f) for f in flags]) for flags, _ in strata]))
    return p, Interval(*_effective_cp(p, groups), "stratified")


def _percentile(values: Sequence[float], worlds: Sequence[Hashable] | None,
                stat: Callable[..., np.ndarray]) -> Interval:
    from scipy.stats import bootstrap

    data = np.asarray(values, dtype=float)
    if len(data) < 2:
        return Interval(float("nan"), float("nan"), "bootstrap")
    groups = _clusters(data, worlds)
    rng = np.random.default_rng(SEED)
    common = {"n_resamples": N_RESAMPLES, "method": "percentile", "confidence_level": CONFIDENCE, "random_state": rng}
    if all(len(g) == 1 for g in groups):
        res = bootstrap((data,), stat, vectorized=True, **common)
        method = "bootstrap"
    elif len(groups) < 2:
        return Interval(float("nan"), float("nan"), "world-bootstrap")
    else:
        def pooled(idx: np.ndarray) -> float:
            return float(stat(np.concatenate([groups[i] for i in idx]), axis=-1))

        res = bootstrap((np.arange(len(groups)),), pooled, vectorized=False, **common)
        method = "world-bootstrap"
    ci = res.confidence_interval
    return Interval(float(ci.low), float(ci.high), method)


def median(values: Sequence[float], worlds: Sequence[Hashable] | None = None) -> Interval:
    """Percentile-bootstrap interval of the median, over worlds when trials share them."""
    return _percentile(values, worlds, np.median)


def mean(values: Sequence[float], worlds: Sequence[Hashable] | None = None) -> Interval:
    """Percentile-bootstrap interval of the mean, over worlds when trials share them."""
    return _percentile(values, worlds, np.mean)


__all__ = ["CONFIDENCE", "METHODS", "Interval", "clopper_pearson", "mean", "mean_of_proportions", "median",
           "proportion"]
