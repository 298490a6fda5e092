"""System identification from sensed push trajectories (paper, section V-A).

The paper fits the support's damping and the probe–part friction to experiments with the
single-tip probe (STP) by Nelder–Mead on a root-mean-square error between measured and
predicted pose trajectories (its Fig. 8). This module does the same against
:func:`meso_gym.simulator.simulate_push`, and says what such a fit can and cannot find.

What kinematics identify
------------------------
The quasi-static balance ``E q̇ = Σ w λ`` fixes the motion up to a common scale of ``E``:
multiplying ``e_x`` and ``e_θ`` by the same factor scales the contact forces and leaves
every pose unchanged (the simulator only ever reads ``e_x / e_θ``). So pose trajectories
identify three numbers, :data:`FIT_PARAMETERS`:

``mu``
    the probe–part friction ``μ``; seen only where a tip slides (an STP push far from
    the centre, ``|d2|`` above ≈ 430 µm at ``θ = π/2``, or a tilted start), never in a
    sticking push;
``e_theta_over_e_x``
    ``e_θ / e_x`` in µm² (its square root is the damping radius of gyration); it sets
    the rotation rate of every push that turns the part (eq. 1);
``beta_deg``
    the dual-tip probe's (DTP) misalignment ``β`` in degrees: a DTP push that reaches
    two-point contact ends with the long edge along the tip line, at ``θ = π/2 + β``.
    STP pushes carry no information on it, hence the DTP trials.

``e_x`` alone is not identifiable: the estimates report ``e_θ`` at the paper's
``e_x = 160.89`` only as a derived number. :func:`sensitivity_table` shows it: its
``scale`` column, the change of a trajectory when ``e_x`` and ``e_θ`` are both doubled,
is zero for every push.

Error metric and weights
------------------------
For frames ``k`` of the trials (pooled, every frame weighs the same) the residual is
``(x̂_k − x_k, ŷ_k − y_k, L_θ · wrap(θ̂_k − θ_k))`` with measured ``x̂, ŷ, θ̂`` and
predicted ``x, y, θ``; ``wrap`` takes the angle difference into ``[−π/2, π/2)``
because the part is symmetric under ``θ → θ + π`` and a camera sees ``θ`` modulo ``π``;
``L_θ`` = :data:`ANGLE_LENGTH_UM` = 500 µm turns radians into micrometres (1° ≈ 8.7 µm,
the sensing bound 0.3° ≈ 2.6 µm, about half the 5 µm position bound). The objective is

    RMS = sqrt( (1/N) Σ_k (Δx_k² + Δy_k² + (L_θ Δθ_k)²) )   (µm),

the root-mean-square length of the weighted per-frame error vector.
:func:`rms_error` also returns the position-only RMS (µm) and angle RMS (degrees).

Prediction
----------
A trial is re-simulated from its recorded initial pose with its probe command, and the
simulated poses, piecewise linear in time between the stored samples, are interpolated
at the frame times (:func:`sample_poses`); a frame after the push's end (or after a jam)
sees the last pose, since a quasi-static part stops with the probe. The stored samples
are :data:`SYSID_RECORD_UM` apart in probe travel, close enough that interpolation moves
a pose by well under 0.1 µm (``tests/test_sysid.py`` checks it against exact pushes that
end at each frame time).

The fit
-------
:func:`fit_parameters` runs ``scipy.optimize.minimize(method="Nelder-Mead")`` on the RMS
in the coordinates ``u = (μ, ln(e_θ/e_x / 1 µm²), β in degrees)``: the log makes a
relative change of the ratio one step size whatever its value, and the three have
comparable effect per unit (0.05, 0.2, 0.3° are the initial simplex's steps). The
bounds :data:`DEFAULT_BOUNDS` are kept by a penalty: outside them, or where a candidate
``β`` puts a DTP tip inside the part at the start, the objective is
:data:`PENALTY_UM` plus the distance outside, so the simplex walks back.

Sensing noise
-------------
Synthetic trials (:func:`synthesize_trials`) add to each frame's true pose independent
errors uniform in ``±5 µm`` on ``x`` and on ``y`` and ``±0.3°`` on ``θ`` (paper, section
II-A; :func:`sensing_noise`). Their recorded initial pose is what a real experiment has:
the mean of the sensed frames before the probe can touch the part
(:func:`estimate_initial_pose`), not the true one (which is kept as ``true_pose0`` for
reference and is never read by the fit).

Trials file (JSON)
------------------
:func:`save_trials` writes, and :func:`load_trials` reads and checks, one JSON object::

    {
      "format": "meso_gym.sysid.trials",   # required, exactly this
      "version": 1,                         # required
      "units": {"position": "um", "angle": "rad", "time": "s", "speed": "um/s"},
      "frame_rate_hz": 30.0,                # informational
      "model": {"d4_um": 600.0, "length_um": 1616.0, "width_um": 837.0},  # optional
      "true_params": {"mu": 0.36, "e_x": 160.89, "e_theta": 55.0,         # optional,
                      "beta_deg": 0.5},                                    # synthetic only
      "noise": {...},                       # optional description of synthetic noise
      "trials": [
        {"name": "t00",
         "arrangement": "stp",              # "stp" or "dtp" (see meso_gym.simulator)
         "pose0": [x_um, y_um, theta_rad],  # initial pose the simulation starts from
         "probe_start_um": [x, y],          # STP tip, or the DTP's top tip, at t = 0
         "speed_um_s": 75.0,
         "direction": [-1.0, 0.0],          # push direction (need not be unit)
         "duration_s": 8.27,                # probe motion time p_t
         "times_s": [0.0, 0.0333, ...],     # frame times from the push's start, increasing
         "poses": [[x_um, y_um, theta_rad], ...],   # sensed poses, one per frame
         "true_pose0": [...]}               # optional, synthetic only
      ]
    }

``model`` gives the geometry the fit holds fixed (keys :data:`MODEL_KEYS`, defaults:
:class:`ModelParams`'s). ``units`` is optional; each quantity left out has the unit shown,
and :data:`TRIAL_UNITS` lists the others accepted (``"µm"``; ``"deg"`` for the angles of
``pose0``, ``poses`` and ``true_pose0``; ``"ms"`` for ``times_s`` and ``duration_s``;
``"um/ms"`` for ``speed_um_s``): the loader converts them, whatever the keys' suffixes say.
Any other unit is refused by name. ``beta_deg`` is always in degrees.

:func:`load_trials` checks everything before it returns, and names the file and the key or
the trial: the blocks' types and numbers, each trial's arrays (no text, no ragged rows),
frame times increasing within ``[0, duration_s + FRAME_TIME_TOLERANCE_S]``, unique trial
names, and no tip that starts inside the part (:func:`check_trials`).

Outcome
-------
:func:`fit_parameters` is a success (:attr:`FitResult.success`) only when Nelder–Mead
converged, no estimate sits at a search bound (:attr:`FitResult.at_bound`: the optimum may
lie beyond it), and the trials carry information on every parameter at the start
(:func:`information_um`; a parameter they do not is held at the start and named in
:attr:`FitResult.not_identifiable`; with none, nothing is searched).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from tqdm import tqdm

from meso_gym._kernel import START_TOLERANCE_UM
from meso_gym.model import E_THETA_UNIT_UM2, ModelParams, dtp_tips, long_edge_point, rotation
from meso_gym.simulator import PushResult, simulate_push
from meso_gym.task import signed_angle_errors_pi_rad
from meso_gym.uncertainty import CAMERA_RATE_HZ, load_uncertainty_set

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
number (see :mod:`meso_gym.model`), ``e_x`` in N·s/m, ``d4`` in µm."""
SIMPLEX_STEPS = (0.05, 0.2, 0.3)
"""Initial Nelder–Mead simplex steps in ``u = (μ, ln ratio, β°)``."""
STANDOFF_UM = 30.0
"""Synthetic pushes start with the first tip this far (µm) from the part along the push."""
PUSH_DESIGNS = ("stp-near", "stp-far", "dtp")
"""Kinds of synthetic push set-up, in the order :func:`synthesize_trials` cycles through."""
SENSITIVITY_STEPS = {"mu": 0.01, "e_theta_over_e_x": 0.10, "beta_deg": 0.1, "scale": 2.0}
"""Parameter changes of :func:`sensitivity_table`: ``μ`` by 0.01, the ratio by 10 %,
``β`` by 0.1°, and ``e_x, e_θ`` both by a factor of 2 (``scale``)."""


