"""Peg-in-hole by pushing under uncertainty: the functional core and the Gymnasium env.

The core is a frozen configuration (:class:`PegInHoleConfig`), a frozen state
(:class:`PegInHoleState`) and pure functions of them, :func:`initial`,
:func:`transition`, :func:`observation`, :func:`terminal`, :func:`truncated`,
:func:`reward` and :func:`step_info`; randomness comes only from the generator passed
in. :class:`PegInHoleEnv` and the vector envs of :mod:`meso_gym.envs.vector` are thin
adapters over it, so a vector env agrees with single envs step for step, and the
planner can run the same transition.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from meso_gym.envs import DEFAULT_MAX_PUSHES
from meso_gym.model import ModelParams, dtp_bottom_offset_um
from meso_gym.simulator import (
    DEFAULT_RECORD_UM,
    DEFAULT_STEP_UM,
    PushResult,
    simulate_push,
)
from meso_gym.uncertainty import PARAM_FIELDS, UncertaintySet, load_uncertainty_set

SPEEDS_UM_S = (140.0, 75.0, 7.4)
"""The probe's three speeds (µm/s), indexed by the ``speed`` action."""
FOV_X_UM = (-850.0, 2520.0)
"""The microscope's field of view in x (µm, 3370 µm wide): holds the whole part both
at the goal (x ∈ [−808, 808]) and at the paper's start (x ∈ [1642, 2479])."""
FOV_Y_UM = (-1260.0, 1260.0)
"""The field of view in y (µm, 2520 µm high), centred on the slot."""
GOAL_POSE = (0.0, 0.0, 0.0)
"""The slot's pose (µm, µm, rad); the part's orientation counts modulo π."""
GOAL_POSITION_TOL_UM = 76.0
"""Success: the part's centre within this distance of the goal (µm)."""
GOAL_ANGLE_TOL_RAD = math.radians(5.0)
"""Success: the part's orientation within this angle of the goal's, modulo π (rad)."""
PAPER_START_POSE = (2060.4, -9.2, 0.5 * math.pi)
"""The paper's initial pose, Fig. 10 (µm, µm, rad)."""
INIT_REGIONS = {
    "paper": ((2040.4, -29.2, 0.5 * math.pi - math.radians(1.0)),
              (2080.4, 10.8, 0.5 * math.pi + math.radians(1.0))),
    "wide": ((1200.0, -400.0, 0.5 * math.pi - math.radians(30.0)),
             (2200.0, 400.0, 0.5 * math.pi + math.radians(30.0))),
}
"""Initial-state boxes ``(low, high)`` of ``(x µm, y µm, θ rad)``, drawn uniformly:
``"paper"`` is the paper's start ±20 µm and ±1°; ``"wide"`` is x ∈ [1200, 2200],
y ∈ [−400, 400], θ ∈ π/2 ± 30°."""
DTP_HEIGHT_RANGE_UM = (-1200.0, 1200.0)
"""Range of the DTP top tip's height above the sensed centre (µm)."""
STP_HEIGHT_RANGE_UM = (-1200.0, 1200.0)
"""Range of the still STP tip's height above the sensed centre (µm)."""
PUSH_RANGE_UM = (0.0, 2000.0)
"""Range of the commanded probe travel per push (µm)."""
PROBE_STANDOFF_UM = 20.0
"""Gap (µm) along x between each probe's start and the sensed part (see placement)."""
BACKOFF_MARGIN_UM = 0.1
"""Gap (µm) left after a probe that would land inside the true part is backed off."""
PUSH_OVERHEAD_S = 3.0
"""Time per push besides the travel (s): lifting, moving and lowering the probes and
grabbing the image. An assumption of ours (the paper gives no number)."""
OBS_POSITION_SCALE_UM = (0.5 * (FOV_X_UM[1] - FOV_X_UM[0]), 0.5 * (FOV_Y_UM[1] - FOV_Y_UM[0]))
"""Observation scale of x and y (µm): the field of view's half width and half height."""
OBS_POSITION_LIMIT = 2.0
"""Scaled positions are clipped to ± this (reached only after leaving the view)."""
ACTION_KEYS = ("dtp_height_um", "push_um", "speed", "stp", "stp_height_um")
"""Keys of the native action (the order of :class:`gymnasium.spaces.Dict`)."""


