"""The peg-in-hole task itself, independent of Gymnasium: goal, field of view, controls.

Everything here is plain Python and NumPy over the model (:mod:`meso_gym.physics.model`); the
Gym environment (:mod:`meso_gym.envs.peg_in_hole`), the planner
(:mod:`meso_gym.planning`, :mod:`agents.planner`), the action codecs
(:mod:`meso_gym.wrappers`) and the renderer (:mod:`meso_gym.rendering`) all import it,
and it imports none of them.

* the goal and its tolerances (:data:`GOAL_POSE`, :data:`GOAL_POSITION_TOL_UM`,
  :data:`GOAL_ANGLE_TOL_RAD`, :func:`is_success`), the field of view (:data:`FOV_X_UM`,
  :data:`FOV_Y_UM`, :func:`in_view`) and the start regions (:data:`INIT_REGIONS`);
* the controls: the probe speeds, the ranges of the action's numbers, the canonical
  order of the action's keys (:data:`ACTION_KEYS`), the validated command
  (:class:`PushCommand`, :func:`parse_action`) and how the controller places the probes
  from the sensed pose (:func:`probe_commands`, :func:`back_off_um`);
* the observation's scaling (:data:`OBS_POSITION_SCALE_UM`,
  :func:`encode_observation`, :func:`sensed_pose_from_observation`);
* angle and geometry helpers (:func:`wrap_angle_pi`, :func:`angle_error_pi_rad`,
  :func:`x_extent_at_height`, :func:`half_x_extent_um`, :func:`point_in_part`).

Units: µm, s, rad. Poses are ``(x, y, θ)``, θ the angle of the part's long axis from x;
the part is symmetric under θ → θ + π, so orientations compare modulo π.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any

import numpy as np

from meso_gym.physics.model import ModelParams
from meso_gym.physics.placement import BACKOFF_MARGIN_UM, back_off, commands_batch  # noqa: F401 (the task's margin)

__all__ = [
    "BACKOFF_MARGIN_UM", "FOV_X_UM", "FOV_Y_UM", "GOAL_POSE", "GOAL_POSITION_TOL_UM", "GOAL_ANGLE_TOL_RAD",
    "PAPER_START_POSE", "INIT_REGIONS", "SPEEDS_UM_S", "DTP_HEIGHT_RANGE_UM", "STP_HEIGHT_RANGE_UM",
    "PUSH_RANGE_UM", "PROBE_STANDOFF_UM", "PUSH_OVERHEAD_S", "JAM_MODES", "OUTCOMES", "episode_outcome",
    "ACTION_KEYS", "OBS_POSITION_SCALE_UM", "OBS_POSITION_LIMIT", "encode_observation",
    "sensed_pose_from_observation", "wrap_angle_pi", "angle_error_pi_rad", "signed_angle_error_pi_rad",
    "in_view", "is_success", "wrap_angles_pi", "signed_angle_errors_pi_rad", "angle_errors_pi_rad",
    "goal_distances_um", "in_views", "successes", "encode_observations", "part_outline_um",
    "x_extent_at_height", "half_x_extent_um", "point_in_part", "PushCommand", "PushCommands",
    "real_scalar", "integer_scalar", "parse_action", "probe_commands", "back_off_um"
]

# ---- the goal, the field of view, the start ------------------------------------------------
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

# ---- the controls ------------------------------------------------------------------------
SPEEDS_UM_S = (140.0, 75.0, 7.4)
"""The probe's three speeds (µm/s), indexed by the ``speed`` action."""
DTP_HEIGHT_RANGE_UM = (-1200.0, 1200.0)
"""Range of the DTP top tip's height above the sensed centre (µm)."""
STP_HEIGHT_RANGE_UM = (-1200.0, 1200.0)
"""Range of the still STP tip's height above the sensed centre (µm)."""
PUSH_RANGE_UM = (0.0, 2000.0)
"""Range of the commanded probe travel per push (µm)."""
PROBE_STANDOFF_UM = 20.0
"""Gap (µm) along x between each probe's start and the sensed part (see placement)."""
PUSH_OVERHEAD_S = 3.0
"""Time per push besides the travel (s): lifting, moving and lowering the probes and
grabbing the image. An assumption of ours (the paper gives no number)."""
JAM_MODES = ("free", "penalty", "fail")
"""What a jammed push (the part wedged between probes, no rigid solution) does to its
episode, the env's ``jam`` field: ``"free"`` nothing but its time (v1), ``"penalty"``
costs ``jam_penalty`` reward and the episode goes on, ``"fail"`` ends the episode as a
failure (v2's default)."""
OUTCOMES = ("running", "success", "jammed", "fov_exit", "out_of_pushes")
"""The values of ``info["outcome"]``: the episode goes on; or it ended with the part at
the goal, with a jam (``jam="fail"``), with the part's centre out of the field of view,
or with ``max_pushes`` used up (truncated)."""


