"""The functional core of the peg-in-hole env: a frozen state (:class:`PegInHoleState`)
and pure functions of a :class:`~meso_gym.envs.config.PegInHoleConfig` and states:
:func:`initial`, :func:`place_probes`, :func:`observation`, :func:`terminal`,
:func:`truncated`, :func:`reward` and :func:`step_info`: the definitions the env step
(:class:`~meso_gym.envs.batched.EpisodeArrays`, compiled) computes with the same
operations. Randomness comes only from the generator passed in. The task's own definitions
(goal, field of view, controls, probe placement) live in :mod:`meso_gym.task`. Lengths in
µm, angles in rad, times in s."""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from meso_gym.envs.config import PARAM_KEYS, PegInHoleConfig, _from_key_units, _to_key_units
from meso_gym.envs.records import PushRecord, PushSummary, PushTrajectory, _freeze
from meso_gym.physics.batch_simulator import modes_from_mask
from meso_gym.physics.model import ModelParams
from meso_gym.physics.placement import place_batch
from meso_gym.physics.simulator import PushResult, call_kernel
from meso_gym.task import (
    FOV_X_UM,
    FOV_Y_UM,
    GOAL_POSE,
    PushCommand,
    angle_error_pi_rad,
    encode_observation,
    episode_outcome,
    in_view,
    in_views,
    is_success,
    real_scalar,
    successes,
    wrap_angle_pi,
)
from meso_gym.uncertainty import PARAM_FIELDS, UncertaintySet

__all__ = [
    "PegInHoleState", "sense", "check_pose", "check_params", "initial", "PushSetup", "place_probes",
    "place_probes_batch", "observation", "jammed_last", "jam_failed", "terminal", "truncated",
    "episode_over", "episodes_over", "potential", "reward", "step_info", "max_tip_force", "params_info",
]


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


def place_probes(config: PegInHoleConfig, state: PegInHoleState, command: PushCommand,
                 rng: np.random.Generator) -> PushSetup:
    """The probes of one push: place them from the sensed pose, add
    actuation error, back off a probe that would land inside the true part, and draw
    the stopping overshoot. Draws, in order: the DTP's placement error, the STP's
    (always, used or not), the stopping overshoot."""
    return place_probes_batch(config, (state,), (command,), (rng,))[0]


def place_probes_batch(config: PegInHoleConfig, states: Sequence[PegInHoleState],
                       commands: Sequence[PushCommand],
                       rngs: Sequence[np.random.Generator]) -> list[PushSetup]:
    """:func:`place_probes` for several episodes, each with its own generator, the
    geometry in one compiled call (:func:`meso_gym.physics.placement.place_batch`, the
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
    :attr:`~meso_gym.physics.simulator.PushResult.normal_force_uN`), the simulator's, or where an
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