# --- parameters ----------------------------------------------------------------------


@dataclass(frozen=True)
class Kinematics:
    """The parameters that pose trajectories identify.

    :param mu: probe–part friction coefficient (dimensionless).
    :param e_theta_over_e_x: ``e_θ/e_x`` (µm²).
    :param beta_deg: DTP misalignment ``β`` (degrees).
    """

    mu: float
    e_theta_over_e_x: float
    beta_deg: float

    @classmethod
    def from_params(cls, params: ModelParams) -> Kinematics:
        """The identifiable part of ``params``."""
        return cls(mu=params.mu, e_theta_over_e_x=params.e_theta_um2 / params.e_x,
                   beta_deg=math.degrees(params.beta))

    def to_params(self, base: ModelParams) -> ModelParams:
        """``base`` with these kinematics; ``e_x`` stays ``base.e_x`` and ``e_θ`` follows."""
        return base.replace(mu=self.mu, e_theta=self.e_theta_over_e_x * base.e_x / E_THETA_UNIT_UM2,
                            beta=math.radians(self.beta_deg))

    @property
    def gyration_radius_um(self) -> float:
        """Damping radius of gyration ``sqrt(e_θ/e_x)`` (µm)."""
        return math.sqrt(self.e_theta_over_e_x)

    def as_dict(self) -> dict[str, float]:
        """``{"mu": ..., "e_theta_over_e_x": ... (µm²), "beta_deg": ...}``."""
        return {"mu": self.mu, "e_theta_over_e_x": self.e_theta_over_e_x, "beta_deg": self.beta_deg}

    def to_vector(self) -> np.ndarray:
        """Search coordinates ``u = (μ, ln(e_θ/e_x / µm²), β°)``."""
        return np.array([self.mu, math.log(self.e_theta_over_e_x), self.beta_deg])

    @classmethod
    def from_vector(cls, u: Sequence[float]) -> Kinematics:
        """Inverse of :meth:`to_vector`."""
        return cls(mu=float(u[0]), e_theta_over_e_x=math.exp(float(u[1])), beta_deg=float(u[2]))


