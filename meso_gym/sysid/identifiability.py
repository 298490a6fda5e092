"""What the trials can identify: each parameter's effect on the trajectories (µm)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import PushResult
from meso_gym.sysid.params import Kinematics
from meso_gym.sysid.prediction import RmsError, predict_poses, simulate_trial, weighted_residuals
from meso_gym.sysid.settings import (
    ANGLE_LENGTH_UM,
    FIT_PARAMETERS,
    SENSING_ANGLE_RAD,
    SENSING_POSITION_UM,
    SENSITIVITY_STEPS,
    SYSID_RECORD_UM,
)
from meso_gym.sysid.trials import Trial

__all__ = [
    "trajectory_change_um", "push_kind", "trial_sensitivity", "information_um", "noise_rms_um",
    "sensitivity_table", "summarize_sensitivity"
]

# --- identifiability ------------------------------------------------------------------


def trajectory_change_um(a: np.ndarray, b: np.ndarray, angle_length_um: float = ANGLE_LENGTH_UM) -> float:
    """Weighted RMS difference (µm) of two pose trajectories at the same frames."""
    return RmsError.from_residuals(weighted_residuals(a, b, angle_length_um), angle_length_um).weighted_um


def push_kind(trial: Trial, result: PushResult) -> str:
    """A label of what a push does: arrangement and the contact modes it goes through."""
    touching = result.modes[:, :2] if trial.arrangement == "dtp" else result.modes[:, :1]
    seen = {int(m) for m in np.unique(touching)}
    if trial.arrangement == "dtp":
        two = bool(np.any(np.all(touching != 0, axis=1)))
        return f"dtp, {'two-point contact' if two else 'one tip only'}" + (", slides" if 2 in seen else "")
    return "stp, " + ("sticks then slides" if {1, 2} <= seen else "slides" if 2 in seen else "sticks")


def trial_sensitivity(trial: Trial, params: ModelParams, angle_length_um: float = ANGLE_LENGTH_UM,
                      record_um: float = SYSID_RECORD_UM,
                      names: Sequence[str] = (*FIT_PARAMETERS, "scale")) -> dict[str, float]:
    """Weighted RMS change (µm) of ``trial``'s predicted trajectory per :data:`SENSITIVITY_STEPS`.

    Central differences: ``μ ± 0.005``, ratio ``× e^{±0.05}`` (≈ 10 % in all), ``β ± 0.05°``;
    ``scale``: ``(e_x, e_θ)`` against ``(2 e_x, 2 e_θ)``. Only the ``names`` asked for.
    """
    k = Kinematics.from_params(params)
    h = SENSITIVITY_STEPS
    half_log = 0.5 * math.log1p(h["e_theta_over_e_x"])
    pairs = {
        "mu": (k.mu - 0.5 * h["mu"], k.mu + 0.5 * h["mu"]),
        "e_theta_over_e_x": (k.e_theta_over_e_x * math.exp(-half_log),
                             k.e_theta_over_e_x * math.exp(half_log)),
        "beta_deg": (k.beta_deg - 0.5 * h["beta_deg"], k.beta_deg + 0.5 * h["beta_deg"]),
    }
    out = {}
    for name, (lo, hi) in pairs.items():
        if name not in names:
            continue
        traj = [predict_poses(trial, Kinematics(**{**k.as_dict(), name: v}).to_params(params), record_um)
                for v in (lo, hi)]
        out[name] = trajectory_change_um(traj[0], traj[1], angle_length_um)
    if "scale" in names:
        scaled = params.replace(e_x=h["scale"] * params.e_x, e_theta=h["scale"] * params.e_theta)
        out["scale"] = trajectory_change_um(predict_poses(trial, params, record_um),
                                            predict_poses(trial, scaled, record_um), angle_length_um)
    return out


def information_um(trials: Sequence[Trial], params: ModelParams, angle_length_um: float = ANGLE_LENGTH_UM
                   ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """What ``trials`` can tell about each of :data:`FIT_PARAMETERS` near ``params``.

    :returns: the pooled weighted RMS change (µm) over all frames of the trials' predictions
        per :data:`SENSITIVITY_STEPS` change, ``sqrt(Σ m_i s_i² / Σ m_i)`` for trials of
        ``m_i`` frames and :func:`trial_sensitivity` ``s_i``; and each trial's ``s_i`` by name.
    """
    per_trial = {t.name: trial_sensitivity(t, params, angle_length_um, names=FIT_PARAMETERS) for t in trials}
    frames = np.array([t.times_s.size for t in trials], dtype=float)
    pooled = {n: math.sqrt(float(np.sum(frames * np.array([s[n] for s in per_trial.values()]) ** 2)
                                 / np.sum(frames)))
              for n in FIT_PARAMETERS}
    return pooled, per_trial


def noise_rms_um(position_um: float = SENSING_POSITION_UM, angle_rad: float = SENSING_ANGLE_RAD,
                 angle_length_um: float = ANGLE_LENGTH_UM) -> float:
    """Expected weighted RMS (µm) of one frame's :func:`sensing_noise`: uniform on ``[−b, b]``
    has variance ``b²/3``, so ``sqrt((2 b_p² + (L_θ b_θ)²) / 3)``."""
    return math.sqrt((2.0 * position_um**2 + (angle_length_um * angle_rad) ** 2) / 3.0)


def sensitivity_table(trials: Sequence[Trial], params: ModelParams, angle_length_um: float = ANGLE_LENGTH_UM,
                      progress: bool = False) -> list[dict]:
    """Per trial: its push kind, frames, :func:`trial_sensitivity`, and which parameters it
    identifies on its own (change above the noise of its mean, ``noise_rms_um / sqrt(frames)``)."""
    rows = []
    for trial in tqdm(trials, desc="sensitivity", disable=not progress, leave=False):
        s = trial_sensitivity(trial, params, angle_length_um)
        floor = noise_rms_um(angle_length_um=angle_length_um) / math.sqrt(trial.times_s.size)
        rows.append({"trial": trial.name, "kind": push_kind(trial, simulate_trial(trial, params)),
                     "n_frames": int(trial.times_s.size), "sensitivity_um": s, "noise_floor_um": floor,
                     "identifies": [n for n in FIT_PARAMETERS if s[n] > floor]})
    return rows


def summarize_sensitivity(rows: Sequence[dict]) -> list[dict]:
    """Rows of :func:`sensitivity_table` grouped by push kind: count, mean and max per parameter."""
    kinds = sorted({r["kind"] for r in rows})
    out = []
    for kind in kinds:
        group = [r for r in rows if r["kind"] == kind]
        names = list(group[0]["sensitivity_um"])
        out.append({"kind": kind, "n_trials": len(group),
                    "mean_um": {n: float(np.mean([r["sensitivity_um"][n] for r in group])) for n in names},
                    "max_um": {n: float(np.max([r["sensitivity_um"][n] for r in group])) for n in names},
                    "identifies": sorted({n for r in group for n in r["identifies"]},
                                         key=FIT_PARAMETERS.index)})
    return out
