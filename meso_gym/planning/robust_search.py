"""Robust motion search (paper, section IV-C), general over a property and an input box.

The search grids the input box at a sampling dispersion that starts at half the box's
width in each dimension and halves while no input is admissible under the nominal
state and parameters; it stops once the dispersion reaches the control uncertainty. An
admissible input is *robust* when its motion keeps the property under every maximal
perturbation (the extremes of the sensing, control and parameter errors). The search
returns the first robust input (grid points nearest the box's preferred point first),
or says that none exists under that uncertainty.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "SearchResult", "grid", "robust_search", "robust_search_many"
]


@dataclass(frozen=True)
class SearchResult:
    """Outcome of :func:`robust_search`.

    :param input: the robust input found, or ``None``.
    :param dispersion: the dispersion at which it was found (or the last one tried).
    :param n_tested: property evaluations made (nominal and perturbed).
    :param admissible_nominal: inputs admissible under the nominal case at the last level.
    :param reason: why no input was returned (empty when one was).
    :param fallback: with ``fallback=True`` and no robust input, the least-bad input:
        the finest-level grid point that keeps the property in the most cases (the
        nominal case counted), nearest the preferred point among ties; else ``None``.
    :param fallback_pass_fraction: the fraction of all cases (nominal and perturbed)
        in which :attr:`fallback` keeps the property.
    """

    input: np.ndarray | None
    dispersion: np.ndarray
    n_tested: int
    admissible_nominal: int = 0
    reason: str = ""
    history: list = field(default_factory=list)
    fallback: np.ndarray | None = None
    fallback_pass_fraction: float = 0.0

    @property
    def found(self) -> bool:
        return self.input is not None


def grid(low, high, dispersion) -> np.ndarray:
    """All inputs on the grid of spacing ``dispersion`` centred in the box, shape (n, m)."""
    axes = []
    for lo, hi, d in zip(low, high, dispersion, strict=True):
        if hi <= lo or d <= 0:
            axes.append(np.array([0.5 * (lo + hi)]))
            continue
        k = int(np.floor((hi - lo) / d + 1e-9))
        centre = 0.5 * (lo + hi)
        offsets = (np.arange(k + 1) - 0.5 * k) * d
        axes.append(centre + offsets)
    return np.array(list(itertools.product(*axes)), dtype=float)


def robust_search(
    admissible: Callable[[np.ndarray, object], bool],
    low: Sequence[float],
    high: Sequence[float],
    control_uncertainty: Sequence[float],
    perturbations: Sequence[object],
    *,
    nominal: object = None,
    preferred: Sequence[float] | None = None,
    max_levels: int = 20,
    fallback: bool = False,
) -> SearchResult:
    """The paper's sampling search for a robust input.

    :param admissible: ``admissible(u, case)`` is the property of the motion from input
        ``u`` under ``case`` (the nominal case or one perturbation).
    :param low, high: the input box.
    :param control_uncertainty: the control error bound per input dimension; the search
        stops when the dispersion reaches it (a finer grid could not be executed).
    :param perturbations: the maximal-uncertainty cases an input must also pass.
    :param nominal: the nominal case.
    :param preferred: grid points are tried nearest this first (default: box centre).
    :param fallback: when no input is robust, also find the least-bad one
        (:attr:`SearchResult.fallback`), at the cost of every case on the finest grid.
    """
    low_a, high_a, floor, dispersion, pref, scale = _search_box(low, high, control_uncertainty,
                                                                preferred)
    n_tested = 0
    seen: set[tuple] = set()
    history = []
    admissible_count = 0

    def nearest_first(dispersion):
        return _nearest_first(low_a, high_a, dispersion, pref, scale)

    for _ in range(max_levels):
        dispersion = np.maximum(dispersion, floor)
        admissible_count = 0
        for u in nearest_first(dispersion):
            key = tuple(np.round(u, 9))
            if key in seen:
                continue
            seen.add(key)
            n_tested += 1
            if not admissible(u, nominal):
                continue
            admissible_count += 1
            robust = True
            for case in perturbations:
                n_tested += 1
                if not admissible(u, case):
                    robust = False
                    break
            if robust:
                history.append((dispersion.copy(), admissible_count))
                return SearchResult(u, dispersion, n_tested, admissible_count, "", history)
        history.append((dispersion.copy(), admissible_count))
        if np.all(dispersion <= floor):
            break
        dispersion = 0.5 * dispersion
    reason = ("no input is admissible even under the nominal case" if not any(
        h[1] for h in history) else "admissible inputs exist, but none keeps the property "
        "under the maximal uncertainties")
    best, best_frac = None, 0.0
    if fallback:
        cases = [nominal, *perturbations]
        for u in nearest_first(dispersion):
            passed = sum(bool(admissible(u, case)) for case in cases)
            n_tested += len(cases)
            if passed / len(cases) > best_frac:
                best, best_frac = u, passed / len(cases)
    return SearchResult(None, dispersion, n_tested, admissible_count, reason, history,
                        best, best_frac)


def _search_box(low, high, control_uncertainty, preferred):
    """The search's arrays: ``(low, high, dispersion floor, first dispersion (half the
    box), preferred point (default: the box's centre), distance scale per dimension)``."""
    low_a, high_a = np.asarray(low, float), np.asarray(high, float)
    floor = np.maximum(np.asarray(control_uncertainty, float), 1e-12)
    pref = 0.5 * (low_a + high_a) if preferred is None else np.asarray(preferred, float)
    scale = np.where(high_a > low_a, high_a - low_a, 1.0)
    return low_a, high_a, floor, 0.5 * (high_a - low_a), pref, scale


def _nearest_first(low, high, dispersion, preferred, scale) -> np.ndarray:
    """The grid of ``dispersion`` in the box, points nearest ``preferred`` first (in units
    of ``scale``; ties in grid order)."""
    points = grid(low, high, dispersion)
    return points[np.argsort(np.linalg.norm((points - preferred) / scale, axis=1), kind="stable")]


def robust_search_many(
    admissible_many: Callable[[np.ndarray, object], np.ndarray] | None,
    low: Sequence[float],
    high: Sequence[float],
    control_uncertainty: Sequence[float],
    perturbations: Sequence[object],
    *,
    nominal: object = None,
    preferred: Sequence[float] | None = None,
    max_levels: int = 20,
    fallback: bool = False,
    admissible_all: Callable[[np.ndarray], np.ndarray] | None = None,
) -> SearchResult:
    """:func:`robust_search` with a property evaluated on a whole grid level at once:
    ``admissible_many(points, case)`` returns whether each row of ``points`` (shape
    (n, m)) keeps the property under ``case``. The same levels and the same order, so
    the same :attr:`SearchResult.input` and :attr:`SearchResult.fallback` as
    :func:`robust_search` with ``admissible(u, case) = admissible_many(u[None], case)[0]``
    (tested). Each case is evaluated only at the points that kept every earlier one;
    :attr:`SearchResult.n_tested` counts those evaluations, and
    :attr:`SearchResult.history` is left empty.

    ``admissible_all(points)``, when given, replaces the calls case by case: it returns
    the property for every case at once, shape ``(1 + len(perturbations), n)``, the
    nominal case first (``admissible_many`` is then not called; every case is evaluated
    at every point and counted so).
    """
    low_a, high_a, floor, dispersion, pref, scale = _search_box(low, high, control_uncertainty,
                                                                preferred)
    cases = [nominal, *perturbations]

    def table(points):  # the property of every case (rows) at every point, for the fallback
        if admissible_all is not None:
            return np.asarray(admissible_all(points), dtype=bool)
        return np.array([np.asarray(admissible_many(points, case), dtype=bool) for case in cases])

    n_tested, admissible_count, any_admissible = 0, 0, False
    for level in range(max_levels + 1):
        if level == max_levels:  # robust_search halves once more after its last level
            break
        dispersion = np.maximum(dispersion, floor)
        points = _nearest_first(low_a, high_a, dispersion, pref, scale)
        if admissible_all is not None:
            held = table(points)
            n_tested += held.size
            admissible_count = int(held[0].sum())
            alive = held.all(axis=0)
        else:
            alive = np.asarray(admissible_many(points, nominal), dtype=bool)
            n_tested += len(points)
            admissible_count = int(alive.sum())
            for case in perturbations:  # each case only where every earlier one held
                if not alive.any():
                    break
                n_tested += int(alive.sum())
                alive[alive] = np.asarray(admissible_many(points[alive], case), dtype=bool)
        any_admissible |= admissible_count > 0
        robust = np.flatnonzero(alive)
        if robust.size:
            return SearchResult(points[robust[0]], dispersion, n_tested, admissible_count)
        if np.all(dispersion <= floor):
            break
        dispersion = 0.5 * dispersion
    reason = ("no input is admissible even under the nominal case" if not any_admissible else
              "admissible inputs exist, but none keeps the property under the maximal uncertainties")
    best, best_frac = None, 0.0
    if fallback:
        points = _nearest_first(low_a, high_a, dispersion, pref, scale)
        passed = table(points).sum(axis=0)
        n_tested += len(cases) * len(points)
        if passed.size and passed.max() > 0:
            i = int(np.argmax(passed))  # the first of the most-passing, as robust_search
            best, best_frac = points[i], float(passed[i] / len(cases))
    return SearchResult(None, dispersion, n_tested, admissible_count, reason, [], best, best_frac)