# ---- configuration, state, command -------------------------------------------------------
@dataclass(frozen=True)
class PegInHoleConfig:
    """Everything that defines one environment (fixed for its lifetime).

    :param uncertainty: the uncertainty set (see :mod:`meso_gym.uncertainty`).
    :param init_low: low corner of the initial-state box ``(x µm, y µm, θ rad)``.
    :param init_high: high corner of the initial-state box.
    :param max_pushes: episode length (pushes) after which the episode is truncated.
    :param standoff_um: probe start gap from the sensed part along x (µm).
    :param push_overhead_s: time per push besides the travel (s).
    :param step_um: simulator step, probe travel per time step (µm).
    :param record_um: simulator recording interval of probe travel (µm).
    :param record_trajectory: put the push's trajectory in ``info``.
    :param progress_position_um: position distance worth one unit of reward (µm).
    :param progress_angle_rad: angle distance worth one unit of reward (rad).
    :param push_cost: reward cost of each push.
    :param time_cost_per_s: reward cost of each second of elapsed time (1/s).
    :param success_reward: reward added on success.
    :param failure_reward: reward added on leaving the field of view (negative).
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
    progress_position_um: float = 1000.0
    progress_angle_rad: float = 0.5 * math.pi
    push_cost: float = 0.01
    time_cost_per_s: float = 0.001
    success_reward: float = 10.0
    failure_reward: float = -10.0

    def __post_init__(self) -> None:
        if isinstance(self.max_pushes, bool) or not isinstance(self.max_pushes, int | np.integer) \
                or self.max_pushes < 1:
            raise ValueError(f"max_pushes must be a positive integer, got {self.max_pushes!r}")
        low, high = np.asarray(self.init_low, float), np.asarray(self.init_high, float)
        if low.shape != (3,) or high.shape != (3,) or not np.all(np.isfinite([low, high])):
            raise ValueError("init low/high must be finite (x µm, y µm, θ rad) triples, "
                             f"got {self.init_low!r}, {self.init_high!r}")
        if np.any(low > high):
            raise ValueError(f"init low {low.tolist()} exceeds high {high.tolist()}")
        for corner in _box_corners(low, high):
            if not in_view(corner):
                raise ValueError(f"the initial-state box reaches {corner[:2].tolist()} µm, outside "
                                 f"the field of view x ∈ {FOV_X_UM}, y ∈ {FOV_Y_UM}")
        for name in ("standoff_um", "push_overhead_s", "step_um", "record_um"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0 or (name in ("step_um", "record_um")
                                                           and value == 0.0):
                raise ValueError(f"{name} must be finite and positive, got {value}")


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
    """
    unc = load_uncertainty_set(uncertainty)
    if isinstance(init, str):
        if init not in INIT_REGIONS:
            raise ValueError(f"unknown init {init!r}; expected one of {tuple(INIT_REGIONS)} or "
                             "a mapping {'low': (x, y, θ), 'high': (x, y, θ)}")
        low, high = INIT_REGIONS[init]
    elif isinstance(init, Mapping):
        if set(init) != {"low", "high"}:
            raise ValueError(f"an init mapping needs exactly the keys 'low' and 'high', got {sorted(init)}")
        low = tuple(float(v) for v in init["low"])
        high = tuple(float(v) for v in init["high"])
    else:
        raise ValueError(f"init must be a name or a mapping, got {init!r}")
    known = set(PegInHoleConfig.__dataclass_fields__) - {"uncertainty", "init_low", "init_high",
                                                        "max_pushes"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        valid = ["uncertainty", "init", "max_pushes", "render_mode", *sorted(known)]
        raise TypeError(f"unknown environment argument(s) {unknown}; valid ones are {valid}")
    return PegInHoleConfig(uncertainty=unc, init_low=low, init_high=high, max_pushes=max_pushes,
                           **overrides)


@dataclass(frozen=True)
class PushCommand:
    """One validated native action.

    :param speed_index: index into :data:`SPEEDS_UM_S`.
    :param dtp_height_um: the DTP top tip's y minus the sensed centre's y (µm).
    :param push_um: commanded probe travel (µm).
    :param use_stp: whether the STP is placed and held still during the push.
    :param stp_height_um: the STP tip's y minus the sensed centre's y (µm).
    """

    speed_index: int
    dtp_height_um: float
    push_um: float
    use_stp: bool
    stp_height_um: float

    @property
    def speed_um_s(self) -> float:
        """The probe speed (µm/s)."""
        return SPEEDS_UM_S[self.speed_index]

    def as_action(self) -> dict[str, Any]:
        """The native ``Dict`` action that parses to this command."""
        return {"dtp_height_um": np.array(self.dtp_height_um, dtype=np.float32),
                "push_um": np.array(self.push_um, dtype=np.float32),
                "speed": int(self.speed_index), "stp": int(self.use_stp),
                "stp_height_um": np.array(self.stp_height_um, dtype=np.float32)}


class PushTrajectory:
    """The trajectory of one push, as put in ``info["trajectory"]`` (compared by value).

    :param times_s: sample times from the start of the push (s), shape (n,).
    :param poses: true part poses ``(x µm, y µm, θ rad)``, shape (n, 3).
    :param tip_positions_um: tips (DTP top, DTP bottom, STP), shape (n, 3, 2), NaN absent.
    :param modes: contact mode codes (0 none, 1 stick, 2 slide), shape (n, 3).
    """

    __slots__ = ("times_s", "poses", "tip_positions_um", "modes")

    def __init__(self, result: PushResult):
        self.times_s = result.times_s
        self.poses = result.poses
        self.tip_positions_um = result.tip_positions_um
        self.modes = result.modes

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
    """What one push did, for ``info`` and rendering.

    :param result: the simulator's trajectory.
    :param command: the action.
    :param travel_um: actual probe travel, the command plus the stopping overshoot (µm).
    :param dtp_top_command_um: commanded DTP top tip start (µm), from the sensed pose.
    :param dtp_top_um: the real start after actuation error and any back-off (µm).
    :param stp_command_um: commanded STP tip (µm), or None without STP.
    :param stp_um: real STP tip (µm), or None.
    :param backoff_um: how far the DTP (+x) and the STP (−x) were backed off (µm).
    :param push_time_s: elapsed time of this push, travel plus overhead (s).
    """

    result: PushResult
    command: PushCommand
    travel_um: float
    dtp_top_command_um: np.ndarray
    dtp_top_um: np.ndarray
    stp_command_um: np.ndarray | None
    stp_um: np.ndarray | None
    backoff_um: tuple[float, float]
    push_time_s: float


@dataclass(frozen=True)
class PegInHoleState:
    """The environment's state (the true world plus what the policy was shown).

    :param true_pose: true part pose ``(x µm, y µm, θ rad)``, θ continuous.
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


# ---- geometry helpers ---------------------------------------------------------------------
def wrap_angle_pi(theta_rad: float) -> float:
    """θ modulo π, in [0, π) (the part is symmetric under θ → θ + π)."""
    value = math.fmod(theta_rad, math.pi)
    if value < 0.0:
        value += math.pi
    return 0.0 if value >= math.pi else value


def angle_error_pi_rad(theta_rad: float, goal_rad: float = 0.0) -> float:
    """Distance of θ from the goal orientation modulo π, in [0, π/2] (rad)."""
    d = wrap_angle_pi(theta_rad - goal_rad)
    return min(d, math.pi - d)


def in_view(pose) -> bool:
    """Whether the part's centre lies in the field of view (:data:`FOV_X_UM`, :data:`FOV_Y_UM`)."""
    return bool(FOV_X_UM[0] <= pose[0] <= FOV_X_UM[1] and FOV_Y_UM[0] <= pose[1] <= FOV_Y_UM[1])


def is_success(pose) -> bool:
    """Whether the pose is within 76 µm and 5° (modulo π) of the goal."""
    return bool(math.hypot(pose[0] - GOAL_POSE[0], pose[1] - GOAL_POSE[1]) <= GOAL_POSITION_TOL_UM
                and angle_error_pi_rad(pose[2], GOAL_POSE[2]) <= GOAL_ANGLE_TOL_RAD)


def x_extent_at_height(pose, y_um: float, length_um: float, width_um: float):
    """Where the horizontal line at ``y_um`` crosses the part: ``(x_min, x_max)`` (µm) or None."""
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(theta), math.sin(theta)
    a, b = 0.5 * length_um, 0.5 * width_um
    corners = [(x + c * u - s * v, y + s * u + c * v) for u, v in ((a, b), (-a, b), (-a, -b), (a, -b))]
    xs = []
    for i in range(4):
        (px, py), (qx, qy) = corners[i], corners[(i + 1) % 4]
        if (py - y_um) * (qy - y_um) > 0.0:
            continue
        if py == qy:
            xs.extend((px, qx))
        else:
            xs.append(px + (y_um - py) * (qx - px) / (qy - py))
    if not xs:
        return None
    return min(xs), max(xs)


def half_x_extent_um(theta_rad: float, length_um: float, width_um: float) -> float:
    """Half the part's extent along x at orientation θ (µm)."""
    return 0.5 * (length_um * abs(math.cos(theta_rad)) + width_um * abs(math.sin(theta_rad)))


def _inside(pose, point, length_um: float, width_um: float) -> bool:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    return abs(c * dx + s * dy) < 0.5 * length_um and abs(-s * dx + c * dy) < 0.5 * width_um


def probe_commands(sensed_pose, command: PushCommand, model: ModelParams, standoff_um: float):
    """Where the controller places the probes, from the sensed pose (µm).

    The DTP's tips lie on its tilted line (``model``'s ``d4`` and ``β``, the controller's
    nominal model), the top tip at height ``sensed_y + dtp_height_um``. Its x is the
    smallest that leaves every tip whose horizontal line crosses the sensed part
    ``standoff_um`` to the +x side of it; if neither line crosses the part, the top tip
    starts ``standoff_um`` beyond the part's half x-extent, ``sensed_x + h_x + standoff``.
    The STP tip, at height ``sensed_y + stp_height_um``, starts ``standoff_um`` to the −x
    side of the part on its line (or at ``sensed_x − h_x − standoff``).

    :returns: ``(dtp_top_um, stp_um or None)``, each shape (2,).
    """
    length, width = model.length, model.width
    top_y = float(sensed_pose[1] + command.dtp_height_um)
    bottom_dx, bottom_dy = dtp_bottom_offset_um(model)
    xs = []
    for dx, dy in ((0.0, 0.0), (bottom_dx, bottom_dy)):
        span = x_extent_at_height(sensed_pose, top_y + dy, length, width)
        if span is not None:
            xs.append(span[1] + standoff_um - dx)
    if xs:
        top_x = max(xs)
    else:
        top_x = sensed_pose[0] + half_x_extent_um(sensed_pose[2], length, width) + standoff_um \
            - min(0.0, bottom_dx)
    stp = None
    if command.use_stp:
        stp_y = sensed_pose[1] + command.stp_height_um
        span = x_extent_at_height(sensed_pose, stp_y, length, width)
        if span is not None:
            stp_x = span[0] - standoff_um
        else:
            stp_x = sensed_pose[0] - half_x_extent_um(sensed_pose[2], length, width) - standoff_um
        stp = np.array([stp_x, stp_y])
    return np.array([top_x, top_y]), stp


def _back_off(true_pose, points: np.ndarray, params: ModelParams, direction: float) -> float:
    """Shift (µm, along ``direction`` = +1 or −1 in x) that moves all ``points`` out of
    the true part: the probe is lowered at its command and slid in along x until clear."""
    total = 0.0
    points = [(float(p[0]), float(p[1])) for p in points]
    for _ in range(4):
        shift = 0.0
        for point in points:
            moved = (point[0] + direction * total, point[1])
            if _inside(true_pose, moved, params.length, params.width):
                span = x_extent_at_height(true_pose, moved[1], params.length, params.width)
                edge = span[1] if direction > 0 else span[0]
                shift = max(shift, direction * (edge - moved[0]) + BACKOFF_MARGIN_UM)
        if shift == 0.0:
            return total
        total += shift
    return total


# ---- the functional core ------------------------------------------------------------------
def sense(config: PegInHoleConfig, true_pose, rng: np.random.Generator) -> np.ndarray:
    """A sensed pose: the truth plus one sensing error draw, θ modulo π."""
    error = config.uncertainty.sample_sensing_error(rng)
    sensed = np.asarray(true_pose, dtype=float) + error
    sensed[2] = wrap_angle_pi(sensed[2])
    return sensed


def check_pose(pose) -> np.ndarray:
    """A validated initial pose ``(x µm, y µm, θ rad)`` with its centre in the field of view."""
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"pose must be a finite (x µm, y µm, θ rad) triple, got {pose!r}")
    if not in_view(arr):
        raise ValueError(f"pose {arr.tolist()} is outside the field of view x ∈ {FOV_X_UM} µm, "
                         f"y ∈ {FOV_Y_UM} µm")
    return arr


