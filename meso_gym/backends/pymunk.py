"""A second engine for one push: overdamped rigid-body dynamics in pymunk (Chipmunk2D).

:func:`simulate_push_pymunk` takes the arguments of :func:`meso_gym.physics.simulator.simulate_push`
(less its ``step_um`` and ``solver``, plus ``substep_s`` and the options below) and returns
the same :class:`~meso_gym.physics.simulator.PushResult`, so a caller can swap engines. It is an
independent check of the quasi-static complementarity model: the same scene, built from a
general-purpose game physics engine instead of our own LCP.

Requires **pymunk 7.x**: developed and measured with pymunk 7.4.0, whose bundled fork of
Chipmunk2D reports ``pymunk.chipmunk_version`` 2.4.1. The 7.x API replaced 6.x's
``add_collision_handler`` with ``Space.on_collision``, and the project's ``pyproject.toml``
still admits 6.x. Importing this module without pymunk, or with another major version,
raises an ``ImportError`` that says so.

How the scene is built, its units, the inertia and drag integration, contact forces, jams
and the agreement with the quasi-static model: ``docs/simulator.md`` (the pymunk engine).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

try:
    import pymunk
except ImportError as exc:  # pragma: no cover - exercised only without pymunk
    raise ImportError(
        "meso_gym.backends.pymunk needs pymunk 7.x (pip install 'pymunk>=7,<8'); "
        "it is not installed"
    ) from exc

PYMUNK_MAJOR = int(str(pymunk.version).split(".")[0])
if PYMUNK_MAJOR != 7:  # pragma: no cover - exercised only with another pymunk
    raise ImportError(
        f"meso_gym.backends.pymunk needs pymunk 7.x (Space.on_collision, damping semantics "
        f"of Chipmunk 7); found pymunk {pymunk.version}. Install 'pymunk>=7,<8'."
    )

from meso_gym.physics.model import ModelParams, dtp_tips  # noqa: E402
from meso_gym.physics.simulator import ARRANGEMENTS, TIP_NAMES, Jam, PushResult, probe_tips  # noqa: E402
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, angle_error_pi_rad  # noqa: E402

__all__ = [
    "PYMUNK_MAJOR", "TIME_CONSTANT_S", "DEFAULT_SUBSTEP_S", "DEFAULT_RECORD_UM", "CHECK_UM",
    "MAX_SUBSTEP_TRAVEL_UM", "TIP_RADIUS_UM", "ITERATIONS", "COLLISION_SLOP_UM",
    "BIAS_FRACTION_PER_SUBSTEP", "SLIP_TOLERANCE", "FORCE_TOLERANCE", "JAM_PENETRATION_UM",
    "JAM_FORCE_RATIO", "SLOT_CLEARANCE_UM", "SLOT_WALL_RADIUS_UM", "SLOT_WALL_FRICTION",
    "INSERTION_TOLERANCE_UM", "InsertionCheck", "tip_gap_um", "part_inertia", "slot_pocket_um", "Scene",
    "build_scene", "simulate_push_pymunk", "insertion_check"
]

TIME_CONSTANT_S = 2.0e-3
"""Inertial time constant ``τ_i = m/e_x = I/e_θ`` of the fictitious part (s)."""
DEFAULT_SUBSTEP_S = 0.5 * TIME_CONSTANT_S
"""Default pymunk substep (s): ``τ_i/2``."""
DEFAULT_RECORD_UM = 25.0
"""Default probe travel between stored samples (µm)."""
CHECK_UM = 1.0
"""Probe travel between penetration (jam) checks (µm)."""
MAX_SUBSTEP_TRAVEL_UM = 1.0
"""Largest probe travel per substep (µm) accepted: a tip lands up to one substep's travel
deep, and the penetration limit :data:`JAM_PENETRATION_UM` must not read that as a jam."""
TIP_RADIUS_UM = 0.5
"""Radius of each tip's circle (µm); the part's box is shrunk by it on every side."""
ITERATIONS = 30
"""Chipmunk solver iterations per substep (its default, 10, leaves two-tip contacts
visibly unconverged)."""
COLLISION_SLOP_UM = 0.01
"""Overlap Chipmunk leaves uncorrected (µm); its default of 0.1 is in game units."""
BIAS_FRACTION_PER_SUBSTEP = 0.2
"""Fraction of the remaining overlap the bias velocity removes per substep."""
SLIP_TOLERANCE = 1.0e-4
"""Slip over this fraction of the probe speed makes a touching tip ``slide``."""
FORCE_TOLERANCE = 1.0e-6
"""Normal force under this fraction of ``e_x × speed`` (µN) counts as no contact."""
JAM_PENETRATION_UM = 2.0
"""A tip deeper than this inside the part's rectangle is a jam (µm)."""
JAM_FORCE_RATIO = 1000.0
"""A tip's normal force over this many times ``e_x × speed`` (µN, the drag of the part
translating with the probe) is a jam."""
SLOT_CLEARANCE_UM = 20.0
"""Clearance between the part and the slot's walls, per side, at the goal (µm)."""
SLOT_WALL_RADIUS_UM = 1.0
"""Radius of the wall segments (µm); they are moved outwards by it."""
SLOT_WALL_FRICTION = 1.0
"""Part–wall friction as a factor on ``μ`` (an assumption: the paper models no walls)."""
INSERTION_TOLERANCE_UM = 1.0
"""How far (µm) a corner may sit outside the slot's pocket and still count as inside."""