def parse_assignments(text: str, allowed: Sequence[str]) -> dict[str, float]:
    """Parse ``"k1=v1,k2=v2"`` into floats, keys from ``allowed``.

    :raises ValueError: on an empty string, an item without ``=``, an unknown or repeated
        key, or a value that is not a finite number.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"expected 'key=value,...' with keys from {list(allowed)}, got {text!r}")
    out: dict[str, float] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{item.strip()!r} in {text!r} is not of the form key=value")
        if key not in allowed:
            raise ValueError(f"unknown key {key!r} in {text!r}; expected keys from {list(allowed)}")
        if key in out:
            raise ValueError(f"key {key!r} given twice in {text!r}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"value of {key!r} in {text!r} is not a number: {value.strip()!r}") from None
        if not math.isfinite(number):
            raise ValueError(f"value of {key!r} in {text!r} must be finite, got {number}")
        out[key] = number
    return out


def parse_true_params(text: str, base: ModelParams | None = None) -> ModelParams:
    """Hidden true parameters from ``"mu=0.36,e_theta=55,e_x=160.89,beta_deg=0.5"``.

    Keys are :data:`TRUE_KEYS`; a key left out keeps ``base``'s value (default: the
    paper's nominal :class:`ModelParams`).

    :raises ValueError: on a malformed string, an unknown key, or an invalid value.
    """
    values = parse_assignments(text, TRUE_KEYS)
    changes = {k: v for k, v in values.items() if k != "beta_deg"}
    if "beta_deg" in values:
        changes["beta"] = math.radians(values["beta_deg"])
    return (base or ModelParams()).replace(**changes)


def parse_kinematics(text: str, base: Kinematics) -> Kinematics:
    """Kinematics from ``"mu=0.3,e_theta_over_e_x=4e5,beta_deg=0"``; missing keys keep ``base``.

    :raises ValueError: on a malformed string, an unknown key, or a ratio ≤ 0.
    """
    values = {**base.as_dict(), **parse_assignments(text, FIT_PARAMETERS)}
    if values["e_theta_over_e_x"] <= 0.0:
        raise ValueError(f"e_theta_over_e_x must be > 0 µm², got {values['e_theta_over_e_x']}")
    return Kinematics(**values)


# --- trials ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Trial:
    """One push and the poses sensed during it.

    :param name: a label.
    :param arrangement: ``"stp"`` or ``"dtp"``.
    :param pose0: initial pose the simulation starts from ``(x µm, y µm, θ rad)``.
    :param probe_start_um: the pushing tip at t = 0 (µm): the STP's tip or the DTP's top tip.
    :param speed_um_s: probe speed (µm/s).
    :param direction: push direction in the world (need not be unit).
    :param duration_s: probe motion time (s).
    :param times_s: frame times (s) from the push's start, shape (m,), increasing.
    :param poses: sensed poses ``(x µm, y µm, θ rad)`` at those times, shape (m, 3).
    :param true_pose0: the true initial pose, for synthetic trials only (never fitted on).
    """

    name: str
    arrangement: str
    pose0: np.ndarray
    probe_start_um: np.ndarray
    speed_um_s: float
    direction: np.ndarray
    duration_s: float
    times_s: np.ndarray
    poses: np.ndarray
    true_pose0: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"trial name must be a non-empty string, got {self.name!r}")

        def array(value, what: str) -> np.ndarray:
            try:
                return _float_array(value)
            except ValueError as exc:
                raise ValueError(f"trial {self.name!r}: {what} {exc}") from None

        def vec(value, n: int, what: str) -> np.ndarray:
            arr = array(value, what)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"trial {self.name!r}: {what} must be {n} finite numbers, got {value!r}")
            return arr

        if self.arrangement not in TRIAL_ARRANGEMENTS:
            raise ValueError(f"trial {self.name!r}: arrangement must be one of {TRIAL_ARRANGEMENTS}, "
                             f"got {self.arrangement!r}")
        object.__setattr__(self, "pose0", vec(self.pose0, 3, "pose0"))
        object.__setattr__(self, "probe_start_um", vec(self.probe_start_um, 2, "probe_start_um"))
        direction = vec(self.direction, 2, "direction")
        if not np.any(direction):
            raise ValueError(f"trial {self.name!r}: direction must be non-zero")
        object.__setattr__(self, "direction", direction)
        if self.true_pose0 is not None:
            object.__setattr__(self, "true_pose0", vec(self.true_pose0, 3, "true_pose0"))
        for what in ("speed_um_s", "duration_s"):
            value = getattr(self, what)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"trial {self.name!r}: {what} must be a finite number, got {value!r}")
            object.__setattr__(self, what, float(value))
        if self.speed_um_s <= 0.0 or self.duration_s < 0.0:
            raise ValueError(f"trial {self.name!r}: need speed_um_s > 0 and duration_s >= 0, "
                             f"got {self.speed_um_s}, {self.duration_s}")
        times = array(self.times_s, "times_s")
        poses = array(self.poses, "poses")
        if times.ndim != 1 or times.size == 0 or poses.shape != (times.size, 3):
            raise ValueError(f"trial {self.name!r}: times_s must be (m,) and poses (m, 3) with m >= 1, "
                             f"got {times.shape} and {poses.shape}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(poses))):
            raise ValueError(f"trial {self.name!r}: times_s and poses must be finite")
        if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
            raise ValueError(f"trial {self.name!r}: times_s must be >= 0 and strictly increasing")
        if times[-1] > self.duration_s + FRAME_TIME_TOLERANCE_S:
            raise ValueError(f"trial {self.name!r}: frame times run to {times[-1]:g} s, past the push's "
                             f"duration_s = {self.duration_s:g} s by more than {FRAME_TIME_TOLERANCE_S:g} s "
                             "(frame times in another unit than duration_s, e.g. ms?)")
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "poses", poses)


def _float_array(value) -> np.ndarray:
    """``value``, a number or nested lists of numbers, as a float array.

    :raises ValueError: with the reason (text, ``None`` or a boolean where a number should be,
        rows of unequal lengths), to be prefixed with what ``value`` is.
    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        return value.astype(float)
    try:
        cells = np.array(value, dtype=object)
    except ValueError:
        raise ValueError("has rows of unequal lengths") from None
    for cell in cells.flat:
        if isinstance(cell, list | tuple | np.ndarray):
            raise ValueError("has rows of unequal lengths")
        if isinstance(cell, bool | np.bool_) or not isinstance(cell, int | float | np.integer | np.floating):
            raise ValueError(f"holds {cell!r}, which is not a number")
    return cells.astype(float)