def check_params(params) -> dict[str, float]:
    """Validated parameter overrides (a mapping of ModelParams fields, or a ModelParams)."""
    if isinstance(params, ModelParams):
        return {name: getattr(params, name) for name in PARAM_FIELDS}
    if not isinstance(params, Mapping):
        raise ValueError(f"options['params'] must be a mapping or a ModelParams, got {params!r}")
    unknown = sorted(set(params) - set(PARAM_FIELDS))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} in options['params']; valid "
                         f"parameters are {PARAM_FIELDS}")
    out = {k: float(v) for k, v in params.items()}
    ModelParams().replace(**out)  # raises ValueError on an invalid value
    return out


def initial(config: PegInHoleConfig, rng: np.random.Generator, *, pose=None,
            params: Mapping | None = None) -> PegInHoleState:
    """A new episode: parameters drawn from the set, a pose from the initial box, one
    sensed pose. ``pose`` and ``params`` (validated, see :func:`check_pose` and
    :func:`check_params`) replace the draws; the draws are still made, so the noise that
    follows does not depend on them."""
    drawn_params = config.uncertainty.sample_params(rng)
    low, high = np.asarray(config.init_low), np.asarray(config.init_high)
    drawn_pose = low + rng.random(3) * (high - low)
    true_pose = drawn_pose if pose is None else check_pose(pose)
    model = drawn_params if params is None else drawn_params.replace(**check_params(params))
    return PegInHoleState(true_pose=true_pose, sensed_pose=sense(config, true_pose, rng),
                          params=model)


