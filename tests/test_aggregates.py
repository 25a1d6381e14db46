"""Aggregates as rliable computes them: the probability of improvement and the mean against
rliable's own functions, the performance profile by its definition, and their stratified-bootstrap
intervals."""

import numpy as np
import pytest

from enoto.views.aggregates import (
    mean_interval,
    mean_score,
    performance_profile,
    performance_profile_interval,
    probability_of_improvement,
    probability_of_improvement_interval,
)


def test_probability_of_improvement_is_rliables():
    from rliable import metrics

    rng = np.random.default_rng(0)
    x = rng.integers(0, 6, size=(5, 3)).astype(float)  # (runs, tasks), integer scores: ties happen
    y = rng.integers(0, 6, size=(4, 3)).astype(float)
    assert probability_of_improvement(x.T, y.T) == pytest.approx(metrics.probability_of_improvement(x, y))
    assert probability_of_improvement(y.T, x.T) == pytest.approx(1 - probability_of_improvement(x.T, y.T))


def test_its_interval_is_a_reproducible_stratified_bootstrap():
    x, y = [[40.0, 60.0, 80.0], [5.0, 6.0]], [[30.0, 60.0, 70.0], [5.0, 7.0]]
    p, low, high = probability_of_improvement_interval(x, y)
    assert p == pytest.approx((5.5 / 9 + 1.5 / 4) / 2) and low <= p <= high and high - low > 0.1
    assert probability_of_improvement_interval(x, y) == (p, low, high)
    assert probability_of_improvement_interval(x, y, seed=1) != (p, low, high)
    assert probability_of_improvement_interval([[3.0] * 4], [[3.0] * 5]) == (0.5, 0.5, 0.5)  # all ties
    assert probability_of_improvement_interval([[9.0, 8.0]], [[1.0, 2.0, 3.0]]) == (1.0, 1.0, 1.0)
    assert probability_of_improvement_interval([[1.0, float("nan")]], [[1.0]]) is None
    assert probability_of_improvement_interval([[]], [[1.0]]) is None


def test_scores_md_gives_the_first_labels_probability_of_improvement(tmp_path):
    from test_plotting import _seeds_folder

    from enoto.views.plotting import plot_sweep

    a = _seeds_folder(tmp_path / "A", finals=(40.0, 60.0, 80.0))
    b = _seeds_folder(tmp_path / "B", finals=(30.0, 60.0, 70.0))
    result = plot_sweep([a, b], tmp_path / "plots")
    (row,) = result["improvement"]
    assert (row["label"], row["against"], row["datasets"]) == ("cql-sac (A)", "cql-sac (B)", 1)  # one method
    assert row["final_p"] == pytest.approx(5.5 / 9)
    online_means = lambda finals: [(30.0 + f) / 2 for f in finals]  # noqa: E731  # online evaluations: 30, final
    assert row["online_p"] == pytest.approx(
        probability_of_improvement([online_means((40, 60, 80))], [online_means((30, 60, 70))])
    )
    text = (tmp_path / "plots" / "scores.md").read_text()
    assert f"| cql-sac (B) | 1 | {row['final_p']:.2f} [{row['final_p_low']:.2f}, {row['final_p_high']:.2f}] |" in text


def test_the_mean_is_rliables_and_its_interval_keeps_each_tasks_count():
    from rliable import metrics

    rng = np.random.default_rng(1)
    x = rng.normal(50, 10, size=(5, 3))  # (runs, tasks)
    assert mean_score(x.T) == pytest.approx(metrics.aggregate_mean(x))
    value, low, high = mean_interval(x.T)
    assert value == pytest.approx(x.mean()) and low < value < high
    assert mean_interval(x.T) == (value, low, high) and mean_interval(x.T, seed=1) != (value, low, high)
    assert mean_interval([[0.0] * 3, [100.0] * 3]) == (50.0, 50.0, 50.0)  # each task's scores equal: no width
    assert mean_score([[0.0], [10.0, 20.0, 30.0]]) == 10.0  # tasks weigh the same (a pooled mean: 15)
    assert mean_interval([[0.0], [10.0, 10.0, 10.0]]) == (5.0, 5.0, 5.0)  # resampled within each task
    assert mean_interval([[1.0, float("nan")]]) is None and mean_interval([[]]) is None


def test_the_performance_profile_is_the_share_of_runs_above_each_threshold():
    strata = [[10.0, 20.0, 30.0, 40.0], [25.0, 35.0, 45.0, 55.0]]
    taus = np.array([0.0, 20.0, 30.0, 50.0, 60.0])
    pooled = [v for s in strata for v in s]
    expected = [sum(v > t for v in pooled) / len(pooled) for t in taus]  # rliable's run_score_deviation
    np.testing.assert_allclose(performance_profile(strata, taus), expected)
    share, low, high = performance_profile_interval(strata, taus)
    np.testing.assert_allclose(share, expected)
    assert np.all(low <= share) and np.all(share <= high) and np.all(np.diff(share) <= 0)
    assert (low[0], high[0], low[-1], high[-1]) == (1.0, 1.0, 0.0, 0.0)  # above or below every score
    assert high[2] - low[2] > 0.1
    # per task, then averaged: a task of one run weighs as one of three
    np.testing.assert_allclose(performance_profile([[0.0], [10.0, 20.0, 30.0]], [5.0]), [0.5])
    # resampled within each task: four 0s and four 100s keep half above 50 in every resample
    assert performance_profile_interval([[0.0] * 4, [100.0] * 4], [50.0]) == ([0.5], [0.5], [0.5])
    assert performance_profile_interval([[1.0, float("nan")]], taus) is None
    assert performance_profile([[1.0, float("nan")]], taus) is None and performance_profile([], taus) is None


def test_the_profiles_thresholds_start_below_every_score_and_end_above_them():
    from enoto.views.plotting import PROFILE_THRESHOLDS, profile_thresholds

    finals = [10.0, 20.0, 40.0]
    taus = profile_thresholds(finals)
    assert len(taus) == PROFILE_THRESHOLDS and taus[0] < 10.0 and taus[-1] > 40.0
    share = performance_profile([finals], taus)
    assert share[0] == 1.0 and share[-1] == 0.0
    assert profile_thresholds([5.0, 5.0])[0] < 5.0 < profile_thresholds([5.0, 5.0])[-1]  # no range: ±5 % of 1