@dataclass(frozen=True, eq=False)
class TrialSet:
    """The content of a trials file.

    :param trials: the trials.
    :param base_params: the model the fit starts from: geometry (``d4``, ``L``, ``W``) held
        fixed, nominal ``μ``, ``e_x``, ``e_θ``, ``β``.
    :param true_params: the hidden parameters of synthetic trials, else ``None``.
    :param noise: a description of the synthetic sensing noise, else ``None``.
    """

    trials: list[Trial]
    base_params: ModelParams = field(default_factory=ModelParams)
    true_params: ModelParams | None = None
    noise: dict | None = None


def _params_to_json(params: ModelParams) -> dict[str, float]:
    return {"mu": params.mu, "e_x": params.e_x, "e_theta": params.e_theta,
            "beta_deg": math.degrees(params.beta), "d4": params.d4}


def save_trials(path: str | Path, trial_set: TrialSet) -> Path:
    """Write ``trial_set`` as a trials file (JSON, see the module docstring); returns the path."""
    p = trial_set.base_params
    doc: dict = {
        "format": TRIALS_FORMAT, "version": TRIALS_VERSION,
        "units": {"position": "um", "angle": "rad", "time": "s", "speed": "um/s"},
        "frame_rate_hz": FRAME_RATE_HZ,
        "model": {"d4_um": p.d4, "length_um": p.length, "width_um": p.width},
    }
    if trial_set.true_params is not None:
        doc["true_params"] = _params_to_json(trial_set.true_params)
    if trial_set.noise is not None:
        doc["noise"] = trial_set.noise
    rows = []
    for t in trial_set.trials:
        row = {"name": t.name, "arrangement": t.arrangement, "pose0": t.pose0.tolist(),
               "probe_start_um": t.probe_start_um.tolist(), "speed_um_s": t.speed_um_s,
               "direction": t.direction.tolist(), "duration_s": t.duration_s,
               "times_s": t.times_s.tolist(), "poses": t.poses.tolist()}
        if t.true_pose0 is not None:
            row["true_pose0"] = t.true_pose0.tolist()
        rows.append(row)
    doc["trials"] = rows
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    return path