def transition(config: PegInHoleConfig, state: PegInHoleState, command: PushCommand,
               rng: np.random.Generator) -> PegInHoleState:
    """One push: place the probes from the sensed pose, add actuation error, back off a
    probe that would land inside the true part, push by the commanded travel plus the
    stopping overshoot, then sense the result.

    Draws, in order: the DTP's placement error, the STP's (always, used or not), the
    stopping overshoot, the next sensing error.
    """
    unc = config.uncertainty
    params = state.params
    dtp_command, stp_command = probe_commands(state.sensed_pose, command, unc.nominal,
                                              config.standoff_um)
    dtp_error = unc.sample_actuation_error(rng)
    stp_error = unc.sample_actuation_error(rng)
    speed = command.speed_um_s
    travel_um = command.push_um + unc.sample_stop_overshoot_um(rng, speed)

    dtp_top = dtp_command + dtp_error
    bottom_dx, bottom_dy = dtp_bottom_offset_um(params)
    bottom = (dtp_top[0] + bottom_dx, dtp_top[1] + bottom_dy)
    dtp_shift = _back_off(state.true_pose, (dtp_top, bottom), params, +1.0)
    dtp_top = dtp_top + np.array([dtp_shift, 0.0])
    stp, stp_shift = None, 0.0
    if stp_command is not None:
        stp = stp_command + stp_error
        stp_shift = _back_off(state.true_pose, (stp,), params, -1.0)
        stp = stp - np.array([stp_shift, 0.0])

    result = simulate_push(
        state.true_pose, params, dtp_top, speed_um_s=speed, duration_s=travel_um / speed,
        arrangement="dtp+stp" if stp is not None else "dtp", stp_um=stp,
        step_um=config.step_um, record_um=config.record_um,
    )
    push_time_s = result.duration_s + config.push_overhead_s
    record = PushRecord(result=result, command=command, travel_um=travel_um,
                        dtp_top_command_um=dtp_command, dtp_top_um=dtp_top,
                        stp_command_um=stp_command, stp_um=stp,
                        backoff_um=(dtp_shift, stp_shift), push_time_s=push_time_s)
    true_pose = result.final_pose.copy()
    return PegInHoleState(true_pose=true_pose, sensed_pose=sense(config, true_pose, rng),
                          params=params, pushes=state.pushes + 1,
                          elapsed_s=state.elapsed_s + push_time_s,
                          jams=state.jams + int(result.jammed), last_push=record)


