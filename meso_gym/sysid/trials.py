"""Push trials: :class:`Trial`, :class:`TrialSet`, their JSON file (read, written, checked)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meso_gym.physics.fixed_step import START_TOLERANCE_UM
from meso_gym.physics.model import ModelParams, dtp_tips, rotation
from meso_gym.sysid.settings import (
    FRAME_RATE_HZ,
    FRAME_TIME_TOLERANCE_S,
    MODEL_KEYS,
    TRIAL_ARRANGEMENTS,
    TRIAL_UNITS,
    TRIALS_FORMAT,
    TRIALS_VERSION,
    TRUE_KEYS,
)

__all__ = [
    "Trial", "TrialSet", "save_trials", "load_trials", "check_trials", "starts_inside"
]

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


def _check_block(block, name: str, keys) -> None:
    """A ValueError unless ``block`` is a dict whose keys are all in ``keys``."""
    if not isinstance(block, dict):
        raise ValueError(f"\"{name}\" must be an object with keys from {list(keys)}, got {block!r}")
    unknown = sorted(set(block) - set(keys))
    if unknown:
        raise ValueError(f"\"{name}\" has unknown key(s) {unknown}; expected keys from {list(keys)}")


def _unit_factors(units) -> dict[str, float]:
    """Factors to µm, rad, s, µm/s for a ``units`` block (a quantity left out has its default)."""
    _check_block(units, "units", TRIAL_UNITS)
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
    _check_block(model, "model", MODEL_KEYS)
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


def _start_depth_um(trial: Trial, params: ModelParams) -> float:
    """How deep (µm) the deepest tip starts inside the part; ≤ 0 when all start outside."""
    if trial.arrangement == "dtp":
        tips = dtp_tips(trial.probe_start_um, params)
    else:
        tips = trial.probe_start_um[None]
    local = (tips - trial.pose0[:2]) @ rotation(trial.pose0[2])  # rows: Rᵀ (tip − c)
    depth = np.minimum(0.5 * params.length - np.abs(local[:, 0]), 0.5 * params.width - np.abs(local[:, 1]))
    return float(np.max(depth))


def starts_inside(trial: Trial, params: ModelParams) -> bool:
    """Whether a tip starts inside the part deeper than the simulator tolerates."""
    return _start_depth_um(trial, params) > START_TOLERANCE_UM