_PART, _TIP, _WALL = 1, 2, 3  # collision types
_MODE_STICK, _MODE_SLIDE = 1, 2  # codes of meso_gym.physics.simulator.MODE_NAMES (0 is none)


@dataclass(frozen=True)
class InsertionCheck:
    """The outcome of :func:`insertion_check`.

    :param push: the push, simulated with the slot's walls.
    :param inserted: whether the part ended inside the pocket (every corner within
        :data:`INSERTION_TOLERANCE_UM` of it) and did not jam.
    :param success: whether the final pose is within the task's goal tolerance (76 µm, 5°).
    :param wall_contacts: how many times the part began touching a wall.
    :param max_wall_force_uN: largest wall force on the part seen at a check (µN).
    :param clearance_um: the slot's clearance per side (µm).
    """

    push: PushResult
    inserted: bool
    success: bool
    wall_contacts: int
    max_wall_force_uN: float
    clearance_um: float

    @property
    def final_pose(self) -> np.ndarray:
        """The part's pose after the push ``(x µm, y µm, θ rad)``."""
        return self.push.final_pose


def tip_gap_um(pose, tip_um, params: ModelParams) -> float:
    """Signed distance (µm) of a point tip from the part's ``L × W`` rectangle: positive
    outside, negative inside (minus the depth to the nearest edge).

    :param pose: part pose ``(x µm, y µm, θ rad)``.
    :param tip_um: the tip ``(x, y)`` (µm).
    """
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = float(tip_um[0]) - float(pose[0]), float(tip_um[1]) - float(pose[1])
    u, v = c * dx + s * dy, -s * dx + c * dy
    ex, ey = abs(u) - 0.5 * params.length, abs(v) - 0.5 * params.width
    if ex > 0.0 or ey > 0.0:
        return math.hypot(max(ex, 0.0), max(ey, 0.0))
    return max(ex, ey)