def observation(config: PegInHoleConfig, state: PegInHoleState) -> np.ndarray:
    """``[x/1685, y/1260, cos 2θ, sin 2θ, pushes_left/max_pushes]`` of the sensed pose,
    float32; positions clipped to ±2."""
    x, y, theta = state.sensed_pose
    sx, sy = OBS_POSITION_SCALE_UM
    lim = OBS_POSITION_LIMIT
    left = max(config.max_pushes - state.pushes, 0) / config.max_pushes
    return np.array([min(max(x / sx, -lim), lim), min(max(y / sy, -lim), lim),
                     math.cos(2.0 * theta), math.sin(2.0 * theta), left], dtype=np.float32)


def terminal(config: PegInHoleConfig, state: PegInHoleState) -> bool:
    """Success (true pose at the goal) or failure (true centre out of the field of view)."""
    return is_success(state.true_pose) or not in_view(state.true_pose)


def truncated(config: PegInHoleConfig, state: PegInHoleState) -> bool:
    """Whether the push limit is reached."""
    return state.pushes >= config.max_pushes


def potential(config: PegInHoleConfig, pose) -> float:
    """Shaping potential ``−(|p| / progress_position_um + Δθ / progress_angle_rad)``."""
    return -(math.hypot(pose[0] - GOAL_POSE[0], pose[1] - GOAL_POSE[1]) / config.progress_position_um
             + angle_error_pi_rad(pose[2], GOAL_POSE[2]) / config.progress_angle_rad)


