"""The configuration of one peg-in-hole environment: :class:`PegInHoleConfig` (frozen,
validated on creation) and :func:`make_config`, and the model parameters' names in reset
options and ``info`` (:data:`PARAM_KEYS`). Lengths in µm, angles in rad unless named."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from meso_gym.envs import DEFAULT_MAX_PUSHES
from meso_gym.physics.simulator import (
    DEFAULT_RECORD_UM,
    DEFAULT_STEP_UM,
    INTEGRATORS,
)
from meso_gym.task import (
    FOV_X_UM,
    FOV_Y_UM,
    INIT_REGIONS,
    JAM_MODES,
    PROBE_STANDOFF_UM,
    PUSH_OVERHEAD_S,
    in_view,
    integer_scalar,
    real_scalar,
)
from meso_gym.uncertainty import PARAM_FIELDS, UncertaintySet, load_uncertainty_set

__all__ = [
    "PARAM_KEYS", "BACKENDS", "PegInHoleConfig", "make_config"
]

PARAM_KEYS = {("beta_deg" if name == "beta" else name): name for name in PARAM_FIELDS}
"""The model parameters' names in ``reset(options={"params": ...})`` and
``info["params"]`` → :class:`~meso_gym.physics.model.ModelParams` field: the names of the
uncertainty set files, so β is ``beta_deg``, in degrees; the others keep their field's
name and unit."""


def _to_key_units(name: str, value: float) -> float:
    """A ModelParams field's value in the unit of its :data:`PARAM_KEYS` name."""
    return math.degrees(value) if name == "beta" else float(value)


def _from_key_units(key: str, value: float) -> float:
    """A :data:`PARAM_KEYS` value in its ModelParams field's unit."""
    return math.radians(value) if key == "beta_deg" else float(value)


# ---- configuration, state ------------------------------------------------------------------
BACKENDS = ("quasi-static", "pymunk")
"""The push engines an env can run on (``backend=``)."""


@dataclass(frozen=True)
class PegInHoleConfig:
    """Everything that defines one environment (fixed for its lifetime), validated on creation.

    :param uncertainty: the uncertainty set (see :mod:`meso_gym.uncertainty`).
    :param init_low: low corner of the initial-state box ``(x µm, y µm, θ rad)``.
    :param init_high: high corner of the initial-state box.
    :param max_pushes: episode length (pushes) after which the episode is truncated.
    :param standoff_um: probe start gap from the sensed part along x (µm), ≥ 0.
    :param push_overhead_s: time per push besides the travel (s), ≥ 0.
    :param step_um: simulator step, probe travel per time step (µm), > 0.
    :param record_um: simulator recording interval of probe travel (µm), > 0.
    :param record_trajectory: put the push's trajectory in ``info`` (a bool).
    :param backend: the push engine, one of :data:`BACKENDS`: ``"quasi-static"`` (the
        package's time-stepper, :func:`~meso_gym.physics.simulator.simulate_push`) or
        ``"pymunk"`` (:func:`meso_gym.backends.pymunk.simulate_push_pymunk`, the same
        scene as overdamped rigid-body dynamics; ``step_um`` does not apply to it).
    :param integrator: the quasi-static stepper's integrator
        (:data:`~meso_gym.physics.simulator.INTEGRATORS`):
        ``"fixed"`` (first-order steps of ``step_um``, this env version's physics) or
        ``"ode"`` (the event-driven ODE integrator: 3–8× faster pushes, within 0.34 µm and
        0.05° of a fine-step reference, so episodes differ slightly from ``"fixed"``).
    :param progress_position_um: position distance worth one unit of reward (µm), > 0.
    :param progress_angle_rad: angle distance worth one unit of reward (rad), > 0.
    :param push_cost: reward cost of each push, ≥ 0.
    :param time_cost_per_s: reward cost of each second of elapsed time (1/s), ≥ 0.
    :param success_reward: reward added on success.
    :param failure_reward: reward added on a failure: leaving the field of view, or a jam
        with ``jam="fail"`` (negative by default).
    :param jam: what a jammed push does to its episode (:data:`~meso_gym.task.JAM_MODES`):
        ``"free"`` nothing but its time (v1's physics of reward), ``"penalty"`` costs
        ``jam_penalty`` and the episode goes on, ``"fail"`` ends the episode (terminated)
        as a failure: ``failure_reward`` added, never a success (v2's default).
    :param jam_penalty: reward subtracted from a jammed push's reward with
        ``jam="penalty"`` (reward units, those of ``success_reward``), ≥ 0.

    Every number must be finite (a Python or NumPy number, not a bool or a string).

    :raises ValueError: naming the field at fault.
    """

    uncertainty: UncertaintySet
    init_low: tuple[float, float, float] = INIT_REGIONS["paper"][0]
    init_high: tuple[float, float, float] = INIT_REGIONS["paper"][1]
    max_pushes: int = DEFAULT_MAX_PUSHES
    standoff_um: float = PROBE_STANDOFF_UM
    push_overhead_s: float = PUSH_OVERHEAD_S
    step_um: float = DEFAULT_STEP_UM
    record_um: float = DEFAULT_RECORD_UM
    record_trajectory: bool = True
    backend: str = "quasi-static"
    integrator: str = "fixed"
    progress_position_um: float = 1000.0
    progress_angle_rad: float = 0.5 * math.pi
    push_cost: float = 0.01
    time_cost_per_s: float = 0.001
    success_reward: float = 10.0
    failure_reward: float = -10.0
    jam: str = "free"
    jam_penalty: float = 1.0

    _NUMBERS = {  # field: (lowest value, whether the lowest is allowed); None: any finite
        "standoff_um": (0.0, True), "push_overhead_s": (0.0, True), "step_um": (0.0, False),
        "record_um": (0.0, False), "progress_position_um": (0.0, False),
        "progress_angle_rad": (0.0, False), "push_cost": (0.0, True), "time_cost_per_s": (0.0, True),
        "success_reward": None, "failure_reward": None, "jam_penalty": (0.0, True),
    }

    def __post_init__(self) -> None:
        if not isinstance(self.uncertainty, UncertaintySet):
            raise ValueError(f"uncertainty must be an UncertaintySet, got {self.uncertainty!r}")
        if integer_scalar(self.max_pushes) is None or self.max_pushes < 1:
            raise ValueError(f"max_pushes must be a positive integer, got {self.max_pushes!r}")
        object.__setattr__(self, "max_pushes", int(self.max_pushes))
        corners = []
        for name in ("init_low", "init_high"):
            value = getattr(self, name)
            try:
                triple = tuple(real_scalar(v) for v in value)
            except TypeError:
                triple = ()
            if len(triple) != 3 or any(v is None or not math.isfinite(v) for v in triple):
                raise ValueError(f"{name} must be a finite (x µm, y µm, θ rad) triple, got {value!r}")
            object.__setattr__(self, name, triple)
            corners.append(np.array(triple))
        low, high = corners
        if np.any(low > high):
            raise ValueError(f"init low {low.tolist()} exceeds high {high.tolist()}")
        for corner in _box_corners(low, high):
            if not in_view(corner):
                raise ValueError(f"the initial-state box reaches {corner[:2].tolist()} µm, outside "
                                 f"the field of view x ∈ {FOV_X_UM}, y ∈ {FOV_Y_UM}")
        if not isinstance(self.record_trajectory, bool | np.bool_):
            raise ValueError(f"record_trajectory must be True or False, got {self.record_trajectory!r}")
        object.__setattr__(self, "record_trajectory", bool(self.record_trajectory))
        if self.backend not in BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; expected one of {BACKENDS}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; expected one of "
                             f"{tuple(INTEGRATORS)}")
        if not isinstance(self.jam, str) or self.jam not in JAM_MODES:
            raise ValueError(f"unknown jam mode {self.jam!r}; expected one of {JAM_MODES}")
        for name, rule in self._NUMBERS.items():
            raw = getattr(self, name)
            value = real_scalar(raw)
            if value is None or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {raw!r}")
            if rule is not None and (value < rule[0] or (value == rule[0] and not rule[1])):
                relation = ">=" if rule[1] else ">"
                raise ValueError(f"{name} must be {relation} {rule[0]:g}, got {value}")
            object.__setattr__(self, name, value)


