"""Aggregates over runs as rliable computes them (Agarwal et al., 2021): the interquartile mean,
the probability of improvement, and their stratified-bootstrap intervals, over tasks (datasets)
each holding its seeds' scores. Pure functions of score arrays; ``enoto plot`` writes them into
scores.md."""

from __future__ import annotations

import numpy as np
from scipy.stats import trim_mean

IQM_RESAMPLES = 2000
"""Bootstrap resamples of the IQM's confidence interval (rliable's default is 2,000 too)."""
IQM_SEED = 0
"""The bootstrap's seed: the same runs give the same interval, so that scores.md is reproducible."""


def iqm(scores) -> float:
    """Interquartile mean: the mean of the middle 50 % of all the scores pooled, what is left after
    cutting ⌊n / 4⌋ of the n scores from each end of their sorted order (rliable's
    ``aggregate_iqm``, ``scipy.stats.trim_mean(x, 0.25)``); n < 4 cuts nothing (the mean)."""
    return float(trim_mean(np.concatenate([np.ravel(np.asarray(s, dtype=float)) for s in scores]), 0.25))


def iqm_interval(
    strata, resamples: int = IQM_RESAMPLES, seed: int = IQM_SEED, level: float = 0.95
) -> tuple[float, float, float] | None:
    """(IQM, low, high): the IQM of the scores of every stratum pooled, and the percentile
    interval at ``level`` of the IQMs of ``resamples`` stratified bootstrap resamples (rliable's
    ``StratifiedBootstrap``: each resample draws, within every stratum apart (a label's datasets,
    each holding its seeds' scores), as many scores as the stratum holds, with replacement), from
    ``numpy.random.default_rng(seed)``. None when there is no score or one is NaN."""
    strata = [np.asarray(s, dtype=float).ravel() for s in strata]
    strata = [s for s in strata if s.size]
    if not strata or any(np.isnan(s).any() for s in strata):
        return None
    rng = np.random.default_rng(seed)
    draws = np.concatenate([s[rng.integers(0, s.size, size=(resamples, s.size))] for s in strata], axis=1)
    low, high = np.percentile(trim_mean(draws, 0.25, axis=1), [50 * (1 - level), 50 * (1 + level)])
    return iqm(strata), float(low), float(high)


def _pairwise_win(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) for one task, the Mann–Whitney U statistic over the n·m pairs, a tie counting ½
    (rliable's ``probability_of_improvement`` per task)."""
    diff = x[:, None] - y[None, :]
    return float(np.mean((diff > 0) + 0.5 * (diff == 0)))


def probability_of_improvement(x_tasks, y_tasks) -> float:
    """P(X > Y): for each task, the probability that a run of X scores above a run of Y (ties ½),
    averaged over the tasks (rliable's ``metrics.probability_of_improvement``). ``x_tasks`` and
    ``y_tasks``: per task, the scores of X's and of Y's runs (their counts may differ)."""
    pairs = [(np.asarray(x, float).ravel(), np.asarray(y, float).ravel()) for x, y in zip(x_tasks, y_tasks)]
    return float(np.mean([_pairwise_win(x, y) for x, y in pairs]))


def probability_of_improvement_interval(
    x_tasks, y_tasks, resamples: int = IQM_RESAMPLES, seed: int = IQM_SEED, level: float = 0.95
) -> tuple[float, float, float] | None:
    """(P(X > Y), low, high): the estimate and the percentile interval at ``level`` of its values
    over ``resamples`` stratified bootstrap resamples, each drawing within every task, for X and
    for Y apart, as many runs as it holds, with replacement (rliable's ``StratifiedBootstrap`` of
    the two score matrices). None when a task of either holds no score or a NaN."""
    pairs = [(np.asarray(x, float).ravel(), np.asarray(y, float).ravel()) for x, y in zip(x_tasks, y_tasks)]
    if not pairs or any(not x.size or not y.size or np.isnan(x).any() or np.isnan(y).any() for x, y in pairs):
        return None
    rng = np.random.default_rng(seed)
    values = np.zeros(resamples)
    for x, y in pairs:
        xs = x[rng.integers(0, x.size, size=(resamples, x.size))]  # (R, n)
        ys = y[rng.integers(0, y.size, size=(resamples, y.size))]  # (R, m)
        diff = xs[:, :, None] - ys[:, None, :]  # (R, n, m)
        values += np.mean((diff > 0) + 0.5 * (diff == 0), axis=(1, 2))
    values /= len(pairs)
    low, high = np.percentile(values, [50 * (1 - level), 50 * (1 + level)])
    return probability_of_improvement(*zip(*pairs)), float(low), float(high)