def reward(config: PegInHoleConfig, state: PegInHoleState, next_state: PegInHoleState) -> float:
    """Progress in :func:`potential`, minus the push and time costs, plus the success
    or failure term (see the env's docstring)."""
    push_time_s = next_state.elapsed_s - state.elapsed_s
    value = (potential(config, next_state.true_pose) - potential(config, state.true_pose)
             - config.push_cost - config.time_cost_per_s * push_time_s)
    if is_success(next_state.true_pose):
        value += config.success_reward
    elif not in_view(next_state.true_pose):
        value += config.failure_reward
    return float(value)


def step_info(config: PegInHoleConfig, state: PegInHoleState) -> dict[str, Any]:
    """The ``info`` dict for ``state`` (see the env's docstring)."""
    info: dict[str, Any] = {
        "true_pose": state.true_pose.copy(),
        "sensed_pose": state.sensed_pose.copy(),
        "is_success": is_success(state.true_pose),
        "in_view": in_view(state.true_pose),
        "elapsed_s": float(state.elapsed_s),
        "pushes": int(state.pushes),
        "jams": int(state.jams),
        "params": {name: float(getattr(state.params, name)) for name in PARAM_FIELDS},
    }
    push = state.last_push
    if push is not None:
        info["jammed"] = push.result.jammed
        info["contact_modes"] = tuple(sorted(push.result.modes_seen))
        info["push_time_s"] = float(push.push_time_s)
        info["travel_um"] = float(push.travel_um)
        info["backoff_um"] = np.array(push.backoff_um)
        if config.record_trajectory:
            info["trajectory"] = PushTrajectory(push.result)
    return info