def episode_outcome(success: bool, in_view_: bool, jam_failed: bool, truncated: bool) -> str:
    """``info["outcome"]`` (:data:`OUTCOMES`) of a state: its success (never with a jam
    that fails), whether its centre is in view, whether its last push jammed under
    ``jam="fail"``, and whether the push limit is reached. A terminal outcome comes before
    truncation, and a jam before leaving the view."""
    if success:
        return "success"
    if jam_failed:
        return "jammed"
    if not in_view_:
        return "fov_exit"
    return "out_of_pushes" if truncated else "running"


ACTION_KEYS = ("speed", "dtp_height_um", "push_um", "stp", "stp_height_um")
"""The native action's keys in their **canonical order**: the order of the env's
``Dict`` action space (so of ``gymnasium.spaces.flatten``), of every codec's flat
action (``codec.keys``) and of :class:`PushCommand`'s fields."""

# ---- the observation ---------------------------------------------------------------------
OBS_POSITION_SCALE_UM = (0.5 * (FOV_X_UM[1] - FOV_X_UM[0]), 0.5 * (FOV_Y_UM[1] - FOV_Y_UM[0]))
"""Observation scale of x and y (µm): the field of view's half width and half height."""
OBS_POSITION_LIMIT = 2.0
"""Scaled positions are clipped to ± this (reached only after leaving the view)."""


def encode_observation(sensed_pose, pushes_left_fraction: float) -> np.ndarray:
    """``[x/1685, y/1260, cos 2θ, sin 2θ, pushes_left_fraction]`` float32, positions
    clipped to ±:data:`OBS_POSITION_LIMIT`."""
    x, y, theta = (float(v) for v in sensed_pose)
    sx, sy = OBS_POSITION_SCALE_UM
    lim = OBS_POSITION_LIMIT
    return np.array([min(max(x / sx, -lim), lim), min(max(y / sy, -lim), lim),
                     math.cos(2.0 * theta), math.sin(2.0 * theta), pushes_left_fraction],
                    dtype=np.float32)


def sensed_pose_from_observation(obs) -> np.ndarray:
    """``(x µm, y µm, θ rad)`` that an observation encodes, θ in [0, π) (the inverse of
    :func:`encode_observation` inside the field of view, to float32 rounding)."""
    o = np.asarray(obs, dtype=np.float64)
    if o.shape != (5,):
        raise ValueError(f"an observation has shape (5,), got {o.shape}")
    theta = wrap_angle_pi(0.5 * math.atan2(o[3], o[2]))
    return np.array([o[0] * OBS_POSITION_SCALE_UM[0], o[1] * OBS_POSITION_SCALE_UM[1], theta])


# ---- angles and geometry -----------------------------------------------------------------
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


def signed_angle_error_pi_rad(theta_rad: float, goal_rad: float = 0.0) -> float:
    """θ minus the goal orientation modulo π, in [−π/2, π/2) (rad)."""
    d = wrap_angle_pi(theta_rad - goal_rad + 0.5 * math.pi) - 0.5 * math.pi
    return d


def in_view(pose) -> bool:
    """Whether the part's centre lies in the field of view (:data:`FOV_X_UM`, :data:`FOV_Y_UM`)."""
    return bool(FOV_X_UM[0] <= pose[0] <= FOV_X_UM[1] and FOV_Y_UM[0] <= pose[1] <= FOV_Y_UM[1])


def is_success(pose) -> bool:
    """Whether the pose is within 76 µm and 5° (modulo π) of the goal."""
    return bool(math.hypot(pose[0] - GOAL_POSE[0], pose[1] - GOAL_POSE[1]) <= GOAL_POSITION_TOL_UM
                and angle_error_pi_rad(pose[2], GOAL_POSE[2]) <= GOAL_ANGLE_TOL_RAD)


