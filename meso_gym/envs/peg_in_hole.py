"""Peg-in-hole by pushing under uncertainty: the functional core and the Gymnasium env.

The core is a frozen configuration (:class:`PegInHoleConfig`), a frozen state
(:class:`PegInHoleState`) and pure functions of them, :func:`initial`,
:func:`transition`, :func:`observation`, :func:`terminal`, :func:`truncated`,
:func:`reward` and :func:`step_info`, and their batched forms over many episodes,
:func:`transition_batch` and :func:`step_outcomes` (the same bits, tested), which the
envs call; randomness comes only from the generator passed in. :class:`PegInHoleEnv`
is a thin adapter over it, and the vector envs of :mod:`meso_gym.envs.vector` step
``PegInHoleEnv`` instances, so a vector env agrees with single envs step for step.

The task's own definitions (goal, field of view, controls, probe placement) live in
:mod:`meso_gym.task`; they are re-exported here under their old names.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from meso_gym._placement import place_batch
from meso_gym.envs import DEFAULT_MAX_PUSHES, ENV_ID
from meso_gym.model import ModelParams
from meso_gym.simulator import (
    DEFAULT_RECORD_UM,
    DEFAULT_STEP_UM,
    INTEGRATORS,
    PushResult,
    call_kernel,
    modes_from_mask,
    simulate_push,
    simulate_pushes,
)
from meso_gym.task import (  # noqa: F401  (re-exported: importable from here as before)
    ACTION_KEYS,
    BACKOFF_MARGIN_UM,
    DTP_HEIGHT_RANGE_UM,
    FOV_X_UM,
    FOV_Y_UM,
    GOAL_ANGLE_TOL_RAD,
    GOAL_POSE,
    GOAL_POSITION_TOL_UM,
    INIT_REGIONS,
    JAM_MODES,
    OBS_POSITION_LIMIT,
    OBS_POSITION_SCALE_UM,
    PAPER_START_POSE,
    PROBE_STANDOFF_UM,
    PUSH_OVERHEAD_S,
    PUSH_RANGE_UM,
    SPEEDS_UM_S,
    STP_HEIGHT_RANGE_UM,
    PushCommand,
    PushCommands,
    angle_error_pi_rad,
    angle_errors_pi_rad,
    back_off_um,
    encode_observation,
    encode_observations,
    episode_outcome,
    goal_distances_um,
    half_x_extent_um,
    in_view,
    in_views,
    integer_scalar,
    is_success,
    parse_action,
    point_in_part,
    probe_commands,
    real_scalar,
    successes,
    wrap_angle_pi,
    x_extent_at_height,
)
from meso_gym.uncertainty import PARAM_FIELDS, UncertaintySet, load_uncertainty_set

_FIRST_ROW = np.zeros(1, dtype=np.int64)
"""The one row of an env's own :class:`~meso_gym.envs.batched.EpisodeArrays`."""

_inside = point_in_part
"""Old name of :func:`meso_gym.task.point_in_part`."""
_back_off = back_off_um
"""Old name of :func:`meso_gym.task.back_off_um`."""