def parse_action(action: Any) -> PushCommand:
    """Validate a native action (see the env's Action Space) into a :class:`PushCommand`.

    :raises ValueError: naming the key at fault for a missing or extra key, a value of the
        wrong shape or type, NaN, or a value outside its range.
    """
    if not isinstance(action, Mapping):
        raise ValueError(f"the action must be a dict with keys {ACTION_KEYS}, got {type(action).__name__}")
    if set(action) != set(ACTION_KEYS):
        raise ValueError(f"the action must have exactly the keys {ACTION_KEYS}, got {sorted(action)}")

    def integer(key: str, n: int) -> int:
        arr = np.asarray(action[key])
        if arr.size != 1 or not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_):
            raise ValueError(f"action[{key!r}] must be an integer in [0, {n - 1}], got {action[key]!r}")
        value = int(arr.reshape(()))
        if not 0 <= value < n:
            raise ValueError(f"action[{key!r}] must be an integer in [0, {n - 1}], got {value}")
        return value

    def real(key: str, bounds: tuple[float, float]) -> float:
        try:
            arr = np.asarray(action[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action[{key!r}] must be a number, got {action[key]!r}") from None
        if arr.size != 1:
            raise ValueError(f"action[{key!r}] must hold one number, got shape {arr.shape}")
        value = float(arr.reshape(()))
        if not math.isfinite(value):
            raise ValueError(f"action[{key!r}] must be finite, got {value}")
        if not bounds[0] <= value <= bounds[1]:
            raise ValueError(f"action[{key!r}] = {value} is outside its range [{bounds[0]}, {bounds[1]}]")
        return value

    return PushCommand(speed_index=integer("speed", len(SPEEDS_UM_S)),
                       dtp_height_um=real("dtp_height_um", DTP_HEIGHT_RANGE_UM),
                       push_um=real("push_um", PUSH_RANGE_UM),
                       use_stp=bool(integer("stp", 2)),
                       stp_height_um=real("stp_height_um", STP_HEIGHT_RANGE_UM))


def action_space() -> spaces.Dict:
    """The native action space (see the env's Action Space)."""
    def box(bounds):
        return spaces.Box(np.float32(bounds[0]), np.float32(bounds[1]), shape=(), dtype=np.float32)

    return spaces.Dict({
        "speed": spaces.Discrete(len(SPEEDS_UM_S)),
        "dtp_height_um": box(DTP_HEIGHT_RANGE_UM),
        "push_um": box(PUSH_RANGE_UM),
        "stp": spaces.Discrete(2),
        "stp_height_um": box(STP_HEIGHT_RANGE_UM),
    })


def observation_space() -> spaces.Box:
    """The observation space (see the env's Observation Space)."""
    lim = OBS_POSITION_LIMIT
    return spaces.Box(low=np.array([-lim, -lim, -1.0, -1.0, 0.0], dtype=np.float32),
                      high=np.array([lim, lim, 1.0, 1.0, 1.0], dtype=np.float32), dtype=np.float32)


def display_available() -> bool:
    """Whether a window can be opened for ``render_mode="human"``."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def parse_reset_options(options: Mapping | None) -> tuple[Any, Any]:
    """Validated ``(pose, params)`` from reset options (each None when not given)."""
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
            None if params is None else check_params(params))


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
    placement error (and stopping overshoot) per push.

    Units: µm, s, rad. Poses are ``(x, y, θ)``, θ the angle of the long axis from x.

    ## Action Space

    A ``Dict`` that keeps the paper's controls, each a scalar in physical units (a
    one-element array or a Python number is accepted too):

    | key | space | meaning |
    |-----|-------|---------|
    | `speed` | `Discrete(3)` | probe speed 140.0, 75.0 or 7.4 µm/s |
    | `dtp_height_um` | `Box(-1200, 1200, ())` | y of the DTP's top tip minus the sensed y (µm) |
    | `push_um` | `Box(0, 2000, ())` | commanded probe travel (µm); duration = travel / speed |
    | `stp` | `Discrete(2)` | 1: place the STP and hold it still during the push |
    | `stp_height_um` | `Box(-1200, 1200, ())` | y of the STP tip minus the sensed y (µm) |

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

    Wrappers for stable-baselines3: :class:`meso_gym.wrappers.FlatBoxAction` (a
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

    ## Rewards

    With the true poses ``q → q'`` of a push and ``Φ(q) = −(|p|/1000 µm + Δθ/(π/2))``
    (``Δθ`` the orientation error modulo π, in [0, π/2]):
    ``r = Φ(q') − Φ(q) − 0.01 − 0.001/s × push time`` plus **+10** on success and
    **−10** on leaving the field of view. Slow pushes cost time (a 1000 µm push costs
    0.010 at 140 µm/s and 0.138 at 7.4 µm/s, overhead included).

    ## Starting State

    ``init="paper"``: uniform in the paper's start ``(2060.4, −9.2, π/2)`` ±20 µm in x
    and y and ±1° in θ. ``init="wide"``: x ∈ [1200, 2200], y ∈ [−400, 400],
    θ ∈ π/2 ± 30°. Or a mapping ``{"low": (x, y, θ), "high": (x, y, θ)}``.
    ``reset(options={"pose": (x, y, θ), "params": {"mu": 0.3, ...}})`` sets the true
    pose and any :class:`~meso_gym.model.ModelParams` field exactly (a pose outside the
    field of view is a ``ValueError``); with ``uncertainty="nominal"`` a push is then
    exact and noise-free.

    ## Episode End

    * **Terminated, success**: the true centre within 76 µm of the origin and the true
      orientation within 5° of 0 modulo π (``info["is_success"]``).
    * **Terminated, failure**: the true centre leaves the field of view.
    * **Truncated**: ``max_pushes`` pushes done (default 10). ``gym.make`` also wraps a
      ``TimeLimit`` of the registered ``max_episode_steps`` (10): to change the length
      pass both, ``gym.make(id, max_pushes=20, max_episode_steps=20)``.

    A push that jams (the part wedged between probes, no rigid solution) stops there and
    ends the step normally with ``info["jammed"] = True``; it is not an error.

    ## Information

    ``true_pose``, ``sensed_pose`` (θ in [0, π), what the observation encodes),
    ``is_success``, ``in_view``, ``elapsed_s`` (episode time), ``pushes``, ``jams``,
    ``params`` (this episode's true parameters); after a push also ``jammed``,
    ``contact_modes`` (sorted names seen), ``push_time_s``, ``travel_um``,
    ``backoff_um`` (DTP, STP) and ``trajectory``, a :class:`PushTrajectory` with
    ``times_s``, ``poses``, ``tip_positions_um`` and ``modes``.

    ## Arguments

    | argument | default | meaning |
    |----------|---------|---------|
    | `uncertainty` | `"paper"` | `"nominal"`, `"paper"`, `"2x"`, `"4x"`, a set file, an `UncertaintySet` |
    | `init` | `"paper"` | `"paper"`, `"wide"` or `{"low": ..., "high": ...}` |
    | `max_pushes` | `10` | pushes per episode |
    | `render_mode` | `None` | `"rgb_array"`, or `"human"` where a display exists |
    | `standoff_um` | `20.0` | probe start gap from the sensed part (µm) |
    | `record_trajectory` | `True` | put the push trajectory in `info` |

    Other :class:`PegInHoleConfig` fields (reward weights, simulator step) are accepted
    as keywords too.

    ## Vectorized environment

    ``gym.make_vec("meso_gym/PegInHole-v0", num_envs=N)`` gives
    :class:`meso_gym.envs.vector.PegInHoleVectorEnv` (next-step autoreset), and
    :class:`meso_gym.envs.vector.PegInHoleVecEnv` is a stable-baselines3 ``VecEnv``; both
    run this module's functional core with per-env generators seeded like single envs.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array", *(["human"] if display_available() else [])],
                "render_fps": 2}

    def __init__(self, uncertainty: str | UncertaintySet = "paper", init: str | Mapping = "paper",
                 max_pushes: int = DEFAULT_MAX_PUSHES, render_mode: str | None = None,
                 **config_overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            hint = " (no display found: 'human' needs one)" if render_mode == "human" else ""
            raise ValueError(f"unknown render_mode {render_mode!r}; available are "
                             f"{self.metadata['render_modes']}{hint}")
        self.config = make_config(uncertainty, init, max_pushes, **config_overrides)
        self.render_mode = render_mode
        self.action_space = action_space()
        self.observation_space = observation_space()
        self.state: PegInHoleState | None = None
        self._viewer = None

    @property
    def uncertainty(self) -> UncertaintySet:
        """The environment's uncertainty set."""
        return self.config.uncertainty

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        pose, params = parse_reset_options(options)
        super().reset(seed=seed)
        self.state = initial(self.config, self.np_random, pose=pose, params=params)
        if self.render_mode == "human":
            self.render()
        return observation(self.config, self.state), step_info(self.config, self.state)

    def step(self, action):
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        command = parse_action(action)
        state = self.state
        next_state = transition(self.config, state, command, self.np_random)
        self.state = next_state
        if self.render_mode == "human":
            self.render()
        return (observation(self.config, next_state), reward(self.config, state, next_state),
                terminal(self.config, next_state), truncated(self.config, next_state),
                step_info(self.config, next_state))

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' "
                            "to gym.make")
            return None
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        from meso_gym import rendering

        frame = rendering.render_frame(self.config, self.state)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = rendering.HumanViewer(fps=self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def close(self):
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