def load_trials(path: str | Path) -> TrialSet:
    """Read and check a trials file (JSON, see the module docstring).

    Everything is checked before anything is returned: the ``units`` block (values converted
    to µm, rad, s, µm/s), the ``model`` and ``true_params`` blocks, every trial
    (:class:`Trial`'s checks), and :func:`check_trials` at the file's nominal model.

    :raises ValueError: if the file is missing or unreadable, is not a trials file of
        :data:`TRIALS_VERSION`, names a unit not in :data:`TRIAL_UNITS`, or has a malformed
        block or trial; the message names the file, and the key or the trial.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"trials file {str(path)!r} does not exist or is not a file")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"trials file {str(path)!r} is not readable JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != TRIALS_FORMAT:
        raise ValueError(f"{str(path)!r} is not a trials file: expected \"format\": \"{TRIALS_FORMAT}\"")
    if doc.get("version") != TRIALS_VERSION:
        raise ValueError(f"{str(path)!r}: trials file version {doc.get('version')!r} is not supported "
                         f"(this code reads version {TRIALS_VERSION})")
    try:
        factors = _unit_factors(doc.get("units", {}))
        base = _model_params(doc.get("model", {}))
        true_params = _true_params(doc["true_params"], base) if "true_params" in doc else None
        trials = _trials(doc.get("trials"), factors)
        check_trials(trials, base)
    except ValueError as exc:
        raise ValueError(f"{str(path)!r}: {exc}") from None
    return TrialSet(trials=trials, base_params=base, true_params=true_params, noise=doc.get("noise"))


def _finite_number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _unit_factors(units) -> dict[str, float]:
    """Factors to µm, rad, s, µm/s for a ``units`` block (a quantity left out has its default)."""
    if not isinstance(units, dict):
        raise ValueError(f"\"units\" must be an object with keys from {list(TRIAL_UNITS)}, got {units!r}")
    unknown = sorted(set(units) - set(TRIAL_UNITS))
    if unknown:
        raise ValueError(f"\"units\" has unknown key(s) {unknown}; expected keys from {list(TRIAL_UNITS)}")
    factors = {}
    for quantity, accepted in TRIAL_UNITS.items():
        unit = units.get(quantity, next(iter(accepted)))
        if not isinstance(unit, str) or unit not in accepted:
            raise ValueError(f"\"units\": {quantity} unit {unit!r} is not supported; "
                             f"use one of {list(accepted)}")
        factors[quantity] = accepted[unit]
    return factors


def _model_params(model) -> ModelParams:
    """The nominal model with a ``model`` block's geometry."""
    if not isinstance(model, dict):
        raise ValueError(f"\"model\" must be an object with keys from {list(MODEL_KEYS)}, got {model!r}")
    unknown = sorted(set(model) - set(MODEL_KEYS))
    if unknown:
        raise ValueError(f"\"model\" has unknown key(s) {unknown}; expected keys from {list(MODEL_KEYS)}")
    changes = {}
    for key, value in model.items():
        number = _finite_number(value, f"\"model\" {key}")
        if number <= 0.0:
            raise ValueError(f"\"model\" {key} must be > 0 µm, got {number}")
        changes[key.removesuffix("_um")] = number
    return ModelParams().replace(**changes)


