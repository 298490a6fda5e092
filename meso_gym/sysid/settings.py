"""The identification's fixed numbers: sensing, weights, file format, bounds, designs."""

from __future__ import annotations

import math

from meso_gym.uncertainty import CAMERA_RATE_HZ, load_uncertainty_set

__all__ = [
    "FRAME_RATE_HZ", "SENSING_POSITION_UM", "SENSING_ANGLE_RAD", "ANGLE_LENGTH_UM", "SYSID_RECORD_UM",
    "PENALTY_UM", "TRIALS_FORMAT", "TRIALS_VERSION", "TRIAL_ARRANGEMENTS", "TRIAL_UNITS", "MODEL_KEYS",
    "FRAME_TIME_TOLERANCE_S", "NO_INFORMATION_UM", "AT_BOUND_FRACTION", "FIT_PARAMETERS",
    "DEFAULT_BOUNDS", "TRUE_KEYS", "SIMPLEX_STEPS", "STANDOFF_UM", "PUSH_DESIGNS", "SENSITIVITY_STEPS"
]

FRAME_RATE_HZ = CAMERA_RATE_HZ
"""Frame rate of the microscope's pose sensing (Hz): the camera's
(:data:`meso_gym.uncertainty.CAMERA_RATE_HZ`)."""
_PAPER = load_uncertainty_set("paper")
SENSING_POSITION_UM = _PAPER.sensing_position_um
"""Bound of the sensing error on ``x`` and on ``y`` (µm): the ``paper`` set's (section II-A)."""
SENSING_ANGLE_RAD = _PAPER.sensing_angle_rad
"""Bound of the sensing error on ``θ`` (rad): the ``paper`` set's (section II-A)."""
ANGLE_LENGTH_UM = 500.0
"""Length ``L_θ`` (µm) that weighs angle residuals (rad) against position residuals (µm)."""
SYSID_RECORD_UM = 5.0
"""Probe travel (µm) between the simulator's stored samples when predicting frames."""
PENALTY_UM = 1.0e6
"""Objective value (µm) outside the bounds or for an impossible start."""
TRIALS_FORMAT = "meso_gym.sysid.trials"
"""The ``format`` tag of a trials file."""
TRIALS_VERSION = 1
"""The ``version`` of the trials file format this module writes and reads."""
TRIAL_ARRANGEMENTS = ("stp", "dtp")
"""Probe arrangements a trial may use."""
TRIAL_UNITS: dict[str, dict[str, float]] = {
    "position": {"um": 1.0, "µm": 1.0},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "time": {"s": 1.0, "ms": 1.0e-3},
    "speed": {"um/s": 1.0, "µm/s": 1.0, "um/ms": 1.0e3, "µm/ms": 1.0e3},
}
"""Units a trials file's ``units`` block may name per quantity, each with its factor to the
units the code works in (µm, rad, s, µm/s); the first of each is the default."""
MODEL_KEYS = ("d4_um", "length_um", "width_um")
"""Keys of a trials file's ``model`` block (µm)."""
FRAME_TIME_TOLERANCE_S = 0.1
"""How far (s) frame times may run past a trial's ``duration_s`` (three frames at 30 Hz)."""
NO_INFORMATION_UM = 1.0e-6
"""A parameter whose :data:`SENSITIVITY_STEPS` change moves the fit trials' predicted frames
by less than this (pooled weighted RMS, µm) is not identifiable from them."""
AT_BOUND_FRACTION = 1.0e-3
"""An estimate within this fraction of its bound interval (in search units) of a bound is
reported as at that bound."""
FIT_PARAMETERS = ("mu", "e_theta_over_e_x", "beta_deg")
"""What kinematics identify: ``μ``, ``e_θ/e_x`` (µm²) and ``β`` (degrees)."""
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "mu": (0.0, 1.5),
    "e_theta_over_e_x": (1.0e4, 1.0e7),
    "beta_deg": (-2.0, 2.0),
}
"""Search bounds: ``μ``; ``e_θ/e_x`` in µm² (radius of gyration 100 µm to 3.2 mm); ``β``
in degrees (the paper's probe is aligned to well under a degree)."""
TRUE_KEYS = ("mu", "e_theta", "e_x", "beta_deg", "d4")
"""Keys of a ``--true`` string (:func:`parse_true_params`); ``e_theta`` in the paper's
number (see :mod:`meso_gym.physics.model`), ``e_x`` in N·s/m, ``d4`` in µm."""
SIMPLEX_STEPS = (0.05, 0.2, 0.3)
"""Initial Nelder–Mead simplex steps in ``u = (μ, ln ratio, β°)``."""
STANDOFF_UM = 30.0
"""Synthetic pushes start with the first tip this far (µm) from the part along the push."""
PUSH_DESIGNS = ("stp-near", "stp-far", "dtp")
"""Kinds of synthetic push set-up, in the order :func:`synthesize_trials` cycles through."""
SENSITIVITY_STEPS = {"mu": 0.01, "e_theta_over_e_x": 0.10, "beta_deg": 0.1, "scale": 2.0}
"""Parameter changes of :func:`sensitivity_table`: ``μ`` by 0.01, the ratio by 10 %,
``β`` by 0.1°, and ``e_x, e_θ`` both by a factor of 2 (``scale``)."""
