"""The seed aggregates against independent computations (scipy's trimmed mean and bootstrap)."""

import numpy as np
import pytest
from scipy import stats

from agents.evaluation import seed_stats


def test_iqm_is_scipys_trimmed_mean_when_the_count_divides_by_four():
    x = np.random.default_rng(1).random((8, 2))
    assert seed_stats.iqm(x) == pytest.approx(stats.trim_mean(x.ravel(), 0.25))


@pytest.mark.parametrize("n", [3, 5, 10, 7])
def test_iqm_weights_the_boundary_scores_by_their_share(n):
    # each score repeated 4 times: a count divisible by 4 whose trimmed mean is the weighted IQM
    x = np.random.default_rng(n).random(n)
    assert seed_stats.iqm(x) == pytest.approx(stats.trim_mean(np.repeat(x, 4), 0.25))


def test_iqm_ignores_one_collapsed_seed_the_mean_does_not():
    scores = np.array([[0.98, 0.9], [0.99, 0.92], [0.97, 0.88], [0.0, 0.05], [0.99, 0.91]])
    assert seed_stats.iqm(scores) > 0.9 > seed_stats.mean(scores)


def test_bootstrap_interval_of_one_task_agrees_with_scipy():
    x = np.random.default_rng(3).random(10)
    lo, hi = seed_stats.stratified_bootstrap_ci(x, seed_stats.mean, reps=4000, seed=1)
    ref = stats.bootstrap((x,), np.mean, n_resamples=4000, method="percentile",
                          random_state=np.random.default_rng(2)).confidence_interval
    assert lo == pytest.approx(ref.low, abs=0.02) and hi == pytest.approx(ref.high, abs=0.02)
    assert lo < x.mean() < hi


def test_stratified_bootstrap_keeps_each_task():
    # one run per task: a stratified resample can only pick that run, the interval is a point
    scores = np.array([[0.2, 0.9]])
    assert seed_stats.stratified_bootstrap_ci(scores, seed_stats.mean) == pytest.approx((0.55, 0.55))
    # a constant matrix: the interval is the constant
    assert seed_stats.stratified_bootstrap_ci(np.full((5, 2), 0.7)) == pytest.approx((0.7, 0.7))


def test_bootstrap_is_seeded():
    x = np.random.default_rng(4).random((5, 2))
    assert seed_stats.stratified_bootstrap_ci(x, seed=7) == seed_stats.stratified_bootstrap_ci(x, seed=7)


def test_performance_profile_counts_scores_above_each_threshold():
    scores = np.array([[0.5, 1.0], [0.9, 0.95], [0.0, 0.6]])
    prof = seed_stats.performance_profile(scores, [0.0, 0.5, 0.9, 0.99])
    assert prof["share"] == pytest.approx([5 / 6, 4 / 6, 2 / 6, 1 / 6])
    assert all(lo <= s <= hi for lo, s, hi in zip(prof["low"], prof["share"], prof["high"], strict=True))


def test_aggregate_names_worst_and_best_run():
    scores = np.array([[0.9, 0.8], [0.1, 0.2], [1.0, 0.99]])
    agg = seed_stats.aggregate(scores, ["seed0", "seed1", "seed2"], ["paper", "wide"])
    assert agg["worst_run"] == {"run": "seed1", "mean": pytest.approx(0.15)}
    assert agg["best_run"]["run"] == "seed2"
    assert agg["iqm_ci95"][0] <= agg["iqm"] <= agg["iqm_ci95"][1]
    assert agg["median_per_task"] == {"paper": pytest.approx(0.9), "wide": pytest.approx(0.8)}


@pytest.mark.parametrize("bad", [[], [[np.nan, 1.0]], np.zeros((2, 2, 2))])
def test_bad_scores_are_refused(bad):
    with pytest.raises(ValueError, match="scores"):
        seed_stats.iqm(bad)