# ---- the same tests for many poses at once (the vector envs' batched step) -------------------
# The operations of the scalar functions above, element by element (IEEE arithmetic,
# fmod, and math.hypot/cos/sin per element, as numpy's vector forms may differ by an
# ulp), so that each element has the scalar function's bits.
def wrap_angles_pi(theta_rad) -> np.ndarray:
    """:func:`wrap_angle_pi` of every element."""
    value = np.fmod(np.asarray(theta_rad, dtype=float), math.pi)
    value = np.where(value < 0.0, value + math.pi, value)
    return np.where(value >= math.pi, 0.0, value)


def signed_angle_errors_pi_rad(theta_rad, goal_rad: float = 0.0) -> np.ndarray:
    """:func:`signed_angle_error_pi_rad` of every element: θ minus the goal modulo π, in
    [−π/2, π/2) (rad); what a fit's angle residual is (the part's symmetry)."""
    return wrap_angles_pi(np.asarray(theta_rad, dtype=float) - goal_rad + 0.5 * math.pi) - 0.5 * math.pi


def angle_errors_pi_rad(theta_rad, goal_rad: float = 0.0) -> np.ndarray:
    """:func:`angle_error_pi_rad` of every element."""
    d = wrap_angles_pi(np.asarray(theta_rad, dtype=float) - goal_rad)
    return np.minimum(d, math.pi - d)


def goal_distances_um(poses) -> np.ndarray:
    """Distance of each pose's centre from the goal's (µm), ``poses`` of shape (N, 3)."""
    p = np.asarray(poses, dtype=float)
    return np.array([math.hypot(x, y) for x, y in zip((p[:, 0] - GOAL_POSE[0]).tolist(),
                                                      (p[:, 1] - GOAL_POSE[1]).tolist(), strict=True)])


def in_views(poses) -> np.ndarray:
    """:func:`in_view` of each pose (rows of ``poses``, shape (N, 3))."""
    p = np.asarray(poses, dtype=float)
    return ((FOV_X_UM[0] <= p[:, 0]) & (p[:, 0] <= FOV_X_UM[1])
            & (FOV_Y_UM[0] <= p[:, 1]) & (p[:, 1] <= FOV_Y_UM[1]))


def successes(poses, distances_um=None, angle_errors_rad=None) -> np.ndarray:
    """:func:`is_success` of each pose (rows of ``poses``, shape (N, 3)); pass the
    poses' :func:`goal_distances_um` and :func:`angle_errors_pi_rad` if already known."""
    p = np.asarray(poses, dtype=float)
    dist = goal_distances_um(p) if distances_um is None else distances_um
    angle = angle_errors_pi_rad(p[:, 2], GOAL_POSE[2]) if angle_errors_rad is None else angle_errors_rad
    return (dist <= GOAL_POSITION_TOL_UM) & (angle <= GOAL_ANGLE_TOL_RAD)


def encode_observations(sensed_poses, pushes_left_fractions) -> np.ndarray:
    """:func:`encode_observation` of each sensed pose (shape (N, 3)) and fraction of
    pushes left (shape (N,)): float32, shape (N, 5)."""
    p = np.asarray(sensed_poses, dtype=float)
    sx, sy = OBS_POSITION_SCALE_UM
    lim = OBS_POSITION_LIMIT
    obs = np.empty((len(p), 5), dtype=np.float32)
    obs[:, 0] = np.minimum(np.maximum(p[:, 0] / sx, -lim), lim)
    obs[:, 1] = np.minimum(np.maximum(p[:, 1] / sy, -lim), lim)
    double = (2.0 * p[:, 2]).tolist()
    obs[:, 2] = [math.cos(t) for t in double]
    obs[:, 3] = [math.sin(t) for t in double]
    obs[:, 4] = pushes_left_fractions
    return obs


def part_outline_um(pose, length_um: float, width_um: float) -> np.ndarray:
    """The part's four corners (µm), counter-clockwise, shape (4, 2)."""
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(theta), math.sin(theta)
    a, b = 0.5 * length_um, 0.5 * width_um
    return np.array([(x + c * u - s * v, y + s * u + c * v) for u, v in ((a, b), (-a, b), (-a, -b), (a, -b))])


def x_extent_at_height(pose, y_um: float, length_um: float, width_um: float):
    """Where the horizontal line at ``y_um`` crosses the part: ``(x_min, x_max)`` (µm) or None."""
    corners = part_outline_um(pose, length_um, width_um).tolist()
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