def _validate(pose, params, pusher_um, speed_um_s, duration_s, arrangement, stp_um, direction,
              substep_s, record_um, time_constant_s):
    """The checks of :func:`meso_gym.physics.simulator.simulate_push`, with its messages; returns
    ``(q0, tips (3, 2), present (3,), velocity (3, 2), substep_s)``."""
    q0 = np.array(pose, dtype=float)
    if q0.shape != (3,) or not np.all(np.isfinite(q0)):
        raise ValueError(f"pose must be a finite (x µm, y µm, θ rad) triple, got {pose!r}")
    if not isinstance(params, ModelParams):
        raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
    if arrangement not in ARRANGEMENTS:
        raise ValueError(f"unknown probe arrangement {arrangement!r}; expected one of {ARRANGEMENTS}")
    if substep_s is None:
        substep_s = DEFAULT_SUBSTEP_S * time_constant_s / TIME_CONSTANT_S
    for name, value in (("speed_um_s", speed_um_s), ("duration_s", duration_s),
                        ("substep_s", substep_s), ("record_um", record_um),
                        ("time_constant_s", time_constant_s)):
        if not isinstance(value, int | float | np.floating | np.integer) or not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if speed_um_s <= 0.0:
        raise ValueError(f"speed_um_s must be > 0, got {speed_um_s}")
    if duration_s < 0.0:
        raise ValueError(f"duration_s must be >= 0, got {duration_s}")
    if substep_s <= 0.0 or record_um <= 0.0 or time_constant_s <= 0.0:
        raise ValueError(f"substep_s, record_um and time_constant_s must be > 0, got "
                         f"{substep_s}, {record_um}, {time_constant_s}")
    if time_constant_s < 1.0 / 700.0:
        # Chipmunk takes the damping per second, e^{-1/τ}, which underflows below ~1.4 ms
        raise ValueError(f"time_constant_s must be >= {1.0 / 700.0:.3g} s, got {time_constant_s}")
    try:
        hx, hy = (float(v) for v in direction)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"direction must be a non-zero (x, y) vector, got {direction!r}") from exc
    tips, present, velocity = probe_tips(pusher_um, params, arrangement, stp_um, (hx, hy),
                                         speed_um_s)
    tips[~present] = np.nan
    for slot in np.flatnonzero(present):
        gap = tip_gap_um(q0, tips[slot], params)
        if gap < -1e-6:
            raise ValueError(f"tip {TIP_NAMES[slot]} at {tips[slot].tolist()} µm starts "
                             f"{-gap:.3g} µm inside the part")
    return q0, tips, present, velocity, float(substep_s)


def part_inertia(params: ModelParams, time_constant_s: float = TIME_CONSTANT_S) -> tuple[float, float]:
    """The fictitious part's mass and moment, ``(e_x τ_i, e_θ τ_i)`` (kg and kg·µm², the
    units of the module docstring), so that ``m/e_x = I/e_θ = τ_i``."""
    return params.e_x * time_constant_s, params.e_theta_um2 * time_constant_s


def slot_pocket_um(params: ModelParams, clearance_um: float = SLOT_CLEARANCE_UM):
    """The slot's pocket ``(x_min, x_max, y_half)`` (µm): the region the part must end in."""
    a, b = 0.5 * params.length, 0.5 * params.width
    return -a - clearance_um, a, b + clearance_um


