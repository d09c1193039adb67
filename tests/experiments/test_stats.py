"""The intervals over seeds: the percentile bootstrap stays inside the quantity's bounds, covers a
known mean about as often as it says, and handles one value and equal values."""

import math

import numpy as np
import pytest

from samarl.experiments.stats import (
    bootstrap_ci,
    difference_ci,
    interval,
    iqm,
    mean_ci,
    performance_profile,
    probability_of_improvement,
    score_matrix,
    stratified_bootstrap,
)


def test_bootstrap_interval_never_leaves_the_bounds_where_the_t_interval_does():
    values = [0.99, 1.0, 0.93]
    t = mean_ci(values)
    b = bootstrap_ci(values, 0.0, 1.0)
    assert t.high > 1.0  # the Student-t interval of an accuracy near 1 passes 1
    assert 0.93 <= b.low <= b.mean <= b.high <= 1.0
    assert b.mean == pytest.approx(np.mean(values))


def test_bootstrap_refuses_values_outside_the_bounds():
    with pytest.raises(ValueError, match=r"outside \[0.0, 1.0\]"):
        bootstrap_ci([0.5, 1.2], 0.0, 1.0)


def test_one_value_has_an_unbounded_interval_and_equal_values_a_point():
    one = bootstrap_ci([0.4], 0.0, 1.0)
    assert one.mean == 0.4 and math.isinf(one.low) and math.isinf(one.high) and one.n == 1
    same = bootstrap_ci([0.7] * 5, 0.0, 1.0)
    assert same.low == same.mean == same.high == pytest.approx(0.7)
    assert bootstrap_ci([], 0.0, 1.0).n == 0


def test_coverage_on_simulated_data_of_known_mean():
    """Beta(8, 2) accuracies (mean 0.8), 10 per sample, 400 samples: the 95 % percentile interval
    covers 0.8 in about 95 % of them (the percentile bootstrap runs a little short at small n;
    at n = 10 it is measured here at about 0.92)."""
    rng = np.random.default_rng(1)
    hits = 0
    trials = 400
    for k in range(trials):
        s = bootstrap_ci(rng.beta(8, 2, size=10), 0.0, 1.0, resamples=2000, seed=k)
        hits += s.low <= 0.8 <= s.high
    assert 0.88 <= hits / trials <= 0.99


def test_the_difference_of_two_means_covers_a_known_difference_and_stays_in_its_range():
    """Beta(8, 2) against Beta(7, 3) accuracies (means 0.8 and 0.7), 5 seeds each, 300 pairs: the
    interval of the change covers -0.1 about as often as the one-sample interval covers its mean,
    and never leaves [min(after) - max(before), max(after) - min(before)] (so never [-1, 1]); measured
    at 0.91 here."""
    rng = np.random.default_rng(2)
    hits, trials = 0, 300
    for k in range(trials):
        before, after = rng.beta(8, 2, size=5), rng.beta(7, 3, size=5)
        d = difference_ci(before, after, 0.0, 1.0, resamples=2000, seed=k)
        assert d.mean == pytest.approx(after.mean() - before.mean())
        assert after.min() - before.max() <= d.low <= d.mean <= d.high <= after.max() - before.min()
        hits += d.low <= -0.1 <= d.high
    assert 0.82 <= hits / trials <= 0.99


def test_the_difference_handles_one_value_equal_values_and_values_out_of_range():
    one = difference_ci([0.9], [0.8, 0.7], 0.0, 1.0)
    assert one.n == 1 and math.isinf(one.low) and math.isinf(one.high) and one.mean == pytest.approx(-0.15)
    same = difference_ci([0.9] * 3, [0.6] * 4, 0.0, 1.0)
    assert same.low == same.mean == same.high == pytest.approx(-0.3)
    with pytest.raises(ValueError, match="outside"):
        difference_ci([0.5, 1.5], [0.5], 0.0, 1.0)


def test_interval_uses_the_bounds_of_the_metric():
    assert interval([0.99, 1.0, 0.93], "accuracy").high <= 1.0
    with pytest.raises(ValueError, match="outside"):
        interval([-1.0, 2.0], "distance_error_m")
    # the return is unbounded: negative values are fine
    r = interval([-5.0, -3.0, -4.0], "return")
    assert r.low <= r.mean <= r.high <= -3.0