def point_in_part(pose, point, length_um: float, width_um: float) -> bool:
    """Whether ``point`` (µm) lies strictly inside the part at ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    return abs(c * dx + s * dy) < 0.5 * length_um and abs(-s * dx + c * dy) < 0.5 * width_um


# ---- the command ---------------------------------------------------------------------------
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
        """The native ``Dict`` action that parses to this command (keys in canonical order)."""
        return {"speed": int(self.speed_index),
                "dtp_height_um": np.array(self.dtp_height_um, dtype=np.float32),
                "push_um": np.array(self.push_um, dtype=np.float32),
                "stp": int(self.use_stp),
                "stp_height_um": np.array(self.stp_height_um, dtype=np.float32)}


@dataclass(frozen=True)
class PushCommands:
    """The commands of a batch of pushes as arrays, one row per push (what the batched
    env step reads); row ``j`` is :meth:`command` ``(j)``.

    :param speed_index: indices into :data:`SPEEDS_UM_S`, int64, shape (N,).
    :param dtp_height_um: the DTP top tips' y minus the sensed centres' y (µm), shape (N,).
    :param push_um: commanded probe travels (µm), shape (N,).
    :param use_stp: whether each push holds the STP still, bool, shape (N,).
    :param stp_height_um: the STP tips' y minus the sensed centres' y (µm), shape (N,).
    :param commands: the :class:`PushCommand` of each row where the caller has them
        (:meth:`command` then returns them as they are), else None.
    """

    speed_index: np.ndarray
    dtp_height_um: np.ndarray
    push_um: np.ndarray
    use_stp: np.ndarray
    stp_height_um: np.ndarray
    commands: tuple[PushCommand, ...] | None = None

    @classmethod
    def from_commands(cls, commands) -> PushCommands:
        """The rows of validated commands (kept, for :meth:`command`)."""
        commands = tuple(commands)
        return cls(np.array([c.speed_index for c in commands], dtype=np.int64),
                   np.array([c.dtp_height_um for c in commands], dtype=float),
                   np.array([c.push_um for c in commands], dtype=float),
                   np.array([c.use_stp for c in commands], dtype=np.bool_),
                   np.array([c.stp_height_um for c in commands], dtype=float), commands)

    def __len__(self) -> int:
        return len(self.speed_index)

    def speeds_um_s(self) -> np.ndarray:
        """The probe speeds (µm/s), shape (N,)."""
        return np.array(SPEEDS_UM_S)[self.speed_index]

    def command(self, j: int) -> PushCommand:
        """Row ``j`` as a :class:`PushCommand` (Python int, floats and bool)."""
        if self.commands is not None:
            return self.commands[j]
        return PushCommand(int(self.speed_index[j]), float(self.dtp_height_um[j]),
                           float(self.push_um[j]), bool(self.use_stp[j]),
                           float(self.stp_height_um[j]))


_REAL_RANGES = {"dtp_height_um": DTP_HEIGHT_RANGE_UM, "push_um": PUSH_RANGE_UM,
                "stp_height_um": STP_HEIGHT_RANGE_UM}
_CHOICES = {"speed": len(SPEEDS_UM_S), "stp": 2}


def real_scalar(value) -> float | None:
    """``value`` as a float if it is one real number, else None.

    A real number is a Python ``int`` or ``float``, a NumPy integer or floating scalar,
    or a 0-d NumPy array of such a dtype; ``bool``, strings, and arrays of any other
    shape (``(1,)`` included) are not.
    """
    if isinstance(value, np.ndarray):
        if value.shape != () or not (np.issubdtype(value.dtype, np.integer)
                                     or np.issubdtype(value.dtype, np.floating)):
            return None
        return float(value)
    if isinstance(value, bool | np.bool_) or not isinstance(value, Real):
        return None
    return float(value)


def integer_scalar(value) -> int | None:
    """``value`` as an int if it is one integer, else None: a Python ``int``, a NumPy
    integer scalar or a 0-d integer array (not ``bool``, a float, or shape ``(1,)``)."""
    if isinstance(value, np.ndarray):
        if value.shape != () or not np.issubdtype(value.dtype, np.integer):
            return None
        return int(value)
    if isinstance(value, bool | np.bool_) or not isinstance(value, Integral):
        return None
    return int(value)


def parse_action(action: Any) -> PushCommand:
    """Validate a native action into a :class:`PushCommand`; nothing is clipped.

    The action is a ``dict`` with exactly the keys :data:`ACTION_KEYS` (any order):
    ``speed`` and ``stp`` integers (see :func:`integer_scalar`) in ``[0, 2]`` and
    ``[0, 1]``; ``dtp_height_um``, ``push_um``, ``stp_height_um`` real numbers (see
    :func:`real_scalar`) in their ranges. These are exactly the values the env's
    ``action_space.contains`` accepts.

    :raises ValueError: naming the key at fault for a missing or extra key, a value of the
        wrong shape or type, NaN, or a value outside its range.
    """
    if not isinstance(action, Mapping):
        raise ValueError(f"the action must be a dict with keys {ACTION_KEYS}, got {type(action).__name__}")
    if set(action) != set(ACTION_KEYS):
        raise ValueError(f"the action must have exactly the keys {ACTION_KEYS}, got {sorted(action)}")

    def integer(key: str) -> int:
        n = _CHOICES[key]
        value = integer_scalar(action[key])
        if value is None:
            raise ValueError(f"action[{key!r}] must be an integer in [0, {n - 1}] (an int, a NumPy "
                             f"integer or a 0-d integer array), got {action[key]!r}")
        if not 0 <= value < n:
            raise ValueError(f"action[{key!r}] must be an integer in [0, {n - 1}], got {value}")
        return value

    def real(key: str) -> float:
        bounds = _REAL_RANGES[key]
        value = real_scalar(action[key])
        if value is None:
            shape = getattr(action[key], "shape", None)
            what = f"shape {shape}" if shape not in (None, ()) else repr(action[key])
            raise ValueError(f"action[{key!r}] must be one real number (an int, a float, a NumPy "
                             f"scalar or a 0-d array), got {what}")
        if not math.isfinite(value):
            raise ValueError(f"action[{key!r}] must be finite, got {value}")
        if not bounds[0] <= value <= bounds[1]:
            raise ValueError(f"action[{key!r}] = {value} is outside its range [{bounds[0]}, {bounds[1]}]")
        return value

    return PushCommand(speed_index=integer("speed"), dtp_height_um=real("dtp_height_um"),
                       push_um=real("push_um"), use_stp=bool(integer("stp")),
                       stp_height_um=real("stp_height_um"))


# ---- probe placement -----------------------------------------------------------------------
def probe_commands(sensed_pose, command: PushCommand, model: ModelParams, standoff_um: float):
    """Where the controller places the probes, from the sensed pose (µm).

    The DTP's tips lie on its tilted line (``model``'s ``d4`` and ``β``, the controller's
    nominal model), the top tip at height ``sensed_y + dtp_height_um``. Its x is the
    smallest that leaves every tip whose horizontal line crosses the sensed part
    ``standoff_um`` to the +x side of it; if neither line crosses the part, the top tip
    starts ``standoff_um`` beyond the part's half x-extent, ``sensed_x + h_x + standoff``.
    The STP tip, at height ``sensed_y + stp_height_um``, starts ``standoff_um`` to the −x
    side of the part on its line (or at ``sensed_x − h_x − standoff``). One row of
    :func:`meso_gym.physics.placement.commands_batch`, what the env and the planner place.

    :returns: ``(dtp_top_um, stp_um or None)``, each shape (2,).
    """
    sensed = np.asarray(sensed_pose, dtype=float).reshape(1, 3)
    dtp, stp = commands_batch(sensed, np.array([float(command.dtp_height_um)]),
                              np.array([float(command.stp_height_um)]), np.array([bool(command.use_stp)]),
                              np.array([model.d4, model.beta, model.length, model.width]), float(standoff_um))
    return dtp[0], (stp[0] if command.use_stp else None)


def back_off_um(true_pose, points, params: ModelParams, direction: float) -> float:
    """Shift (µm, along ``direction`` = +1 or −1 in x) that moves all ``points`` out of
    the true part, :data:`BACKOFF_MARGIN_UM` clear: the probe is lowered at its command
    and slid in along x until clear, as it would stop on contact while being brought in
    (:func:`meso_gym.physics.placement.back_off`)."""
    pts = np.array([(float(p[0]), float(p[1])) for p in points], dtype=float).reshape(-1, 2)
    x, y, th = (float(v) for v in true_pose)
    return float(back_off(x, y, th, pts, pts.shape[0], float(params.length), float(params.width),
                          float(direction)))
