"""The fit: Nelder–Mead on the weighted RMS error, bounded, with a message on what it found."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from tqdm import tqdm

from meso_gym.physics.model import ModelParams
from meso_gym.sysid.identifiability import information_um
from meso_gym.sysid.params import Kinematics
from meso_gym.sysid.prediction import RmsError, rms_error
from meso_gym.sysid.settings import (
    ANGLE_LENGTH_UM,
    AT_BOUND_FRACTION,
    DEFAULT_BOUNDS,
    FIT_PARAMETERS,
    NO_INFORMATION_UM,
    PENALTY_UM,
    SIMPLEX_STEPS,
)

# --- the fit --------------------------------------------------------------------------
from meso_gym.sysid.trials import Trial, check_trials, starts_inside

__all__ = [
    "FitResult", "at_bounds", "make_objective", "fit_parameters"
]


@dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fit_parameters`.

    :param estimates: the fitted kinematics (a parameter in ``not_identifiable`` keeps its
        ``initial`` value).
    :param initial: where the search started.
    :param rms: RMS errors of the estimates on the fit trials.
    :param n_evaluations: objective evaluations (each re-simulates every fit trial).
    :param n_iterations: Nelder–Mead iterations.
    :param success: ``converged``, no estimate in ``at_bound`` and nothing in ``not_identifiable``.
    :param message: what happened, in words (scipy's message and what spoils a success).
    :param wall_s: time the search took (s).
    :param converged: scipy's convergence flag (``False`` when nothing was identifiable).
    :param at_bound: the parameters whose estimate is at a search bound (within
        :data:`AT_BOUND_FRACTION` of the bound interval): the optimum may lie beyond it.
    :param not_identifiable: the parameters the fit trials carry no information on at
        ``initial`` (:data:`NO_INFORMATION_UM`); held at ``initial``, not searched.
    :param uninformative_trials: fit trials whose predictions depend on no parameter (no
        contact, or a part that does not move).
    :param information_um: per parameter, the pooled weighted RMS change (µm) of the fit
        trials' predicted frames for a :data:`SENSITIVITY_STEPS` change at ``initial``.
    """

    estimates: Kinematics
    initial: Kinematics
    rms: RmsError
    n_evaluations: int
    n_iterations: int
    success: bool
    message: str
    wall_s: float
    converged: bool
    at_bound: tuple[str, ...]
    not_identifiable: tuple[str, ...]
    uninformative_trials: tuple[str, ...]
    information_um: dict[str, float]