def test_iqm_is_the_mean_of_the_middle_half():
    scores = np.arange(8.0).reshape(4, 2)  # 0..7: the middle half is 2, 3, 4, 5
    assert iqm(scores) == pytest.approx(3.5)
    assert iqm([[0.0, 100.0], [1.0, 2.0], [2.0, 1.0], [1.5, -50.0]]) == pytest.approx(np.mean([1.0, 1.0, 1.5, 2.0]))
    with pytest.raises(ValueError, match=r"\[runs, tasks\]"):
        iqm([1.0, 2.0])


def test_probability_of_improvement_counts_ties_as_half_and_is_antisymmetric():
    x = np.array([[0.9, 0.5], [0.8, 0.5]])
    y = np.array([[0.1, 0.5], [0.2, 0.5], [0.3, 0.5]])
    assert probability_of_improvement(x, y) == pytest.approx((1.0 + 0.5) / 2)
    rng = np.random.default_rng(0)
    a, b = rng.random((5, 3)), rng.random((4, 3))
    assert probability_of_improvement(a, b) + probability_of_improvement(b, a) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="same scenarios"):
        probability_of_improvement(a, b[:, :2])


def test_performance_profile_is_the_fraction_above_each_threshold():
    scores = np.array([[0.1, 0.6], [0.4, 0.9]])
    profile = performance_profile(scores, [0.0, 0.5, 0.95])
    np.testing.assert_allclose(profile, [1.0, 0.5, 0.0])


def test_stratified_bootstrap_resamples_within_tasks():
    """Task 0's runs are all 0 and task 1's all 1: a resample that mixed tasks would move the
    mean, one within tasks keeps it at 0.5 exactly."""
    scores = np.array([[0.0, 1.0]] * 4)
    point, low, high = stratified_bootstrap(lambda s: s.mean(), scores, resamples=500)
    assert point == low == high == pytest.approx(0.5)
    rng = np.random.default_rng(3)
    noisy = rng.beta(8, 2, size=(5, 3))
    point, low, high = stratified_bootstrap(iqm, noisy, resamples=2000)
    assert 0.0 <= low < point < high <= 1.0
    one_run = stratified_bootstrap(iqm, noisy[:1], resamples=10)
    assert math.isinf(one_run[1]) and math.isinf(one_run[2])


def test_stratified_bootstrap_covers_a_known_probability_of_improvement():
    """X ~ N(0.5, 1), Y ~ N(0, 1) on 3 tasks with 5 runs each: P(X > Y) = Phi(0.5 / sqrt 2) = 0.638.
    The 95 % interval covers it in most samples (the percentile bootstrap of 5 runs runs short)."""
    truth = 0.6382
    rng = np.random.default_rng(7)
    trials, hits = 60, 0
    for k in range(trials):
        x, y = rng.normal(0.5, 1.0, (5, 3)), rng.normal(0.0, 1.0, (5, 3))
        _, low, high = stratified_bootstrap(probability_of_improvement, x, y, resamples=400, seed=k)
        hits += low <= truth <= high
    assert hits / trials >= 0.8


def test_score_matrix_keeps_the_seeds_every_task_has():
    per_task = {"a": {0: 0.1, 1: 0.2, 2: 0.3}, "b": {1: 0.5, 2: 0.6, 5: 0.9}}
    scores, seeds = score_matrix(per_task, ["a", "b"])
    assert seeds == [1, 2]
    np.testing.assert_allclose(scores, [[0.2, 0.5], [0.3, 0.6]])


def test_agrees_with_rliable_on_recorded_scores():
    """rliable 1.2.0's `metrics.aggregate_iqm` and `metrics.probability_of_improvement` on these
    scores (run once beside this module) give 0.7520215371890511 and 0.8333333333333334; the
    score distribution at these thresholds is rliable's `create_performance_profile`."""
    rng = np.random.default_rng(11)
    x, y = rng.beta(8, 2, size=(5, 3)), rng.beta(5, 3, size=(4, 3))
    assert iqm(x) == pytest.approx(0.7520215371890511, abs=1e-12)
    assert probability_of_improvement(x, y) == pytest.approx(0.8333333333333334, abs=1e-12)
    np.testing.assert_allclose(
        performance_profile(x, [0.2, 0.5, 0.7, 0.8, 0.9]), [1.0, 1.0, 2 / 3, 1 / 3, 2 / 15], atol=1e-12
    )