def _true_params(values, base: ModelParams) -> ModelParams:
    """``base`` with a ``true_params`` block's values (keys :data:`TRUE_KEYS`)."""
    if not isinstance(values, dict) or set(values) - set(TRUE_KEYS):
        raise ValueError(f"\"true_params\" must be an object with keys from {list(TRUE_KEYS)}, "
                         f"got {values!r}")
    numbers = {k: _finite_number(v, f"\"true_params\" {k}") for k, v in values.items()}
    changes = {k: v for k, v in numbers.items() if k != "beta_deg"}
    if "beta_deg" in numbers:
        changes["beta"] = math.radians(numbers["beta_deg"])
    try:
        return base.replace(**changes)
    except ValueError as exc:
        raise ValueError(f"\"true_params\": {exc}") from None


_TRIAL_KEYS = ("name", "arrangement", "pose0", "probe_start_um", "speed_um_s", "direction",
               "duration_s", "times_s", "poses")


def _trials(rows, factors: Mapping[str, float]) -> list[Trial]:
    """The ``trials`` list as :class:`Trial` objects, converted by the unit ``factors``."""
    if not isinstance(rows, list) or not rows:
        raise ValueError("\"trials\" must be a non-empty list")
    trials = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise ValueError(f"trial {i} must be an object, got {row!r}")
        missing = [k for k in _TRIAL_KEYS if k not in row]
        if missing:
            raise ValueError(f"trial {i} ({row.get('name')!r}) lacks {missing}")
        fields = {k: row[k] for k in _TRIAL_KEYS} | {"true_pose0": row.get("true_pose0")}
        for key, factor, column in (("pose0", factors["angle"], 2), ("true_pose0", factors["angle"], 2),
                                    ("poses", factors["angle"], 2), ("times_s", factors["time"], None),
                                    ("duration_s", factors["time"], None),
                                    ("speed_um_s", factors["speed"], None)):
            fields[key] = _scaled(fields[key], factor, column)
        try:
            trials.append(Trial(**fields))
        except ValueError as exc:  # Trial's messages name the trial, unless its name is the problem
            named = isinstance(row["name"], str) and row["name"].strip()
            raise ValueError(str(exc) if named else f"trial {i}: {exc}") from None
    return trials


def _scaled(value, factor: float, column: int | None):
    """``value`` times ``factor`` (only its last axis's ``column``, if given), or ``value``
    itself where it is not numbers of that shape (:class:`Trial` then names the problem)."""
    if factor == 1.0 or value is None:
        return value
    if isinstance(value, int | float) and not isinstance(value, bool):
        return value * factor if column is None else value
    try:
        arr = _float_array(value)
    except ValueError:
        return value
    if column is None:
        return arr * factor
    if arr.ndim == 0 or arr.shape[-1] <= column:
        return value
    arr[..., column] *= factor
    return arr


def check_trials(trials: Sequence[Trial], params: ModelParams) -> None:
    """Refuse trials that no fit can use: names given twice, and probe tips that start
    inside the part with ``params`` (a DTP's bottom tip moves with ``β``).

    :raises ValueError: naming every such trial.
    """
    names = [t.name for t in trials]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"trial names must be unique; given more than once: {repeated}")
    inside = {t.name: depth for t in trials if (depth := _start_depth_um(t, params)) > START_TOLERANCE_UM}
    if inside:
        listed = ", ".join(f"{name!r} ({depth:.3g} µm deep)" for name, depth in inside.items())
        raise ValueError(f"a probe tip starts inside the part in trial(s) {listed} (with β = "
                         f"{math.degrees(params.beta):g}°): check their pose0 and probe_start_um")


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


# --- synthetic trials -------------------------------------------------------------------


def sensing_noise(rng: np.random.Generator, n_frames: int, position_um: float = SENSING_POSITION_UM,
                  angle_rad: float = SENSING_ANGLE_RAD) -> np.ndarray:
    """Sensing errors ``(δx µm, δy µm, δθ rad)``, shape (n, 3): independent per frame and
    component, uniform in ``[−position_um, position_um]`` and ``[−angle_rad, angle_rad]``."""
    bounds = np.array([position_um, position_um, angle_rad])
    return rng.uniform(-1.0, 1.0, size=(n_frames, 3)) * bounds


def frame_times(duration_s: float, rate_hz: float = FRAME_RATE_HZ) -> np.ndarray:
    """Frame times ``k / rate`` (s) from 0 up to ``duration_s`` inclusive."""
    n = int(math.floor(duration_s * rate_hz + 1e-9)) + 1
    return np.arange(n) / rate_hz