PARAM_KEYS = {("beta_deg" if name == "beta" else name): name for name in PARAM_FIELDS}
"""The model parameters' names in ``reset(options={"params": ...})`` and
``info["params"]`` → :class:`~meso_gym.model.ModelParams` field: the names of the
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
        package's time-stepper, :func:`~meso_gym.simulator.simulate_push`) or
        ``"pymunk"`` (:func:`meso_gym.pymunk_backend.simulate_push_pymunk`, the same
        scene as overdamped rigid-body dynamics; ``step_um`` does not apply to it).
    :param integrator: the quasi-static stepper's integrator (:data:`~meso_gym.simulator.INTEGRATORS`):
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


def _freeze(array: np.ndarray) -> np.ndarray:
    """``array`` itself, made read-only."""
    array.setflags(write=False)
    return array


def _readonly_copy(array: np.ndarray) -> np.ndarray:
    """A read-only view of a read-only copy of ``array``: its writeable flag cannot be
    set again, and it shares nothing with ``array``."""
    view = _freeze(np.array(array, copy=True)).view()
    view.flags.writeable = False
    return view


class PushTrajectory:
    """The trajectory of one push, as put in ``info["trajectory"]`` (compared by value).

    Its arrays are read-only copies of the env's own record of the push: writing into
    them raises (it could not change what :meth:`PegInHoleEnv.render` draws anyway);
    ``np.array(traj.poses)`` gives a writeable array of your own.

    :param times_s: sample times from the start of the push (s), shape (n,).
    :param poses: true part poses ``(x µm, y µm, θ rad)``, shape (n, 3), θ continuous.
    :param tip_positions_um: tips (DTP top, DTP bottom, STP), shape (n, 3, 2), NaN absent.
    :param modes: contact mode codes (0 none, 1 stick, 2 slide), shape (n, 3).
    """

    __slots__ = ("times_s", "poses", "tip_positions_um", "modes")

    def __init__(self, result: PushResult):
        self.times_s = _readonly_copy(result.times_s)
        self.poses = _readonly_copy(result.poses)
        self.tip_positions_um = _readonly_copy(result.tip_positions_um)
        self.modes = _readonly_copy(result.modes)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PushTrajectory):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k), equal_nan=True)
                   for k in self.__slots__)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"PushTrajectory({len(self.times_s)} samples, {self.times_s[-1]:.3g} s)"


@dataclass(frozen=True)
class PushRecord:
    """What one push did, for ``info`` and rendering (its arrays are read-only).

    :param result: the simulator's trajectory (a :class:`PushSummary` when a batched
        step kept none).
    :param command: the action.
    :param travel_um: actual probe travel, the command plus the stopping overshoot (µm).
    :param dtp_top_command_um: commanded DTP top tip start (µm), from the sensed pose.
    :param dtp_top_um: the real start after actuation error and any back-off (µm).
    :param stp_command_um: commanded STP tip (µm), or None without STP.
    :param stp_um: real STP tip (µm), or None.
    :param backoff_um: how far the DTP (+x) and the STP (−x) were backed off (µm).
    :param push_time_s: elapsed time of this push, travel plus overhead (s).
    """

    result: PushResult | PushSummary
    command: PushCommand
    travel_um: float
    dtp_top_command_um: np.ndarray
    dtp_top_um: np.ndarray
    stp_command_um: np.ndarray | None
    stp_um: np.ndarray | None
    backoff_um: tuple[float, float]
    push_time_s: float

    def __post_init__(self) -> None:
        res = self.result
        arrays = ((res.times_s, res.poses, res.modes, res.tips0_um, res.tip_velocity_um_s)
                  if isinstance(res, PushResult) else (res.final_pose,))
        for array in (*arrays, self.dtp_top_command_um, self.dtp_top_um, self.stp_command_um,
                      self.stp_um):
            if array is not None:
                _freeze(array)


@dataclass(frozen=True)
class PegInHoleState:
    """The environment's state (the true world plus what the policy was shown); its
    arrays are read-only.

    :param true_pose: true part pose ``(x µm, y µm, θ rad)``, θ continuous (not wrapped:
        it is where the simulator's integration took it, any real number).
    :param sensed_pose: the pose the last observation encodes, θ in [0, π).
    :param params: this episode's true model parameters.
    :param pushes: pushes done this episode.
    :param elapsed_s: time since the episode started (s).
    :param jams: pushes that ended in a jam this episode.
    :param last_push: the last push, or None right after reset.
    """

    true_pose: np.ndarray
    sensed_pose: np.ndarray
    params: ModelParams
    pushes: int = 0
    elapsed_s: float = 0.0
    jams: int = 0
    last_push: PushRecord | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        _freeze(self.true_pose)
        _freeze(self.sensed_pose)


# ---- the functional core ------------------------------------------------------------------
def sense(config: PegInHoleConfig, true_pose, rng: np.random.Generator) -> np.ndarray:
    """A sensed pose: the truth plus one sensing error draw, θ modulo π."""
    error = config.uncertainty.sample_sensing_error(rng)
    sensed = np.asarray(true_pose, dtype=float) + error
    sensed[2] = wrap_angle_pi(sensed[2])
    return sensed


def check_pose(pose) -> np.ndarray:
    """A validated initial pose ``(x µm, y µm, θ rad)`` with its centre in the field of
    view, as a new array (never the caller's)."""
    try:
        values = [real_scalar(v) for v in pose]
    except TypeError:
        values = []
    if len(values) != 3 or any(v is None or not math.isfinite(v) for v in values):
        raise ValueError(f"pose must be a finite (x µm, y µm, θ rad) triple, got {pose!r}")
    arr = np.array(values, dtype=float)
    if not in_view(arr):
        raise ValueError(f"pose {arr.tolist()} is outside the field of view x ∈ {FOV_X_UM} µm, "
                         f"y ∈ {FOV_Y_UM} µm")
    return arr


def check_params(params, uncertainty: UncertaintySet | None = None) -> dict[str, float]:
    """Validated parameter overrides as :class:`ModelParams` fields (β in rad).

    :param params: a mapping of :data:`PARAM_KEYS` names (β as ``beta_deg``, in degrees)
        to numbers, or a :class:`ModelParams` (its own fields and units, β in rad).
    :param uncertainty: when given, a ``UserWarning`` names each value outside the set's
        bounds (a field the set does not vary is bounded by its nominal value).
    :raises ValueError: on an unknown name, a value that is not a finite number, or an
        invalid parameter (``mu < 0``, ...).
    """
    if isinstance(params, ModelParams):
        fields = {name: float(getattr(params, name)) for name in PARAM_FIELDS}
        given = {key: _to_key_units(name, fields[name]) for key, name in PARAM_KEYS.items()}
    elif isinstance(params, Mapping):
        unknown = sorted(set(params) - set(PARAM_KEYS))
        if unknown:
            hint = (" (β is given in degrees, as 'beta_deg', like in the uncertainty set files)"
                    if "beta" in unknown else "")
            raise ValueError(f"unknown parameter(s) {unknown} in options['params']; valid "
                             f"parameters are {tuple(PARAM_KEYS)}{hint}")
        given = {}
        for key, raw in params.items():
            value = real_scalar(raw)
            if value is None or not math.isfinite(value):
                raise ValueError(f"options['params'][{key!r}] must be a finite number, got {raw!r}")
            given[key] = value
        fields = {PARAM_KEYS[key]: _from_key_units(key, value) for key, value in given.items()}
    else:
        raise ValueError(f"options['params'] must be a mapping or a ModelParams, got {params!r}")
    try:
        ModelParams().replace(**fields)
    except ValueError as err:
        raise ValueError(f"invalid options['params']: {err}") from None
    if uncertainty is not None:
        _warn_outside_bounds(given, fields, uncertainty)
    return fields


def _warn_outside_bounds(given: Mapping[str, float], fields: Mapping[str, float],
                         uncertainty: UncertaintySet) -> None:
    outside = []
    for key, value in given.items():
        name = PARAM_KEYS[key]
        nominal = getattr(uncertainty.nominal, name)
        low, high = uncertainty.param_bounds.get(name, (nominal, nominal))
        slack = 1e-9 * max(1.0, abs(low), abs(high))
        if not low - slack <= fields[name] <= high + slack:
            lo, hi = _to_key_units(name, low), _to_key_units(name, high)
            outside.append(f"{key} = {value:g} (set {uncertainty.name!r}: [{lo:g}, {hi:g}])")
    if outside:
        warnings.warn(f"reset params outside the uncertainty set's bounds: {', '.join(outside)}; "
                      "the episode runs with them, but no agent or planner built for this set "
                      "expects them", UserWarning, stacklevel=5)


def initial(config: PegInHoleConfig, rng: np.random.Generator, *, pose=None,
            params: ModelParams | Mapping[str, float] | None = None) -> PegInHoleState:
    """A new episode: parameters drawn from the set, a pose from the initial box, one
    sensed pose. ``pose`` (see :func:`check_pose`) and ``params`` (a
    :class:`ModelParams`, or :class:`ModelParams` field overrides as
    :func:`check_params` returns them, β in rad) replace the draws; the draws are still
    made, so the noise that follows does not depend on them."""
    drawn_params = config.uncertainty.sample_params(rng)
    low, high = np.asarray(config.init_low), np.asarray(config.init_high)
    drawn_pose = low + rng.random(3) * (high - low)
    true_pose = drawn_pose if pose is None else check_pose(pose)
    if params is None:
        model = drawn_params
    elif isinstance(params, ModelParams):
        model = params
    else:
        try:
            model = drawn_params.replace(**params)
        except TypeError as err:
            raise ValueError(str(err)) from None
    return PegInHoleState(true_pose=true_pose, sensed_pose=sense(config, true_pose, rng),
                          params=model)


@dataclass(frozen=True)
class PushSetup:
    """Where one push's probes really start, before it is simulated (µm).

    :param command: the action.
    :param travel_um: probe travel, the command plus the stopping overshoot (µm).
    :param dtp_top_command_um: commanded DTP top tip start, from the sensed pose.
    :param dtp_top_um: the real start after actuation error and any back-off.
    :param stp_command_um: commanded STP tip, or None without STP.
    :param stp_um: real STP tip, or None.
    :param backoff_um: how far the DTP (+x) and the STP (−x) were backed off.
    """

    command: PushCommand
    travel_um: float
    dtp_top_command_um: np.ndarray
    dtp_top_um: np.ndarray
    stp_command_um: np.ndarray | None
    stp_um: np.ndarray | None
    backoff_um: tuple[float, float]

    @property
    def arrangement(self) -> str:
        """The simulator's probe arrangement for this push."""
        return "dtp+stp" if self.stp_um is not None else "dtp"


@dataclass(frozen=True)
class PushSummary:
    """What a push did without its trajectory (a batched step that keeps none): the
    attributes of :class:`~meso_gym.simulator.PushResult` the env reads.

    :param final_pose: the part's pose at the end of the push or its jam (µm, µm, rad).
    :param duration_s: time actually pushed (s).
    :param jammed: whether the push stopped early on a jam.
    :param modes_seen: names of the contact modes that occurred.
    :param n_steps: time steps taken.
    :param max_normal_force_uN: the largest tip normal force of the push
        (:attr:`~meso_gym.simulator.PushResult.max_normal_force_uN`).
    """

    final_pose: np.ndarray
    duration_s: float
    jammed: bool
    modes_seen: frozenset[str]
    n_steps: int
    max_normal_force_uN: float = 0.0


def place_probes(config: PegInHoleConfig, state: PegInHoleState, command: PushCommand,
                 rng: np.random.Generator) -> PushSetup:
    """The first half of :func:`transition`: place the probes from the sensed pose, add
    actuation error, back off a probe that would land inside the true part, and draw
    the stopping overshoot. Draws, in order: the DTP's placement error, the STP's
    (always, used or not), the stopping overshoot."""
    return place_probes_batch(config, (state,), (command,), (rng,))[0]


def place_probes_batch(config: PegInHoleConfig, states: Sequence[PegInHoleState],
                       commands: Sequence[PushCommand],
                       rngs: Sequence[np.random.Generator]) -> list[PushSetup]:
    """:func:`place_probes` for several episodes, each with its own generator, the
    geometry in one compiled call (:func:`meso_gym._placement.place_batch`, the
    same operations as :func:`~meso_gym.task.probe_commands` and
    :func:`~meso_gym.task.back_off_um`)."""
    unit = np.array([config.uncertainty.push_unit_draws(rng, sensing=False) for rng in rngs])
    return _place(config, states, commands, unit.reshape(len(states), -1))


def _place(config: PegInHoleConfig, states: Sequence[PegInHoleState],
           commands: Sequence[PushCommand], unit: np.ndarray) -> list[PushSetup]:
    """The probes' set-ups of pushes whose draws in [-1, 1] are the rows of ``unit``
    (:meth:`~meso_gym.uncertainty.UncertaintySet.push_unit_draws`, shape (N, 5) or
    (N, 8))."""
    unc = config.uncertainty
    errors = unc.actuation_um * unit[:, :4]
    speeds = np.array([c.speed_um_s for c in commands])
    travel = (np.array([c.push_um for c in commands]) + unc.stop_overshoots_um(unit[:, 4], speeds)).tolist()
    nom = unc.nominal
    dtp_cmd, dtp_top, stp_cmd, stp, backoff = call_kernel(
        place_batch,
        np.array([s.sensed_pose for s in states]), np.array([s.true_pose for s in states]),
        np.array([c.dtp_height_um for c in commands], dtype=float),
        np.array([c.stp_height_um for c in commands], dtype=float),
        np.array([c.use_stp for c in commands], dtype=np.bool_),
        np.array([nom.d4, nom.beta, nom.length, nom.width]),
        np.array([[s.params.d4, s.params.beta, s.params.length, s.params.width] for s in states]),
        np.ascontiguousarray(errors[:, :2]), np.ascontiguousarray(errors[:, 2:]),
        float(config.standoff_um))
    backoff = backoff.tolist()
    return [PushSetup(command=c, travel_um=travel[j], dtp_top_command_um=dtp_cmd[j],
                      dtp_top_um=dtp_top[j], stp_command_um=stp_cmd[j] if c.use_stp else None,
                      stp_um=stp[j] if c.use_stp else None, backoff_um=tuple(backoff[j]))
            for j, c in enumerate(commands)]


def finish_push(config: PegInHoleConfig, state: PegInHoleState, setup: PushSetup,
                result: PushResult | PushSummary, rng: np.random.Generator) -> PegInHoleState:
    """The second half of :func:`transition`: the state after the simulated push
    ``result`` of ``setup``, with one sensing error drawn for the new observation."""
    true_pose = np.array(result.final_pose, dtype=float)
    return _finish(config, state, setup, result, true_pose, sense(config, true_pose, rng))


def _finish(config: PegInHoleConfig, state: PegInHoleState, setup: PushSetup,
            result: PushResult | PushSummary, true_pose: np.ndarray,
            sensed_pose: np.ndarray) -> PegInHoleState:
    push_time_s = result.duration_s + config.push_overhead_s
    record = PushRecord(result=result, command=setup.command, travel_um=setup.travel_um,
                        dtp_top_command_um=setup.dtp_top_command_um, dtp_top_um=setup.dtp_top_um,
                        stp_command_um=setup.stp_command_um, stp_um=setup.stp_um,
                        backoff_um=setup.backoff_um, push_time_s=push_time_s)
    return PegInHoleState(true_pose=true_pose, sensed_pose=sensed_pose,
                          params=state.params, pushes=state.pushes + 1,
                          elapsed_s=state.elapsed_s + push_time_s,
                          jams=state.jams + int(result.jammed), last_push=record)


def transition(config: PegInHoleConfig, state: PegInHoleState, command: PushCommand,
               rng: np.random.Generator) -> PegInHoleState:
    """One push: place the probes from the sensed pose, add actuation error, back off a
    probe that would land inside the true part, push by the commanded travel plus the
    stopping overshoot, then sense the result (:func:`place_probes`, the simulator,
    :func:`finish_push`).

    Draws, in order: the DTP's placement error, the STP's (always, used or not), the
    stopping overshoot, the next sensing error. It pushes whatever the state; the env
    refuses to step an ended episode (:func:`episode_over`).
    """
    setup = place_probes(config, state, command, rng)
    speed = command.speed_um_s
    kwargs = {"speed_um_s": speed, "duration_s": setup.travel_um / speed,
              "arrangement": setup.arrangement, "stp_um": setup.stp_um,
              "record_um": config.record_um}
    if config.backend == "pymunk":
        from meso_gym.pymunk_backend import simulate_push_pymunk

        result = simulate_push_pymunk(state.true_pose, state.params, setup.dtp_top_um, **kwargs)
    else:
        result = simulate_push(state.true_pose, state.params, setup.dtp_top_um,
                               step_um=config.step_um, integrator=config.integrator, **kwargs)
    return finish_push(config, state, setup, result, rng)


def transition_batch(config: PegInHoleConfig, states: Sequence[PegInHoleState],
                     commands: Sequence[PushCommand], rngs: Sequence[np.random.Generator],
                     trajectories: bool = True) -> list[PegInHoleState]:
    """:func:`transition` for several episodes of one config, their pushes simulated in
    one parallel call (:func:`~meso_gym.simulator.simulate_pushes`); each state is what
    :func:`transition` gives with its own generator, the same draws (each episode's in
    one call, :meth:`~meso_gym.uncertainty.UncertaintySet.push_unit_draws`). With
    ``trajectories=False`` the pushes keep no trajectory (:class:`PushSummary`)."""
    if not states:
        return []
    if config.backend != "quasi-static":  # no batched form: one push at a time
        return [transition(config, s, c, r) for s, c, r in zip(states, commands, rngs, strict=True)]
    unc = config.uncertainty
    unit = np.array([unc.push_unit_draws(rng) for rng in rngs])
    setups = _place(config, states, commands, unit)
    speeds = np.array([c.speed_um_s for c in commands])
    batch = simulate_pushes(
        np.array([s.true_pose for s in states]), [s.params for s in states],
        np.array([u.dtp_top_um for u in setups]), speed_um_s=speeds,
        duration_s=np.array([u.travel_um for u in setups]) / speeds,
        arrangement=[u.arrangement for u in setups],
        stp_um=np.array([u.stp_um if u.stp_um is not None else (math.nan, math.nan) for u in setups]),
        step_um=config.step_um, record_um=config.record_um, trajectories=trajectories,
        integrator=config.integrator,
    )
    true_poses = np.array(batch.final_poses, dtype=float)
    sensed = true_poses + unc.sensing_errors(unit[:, 5:])
    sensed[:, 2] = [wrap_angle_pi(v) for v in sensed[:, 2].tolist()]
    durations, jammed, steps = batch.duration_s.tolist(), batch.jammed.tolist(), batch.n_steps.tolist()
    max_forces = batch.max_normal_force_uN.tolist()
    out = []
    for i, (state, setup) in enumerate(zip(states, setups, strict=True)):
        if trajectories:
            result = batch.results[i]
        else:
            result = PushSummary(final_pose=batch.final_poses[i], duration_s=durations[i],
                                 jammed=jammed[i], modes_seen=_modes_of_mask(int(batch.modes_seen_mask[i])),
                                 n_steps=steps[i], max_normal_force_uN=max_forces[i])
        out.append(_finish(config, state, setup, result, true_poses[i], sensed[i]))
    return out


@functools.lru_cache(maxsize=512)
def _modes_of_mask(mask: int) -> frozenset[str]:
    return frozenset(modes_from_mask(mask))


def observation(config: PegInHoleConfig, state: PegInHoleState) -> np.ndarray:
    """``[x/1685, y/1260, cos 2θ, sin 2θ, pushes_left/max_pushes]`` of the sensed pose,
    float32; positions clipped to ±2."""
    left = max(config.max_pushes - state.pushes, 0) / config.max_pushes
    return encode_observation(state.sensed_pose, left)


def jammed_last(state: PegInHoleState) -> bool:
    """Whether the push that led to ``state`` jammed (False right after reset)."""
    return state.last_push is not None and bool(state.last_push.result.jammed)


def jam_failed(config: PegInHoleConfig, state: PegInHoleState) -> bool:
    """Whether ``state`` ends its episode by a jam: its push jammed under ``jam="fail"``."""
    return config.jam == "fail" and jammed_last(state)


def terminal(config: PegInHoleConfig, state: PegInHoleState) -> bool:
    """Success (true pose at the goal) or failure (true centre out of the field of view,
    or with ``jam="fail"`` a jammed push)."""
    return is_success(state.true_pose) or not in_view(state.true_pose) or jam_failed(config, state)


def truncated(config: PegInHoleConfig, state: PegInHoleState) -> bool:
    """Whether the push limit is reached."""
    return state.pushes >= config.max_pushes


def episode_over(config: PegInHoleConfig, state: PegInHoleState) -> str | None:
    """``"terminated"``, ``"truncated"`` or None: whether ``state`` ends its episode."""
    if terminal(config, state):
        return "terminated"
    if truncated(config, state):
        return "truncated"
    return None


def episodes_over(config: PegInHoleConfig, states: Sequence[PegInHoleState]) -> np.ndarray:
    """Whether each state ends its episode (:func:`episode_over` is not None), shape (N,)."""
    poses = np.array([s.true_pose for s in states])
    over = (successes(poses) | ~in_views(poses)
            | (np.array([s.pushes for s in states]) >= config.max_pushes))
    if config.jam == "fail":
        over |= np.array([jammed_last(s) for s in states], dtype=np.bool_)
    return over


def potential(config: PegInHoleConfig, pose) -> float:
    """Shaping potential ``−(|p| / progress_position_um + Δθ / progress_angle_rad)``."""
    return -(math.hypot(pose[0] - GOAL_POSE[0], pose[1] - GOAL_POSE[1]) / config.progress_position_um
             + angle_error_pi_rad(pose[2], GOAL_POSE[2]) / config.progress_angle_rad)


def reward(config: PegInHoleConfig, state: PegInHoleState, next_state: PegInHoleState) -> float:
    """Progress in :func:`potential`, minus the push and time costs, plus the success
    or failure term, minus the jam penalty (see the env's docstring)."""
    push_time_s = next_state.elapsed_s - state.elapsed_s
    value = (potential(config, next_state.true_pose) - potential(config, state.true_pose)
             - config.push_cost - config.time_cost_per_s * push_time_s)
    failed = jam_failed(config, next_state)
    if is_success(next_state.true_pose) and not failed:
        value += config.success_reward
    elif failed or not in_view(next_state.true_pose):
        value += config.failure_reward
    if config.jam == "penalty" and jammed_last(next_state):
        value -= config.jam_penalty
    return float(value)


def step_info(config: PegInHoleConfig, state: PegInHoleState) -> dict[str, Any]:
    """The ``info`` dict for ``state`` (see the env's docstring)."""
    failed = jam_failed(config, state)
    return _info(config, state, is_success(state.true_pose) and not failed, in_view(state.true_pose),
                 failed)


def _info(config: PegInHoleConfig, state: PegInHoleState, success: bool, view: bool,
          failed: bool) -> dict[str, Any]:
    info: dict[str, Any] = {
        "true_pose": state.true_pose.copy(),
        "sensed_pose": state.sensed_pose.copy(),
        "is_success": success,
        "in_view": view,
        "outcome": episode_outcome(success, view, failed, state.pushes >= config.max_pushes),
        "elapsed_s": float(state.elapsed_s),
        "pushes": int(state.pushes),
        "jams": int(state.jams),
        "params": dict(_params_info(state.params)),
    }
    push = state.last_push
    if push is not None:
        info["jammed"] = push.result.jammed
        info["max_tip_force"] = max_tip_force(push.result)
        info["contact_modes"] = _sorted_modes(frozenset(push.result.modes_seen))
        info["push_time_s"] = float(push.push_time_s)
        info["travel_um"] = float(push.travel_um)
        info["backoff_um"] = np.array(push.backoff_um)
        if config.record_trajectory:
            info["trajectory"] = PushTrajectory(push.result)
    return info


def max_tip_force(result: PushResult | PushSummary) -> float:
    """``info["max_tip_force"]``: the push's largest tip normal force (the unit of
    :attr:`~meso_gym.simulator.PushResult.normal_force_uN`), the simulator's, or where an
    engine reports none (pymunk) the largest in its record."""
    value = result.max_normal_force_uN
    if value is None:
        return float(np.max(result.normal_force_uN, initial=0.0))
    return float(value)


@functools.lru_cache(maxsize=512)
def _sorted_modes(modes: frozenset[str]) -> tuple[str, ...]:
    return tuple(sorted(modes))


def params_info(params: ModelParams) -> dict[str, float]:
    """``info["params"]`` of an episode's parameters: :data:`PARAM_KEYS` names and units."""
    return {key: _to_key_units(name, getattr(params, name)) for key, name in PARAM_KEYS.items()}


_params_info = functools.lru_cache(maxsize=1024)(params_info)
""":func:`params_info`, cached (copied by :func:`_info`)."""


def step_outcomes(config: PegInHoleConfig, states: Sequence[PegInHoleState],
                  next_states: Sequence[PegInHoleState]):
    """What :func:`observation`, :func:`reward`, :func:`terminal`, :func:`truncated` and
    :func:`step_info` give for the steps ``states[i] → next_states[i]``, computed for all
    at once (:func:`~meso_gym.task.successes` and the other batched tests of
    :mod:`meso_gym.task`, the same bits as the scalar functions; tested).

    :returns: ``(observations (N, 5) float32, rewards, terminated, truncated, infos)``,
        the last four lists of Python floats, bools and dicts.
    """
    obs, value, success, view, truncated_, failed = outcome_arrays(
        config, np.array([s.true_pose for s in states]), np.array([s.true_pose for s in next_states]),
        np.array([s.elapsed_s for s in states]), np.array([s.elapsed_s for s in next_states]),
        np.array([s.pushes for s in next_states]), np.array([s.sensed_pose for s in next_states]),
        np.array([jammed_last(s) for s in next_states], dtype=np.bool_))
    success_list, view_list, failed_list = success.tolist(), view.tolist(), failed.tolist()
    infos = [_info(config, s, ok, seen, jam) for s, ok, seen, jam
             in zip(next_states, success_list, view_list, failed_list, strict=True)]
    terminated = [ok or not seen or jam for ok, seen, jam in zip(success_list, view_list, failed_list,
                                                                 strict=True)]
    return obs, value.tolist(), terminated, truncated_.tolist(), infos


def outcome_arrays(config: PegInHoleConfig, old_poses: np.ndarray, new_poses: np.ndarray,
                   old_elapsed_s: np.ndarray, new_elapsed_s: np.ndarray, pushes: np.ndarray,
                   sensed_poses: np.ndarray, jammed: np.ndarray):
    """:func:`step_outcomes` of steps given as arrays: true poses before and after
    ``(x µm, y µm, θ rad)`` (N, 3), episode times before and after (s) (N,), pushes done
    after (N,), the sensed poses after (N, 3) and whether each push jammed (N,).

    :returns: ``(observations (N, 5) float32, rewards (N,), success (N,), in view (N,),
        truncated (N,), jam failures (N,))``; a jam failure (``jam="fail"``) is never a
        success.
    """
    dist = goal_distances_um(new_poses)
    angle = angle_errors_pi_rad(new_poses[:, 2], GOAL_POSE[2])
    failed = jammed & (config.jam == "fail")
    success, view = successes(new_poses, dist, angle) & ~failed, in_views(new_poses)
    old_potential = -(goal_distances_um(old_poses) / config.progress_position_um
                      + angle_errors_pi_rad(old_poses[:, 2], GOAL_POSE[2]) / config.progress_angle_rad)
    new_potential = -(dist / config.progress_position_um + angle / config.progress_angle_rad)
    push_time_s = new_elapsed_s - old_elapsed_s
    value = new_potential - old_potential - config.push_cost - config.time_cost_per_s * push_time_s
    value = np.where(success, value + config.success_reward,
                     np.where(view & ~failed, value, value + config.failure_reward))
    if config.jam == "penalty":
        value = np.where(jammed, value - config.jam_penalty, value)
    obs = encode_observations(sensed_poses, np.maximum(config.max_pushes - pushes, 0) / config.max_pushes)
    return obs, value, success, view, pushes >= config.max_pushes, failed


# ---- spaces ----------------------------------------------------------------------------------
class RealScalar(spaces.Box):
    """A bounded real number: a float32 ``Box`` of shape ``()`` whose :meth:`contains`
    accepts exactly what the env's ``step`` does (:func:`meso_gym.task.real_scalar`:
    a Python or NumPy number or a 0-d array, finite and in range; not a bool, a string
    or a shape-(1,) array)."""

    def __init__(self, bounds: tuple[float, float], seed=None):
        super().__init__(np.float32(bounds[0]), np.float32(bounds[1]), shape=(), dtype=np.float32,
                         seed=seed)

    def contains(self, x: Any) -> bool:
        value = real_scalar(x)
        return bool(value is not None and math.isfinite(value)
                    and float(self.low) <= value <= float(self.high))


class IntegerChoice(spaces.Discrete):
    """``Discrete(n)`` whose :meth:`contains` accepts exactly what the env's ``step``
    does (:func:`meso_gym.task.integer_scalar`: a Python int, a NumPy integer or a 0-d
    integer array; not a bool or a float)."""

    def contains(self, x: Any) -> bool:
        value = integer_scalar(x)
        return bool(value is not None and int(self.start) <= value < int(self.start) + int(self.n))


class NativeActionSpace(spaces.Dict):
    """The native ``Dict`` action, its keys in the canonical order :data:`ACTION_KEYS`;
    :meth:`contains` is true exactly when :func:`parse_action` accepts the action."""

    def contains(self, x: Any) -> bool:
        try:
            parse_action(x)
        except ValueError:
            return False
        return True


def action_space() -> NativeActionSpace:
    """The native action space (see the env's Action Space)."""
    subspaces = {"speed": IntegerChoice(len(SPEEDS_UM_S)),
                 "dtp_height_um": RealScalar(DTP_HEIGHT_RANGE_UM),
                 "push_um": RealScalar(PUSH_RANGE_UM),
                 "stp": IntegerChoice(2),
                 "stp_height_um": RealScalar(STP_HEIGHT_RANGE_UM)}
    return NativeActionSpace([(key, subspaces[key]) for key in ACTION_KEYS], sort_keys=False)


def observation_space() -> spaces.Box:
    """The observation space (see the env's Observation Space)."""
    lim = OBS_POSITION_LIMIT
    return spaces.Box(low=np.array([-lim, -lim, -1.0, -1.0, 0.0], dtype=np.float32),
                      high=np.array([lim, lim, 1.0, 1.0, 1.0], dtype=np.float32), dtype=np.float32)


# ---- adapters' helpers ---------------------------------------------------------------------
def display_available() -> bool:
    """Whether a window can be opened for ``render_mode="human"``."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def episode_length(max_pushes: Any, max_episode_steps: Any) -> Any:
    """The episode length (pushes) of an env made with ``max_pushes`` (None: not given)
    under a time limit of ``max_episode_steps`` steps (``gym.make``'s and ``make_vec``'s
    keyword; None or -1: none): the limit sets the length where ``max_pushes`` is not
    given. Given both, the limit may be longer (it never binds: the env truncates first)
    but not shorter, since it would cut episodes while ``obs[4]`` still counts towards
    ``max_pushes``. ``max_pushes`` itself is validated by :func:`make_config`.

    :raises ValueError: naming both numbers, or a limit that is not a positive integer.
    """
    steps = None if max_episode_steps is None else integer_scalar(max_episode_steps)
    if max_episode_steps is None or steps == -1:
        return DEFAULT_MAX_PUSHES if max_pushes is None else max_pushes
    if steps is None or steps < 1:
        raise ValueError(f"max_episode_steps must be a positive integer or -1, got {max_episode_steps!r}")
    if max_pushes is None:
        return steps
    given = integer_scalar(max_pushes)
    if given is not None and steps < given:
        raise ValueError(f"max_episode_steps={steps} is shorter than max_pushes={given}; the episode "
                         "length is max_pushes (obs[4] counts the pushes left of it), so pass "
                         f"max_pushes={steps} or max_episode_steps={steps} alone")
    return max_pushes


def _make_time_limit(frame) -> int | None:
    """The ``TimeLimit`` (steps) that ``gymnasium.make`` is about to put around the env,
    read from ``frame`` if it is ``make``'s own (where it sets ``env.unwrapped.spec``,
    just before it adds the ``TimeLimit``, by the same rule); None where ``frame`` is
    not ``make``'s or ``make`` adds none. Gymnasium gives the env no other way to see its
    ``max_episode_steps`` (the env's own spec has ``max_episode_steps=None``)."""
    from gymnasium.envs import registration

    if frame is None or frame.f_code is not registration.make.__code__:
        return None
    steps = frame.f_locals.get("max_episode_steps")
    if steps is None:
        steps = getattr(frame.f_locals.get("env_spec"), "max_episode_steps", None)
    return None if steps is None or steps == -1 else steps


def parse_reset_options(options: Mapping | None,
                        uncertainty: UncertaintySet | None = None) -> tuple[Any, Any]:
    """Validated ``(pose, params)`` from reset options (each None when not given);
    ``params`` as :class:`ModelParams` fields (see :func:`check_params`, which warns
    about values outside ``uncertainty``'s bounds)."""
    if options is None:
        return None, None
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict, got {options!r}")
    unknown = sorted(set(options) - {"pose", "params"})
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid options are ['params', 'pose']")
    pose = options.get("pose")
    params = options.get("params")
    return (None if pose is None else check_pose(pose),
            None if params is None else check_params(params, uncertainty))


def render_state(config: PegInHoleConfig, state: PegInHoleState, **kwargs: Any) -> np.ndarray:
    """:func:`meso_gym.rendering.render_frame` of ``state``, from its plain data."""
    from meso_gym import rendering

    push = state.last_push
    return rendering.render_frame(
        true_pose=state.true_pose, sensed_pose=state.sensed_pose,
        part_size_um=(state.params.length, state.params.width),
        centre_path_um=None if push is None else push.result.poses[:, :2],
        tip_paths_um=None if push is None else push.result.tip_positions_um,
        pushes=state.pushes, max_pushes=config.max_pushes, elapsed_s=state.elapsed_s,
        label=f"set '{config.uncertainty.name}'",
        jammed=push is not None and push.result.jammed,
        push_speed_um_s=None if push is None else push.command.speed_um_s,
        push_travel_um=None if push is None else push.travel_um,
        sensing_bounds=(config.uncertainty.sensing_position_um, config.uncertainty.sensing_angle_rad),
        **kwargs)


# ---- the Gymnasium adapter ----------------------------------------------------------------
class PegInHoleEnv(gym.Env[np.ndarray, dict]):
    """
    ## Description

    A rectangular peg (1616 × 837 µm) lies on an oiled plate under a microscope and is
    pushed by probes into a slot at the origin (Cheng, Cappelleri, Gavrea and Kumar,
    *Planning and Control of Meso-scale Manipulation Tasks with Uncertainties*, RSS 2007).
    One step is one push, simulated by the quasi-static complementarity model of
    :func:`meso_gym.simulator.simulate_push`. Three bounded sources of uncertainty are
    drawn from a named set (:mod:`meso_gym.uncertainty`, ``configs/uncertainty``): the
    model parameters per episode, the sensing error per observation, the probes'
    placement error (and stopping overshoot) per push. The task's definitions (goal,
    field of view, controls, probe placement) are in :mod:`meso_gym.task`.

    Units: µm, s, rad. Poses are ``(x, y, θ)``, θ the angle of the long axis from x.

    ## Action Space

    A ``Dict`` that keeps the paper's controls, each a scalar in physical units. Its
    keys, in the **canonical order** (:data:`meso_gym.task.ACTION_KEYS`; the order of
    the ``Dict``, of ``gymnasium.spaces.flatten`` and of every codec's flat action,
    ``codec.keys``):

    | key | space | meaning |
    |-----|-------|---------|
    | `speed` | `Discrete(3)` | probe speed 140.0, 75.0 or 7.4 µm/s |
    | `dtp_height_um` | `Box(-1200, 1200, ())` | y of the DTP's top tip minus the sensed y (µm) |
    | `push_um` | `Box(0, 2000, ())` | commanded probe travel (µm); duration = travel / speed |
    | `stp` | `Discrete(2)` | 1: place the STP and hold it still during the push |
    | `stp_height_um` | `Box(-1200, 1200, ())` | y of the STP tip minus the sensed y (µm) |

    ``step`` accepts exactly what ``action_space.contains`` accepts: a ``dict`` with
    these keys in any order; ``speed`` and ``stp`` integers (a Python int, a NumPy
    integer or a 0-d integer array); the others real numbers (a Python int or float, a
    NumPy number or a 0-d array), finite and in range. Anything else (a string, a bool,
    a shape-(1,) array, a value out of range) raises ``ValueError`` naming the key:
    **nothing is clipped**, and a refused action leaves the env as it was.

    The DTP always pushes along −x; its bottom tip is ``d4`` (600 µm) below the top one
    on a line tilted by ``β``. **Where the probes start** (from the *sensed* pose and the
    nominal model): the DTP's x is the smallest that leaves each of its tips whose
    horizontal line crosses the sensed part 20 µm (``standoff_um``) to the +x side of
    the part; if neither line crosses it, the top tip starts at
    ``sensed_x + h_x + 20 µm``, with ``h_x = (L|cos θ| + W|sin θ|)/2``. The STP starts
    20 µm to the −x side of the sensed part on its line (or at ``sensed_x − h_x − 20``).
    Each probe then gets its placement error (±5 µm in x and y under ``paper``). A probe
    that would land inside the true part is slid out along x (the DTP towards +x, the
    STP towards −x) until 0.1 µm clear, as it would stop on contact while being brought
    in; ``info["backoff_um"]`` reports the shifts.

    **Why speed matters** (quasi-static paths do not depend on it): a push takes
    ``travel / speed`` plus 3 s of repositioning overhead, and the probe is stopped by
    the 30 Hz vision loop, so it overshoots the commanded travel by ``U(0, speed × 1
    frame)``, up to 4.7 µm at 140 µm/s and 0.25 µm at 7.4 µm/s (the set's
    ``stop_latency_s``; none under ``nominal``). Fast is quicker, slow more precise.

    Flat actions for stable-baselines3: :class:`meso_gym.wrappers.FlatBoxAction` (a
    ``Box(-1, 1, (5,))``) and :class:`meso_gym.wrappers.MultiDiscreteAction`.

    ## Observation Space

    ``Box(5,)`` float32 from the **sensed** pose ``(x̂, ŷ, θ̂)``, never the true one:

    | index | value | range |
    |-------|-------|-------|
    | 0 | x̂ / 1685 µm | [-2, 2] (clipped) |
    | 1 | ŷ / 1260 µm | [-2, 2] (clipped) |
    | 2 | cos 2θ̂ | [-1, 1] |
    | 3 | sin 2θ̂ | [-1, 1] |
    | 4 | pushes left / max_pushes | [0, 1] |

    The doubled angle encodes the orientation modulo π. The field of view
    (x ∈ [−850, 2520] µm, y ∈ [−1260, 1260] µm) maps into [−0.5, 1.5] × [−1, 1].
    ``obs[4]`` is exactly 0 on the last push of an episode that runs to its length.

    ## Rewards

    With the true poses ``q → q'`` of a push and ``Φ(q) = −(|p|/1000 µm + Δθ/(π/2))``
    (``Δθ`` the orientation error modulo π, in [0, π/2]):
    ``r = Φ(q') − Φ(q) − 0.01 − 0.001/s × push time`` plus **+10** on success and
    **−10** (``failure_reward``) on a failure: leaving the field of view, or a jam with
    ``jam="fail"`` (v2's default; a jammed push is then never a success). With
    ``jam="penalty"`` a jammed push costs ``jam_penalty`` (default 1.0, in reward units)
    and the episode goes on; with ``jam="free"`` (v1) a jam costs only its time. Slow
    pushes cost time (a 1000 µm push costs 0.010 at 140 µm/s and 0.138 at 7.4 µm/s,
    overhead included).

    ## Starting State

    ``init="paper"``: uniform in the paper's start ``(2060.4, −9.2, π/2)`` ±20 µm in x
    and y and ±1° in θ. ``init="wide"``: x ∈ [1200, 2200], y ∈ [−400, 400],
    θ ∈ π/2 ± 30°. Or a mapping ``{"low": (x, y, θ), "high": (x, y, θ)}``.

    ``reset(options={"pose": (x, y, θ), "params": {"mu": 0.3, "beta_deg": 0.1}})`` sets
    the true pose (θ in rad; a pose outside the field of view is a ``ValueError``) and
    any model parameter exactly. The parameters go by the names and units of the
    uncertainty set files (:data:`PARAM_KEYS`: ``mu``, ``e_x``, ``e_theta``,
    ``beta_deg`` **in degrees**, ``d4``, ``length``, ``width``), the same as in
    ``info["params"]``; ``beta`` is refused. A :class:`~meso_gym.model.ModelParams` is
    accepted too (its own fields, β in rad). A value outside the episode's uncertainty
    bounds (outside the set's range, or different from its nominal value for a
    parameter the set does not vary) is used as given, with a ``UserWarning``: agents and
    the planner built for the set never meet it. With ``uncertainty="nominal"`` a push
    is then exact and noise-free.

    ## Episode End

    * **Terminated, success**: the true centre within 76 µm of the origin and the true
      orientation within 5° of 0 modulo π (``info["is_success"]``).
    * **Terminated, failure**: the true centre leaves the field of view, or (with
      ``jam="fail"``, v2's default) a push jams.
    * **Truncated**: ``max_pushes`` pushes done (default 10). This one number sets the
      length everywhere: the id is registered without a ``TimeLimit`` (the env
      truncates itself), ``gym.make_vec`` and both vector envs take it too.
      ``gym.make(..., max_episode_steps=N)`` (and ``make_vec``'s) sets it as well: the
      env reads the ``TimeLimit`` that ``gym.make`` adds, so without ``max_pushes`` the
      episodes are ``N`` pushes long, truncated by the env and the ``TimeLimit`` at the
      same step, ``obs[4]`` counting towards ``N``, and ``env.spec.kwargs`` says
      ``max_pushes=N``. Given both, ``N`` may be longer than ``max_pushes`` (it never
      binds) but not shorter: that is a ``ValueError``
      (:func:`episode_length`).

    After an episode ends (terminated or truncated), ``step`` raises
    ``gymnasium.error.ResetNeeded`` until ``reset``: the part is not pushed on and no
    reward is paid twice.

    A push that jams (the part wedged between probes, no rigid solution: on a real plate a
    crushed part, a bent probe or a part that flips out) stops there with
    ``info["jammed"] = True``; it is never an error. What it does to the episode is the
    ``jam`` argument's: ``"fail"`` (v2) ends it, terminated, as a failure;
    ``"penalty"`` charges ``jam_penalty``; ``"free"`` (v1) only counts it.

    ``info["outcome"]`` names where the episode stands, at reset and every step:
    ``"running"``, or at its end ``"success"``, ``"jammed"`` (``jam="fail"``),
    ``"fov_exit"`` or ``"out_of_pushes"`` (truncated; :data:`meso_gym.task.OUTCOMES`).

    ## Information

    ``true_pose`` (θ continuous, *not* wrapped: any real number, as the simulator
    integrated it; ``wrap_angle_pi`` gives the [0, π) value), ``sensed_pose`` (θ in
    [0, π), what the observation encodes), ``is_success``, ``in_view``, ``elapsed_s``
    (episode time), ``outcome`` (see Episode End), ``pushes``, ``jams``, ``params`` (this
    episode's true parameters, named as in the reset options, β as ``beta_deg``); after
    a push also ``jammed`` (this push jammed), ``max_tip_force`` (this push's largest
    tip normal force, see below), ``contact_modes`` (sorted names seen), ``push_time_s``, ``travel_um``,
    ``backoff_um`` (DTP, STP) and ``trajectory``, a :class:`PushTrajectory` with
    ``times_s``, ``poses``, ``tip_positions_um`` and ``modes`` (read-only copies).
    ``true_pose``, ``sensed_pose`` and ``backoff_um`` are the caller's own copies:
    nothing in ``info`` shares memory with the env's state.

    ``max_tip_force`` is in the model's force unit, that of
    :attr:`~meso_gym.simulator.PushResult.normal_force_uN`: ``e_x`` (the paper's 160.89)
    × µm/s, the balance ``E q̇ = Σ w λ`` with ``q̇`` in µm/s (the paper's units of
    ``E`` are not consistent, so read it as relative, not as µN). It is the largest over
    the simulator's steps (the ``"ode"`` integrator's segment ends), with or without a
    kept trajectory, and as large as any sample of the trajectory's forces (with fixed
    steps and every step recorded, ``record_um <= step_um``, their largest). Issue 27
    measured ~4e5 for the planner's largest push against ~1e10 where PPO's pushes
    wedged the part; a jam met at first contact (two tips squeezing the part on one
    line) can stop at ordinary forces (2.2e4): ``jammed`` says whether a push jammed,
    and ``max_tip_force`` lets a user set a force limit of their own.

    ## Arguments

    | argument | default | meaning |
    |----------|---------|---------|
    | `uncertainty` | `"paper"` | `"nominal"`, `"paper"`, `"2x"`, `"4x"`, a set file, an `UncertaintySet` |
    | `init` | `"paper"` | `"paper"`, `"wide"` or `{"low": ..., "high": ...}` |
    | `max_pushes` | `10` | pushes per episode (the episode length) |
    | `render_mode` | `None` | `"rgb_array"`, or `"human"` (a window; shows nothing without a display) |
    | `standoff_um` | `20.0` | probe start gap from the sensed part (µm) |
    | `record_trajectory` | `True` | put the push trajectory in `info` (the vector envs' default: `False`) |
    | `backend` | `"quasi-static"` | push engine: the stepper, or `"pymunk"` (about 100× slower) |
    | `integrator` | `"fixed"` (v2 `"ode"`) | the integrator: `"fixed"` steps, or `"ode"` (3–8× faster) |
    | `jam` | `"free"` (v2 `"fail"`) | a jam: costs its time, `"penalty"`: `jam_penalty`, `"fail"`: ends it |
    | `jam_penalty` | `1.0` | reward cost of a jammed push with `jam="penalty"` (reward units) |

    The defaults are v1's; ``gym.make("meso_gym/PegInHole-v2")`` passes v2's
    (:data:`meso_gym.envs.ENV_DEFAULTS`), which a directly built env or
    :class:`~meso_gym.envs.vector.PegInHoleVecEnv` takes as keywords. Other
    :class:`PegInHoleConfig` fields (reward weights, simulator step) are accepted
    as keywords too; every value is checked when the env is made (``ValueError``), an
    unknown name is a ``TypeError``.

    ## Rendering

    ``render()`` (``render_mode="rgb_array"``) returns an RGB ``uint8`` frame: the field
    of view at 0.2 px/µm (the slot and its 76 µm circle, the true part, the sensed
    outline, the last push's centre path and tip travel with arrowheads, the probes),
    and a side panel with a ×7.5 inset around the part's centre (true against sensed
    centre, the sensing bound, the goal circle), a gauge of the orientation error
    against the ±5° tolerance (true against sensed), and the legend; a status line
    below. ``render_mode="human"`` shows the frames in a matplotlib window. Without a
    display (no ``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux) it falls back with one
    warning when the env is made: the env runs and ``render()`` returns None, showing
    nothing, so ``check_env`` (Gymnasium's, which remakes the env in every listed
    render mode, and SB3's) passes headless without ``skip_render_check=True``.

    ## Vectorized environment

    ``gym.make_vec("meso_gym/PegInHole-v1", num_envs=N)`` gives
    :class:`meso_gym.envs.vector.PegInHoleVectorEnv` (next-step autoreset), and
    :class:`meso_gym.envs.vector.PegInHoleVecEnv` is a stable-baselines3 ``VecEnv``; both
    step ``PegInHoleEnv`` instances seeded like single envs. They keep no trajectories
    unless asked (``record_trajectory=False`` by default) and then step all sub-envs in
    one compiled call, in every action format (``fast_path``). With ``wrappers=[...]``,
    ``make_vec`` needs ``vectorization_mode="sync"``.

    ## Version History

    * v2 (issue 27): **jams are an outcome**. ``jam="fail"`` is the default: a jammed
      push ends the episode (terminated) as a failure, ``failure_reward`` added, never a
      success, ``info["outcome"] == "jammed"``. v1 charged a jam only its time, which
      rewarded policies for using jams as a brake (PPO jammed in 3–17 % of its pushes).
      ``jam="penalty"`` (cost ``jam_penalty``, the episode goes on) and ``jam="free"``
      (v1) remain. **The default integrator is ``"ode"``** (event-driven), not
      ``"fixed"`` 2 µm steps: against a fixed-step reference at 0.25 µm (``.venv/bin/python
      scripts/benchmark_ode.py``, ``results/benchmark_ode.md``) its final poses are within
      0.0675 µm / 0.0129° on the paper's primitives (fixed steps: 0.462 µm / 0.109°),
      0.343 µm / 0.044° on 300 random pushes (fixed: 1.59 µm / 0.414°) and 0.262 µm /
      0.0416° on 100 contact-rich ones (fixed: 2.69 µm / 0.443°), the worst case of the
      pushes within 1 µm / 0.05° (the 4 beyond it are the reference's own error, by finer
      references), both finding the same 134 jams; and its pushes are 2.9–8.0× faster.
      So v2 episodes differ from v1's in every push's last bits, and in jams. v1 stays
      registered with its defaults (``jam="free"``, ``"fixed"``), bit for bit, for the
      published v1 figures; both versions report ``info["outcome"]`` and
      ``info["max_tip_force"]`` (no v1 episode's bits change).
    * v1, later (issue 26; no episode's bits change): ``gym.make(...,
      max_episode_steps=N)`` sets the episode length where ``max_pushes`` is not given
      (before, the env ended at its default 10 whatever ``N``, and a shorter ``N`` cut
      episodes with ``obs[4] > 0``), and a shorter ``N`` than a given ``max_pushes`` is
      a ``ValueError``; ``render_mode="human"`` without a display warns and shows nothing
      (it was a ``ValueError``, which failed ``check_env`` headless); the vector envs'
      ``record_trajectory`` defaults to False (``info["trajectory"]`` only when asked).
    * v1: the episode length is ``max_pushes`` on every path (v0 was registered with a
      ``TimeLimit`` of 10 steps, which cut ``max_pushes=20`` at 10 with ``obs[4] = 0.5``);
      ``step`` after the episode's end raises ``ResetNeeded`` (v0 pushed on and paid the
      terminal reward again); the ``Dict`` action's keys in the canonical order (v0:
      alphabetical, so ``flatten`` changes) and ``step`` accepts what
      ``action_space.contains`` does (v0 also took strings and shape-(1,) arrays);
      reset and info parameters named as in the set files (β as ``beta_deg`` in
      degrees; v0 took ``beta`` in rad); every argument validated when made. v0 is no
      longer registered (``gym.make`` of it names v1).
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2}

    def __init__(self, uncertainty: str | UncertaintySet = "paper", init: str | Mapping = "paper",
                 max_pushes: int = DEFAULT_MAX_PUSHES, render_mode: str | None = None,
                 **config_overrides: Any):
        self._setup(make_config(uncertainty, init, max_pushes, **config_overrides), render_mode)

    @classmethod
    def from_config(cls, config: PegInHoleConfig, render_mode: str | None = None) -> PegInHoleEnv:
        """An env over an existing (validated) :class:`PegInHoleConfig`."""
        if not isinstance(config, PegInHoleConfig):
            raise ValueError(f"config must be a PegInHoleConfig, got {config!r}")
        env = cls.__new__(cls)
        env._setup(config, render_mode)
        return env

    def _setup(self, config: PegInHoleConfig, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; available are "
                             f"{self.metadata['render_modes']}")
        self._shows_frames = render_mode == "human" and display_available()
        if render_mode == "human" and not self._shows_frames:
            gym.logger.warn("render_mode='human' needs a display, and none was found (no DISPLAY or "
                            "WAYLAND_DISPLAY): the env runs, but render() shows nothing; use "
                            "render_mode='rgb_array' to get the frames")
        self.config = config
        self.render_mode = render_mode
        self.action_space = action_space()
        self.observation_space = observation_space()
        self.state = None
        self._viewer = None
        self._arrays = None  # the env's own one-row EpisodeArrays, made at its first step there

    @property
    def state(self) -> PegInHoleState | None:
        """The current state (None before the first reset). A batched vector step leaves
        a pending state (:mod:`meso_gym.envs.batched`), built on read (and kept by it)."""
        pending = self._pending_state
        if pending is not None:
            return pending.build()
        return self._state

    @state.setter
    def state(self, value: PegInHoleState | None) -> None:
        self._state = value
        self._pending_state = None
        self._state_origin = None
        PegInHoleEnv._states_set += 1

    _states_set = 0
    """States set so far, by every env: a batched step whose count is unchanged since it
    last looked knows that it left every state (:meth:`meso_gym.envs.batched.EpisodeArrays.sync`)."""

    def _defer_state(self, pending) -> None:
        """Make ``pending`` (an object whose ``build()`` returns the state, the same
        object until the batched step moves on) the state, until a state is set;
        ``pending`` is also kept as the state's origin, which tells the batched step
        whether the state is still the one it left."""
        self._state = None
        self._pending_state = pending
        self._state_origin = pending
        PegInHoleEnv._states_set += 1  # another batched step that held this env must look again

    _spec = None

    @property
    def spec(self):
        """The env's ``EnvSpec`` (None unless made by ``gym.make``)."""
        return self._spec

    @spec.setter
    def spec(self, spec) -> None:
        # gym.make sets the spec right before it adds its TimeLimit: the limit sets the episode
        # length (episode_length), and the spec's kwargs say it, so that spec.make() remakes it
        limit = _make_time_limit(sys._getframe(1))
        if limit is not None and spec is not None:
            length = episode_length(spec.kwargs.get("max_pushes"), limit)
            if length != self.config.max_pushes:
                self.config = dataclasses.replace(self.config, max_pushes=length)
                self._arrays = None
            spec = dataclasses.replace(spec, kwargs={**spec.kwargs, "max_pushes": self.config.max_pushes})
        self._spec = spec

    @property
    def uncertainty(self) -> UncertaintySet:
        """The environment's uncertainty set."""
        return self.config.uncertainty

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        :param seed: seeds the env's generator (``None`` keeps its stream; the first
            reset without a seed seeds it from the OS).
        :param options: ``{"pose": (x µm, y µm, θ rad), "params": {...}}``, each
            optional: the true start pose and model parameters (names and units of the
            set files, β as ``beta_deg`` in degrees; a value outside the set's bounds
            warns); see the class docstring's Starting State.
        :returns: ``(observation, info)``.
        :raises ValueError: on an unknown option, a pose outside the field of view, an
            unknown parameter name or an invalid value; the env is then left as it was.
        """
        pose, params = parse_reset_options(options, self.config.uncertainty)
        arrays = self._own_arrays() if pose is None and params is None else None
        if arrays is not None:  # initial()'s draws and state, as arrays (the same bits, tested)
            super().reset(seed=seed)
            obs, infos = arrays.reset((self,), _FIRST_ROW)
            return obs[0], infos[0]
        return self._reset(seed, pose, params)

    def _reset(self, seed: int | None, pose, params):
        """:meth:`reset` with options already parsed (the vector envs' entry)."""
        super().reset(seed=seed)
        self.state = initial(self.config, self.np_random, pose=pose, params=params)
        if self.render_mode == "human":
            self.render()
        return observation(self.config, self.state), step_info(self.config, self.state)

    def step(self, action):
        """One push.

        :param action: a native action (see the class docstring's Action Space): exactly
            what ``action_space.contains`` accepts; nothing is clipped.
        :returns: ``(observation, reward, terminated, truncated, info)``.
        :raises ValueError: for an invalid action, naming the key; the env is unchanged.
        :raises gymnasium.error.ResetNeeded: before the first ``reset``, and after the
            episode has ended (terminated or truncated) until the next ``reset``.
        """
        self._check_steppable()
        return self._step_command(parse_action(action))

    def _check_steppable(self) -> None:
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        ended = episode_over(self.config, self.state)
        if ended is not None:
            raise gym.error.ResetNeeded(f"the episode has ended ({ended} after {self.state.pushes} "
                                        "pushes); call reset() before step()")

    def _own_arrays(self):
        """The env's own one-row :class:`~meso_gym.envs.batched.EpisodeArrays`, which
        steps and resets it in one compiled call each where it serves the env (the
        quasi-static backend, no trajectories kept, no render mode); else None."""
        if self._arrays is None:
            from meso_gym.envs.batched import EpisodeArrays, fast_path_serves

            if not fast_path_serves(self.config, self.render_mode):
                self._arrays = False
            else:
                self._arrays = EpisodeArrays(self.config, 1)
        return self._arrays or None

    def _step_command(self, command: PushCommand):
        """:meth:`step` with a parsed command. Where the env's own
        :class:`~meso_gym.envs.batched.EpisodeArrays` serves it, the push goes through
        them (the same bits as :func:`transition` and :func:`step_outcomes`, tested), and
        the state is built only when read."""
        arrays = self._own_arrays()
        if arrays is not None:
            envs = (self,)
            arrays.sync(envs)  # raises ResetNeeded before the first reset
            if arrays.ended[0]:
                self._check_steppable()  # raises the episode's end
            obs, rewards, terminated, truncated_, infos = arrays.step(
                envs, _FIRST_ROW, PushCommands.from_commands((command,)))
            return obs[0], rewards.item(), terminated.item(), truncated_.item(), infos[0]
        self._check_steppable()
        state = self.state
        next_state = transition(self.config, state, command, self.np_random)
        self.state = next_state
        if self.render_mode == "human":
            self.render()
        obs, rewards, terminated, truncated_, infos = step_outcomes(self.config, (state,), (next_state,))
        return obs[0], rewards[0], terminated[0], truncated_[0], infos[0]

    def render(self):
        """A picture of the current state.

        :returns: with ``render_mode="rgb_array"`` an RGB frame, ``uint8`` of shape
            ``(544, 934, 3)`` (see the class docstring's Rendering); with ``"human"``
            None, after drawing the frame in a window (without a display, drawing
            nothing: warned when made); with no render mode None and a warning.
        :raises gymnasium.error.ResetNeeded: before the first ``reset``.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' "
                            "to gym.make")
            return None
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self.render_mode == "human" and not self._shows_frames:
            return None  # no display (warned when made)
        frame = render_state(self.config, self.state)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            from meso_gym import rendering

            self._viewer = rendering.HumanViewer(fps=self.metadata["render_fps"],
                                                 title=self.spec.id if self.spec else ENV_ID)
        self._viewer.show(frame)
        return None

    def close(self):
        """Close the ``"human"`` window, if one is open."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
