"""Aggregates over runs as rliable computes them (Agarwal et al., 2021): the interquartile mean,
the mean, the probability of improvement, the performance profile (score distribution), and
their stratified-bootstrap intervals, over tasks (datasets) each holding its seeds' scores. Pure
functions of score arrays; ``enoto plot`` writes them into scores.md and profile figures."""

from __future__ import annotations

import numpy as np

IQM_RESAMPLES = 2000
"""Bootstrap resamples of the IQM's confidence interval (rliable's default is 2,000 too)."""
IQM_SEED = 0
"""The bootstrap's seed: the same runs give the same interval, so that scores.md is reproducible."""


def _trim_mean(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """``scipy.stats.trim_mean(x, 0.25, axis)``, scipy.stats imported here: it takes 1.5–2 s to import,
    and every ``enoto run`` loads this module through its curve's drawing, which needs none of it."""
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


def iqm(scores) -> float:
    """Interquartile mean: the mean of the middle 50 % of all the scores pooled, what is left after
    cutting ⌊n / 4⌋ of the n scores from each end of their sorted order (rliable's
    ``aggregate_iqm``, ``scipy.stats.trim_mean(x, 0.25)``); n < 4 cuts nothing (the mean)."""
    return float(_trim_mean(np.concatenate([np.ravel(np.asarray(s, dtype=float)) for s in scores])))


def _strata(strata) -> list[np.ndarray] | None:
    """The non-empty strata as float arrays; None when none is left or one holds a NaN."""
    arrays = [np.asarray(x, dtype=float).ravel() for x in strata]
    arrays = [x for x in arrays if x.size]
    return None if not arrays or any(np.isnan(x).any() for x in arrays) else arrays


def _resampled(strata: list[np.ndarray], resamples: int, seed: int) -> list[np.ndarray]:
    """Per stratum, ``resamples`` draws of as many of its scores as it holds, with replacement, from
    ``numpy.random.default_rng(seed)`` (rliable's ``StratifiedBootstrap``): [(R, n_k)]."""
    rng = np.random.default_rng(seed)
    return [x[rng.integers(0, x.size, size=(resamples, x.size))] for x in strata]


def _percentiles(values: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """The percentile interval at ``level`` over the resamples' axis 0."""
    low, high = np.percentile(values, [50 * (1 - level), 50 * (1 + level)], axis=0)
    return low, high


def iqm_interval(
    strata, resamples: int = IQM_RESAMPLES, seed: int = IQM_SEED, level: float = 0.95
) -> tuple[float, float, float] | None:
    """(IQM, low, high): the IQM of the scores of every stratum pooled, and the percentile
    interval at ``level`` of the IQMs of ``resamples`` stratified bootstrap resamples (rliable's
    ``StratifiedBootstrap``: each resample draws, within every stratum apart (a label's datasets,
    each holding its seeds' scores), as many scores as the stratum holds, with replacement), from
    ``numpy.random.default_rng(seed)``. None when there is no score or one is NaN."""
    arrays = _strata(strata)
    if arrays is None:
        return None
    low, high = _percentiles(_trim_mean(np.concatenate(_resampled(arrays, resamples, seed), axis=1), axis=1), level)
    return iqm(arrays), float(low), float(high)


def mean_score(strata) -> float:
    """The mean over strata (tasks) of each stratum's mean over its runs (rliable's ``aggregate_mean``):
    every task weighs the same whatever its number of runs. NaN when there is no score or one is NaN."""
    arrays = _strata(strata)
    return float("nan") if arrays is None else float(np.mean([x.mean() for x in arrays]))


def mean_interval(
    strata, resamples: int = IQM_RESAMPLES, seed: int = IQM_SEED, level: float = 0.95
) -> tuple[float, float, float] | None:
    """(mean, low, high): :func:`mean_score` and its stratified-bootstrap percentile interval, the
    resamples drawn as :func:`iqm_interval`'s. None when there is no score or one is NaN."""
    arrays = _strata(strata)
    if arrays is None:
        return None
    low, high = _percentiles(np.mean([r.mean(axis=1) for r in _resampled(arrays, resamples, seed)], axis=0), level)
    return mean_score(arrays), float(low), float(high)


def _shares_above(strata: list[np.ndarray], taus: np.ndarray) -> np.ndarray:
    """Mean over strata of each one's share of runs above each τ: [(..., n_k)], (T,) -> (..., T)."""
    return np.mean([np.mean(x[..., None, :] > taus[:, None], axis=-1) for x in strata], axis=0)


def performance_profile(strata, taus) -> np.ndarray | None:
    """The score distribution at each threshold τ: per stratum (task) the share of its runs scoring
    above τ, averaged over strata as :func:`mean_score` averages (rliable's
    ``create_performance_profile`` with ``use_score_distribution``, which for equal run counts is the
    share of all runs): (T,) thresholds -> (T,). None when there is no score or one is NaN."""
    arrays = _strata(strata)
    return None if arrays is None else _shares_above(arrays, np.asarray(taus, dtype=float))


def performance_profile_interval(
    strata, taus, resamples: int = IQM_RESAMPLES, seed: int = IQM_SEED, level: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(profile, low, high), each (T,): :func:`performance_profile` and its pointwise stratified
    bootstrap percentile band. None when there is no score or one is NaN."""
    arrays = _strata(strata)
    if arrays is None:
        return None
    taus = np.asarray(taus, dtype=float)
    shares = _shares_above(_resampled(arrays, resamples, seed), taus)  # (R, T)
    low, high = _percentiles(shares, level)
    return _shares_above(arrays, taus), low, high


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
    low, high = _percentiles(values, level)
    return probability_of_improvement(*zip(*pairs)), float(low), float(high)
