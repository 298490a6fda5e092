"""A trial's predicted poses and their error against the sensed ones (µm)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import PushResult, simulate_push
from meso_gym.sysid.settings import ANGLE_LENGTH_UM, SYSID_RECORD_UM
from meso_gym.sysid.trials import Trial
from meso_gym.task import signed_angle_errors_pi_rad

__all__ = [
    "simulate_trial", "sample_poses", "predict_poses", "weighted_residuals", "RmsError", "rms_error"
]

# --- prediction and error --------------------------------------------------------------


def simulate_trial(trial: Trial, params: ModelParams, record_um: float = SYSID_RECORD_UM) -> PushResult:
    """Re-simulate ``trial``'s push from its ``pose0`` with ``params``."""
    return simulate_push(trial.pose0, params, trial.probe_start_um, speed_um_s=trial.speed_um_s,
                         duration_s=trial.duration_s, arrangement=trial.arrangement,
                         direction=tuple(trial.direction), record_um=record_um)


def sample_poses(result: PushResult, times_s: np.ndarray) -> np.ndarray:
    """The simulated poses at ``times_s`` (s), shape (m, 3).

    Linear interpolation between the stored samples (the stepper's poses are piecewise
    linear in time between them); before the first sample the first pose, after the
    last (the push's end or a jam) the last pose.
    """
    t = np.asarray(times_s, dtype=float)
    return np.stack([np.interp(t, result.times_s, result.poses[:, j]) for j in range(3)], axis=1)


def predict_poses(trial: Trial, params: ModelParams, record_um: float = SYSID_RECORD_UM) -> np.ndarray:
    """The model's poses at ``trial``'s frame times, shape (m, 3)."""
    return sample_poses(simulate_trial(trial, params, record_um), trial.times_s)


def weighted_residuals(measured: np.ndarray, predicted: np.ndarray,
                       angle_length_um: float = ANGLE_LENGTH_UM) -> np.ndarray:
    """Per-frame residuals ``(Δx µm, Δy µm, L_θ·Δθ µm)``, shape (m, 3) (module docstring)."""
    m, p = np.asarray(measured, dtype=float), np.asarray(predicted, dtype=float)
    return np.column_stack([m[:, 0] - p[:, 0], m[:, 1] - p[:, 1],
                            angle_length_um * signed_angle_errors_pi_rad(m[:, 2] - p[:, 2])])


@dataclass(frozen=True)
class RmsError:
    """Root-mean-square errors over a set of frames.

    :param weighted_um: ``sqrt(mean(Δx² + Δy² + (L_θ Δθ)²))`` (µm), the fit's objective.
    :param position_um: ``sqrt(mean(Δx² + Δy²))`` (µm).
    :param angle_deg: ``sqrt(mean(Δθ²))`` (degrees).
    :param n_frames: number of frames.
    """

    weighted_um: float
    position_um: float
    angle_deg: float
    n_frames: int

    @classmethod
    def from_residuals(cls, residuals: np.ndarray, angle_length_um: float = ANGLE_LENGTH_UM) -> RmsError:
        """From stacked :func:`weighted_residuals` rows."""
        r = np.asarray(residuals, dtype=float)
        return cls(weighted_um=float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
                   position_um=float(np.sqrt(np.mean(np.sum(r[:, :2] ** 2, axis=1)))),
                   angle_deg=math.degrees(float(np.sqrt(np.mean(r[:, 2] ** 2)))) / angle_length_um,
                   n_frames=int(r.shape[0]))

    def as_dict(self) -> dict[str, float]:
        return {"weighted_um": self.weighted_um, "position_um": self.position_um,
                "angle_deg": self.angle_deg, "n_frames": self.n_frames}


def rms_error(trials: Sequence[Trial], params: ModelParams, angle_length_um: float = ANGLE_LENGTH_UM,
              record_um: float = SYSID_RECORD_UM) -> RmsError:
    """RMS errors of ``params``' predictions over all frames of ``trials`` (pooled)."""
    res = [weighted_residuals(t.poses, predict_poses(t, params, record_um), angle_length_um) for t in trials]
    return RmsError.from_residuals(np.concatenate(res), angle_length_um)