@dataclass
class Scene:
    """A built pymunk scene of one push (see :func:`build_scene`).

    :param space: the pymunk space (µm, s, kg).
    :param part: the part's dynamic body.
    :param box: the part's shape.
    :param tips: the kinematic body of each present tip slot (:data:`TIP_NAMES` order).
    :param substep_s: the time step the space's bias was tuned for (s).
    :param time_constant_s: the inertial time constant ``τ_i`` (s).
    :param wall_contacts: how many times the part began touching a wall (updated while
        stepping).
    """

    space: pymunk.Space
    part: pymunk.Body
    box: pymunk.Poly
    tips: dict[int, pymunk.Body]
    substep_s: float
    time_constant_s: float
    wall_contacts: int = 0
    slot_of_shape: dict[Any, int] = field(default_factory=dict)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` substeps."""
        space, dt = self.space, self.substep_s
        for _ in range(n):
            space.step(dt)


def build_scene(pose, params: ModelParams, tips_um, tip_velocity_um_s, *,
                substep_s: float = DEFAULT_SUBSTEP_S, time_constant_s: float = TIME_CONSTANT_S,
                iterations: int = ITERATIONS, slot: bool = False,
                slot_clearance_um: float = SLOT_CLEARANCE_UM) -> Scene:
    """Build the pymunk scene: the part at ``pose``, a kinematic circle per tip, and
    optionally the slot's walls. No input checks beyond pymunk's own: this is the building
    block of :func:`simulate_push_pymunk`, which validates.

    :param pose: part pose ``(x µm, y µm, θ rad)``.
    :param params: the model's parameters.
    :param tips_um: tip positions (µm), shape (3, 2), NaN rows for absent tips.
    :param tip_velocity_um_s: tip velocities (µm/s), shape (3, 2).
    :param substep_s: the substep the penetration bias is tuned for (s).
    :param time_constant_s: inertial time constant ``τ_i`` (s).
    :param iterations: solver iterations per substep.
    :param slot: add the slot's walls.
    :param slot_clearance_um: the slot's clearance per side (µm).
    :raises ValueError: when the part starts overlapping the slot's walls.
    """
    q0 = np.asarray(pose, dtype=float)
    tips_um = np.asarray(tips_um, dtype=float)
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = math.exp(-1.0 / time_constant_s)  # per second; Chipmunk raises it to dt
    space.iterations = int(iterations)
    space.collision_slop = COLLISION_SLOP_UM
    space.collision_bias = max((1.0 - BIAS_FRACTION_PER_SUBSTEP) ** (1.0 / substep_s), 1e-300)

    part = pymunk.Body(*part_inertia(params, time_constant_s))
    part.position = (float(q0[0]), float(q0[1]))
    part.angle = float(q0[2])
    a, b = 0.5 * params.length - TIP_RADIUS_UM, 0.5 * params.width - TIP_RADIUS_UM
    box = pymunk.Poly(part, [(a, b), (-a, b), (-a, -b), (a, -b)])
    box.friction = params.mu
    box.elasticity = 0.0
    box.collision_type = _PART
    space.add(part, box)
    scene = Scene(space=space, part=part, box=box, tips={}, substep_s=float(substep_s),
                  time_constant_s=float(time_constant_s))
    for slot_index in range(3):
        if not np.all(np.isfinite(tips_um[slot_index])):
            continue
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = (float(tips_um[slot_index, 0]), float(tips_um[slot_index, 1]))
        body.velocity = (float(tip_velocity_um_s[slot_index][0]), float(tip_velocity_um_s[slot_index][1]))
        circle = pymunk.Circle(body, TIP_RADIUS_UM)
        circle.friction = 1.0
        circle.elasticity = 0.0
        circle.collision_type = _TIP
        space.add(body, circle)
        scene.tips[slot_index] = body
        scene.slot_of_shape[circle] = slot_index
    if slot:
        _slot_walls(space, params, slot_clearance_um, params.mu * SLOT_WALL_FRICTION)
        if any(hit.shape.collision_type == _WALL for hit in space.shape_query(box)):
            raise ValueError(f"the part at {q0.tolist()} starts overlapping the slot's walls")

        def _wall_begin(arbiter, space_, data) -> None:
            scene.wall_contacts += 1

        space.on_collision(_PART, _WALL, begin=_wall_begin)
    return scene


def _slot_walls(space: pymunk.Space, params: ModelParams, clearance_um: float, mu_wall: float):
    """Static segments of the slot's pocket (see the module docstring)."""
    a, b, r = 0.5 * params.length, 0.5 * params.width, SLOT_WALL_RADIUS_UM
    x_back, y_side = -a - clearance_um, b + clearance_um
    segments = [((x_back - r, y_side + r), (a, y_side + r)),      # upper side wall
                ((x_back - r, -y_side - r), (a, -y_side - r)),    # lower side wall
                ((x_back - r, -y_side - r), (x_back - r, y_side + r))]  # back wall
    for p0, p1 in segments:
        wall = pymunk.Segment(space.static_body, p0, p1, r)
        wall.friction = mu_wall
        wall.elasticity = 0.0
        wall.collision_type = _WALL
        space.add(wall)


def _read_contacts(scene: Scene, force_scale: float, force_floor_uN: float, slip_floor_um_s: float):
    """Modes, forces (µN) and normals of the tip slots after the last substep, and the
    total wall force on the part (µN); see the module docstring, "Contact modes"."""
    modes = np.zeros(3, dtype=np.int64)
    pn = np.zeros(3)
    pt = np.zeros(3)
    normals = np.zeros((3, 2))
    wall = [0.0]
    part, box = scene.part, scene.box

    def visit(arb: pymunk.Arbiter) -> None:  # an arbiter must not outlive its callback
        sa, sb = arb.shapes
        part_is_b = sb is box
        other = sa if part_is_b else sb
        impulse = arb.total_impulse
        if other.collision_type == _WALL:
            wall[0] += math.hypot(impulse.x, impulse.y) * force_scale
            return
        slot_index = scene.slot_of_shape.get(other)
        if slot_index is None:
            return
        nx, ny = arb.normal.x, arb.normal.y  # from shape a to shape b
        if not part_is_b:
            nx, ny = -nx, -ny  # into the part
        tx, ty = -ny, nx
        # contacts only push: orient the impulse so that it pushes the part (pymunk's
        # total_impulse is on one shape or the other depending on the pair's order)
        sign = 1.0 if impulse.x * nx + impulse.y * ny >= 0.0 else -1.0
        f_n = sign * (impulse.x * nx + impulse.y * ny) * force_scale
        f_t = sign * (impulse.x * tx + impulse.y * ty) * force_scale
        if f_n <= force_floor_uN:
            return
        points = arb.contact_point_set.points
        px = sum(p.point_a.x + p.point_b.x for p in points) / (2 * len(points))
        py = sum(p.point_a.y + p.point_b.y for p in points) / (2 * len(points))
        v_part = part.velocity_at_world_point((px, py))
        v_tip = scene.tips[slot_index].velocity
        slip = (v_part.x - v_tip.x) * tx + (v_part.y - v_tip.y) * ty
        modes[slot_index] = _MODE_SLIDE if abs(slip) > slip_floor_um_s else _MODE_STICK
        pn[slot_index], pt[slot_index] = f_n, f_t
        normals[slot_index] = (nx, ny)

    part.each_arbiter(visit)
    return (modes, pn, pt, normals), wall[0]


def _run(pose, params: ModelParams, pusher_um, *, speed_um_s: float, duration_s: float,
         arrangement: str, stp_um, direction, substep_s, record_um: float, slot: bool,
         slot_clearance_um: float, time_constant_s: float, iterations: int):
    """:func:`simulate_push_pymunk`, also returning the scene (for its wall contacts) and
    the largest wall force seen at a check (µN)."""
    q0, tips0, present, velocity, dt_req = _validate(
        pose, params, pusher_um, speed_um_s, duration_s, arrangement, stp_um, direction,
        substep_s, record_um, time_constant_s)
    _check_run_options(iterations, slot_clearance_um, speed_um_s, dt_req)
    tau = float(time_constant_s)
    n_steps = int(math.ceil(duration_s / dt_req - 1e-9)) if duration_s > 0.0 else 0
    dt = duration_s / n_steps if n_steps else dt_req
    travel_per_step = speed_um_s * dt
    k_check = max(1, int(round(CHECK_UM / travel_per_step)))
    k_record = max(1, int(round(record_um / travel_per_step)))
    scene = build_scene(q0, params, tips0, velocity, substep_s=dt, time_constant_s=tau,
                        iterations=iterations, slot=slot, slot_clearance_um=slot_clearance_um)
    part = scene.part

    force_scale = 1.0 / (tau * -math.expm1(-dt / tau))  # impulse → steady force (µN)
    force_floor = FORCE_TOLERANCE * params.e_x * speed_um_s
    slip_floor = SLIP_TOLERANCE * speed_um_s
    jam_force_uN = JAM_FORCE_RATIO * params.e_x * speed_um_s
    max_wall_force = 0.0

    def state():
        return (part.position.x, part.position.y, part.angle,
                part.velocity.x, part.velocity.y, part.angular_velocity)

    def contacts():
        nonlocal max_wall_force
        out, wall = _read_contacts(scene, force_scale, force_floor, slip_floor)
        max_wall_force = max(max_wall_force, wall)
        return out

    def deepest_um(q, t):
        return max((-tip_gap_um(q, tips0[i] + t * velocity[i], params) for i in scene.tips),
                   default=0.0)

    samples: list[tuple] = []  # (t, state, (modes, pn, pt, normals))
    jam = None
    max_pen = 0.0
    step = 0
    if n_steps == 0:
        samples.append((0.0, (*q0, 0.0, 0.0, 0.0),
                        (np.zeros(3, dtype=np.int64), np.zeros(3), np.zeros(3), np.zeros((3, 2)))))
    else:
        scene.step()  # sample 0: the start pose with the first substep's velocity and contacts
        step = 1
        last_ok = (0.0, (*q0, *state()[3:]), contacts())
        samples.append(last_ok)
    while step < n_steps:
        target = min(n_steps, (step // k_check + 1) * k_check, (step // k_record + 1) * k_record)
        scene.step(target - step)
        step = target
        t = step * dt
        s = state()
        c = contacts()
        depth = deepest_um(s[:3], t)
        if depth > JAM_PENETRATION_UM or float(np.max(c[1])) > jam_force_uN:
            if samples[-1] is not last_ok:
                samples.append(last_ok)
            t_jam, s_jam = last_ok[0], last_ok[1]
            jam = Jam(time_s=float(t_jam), pose=np.array(s_jam[:3], dtype=float),
                      tips_um=np.where(present[:, None], tips0 + t_jam * velocity, np.nan))
            break
        max_pen = max(max_pen, depth)
        last_ok = (t, s, c)
        if step % k_record == 0 or step == n_steps:
            samples.append(last_ok)

    result = _samples_result(samples, tips0, present, velocity, params, arrangement, jam=jam,
                             n_steps=step, max_pen=max_pen, step_um=travel_per_step)
    return result, scene, max_wall_force


def _check_run_options(iterations, slot_clearance_um: float, speed_um_s: float, dt_req: float) -> None:
    """:func:`_run`'s checks beyond :func:`_validate`'s, with its messages."""
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    if not (math.isfinite(slot_clearance_um) and slot_clearance_um > 0.0):
        raise ValueError(f"slot_clearance_um must be finite and > 0, got {slot_clearance_um}")
    if speed_um_s * dt_req > MAX_SUBSTEP_TRAVEL_UM * (1.0 + 1e-9):
        raise ValueError(f"substep_s × speed_um_s = {speed_um_s * dt_req:.3g} µm of probe travel per "
                         f"substep; at most {MAX_SUBSTEP_TRAVEL_UM} µm is accepted")


def _samples_result(samples: list[tuple], tips0, present, velocity, params: ModelParams,
                    arrangement: str, *, jam: Jam | None, n_steps: int, max_pen: float,
                    step_um: float) -> PushResult:
    """The :class:`~meso_gym.physics.simulator.PushResult` of :func:`_run`'s samples ``(t, state,
    (modes, pn, pt, normals))``."""
    return PushResult(
        times_s=np.array([smp[0] for smp in samples], dtype=float),
        poses=np.array([smp[1][:3] for smp in samples], dtype=float),
        velocities=np.array([smp[1][3:] for smp in samples], dtype=float),
        modes=np.array([smp[2][0] for smp in samples], dtype=np.int64),
        normal_force_uN=np.array([smp[2][1] for smp in samples], dtype=float),
        tangential_force_uN=np.array([smp[2][2] for smp in samples], dtype=float),
        normals=np.array([smp[2][3] for smp in samples], dtype=float),
        tips0_um=np.where(present[:, None], tips0, np.nan),
        tip_velocity_um_s=velocity,
        params=params,
        arrangement=arrangement,
        jam=jam,
        n_steps=int(n_steps),
        max_penetration_um=float(max_pen),
        step_um=float(step_um),
    )


def simulate_push_pymunk(
    pose,
    params: ModelParams,
    pusher_um,
    *,
    speed_um_s: float,
    duration_s: float,
    arrangement: str = "dtp",
    stp_um=None,
    direction=(-1.0, 0.0),
    substep_s: float | None = None,
    record_um: float = DEFAULT_RECORD_UM,
    slot: bool = False,
    slot_clearance_um: float = SLOT_CLEARANCE_UM,
    time_constant_s: float = TIME_CONSTANT_S,
    iterations: int = ITERATIONS,
) -> PushResult:
    """Push the part from ``pose`` in pymunk and return the whole trajectory, as
    :func:`meso_gym.physics.simulator.simulate_push` does.

    :param pose: initial part pose ``(x µm, y µm, θ rad)``.
    :param params: the model's parameters.
    :param pusher_um: start of the pushing probe: the DTP's top tip, or the STP's tip (µm).
    :param speed_um_s: probe speed ``|v_p|`` (µm/s), > 0.
    :param duration_s: push duration ``p_t`` (s), ≥ 0.
    :param arrangement: one of :data:`meso_gym.physics.simulator.ARRANGEMENTS`.
    :param stp_um: the still STP's tip for ``"dtp+stp"`` (µm).
    :param direction: push direction in the world (normalised); the paper pushes along −x.
    :param substep_s: pymunk time step (s); default ``τ_i/2`` (:data:`DEFAULT_SUBSTEP_S` for
        the default ``τ_i``), shortened so that a whole number of substeps fills
        ``duration_s``. The probe's travel per substep must stay within
        :data:`MAX_SUBSTEP_TRAVEL_UM`; the agreement degrades with it (about 1–3 µm at
        1 µm per substep, ``results/pymunk/agreement.md``), and at 7.4 µm/s a substep
        of ``0.1 µm / speed`` keeps the default's agreement in a fifth to a tenth of its
        time.
    :param record_um: probe travel between stored samples (µm), rounded to whole
        substeps; the end is always stored.
    :param slot: add the slot's walls (module docstring, "The slot").
    :param slot_clearance_um: the slot's clearance per side (µm).
    :param time_constant_s: inertial time constant ``τ_i = m/e_x = I/e_θ`` (s), ≥ 1/700 s.
    :param iterations: solver iterations per substep.
    :returns: a :class:`~meso_gym.physics.simulator.PushResult`. ``n_steps`` counts pymunk substeps,
        ``step_um`` is the probe travel per substep, ``max_penetration_um`` the deepest tip
        inside the true rectangle at a check, and ``jam`` is set by the rule of the module
        docstring; ``lemke_fallback_steps`` is 0.
    :raises ValueError: on non-finite or out-of-range input, an unknown arrangement, a
        misplaced ``stp_um``, a tip that starts inside the part (the messages of
        :func:`~meso_gym.physics.simulator.simulate_push`), or a part that starts in the walls.
    :raises TypeError: when ``params`` is not a :class:`ModelParams`.
    """
    result, _, _ = _run(pose, params, pusher_um, speed_um_s=speed_um_s, duration_s=duration_s,
                        arrangement=arrangement, stp_um=stp_um, direction=direction,
                        substep_s=substep_s, record_um=record_um, slot=slot,
                        slot_clearance_um=slot_clearance_um, time_constant_s=time_constant_s,
                        iterations=iterations)
    return result


def insertion_check(
    pose,
    params: ModelParams,
    *,
    speed_um_s: float = 7.4,
    dtp_offset_um: float = 0.0,
    standoff_um: float = 20.0,
    push_um: float | None = None,
    clearance_um: float = SLOT_CLEARANCE_UM,
    substep_s: float | None = None,
    record_um: float = DEFAULT_RECORD_UM,
) -> InsertionCheck:
    """Push a part lying roughly horizontal (θ near 0 or π) into the slot with the DTP, with
    the walls in place, and say whether it went in.

    The DTP straddles the part's centre height (its tips at ``y + dtp_offset ± d4 cos β/2``),
    starts with its leading tip ``standoff_um`` to the right of the part's rightmost corner
    and pushes along −x until that tip reaches ``x = L/2 − c/2``: the part's +x edge half the
    clearance inside the mouth, its −x edge half the clearance short of the back wall.

    :param pose: the part's true pose ``(x µm, y µm, θ rad)``, right of the slot's mouth or
        partly inside it.
    :param params: the model's parameters.
    :param speed_um_s: probe speed (µm/s); the paper's slow 7.4 by default.
    :param dtp_offset_um: the DTP's centre height above the part's centre (µm).
    :param standoff_um: the leading tip's start gap along x (µm), > 0.
    :param push_um: probe travel (µm); default: to bring the leading tip to ``x = L/2 − c/2``.
    :param clearance_um: the slot's clearance per side (µm).
    :param substep_s: as :func:`simulate_push_pymunk`.
    :param record_um: as :func:`simulate_push_pymunk`.
    :raises ValueError: on bad input, as :func:`simulate_push_pymunk`.
    """
    q = np.array(pose, dtype=float)
    if q.shape != (3,) or not np.all(np.isfinite(q)):
        raise ValueError(f"pose must be a finite (x µm, y µm, θ rad) triple, got {pose!r}")
    for name, value in (("standoff_um", standoff_um), ("dtp_offset_um", dtp_offset_um),
                        ("clearance_um", clearance_um), ("speed_um_s", speed_um_s)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if standoff_um <= 0.0 or clearance_um <= 0.0 or speed_um_s <= 0.0:
        raise ValueError(f"standoff_um, clearance_um and speed_um_s must be > 0, got "
                         f"{standoff_um}, {clearance_um}, {speed_um_s}")
    a, b = 0.5 * params.length, 0.5 * params.width
    c, s = math.cos(q[2]), math.sin(q[2])
    right_x = q[0] + a * abs(c) + b * abs(s)  # the part's rightmost corner
    tips = dtp_tips(np.array([0.0, q[1] + dtp_offset_um + 0.5 * params.d4 * math.cos(params.beta)]),
                    params)
    lead_x = float(np.min(tips[:, 0]))  # the leading tip's x relative to the top tip
    top = tips[0] + np.array([right_x + standoff_um - lead_x, 0.0])
    if push_um is None:
        push_um = right_x + standoff_um - (a - 0.5 * clearance_um)
    if not (math.isfinite(push_um) and push_um >= 0.0):
        raise ValueError(f"push_um must be finite and >= 0, got {push_um}")
    result, scene, max_wall_force = _run(
        q, params, top, speed_um_s=speed_um_s, duration_s=push_um / speed_um_s, arrangement="dtp",
        stp_um=None, direction=(-1.0, 0.0), substep_s=substep_s, record_um=record_um, slot=True,
        slot_clearance_um=clearance_um, time_constant_s=TIME_CONSTANT_S, iterations=ITERATIONS)
    x_min, x_max, y_half = slot_pocket_um(params, clearance_um)
    final = result.final_pose
    cf, sf = math.cos(final[2]), math.sin(final[2])
    corners = np.array([(final[0] + cf * u - sf * v, final[1] + sf * u + cf * v)
                        for u, v in ((a, b), (-a, b), (-a, -b), (a, -b))])
    tol = INSERTION_TOLERANCE_UM
    inside = bool(np.all((corners[:, 0] >= x_min - tol) & (corners[:, 0] <= x_max + tol)
                         & (np.abs(corners[:, 1]) <= y_half + tol)))
    success = bool(math.hypot(final[0], final[1]) <= GOAL_POSITION_TOL_UM
                   and angle_error_pi_rad(final[2], 0.0) <= GOAL_ANGLE_TOL_RAD)
    return InsertionCheck(push=result, inserted=inside and not result.jammed, success=success,
                          wall_contacts=scene.wall_contacts, max_wall_force_uN=max_wall_force,
                          clearance_um=float(clearance_um))