def estimate_initial_pose(times_s: np.ndarray, poses: np.ndarray, before_s: float) -> np.ndarray:
    """Mean of the sensed poses at frames ``t < before_s`` (at least the first frame), with
    angles averaged as differences from the first frame modulo π."""
    t = np.asarray(times_s, dtype=float)
    q = np.asarray(poses, dtype=float)
    n = max(1, int(np.count_nonzero(t < before_s)))
    still = q[:n]
    theta = still[0, 2] + float(np.mean(signed_angle_errors_pi_rad(still[:, 2] - still[0, 2])))
    return np.array([still[:, 0].mean(), still[:, 1].mean(), theta])


def travel_to_long_edge_um(pose: np.ndarray, tip_um: np.ndarray, direction: np.ndarray,
                           params: ModelParams) -> float:
    """Travel (µm) of a tip moving along ``direction`` before it meets the line of the
    part's long edge at part-frame ``y = −d1`` (the edge of :func:`long_edge_point`)."""
    h = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    normal = rotation(pose[2]) @ np.array([0.0, -1.0])  # outward normal of that edge
    return float((params.d1 - normal @ (np.asarray(tip_um) - pose[:2])) / (normal @ h))


def place_probe(pose: np.ndarray, arrangement: str, d2_um: float, params: ModelParams,
                standoff_um: float = STANDOFF_UM, direction=(-1.0, 0.0)) -> np.ndarray:
    """The pushing tip (STP) or top tip (DTP) at t = 0 (µm) for a push along ``direction``
    whose (top) tip meets the long edge at ``d2_um``, the nearest tip ``standoff_um`` away."""
    h = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    top = long_edge_point(pose, d2_um, params) - standoff_um * h
    if arrangement == "dtp":
        nearest = min(travel_to_long_edge_um(pose, tip, h, params) for tip in dtp_tips(top, params))
        top = top - (standoff_um - nearest) * h
    return top


def design_push(rng: np.random.Generator, design: str, params: ModelParams) -> dict:
    """A random push set-up of one of :data:`PUSH_DESIGNS` (keyword arguments of :class:`Trial`
    without the frames and ``pose0``'s estimate; ``pose0`` is the true initial pose).

    The part starts at ``(2000, 0) ± 100 µm``. ``"stp-near"``: STP tip meeting the long
    edge at ``|d2| ≤ 350 µm``, ``θ = π/2`` within 1° or (half the time) tilted up to 20°;
    these pushes stick and turn the part. ``"stp-far"``: the same at ``480 ≤ |d2| ≤ 650 µm``,
    where the tip slides (at ``θ = π/2`` it sticks only for ``|d2| ≲ 435 µm`` with μ = 0.33).
    ``"dtp"``: tilted 2–12° either way, top tip at ``d2 ∈ [150, 450] µm`` so both tips
    reach the edge (a to-two-contact motion). Push 400–700 µm along −x at 140 or 75 µm/s,
    the nearest tip starting :data:`STANDOFF_UM` from the edge.

    :raises ValueError: for an unknown design.
    """
    pose = np.array([2000.0 + rng.uniform(-100.0, 100.0), rng.uniform(-100.0, 100.0), 0.5 * math.pi])
    if design in ("stp-near", "stp-far"):
        arrangement = "stp"
        tilt_deg = rng.uniform(-1.0, 1.0) if rng.random() < 0.5 else rng.uniform(-20.0, 20.0)
        lo, hi = (0.0, 350.0) if design == "stp-near" else (480.0, 650.0)
        d2 = rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi)
    elif design == "dtp":
        arrangement = "dtp"
        tilt_deg = rng.choice([-1.0, 1.0]) * rng.uniform(2.0, 12.0)
        d2 = rng.uniform(150.0, 450.0)
    else:
        raise ValueError(f"unknown push design {design!r}; expected one of {PUSH_DESIGNS}")
    pose[2] += math.radians(tilt_deg)
    speed = float(rng.choice([140.0, 75.0]))
    travel = rng.uniform(400.0, 700.0)
    return dict(arrangement=arrangement, pose0=pose, speed_um_s=speed, direction=np.array([-1.0, 0.0]),
                probe_start_um=place_probe(pose, arrangement, d2, params),
                duration_s=(STANDOFF_UM + travel) / speed)


def _acceptable(result: PushResult) -> bool:
    """A push that is no jam, touches the part, and (DTP) ends in two-point contact."""
    if result.jammed or not np.any(result.modes != 0):
        return False
    return result.arrangement != "dtp" or bool(result.modes[-1, 0] != 0 and result.modes[-1, 1] != 0)