def _box_corners(low: np.ndarray, high: np.ndarray) -> list[np.ndarray]:
    """The 8 corners of a box in (x, y, θ)."""
    return [np.array([(low, high)[i][0], (low, high)[j][1], (low, high)[k][2]])
            for i in (0, 1) for j in (0, 1) for k in (0, 1)]


def make_config(uncertainty: str | UncertaintySet = "paper",
                init: str | Mapping = "paper",
                max_pushes: int = DEFAULT_MAX_PUSHES, **overrides: Any) -> PegInHoleConfig:
    """Build a :class:`PegInHoleConfig` from the environment's keyword arguments.

    :param uncertainty: a set name, a path to a set file, or an :class:`UncertaintySet`.
    :param init: ``"paper"``, ``"wide"`` (see :data:`INIT_REGIONS`) or a mapping with
        ``"low"`` and ``"high"`` triples ``(x µm, y µm, θ rad)``.
    :param max_pushes: episode length in pushes.
    :param overrides: other :class:`PegInHoleConfig` fields.
    :raises ValueError: on a bad value; ``TypeError`` on an unknown argument name.
    """
    known = set(PegInHoleConfig.__dataclass_fields__) - {"uncertainty", "init_low", "init_high",
                                                        "max_pushes"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        valid = ["uncertainty", "init", "max_pushes", "render_mode", *sorted(known)]
        raise TypeError(f"unknown environment argument(s) {unknown}; valid ones are {valid}")
    unc = load_uncertainty_set(uncertainty)
    if isinstance(init, str):
        if init not in INIT_REGIONS:
            raise ValueError(f"unknown init {init!r}; expected one of {tuple(INIT_REGIONS)} or "
                             "a mapping {'low': (x, y, θ), 'high': (x, y, θ)}")
        low, high = INIT_REGIONS[init]
    elif isinstance(init, Mapping):
        if set(init) != {"low", "high"}:
            raise ValueError(f"an init mapping needs exactly the keys 'low' and 'high', got {sorted(init)}")
        low, high = init["low"], init["high"]
    else:
        raise ValueError(f"init must be a name or a mapping, got {init!r}")
    return PegInHoleConfig(uncertainty=unc, init_low=low, init_high=high, max_pushes=max_pushes,
                           **overrides)