def _bound_vectors(bounds: Mapping[str, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds in the search coordinates ``u`` of :meth:`Kinematics.to_vector`."""
    lo_r, hi_r = bounds["e_theta_over_e_x"]
    return (np.array([bounds["mu"][0], math.log(lo_r), bounds["beta_deg"][0]]),
            np.array([bounds["mu"][1], math.log(hi_r), bounds["beta_deg"][1]]))


def _outside_bounds(k: Kinematics, bounds: Mapping[str, tuple[float, float]]) -> float:
    """Distance outside the bounds, in search units (0 inside)."""
    lo, hi = _bound_vectors(bounds)
    u = k.to_vector()
    return float(np.sum(np.maximum(lo - u, 0.0) + np.maximum(u - hi, 0.0)))


def at_bounds(k: Kinematics, bounds: Mapping[str, tuple[float, float]],
              names: Sequence[str] = FIT_PARAMETERS) -> tuple[str, ...]:
    """The ``names`` whose value in ``k`` is at a bound: within :data:`AT_BOUND_FRACTION` of
    the bound interval of it, in search units."""
    lo, hi = _bound_vectors(bounds)
    u = k.to_vector()
    near = AT_BOUND_FRACTION * (hi - lo)
    return tuple(n for i, n in enumerate(FIT_PARAMETERS)
                 if n in names and (u[i] - lo[i] <= near[i] or hi[i] - u[i] <= near[i]))


def make_objective(trials: Sequence[Trial], base_params: ModelParams,
                   bounds: Mapping[str, tuple[float, float]] = DEFAULT_BOUNDS,
                   angle_length_um: float = ANGLE_LENGTH_UM) -> Callable[[np.ndarray], float]:
    """The fit's objective ``u ↦ RMS (µm)`` with the bounds' penalty (module docstring)."""

    def objective(u: np.ndarray) -> float:
        k = Kinematics.from_vector(u)
        outside = _outside_bounds(k, bounds)
        if outside > 0.0:
            return PENALTY_UM * (1.0 + outside)
        params = k.to_params(base_params)
        if any(starts_inside(t, params) for t in trials):
            return PENALTY_UM
        return rms_error(trials, params, angle_length_um).weighted_um

    return objective


def fit_parameters(trials: Sequence[Trial], base_params: ModelParams, initial: Kinematics | None = None,
                   bounds: Mapping[str, tuple[float, float]] = DEFAULT_BOUNDS,
                   angle_length_um: float = ANGLE_LENGTH_UM, xatol: float = 1e-4, fatol: float = 1e-5,
                   max_evaluations: int = 2000, progress: bool = False) -> FitResult:
    """Fit ``μ``, ``e_θ/e_x`` and ``β`` to ``trials`` by Nelder–Mead on the RMS error.

    Before any search it checks the trials (:func:`check_trials` at ``initial``) and which
    parameters they carry information on (:func:`information_um`): a parameter they do not
    is held at ``initial`` and reported in :attr:`FitResult.not_identifiable`, and with no
    information at all nothing is searched. An estimate at a bound is reported in
    :attr:`FitResult.at_bound`; either makes :attr:`FitResult.success` false.

    :param base_params: fixed geometry, and ``e_x`` (not identifiable: only ``e_θ`` moves).
    :param initial: start of the search (default: ``base_params``' kinematics).
    :param xatol: convergence tolerance on the simplex in ``u = (μ, ln ratio, β°)``.
    :param fatol: convergence tolerance on the objective (µm).
    :param max_evaluations: cap on objective evaluations.
    :raises ValueError: with no trials, an ``initial`` outside the bounds, or trials that
        :func:`check_trials` refuses.
    """
    if not trials:
        raise ValueError("fit_parameters needs at least one trial")
    initial = initial or Kinematics.from_params(base_params)
    if _outside_bounds(initial, bounds) > 0.0:
        raise ValueError(f"initial guess {initial.as_dict()} is outside the bounds {dict(bounds)}")
    start = initial.to_params(base_params)
    check_trials(trials, start)
    information, per_trial = information_um(trials, start, angle_length_um)
    not_identifiable = tuple(n for n in FIT_PARAMETERS if information[n] < NO_INFORMATION_UM)
    uninformative = tuple(name for name, s in per_trial.items() if max(s.values()) < NO_INFORMATION_UM)
    free = [i for i, n in enumerate(FIT_PARAMETERS) if n not in not_identifiable]
    objective = make_objective(trials, base_params, bounds, angle_length_um)
    u0 = initial.to_vector()
    bar = tqdm(total=max_evaluations, desc="Nelder-Mead", unit="eval", disable=not progress, leave=False)
    best = [math.inf]

    def counted(v: np.ndarray) -> float:
        u = u0.copy()
        u[free] = v
        value = objective(u)
        best[0] = min(best[0], value)
        bar.update(1)
        bar.set_postfix(rms_um=f"{best[0]:.4g}", refresh=False)
        return value

    t0 = time.perf_counter()
    estimates, n_evaluations, n_iterations, converged = initial, 0, 0, False
    scipy_message = "nothing to search"
    try:
        if free:
            simplex = np.vstack([u0[free], u0[free] + np.diag(np.asarray(SIMPLEX_STEPS)[free])])
            out = minimize(counted, u0[free], method="Nelder-Mead",
                           options={"initial_simplex": simplex, "xatol": xatol, "fatol": fatol,
                                    "maxfev": max_evaluations, "maxiter": max_evaluations})
            u = u0.copy()
            u[free] = out.x
            searched = Kinematics.from_vector(u).as_dict()
            estimates = Kinematics(**{n: searched[n] if i in free else getattr(initial, n)
                                      for i, n in enumerate(FIT_PARAMETERS)})
            n_evaluations, n_iterations = int(out.nfev), int(out.nit)
            converged, scipy_message = bool(out.success), str(out.message)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    at_bound = at_bounds(estimates, bounds, [FIT_PARAMETERS[i] for i in free])
    return FitResult(estimates=estimates, initial=initial,
                     rms=rms_error(trials, estimates.to_params(base_params), angle_length_um),
                     n_evaluations=n_evaluations, n_iterations=n_iterations,
                     success=converged and not at_bound and not not_identifiable,
                     message=_fit_message(scipy_message, estimates, bounds, at_bound, not_identifiable,
                                          uninformative),
                     wall_s=wall, converged=converged, at_bound=at_bound, not_identifiable=not_identifiable,
                     uninformative_trials=uninformative, information_um=information)


def _fit_message(scipy_message: str, estimates: Kinematics, bounds: Mapping[str, tuple[float, float]],
                 at_bound: Sequence[str], not_identifiable: Sequence[str],
                 uninformative: Sequence[str]) -> str:
    """:attr:`FitResult.message`: scipy's message, then what spoils the fit, if anything."""
    parts = [scipy_message.rstrip(".")]
    values = estimates.as_dict()
    for name in at_bound:
        parts.append(f"{name} = {values[name]:.6g} is at its search bound {list(bounds[name])}: the optimum "
                     "may lie beyond it")
    if not_identifiable:
        parts.append(f"not identifiable from these trials: {', '.join(not_identifiable)} (the predicted "
                     "frames do not change with it at the start, where it is held)")
    if uninformative:
        parts.append(f"trial(s) {list(uninformative)} carry no information (no contact, or the part does "
                     "not move)")
    return "; ".join(parts)
