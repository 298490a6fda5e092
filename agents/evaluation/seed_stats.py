"""Aggregates over training seeds, as Agarwal et al. (2021, "Deep RL at the edge of the
statistical precipice") recommend for a few runs: the interquartile mean (IQM) and the mean
of the runs' scores with stratified-bootstrap 95 % confidence intervals, and performance
profiles (the share of runs scoring above each threshold τ).

A *score* here is one run's success rate (0 to 1) on one *task*; the tasks of a PPO set
are its test cells (its own set from the paper's start and from the wide start), and a
score matrix is ``scores[run, task]``. The stratified bootstrap resamples the runs with
replacement *within each task* (so every task keeps its weight) and recomputes the
aggregate; the interval is the percentile interval of those resamples. This is rliable's
``get_interval_estimates`` with its default percentile method, written out in numpy so that
the project needs no further dependency.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["iqm", "mean", "stratified_bootstrap_ci", "performance_profile", "aggregate"]

BOOTSTRAP_REPS = 2000
"""Bootstrap resamples per interval (rliable's default is 50,000; 2,000 keeps a report
under a second and its interval ends within about half a percentage point)."""


def _matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"scores must be a non-empty [runs, tasks] matrix, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores must be finite (an errored run has no score: leave it out)")
    return x


def _resamples(x: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """``reps`` stratified bootstrap resamples of ``x[run, task]``, shape (reps, runs, tasks):
    each task's column replaced by ``runs`` draws with replacement from that column."""
    runs, tasks = x.shape
    picks = np.random.default_rng(seed).integers(0, runs, size=(reps, runs, tasks))
    return np.take_along_axis(np.broadcast_to(x, (reps, runs, tasks)), picks, axis=1)


def iqm(scores) -> float:
    """The interquartile mean of all scores of a ``[runs, tasks]`` matrix (or a vector): the
    mean of the middle 50 % once sorted, with the boundary scores weighted by the fraction
    of them inside the middle half (so it is defined for any count, e.g. 5 runs × 2 tasks),
    as ``scipy.stats.trim_mean(x, 0.25)`` is for counts divisible by 4."""
    x = np.sort(_matrix(scores).ravel())
    n = x.size
    lo, hi = 0.25 * n, 0.75 * n
    # weight of each sorted score: the length of [i, i+1] ∩ [lo, hi]
    edges = np.arange(n + 1)
    w = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)
    return float(np.dot(w, x) / w.sum())


def mean(scores) -> float:
    """The mean of all scores of a ``[runs, tasks]`` matrix (or a vector)."""
    return float(_matrix(scores).mean())


def stratified_bootstrap_ci(scores, statistic: Callable[[np.ndarray], float] = iqm, *,
                            reps: int = BOOTSTRAP_REPS, seed: int = 0,
                            level: float = 0.95) -> tuple[float, float]:
    """The percentile ``level`` interval of ``statistic`` over ``reps`` stratified bootstrap
    resamples of ``scores[run, task]``: in each, every task's column is replaced by ``runs``
    draws with replacement from that column. Seeded: the same scores give the same interval."""
    values = np.array([statistic(r) for r in _resamples(_matrix(scores), reps, seed)])
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(values, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def performance_profile(scores, taus: Sequence[float], *, reps: int = BOOTSTRAP_REPS,
                        seed: int = 0) -> dict[str, list[float]]:
    """The run-score distribution: for each threshold τ, the share of (run, task) scores
    above τ, with its stratified-bootstrap 95 % interval (``low``, ``high``)."""
    x = _matrix(scores)
    taus = np.asarray(taus, dtype=float)

    def share_above(m: np.ndarray) -> np.ndarray:
        return (m.ravel()[:, None] > taus[None, :]).mean(axis=0)

    boot = np.array([share_above(r) for r in _resamples(x, reps, seed)])
    return {"tau": taus.tolist(), "share": share_above(x).tolist(),
            "low": np.quantile(boot, 0.025, axis=0).tolist(),
            "high": np.quantile(boot, 0.975, axis=0).tolist()}


def aggregate(scores, run_names: Sequence, task_names: Sequence[str], *, seed: int = 0) -> dict:
    """IQM and mean with stratified-bootstrap 95 % intervals, the worst and best run (by
    their mean over tasks) and the median run of ``scores[run, task]``, for a report."""
    x = _matrix(scores)
    if len(run_names) != x.shape[0] or len(task_names) != x.shape[1]:
        raise ValueError(f"{len(run_names)} run names and {len(task_names)} task names for "
                         f"scores of shape {x.shape}")
    per_run = x.mean(axis=1)
    worst, best = int(np.argmin(per_run)), int(np.argmax(per_run))
    return {
        "runs": list(run_names),
        "tasks": list(task_names),
        "iqm": iqm(x),
        "iqm_ci95": list(stratified_bootstrap_ci(x, iqm, seed=seed)),
        "mean": mean(x),
        "mean_ci95": list(stratified_bootstrap_ci(x, mean, seed=seed)),
        "median_per_task": {t: float(np.median(x[:, j])) for j, t in enumerate(task_names)},
        "worst_run": {"run": run_names[worst], "mean": float(per_run[worst])},
        "best_run": {"run": run_names[best], "mean": float(per_run[best])},
        "bootstrap": {"reps": BOOTSTRAP_REPS, "seed": seed, "stratified_by": "task",
                      "interval": "percentile"},
    }