def synthesize_trials(true_params: ModelParams, n_trials: int, seed: int, noise_scale: float = 1.0,
                      progress: bool = False) -> TrialSet:
    """Trials simulated with ``true_params`` and sensed with :func:`sensing_noise`.

    Trial ``i`` is of design ``PUSH_DESIGNS[i % 3]`` (:func:`design_push`: a sticking STP
    push, a sliding STP push, a DTP push), redrawn until :func:`_acceptable`. Each trial's
    ``pose0`` is :func:`estimate_initial_pose` of its sensed frames before the first tip
    can touch; ``true_pose0`` keeps the truth.

    :param noise_scale: multiplies the sensing bounds (0: noise-free; 1: the paper's).
    :raises ValueError: for ``n_trials < 1`` or ``noise_scale < 0``.
    """
    if n_trials < 1 or not noise_scale >= 0.0:
        raise ValueError(f"need n_trials >= 1 and noise_scale >= 0, got {n_trials}, {noise_scale}")
    rng = np.random.default_rng(seed)
    trials = []
    for i in tqdm(range(n_trials), desc="synthesize", disable=not progress, leave=False):
        design = PUSH_DESIGNS[i % len(PUSH_DESIGNS)]
        for _ in range(200):
            setup = design_push(rng, design, true_params)
            result = simulate_push(setup["pose0"], true_params, setup["probe_start_um"],
                                   speed_um_s=setup["speed_um_s"], duration_s=setup["duration_s"],
                                   arrangement=setup["arrangement"], direction=tuple(setup["direction"]),
                                   record_um=SYSID_RECORD_UM)
            if _acceptable(result):
                break
        else:
            raise RuntimeError(f"no acceptable {design} push in 200 draws for {true_params}")
        times = frame_times(setup["duration_s"])
        sensed = sample_poses(result, times) + sensing_noise(
            rng, times.size, noise_scale * SENSING_POSITION_UM, noise_scale * SENSING_ANGLE_RAD)
        true_pose0 = setup.pop("pose0")
        pose0 = estimate_initial_pose(times, sensed, STANDOFF_UM / setup["speed_um_s"])
        trials.append(Trial(name=f"t{i:02d}", pose0=pose0, times_s=times, poses=sensed,
                            true_pose0=true_pose0, **setup))
    noise = {"model": "independent uniform per frame and component",
             "position_bound_um": noise_scale * SENSING_POSITION_UM,
             "angle_bound_deg": noise_scale * math.degrees(SENSING_ANGLE_RAD),
             "pose0": "mean of the sensed frames before the first tip can touch"}
    base = ModelParams().replace(d4=true_params.d4, length=true_params.length, width=true_params.width)
    return TrialSet(trials=trials, base_params=base, true_params=true_params, noise=noise)


def split_trials(trials: Sequence[Trial], holdout: float, seed: int) -> tuple[list[Trial], list[Trial]]:
    """Split into (fit, held-out) trials, stratified by arrangement.

    Of each arrangement's ``n`` trials, ``round(holdout · n)`` (at least one if
    ``holdout > 0`` and ``n ≥ 2``, never all) are held out, chosen by ``seed``; order kept.

    :raises ValueError: for ``holdout`` outside ``[0, 1)``.
    """
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"holdout must be in [0, 1), got {holdout}")
    rng = np.random.default_rng(seed)
    held: set[int] = set()
    for arrangement in TRIAL_ARRANGEMENTS:
        idx = [i for i, t in enumerate(trials) if t.arrangement == arrangement]
        n_out = round(holdout * len(idx))
        if holdout > 0.0 and len(idx) >= 2:
            n_out = max(1, n_out)
        n_out = min(n_out, len(idx) - 1) if idx else 0
        held.update(int(i) for i in rng.permutation(idx)[:n_out])
    return ([t for i, t in enumerate(trials) if i not in held],
            [t for i, t in enumerate(trials) if i in held])


# --- the fit --------------------------------------------------------------------------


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


def _start_depth_um(trial: Trial, params: ModelParams) -> float:
    """How deep (µm) the deepest tip starts inside the part; ≤ 0 when all start outside."""
    if trial.arrangement == "dtp":
        tips = dtp_tips(trial.probe_start_um, params)
    else:
        tips = trial.probe_start_um[None]
    local = (tips - trial.pose0[:2]) @ rotation(trial.pose0[2])  # rows: Rᵀ (tip − c)
    depth = np.minimum(0.5 * params.length - np.abs(local[:, 0]), 0.5 * params.width - np.abs(local[:, 1]))
    return float(np.max(depth))


def _starts_inside(trial: Trial, params: ModelParams) -> bool:
    """Whether a tip starts inside the part deeper than the simulator tolerates."""
    return _start_depth_um(trial, params) > START_TOLERANCE_UM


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
        if any(_starts_inside(t, params) for t in trials):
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
