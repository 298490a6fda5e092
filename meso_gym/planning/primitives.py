"""The higher-level robust primitives of section IV-E, as environment push commands.

Every primitive is a :class:`~meso_gym.task.PushCommand` computed from a
*sensed* pose and the *nominal* parameters only; the probes are placed exactly as the
environment places them (:func:`~meso_gym.task.probe_commands`), so a
nominal prediction here is the environment's push without noise.

* :func:`t2_command` — the to-two-contact push (Lemma 3) on the long edge (near
  ``θ = π/2``) or the short edge (near ``θ = π``): x translation (step 4) and the
  alignment half of the y translation;
* :func:`tilt_command` — the one-point sticking rotation by ``φ`` (Lemma 1), the first
  half of the y translation (Fig. 7);
* :func:`rotation_command` — the STP/DTP rotation from ``π/2`` towards ``π``
  (eq. 6–7), with the DTP's bottom tip at the upper right and the STP at the lower left,
  both ``offset_um`` above the centred set-up of the paper.

Beyond the paper, the same STP/DTP couple with free tip heights and separation, in both
directions (the planner's rotation search), is :mod:`meso_gym.planning.pair_rotation`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from meso_gym.physics.batch_simulator import (
    ARRANGEMENT_CODES,
    PushBatch,
    param_row,
    simulate_pushes,
    simulate_rows,
    use_threads,
)
from meso_gym.physics.event_driven import MAX_STEP_PER_STEP_UM
from meso_gym.physics.model import ModelParams
from meso_gym.physics.placement import place_batch
from meso_gym.physics.simulator import DEFAULT_STEP_UM, PushResult, call_kernel, simulate_push
from meso_gym.planning import properties as props
from meso_gym.planning._probe_kernel import probe_travels
from meso_gym.task import (
    DTP_HEIGHT_RANGE_UM,
    PROBE_STANDOFF_UM,
    SPEEDS_UM_S,
    STP_HEIGHT_RANGE_UM,
    PushCommand,
    PushCommands,
)

__all__ = [
    "FAST", "MEDIUM", "SLOW", "MAX_PUSH_UM", "PROBE_RECORD_UM", "PROBE_CUT_EXTRA_UM", "SLOPE_RANGE",
    "TARGET_X_TOL_UM", "Case", "nominal_case", "extreme_cases", "rotation_check_cases",
    "PLANNER_PARALLEL_MIN_PUSHES", "execute_batch", "execute", "predict", "make_command", "pushed_edge",
    "edge_tilt", "edge_geometry", "t2_lead", "t2_command", "t2_commands", "first_two_point_sample",
    "tilt_travel_um", "tilt_sticks", "tilt_command", "rotation_separation", "ROTATION_OFFSET_LOW_UM",
    "HEIGHT_MARGIN_UM", "rotation_offset_range", "rotation_command", "y_shift_estimate",
    "y_error_bound", "step4_bounds"
]

FAST, MEDIUM, SLOW = 0, 1, 2
"""Indices into :data:`~meso_gym.task.SPEEDS_UM_S`."""
MAX_PUSH_UM = 2000.0
PROBE_RECORD_UM = 50.0
""":func:`t2_commands`' probe push is sampled every this much probe travel (µm) and at
its contact-mode changes: in two-point sticking the centre moves 1:1 with the probe, so
the samples around a target there bracket a straight line, and before it (one-point
contact, the part turning) they are close enough for the secant steps to start near."""
PROBE_CUT_EXTRA_UM = 600.0
""":func:`t2_commands`' probe with the ODE integrator and a target x travels the centre's
distance to the target plus this much (µm), and the full range only where it finds no
crossing before its last longest step (:data:`_ODE_LAST_STEP_UM`): the rest covers the
tips' way to the part and its turn into contact. On 10,492 exact x translations of the
look-ahead (4x) 400–600 µm were equally fast, 300 µm slower (more poses probed twice)."""
_ODE_LAST_STEP_UM = 1.01 * MAX_STEP_PER_STEP_UM * DEFAULT_STEP_UM
"""Probe travel at the end of an ODE push (at the default ``step_um``, as
:func:`execute_batch` runs it) whose steps may depend on its duration (µm): its longest
step, with the kernel's margin for a last step stretched to the end."""
SLOPE_RANGE = (-1.5, -0.05)
""":func:`t2_commands`' range of the final x's slope against the push (µm/µm): a secant
outside it crosses a kink (a mode change), and the slope in use stays."""
TARGET_X_TOL_UM = 1e-3
""":func:`t2_commands` stops correcting the push once the predicted final x is this close
to its target (µm)."""


@dataclass(frozen=True)
class Case:
    """One realisation of the uncertainty for one push.

    :param sensing: sensed minus true pose ``(µm, µm, rad)``.
    :param dtp_error_um: DTP placement error (µm).
    :param stp_error_um: STP placement error (µm).
    :param params: the true parameters.
    :param overshoot_um: extra travel past the command (µm).
    """

    sensing: np.ndarray
    dtp_error_um: np.ndarray
    stp_error_um: np.ndarray
    params: ModelParams
    overshoot_um: float = 0.0

    @functools.cached_property
    def batch_row(self) -> np.ndarray:
        """The case as :func:`execute_batch` reads it, made once (the case's arrays are
        not to be changed in place): ``sensing`` (3), the true ``(d4 µm, β rad, length
        µm, width µm)``, ``dtp_error_um`` (2), ``stp_error_um`` (2), ``overshoot_um``,
        then the kernel's row of the true parameters (6,
        :func:`meso_gym.physics.batch_simulator.param_row`)."""
        p = self.params  # the columns named by _SENSING … _PARAM_ROW
        return np.array([*np.asarray(self.sensing, float), p.d4, p.beta, p.length, p.width,
                         *np.asarray(self.dtp_error_um, float), *np.asarray(self.stp_error_um, float),
                         self.overshoot_um, *param_row(p)])


_SENSING, _GEOMETRY, _DTP_ERROR, _STP_ERROR = slice(0, 3), slice(3, 7), slice(7, 9), slice(9, 11)
_OVERSHOOT, _PARAM_ROW, _ROW_WIDTH = 11, slice(12, 18), 18
"""The columns of :attr:`Case.batch_row`."""


def nominal_case(params: ModelParams) -> Case:
    """No error at all, the given parameters."""
    zero = np.zeros(2)
    return Case(np.zeros(3), zero, zero, params)


def _sensing_corner_cases(uset, params: ModelParams) -> list[Case]:
    """The 8 sensing corners of ``uset`` at ``params``, the probes displaced along the
    same signs as the position error (where the errors add up)."""
    s_p, s_t, c = uset.sensing_position_um, uset.sensing_angle_rad, uset.actuation_um
    cases = []
    for v in np.ndindex(2, 2, 2):
        sg = 2 * np.array(v, float) - 1
        cases.append(Case(sg * np.array([s_p, s_p, s_t]), -c * sg[:2], c * sg[:2], params))
    return cases


def extreme_cases(uset, *, full: bool = False) -> list[Case]:
    """The maximal-uncertainty cases (corners of the boxes) of an uncertainty set.

    ``full=False`` pairs every parameter corner with the 8 sensing corners, the probe
    errors along the same signs as the position errors (those that add up,
    :func:`_sensing_corner_cases`); ``full=True`` also crosses in all DTP and STP
    placement corners (many more cases).
    """
    if not full:
        return [case for params in uset.param_corners()
                for case in _sensing_corner_cases(uset, params)]
    s_p, s_t, c = uset.sensing_position_um, uset.sensing_angle_rad, uset.actuation_um
    signs2 = [2 * np.array(v, float) - 1 for v in np.ndindex(2, 2)]
    cases = []
    for params in uset.param_corners():
        for v in np.ndindex(2, 2, 2):
            sensing = (2 * np.array(v, float) - 1) * np.array([s_p, s_p, s_t])
            for a in signs2:
                for b in signs2:
                    cases.append(Case(sensing, c * a, c * b, params))
    return cases


def rotation_check_cases(uset) -> list[Case]:
    """The cases in which the planner checks a rotation plan (µm, rad): every parameter
    corner with no other error, and the nominal parameters with each of the 8 sensing
    corners, the probes displaced along the same signs as the position error (the
    pairing of :func:`extreme_cases`, where the errors add up). The full product
    (:func:`extreme_cases`, 8 × as many) is left out for time."""
    nominal = uset.nominal
    cases = [nominal_case(p) for p in uset.param_corners() if p != nominal]
    if uset.sensing_position_um or uset.sensing_angle_rad or uset.actuation_um:
        cases += _sensing_corner_cases(uset, nominal)
    return cases


PLANNER_PARALLEL_MIN_PUSHES = 2
""":func:`execute_batch` runs batches from this many pushes up on numba's threads (when it
has more than one). The planner's pushes are long (rotations, x translations), so threads
pay from two: under ``4x`` from wide (40 episodes from seed 987654, alone on 2 cores) the
decision median was 39.4 ms with threads from 2 pushes, 43.3 ms from 8 and 50.9 ms
serial."""


def execute_batch(true_poses, commands, cases, nominal: ModelParams, *,
                  parallel: bool | None = None, integrator: str = "fixed", record_um: float = 25.0,
                  trajectories: bool = False, records: bool = False) -> PushBatch:
    """:func:`execute` for ``N`` pushes in one call: the placement compiled
    (:func:`meso_gym.physics.placement.place_batch`, the same operations) and the pushes
    batched (:func:`~meso_gym.physics.batch_simulator.simulate_pushes`), so each final pose is
    :func:`execute`'s bit for bit, and with ``trajectories`` each push's whole
    :class:`~meso_gym.physics.simulator.PushResult` (sampled every ``record_um``) too.

    :param true_poses: true poses ``(x µm, y µm, θ rad)``, shape (N, 3).
    :param commands: N :class:`~meso_gym.task.PushCommand`, or their rows as a
        :class:`~meso_gym.task.PushCommands` (no command objects built); ``cases``: N
        :class:`Case`.
    :param parallel: on all cores (numba threads); None (the default): from
        :data:`PLANNER_PARALLEL_MIN_PUSHES` pushes up when the process has more than one
        numba thread (:func:`~meso_gym.physics.batch_simulator.use_threads`), so serial in the
        benchmark's and the evaluations' worker processes, which limit numba to one
        thread each (the same pushes either way).
    :param integrator: the simulator's (:data:`~meso_gym.physics.simulator.INTEGRATORS`).
    :param records: keep the records (:meth:`~meso_gym.physics.batch_simulator.PushBatch.record`)
        without building the :class:`~meso_gym.physics.simulator.PushResult` of each push.
    """
    true = np.ascontiguousarray(true_poses, dtype=float)
    n = len(commands)
    if n == 0:
        true = true.reshape(0, 3)
    if true.shape != (n, 3) or len(cases) != n:
        raise ValueError(f"execute_batch needs one true pose (x, y, theta) and one case per "
                         f"command ({n}), got poses of shape {true.shape} and {len(cases)} cases")
    if not np.isfinite(true).all():
        raise ValueError("poses must be finite")
    rows = np.array([c.batch_row for c in cases]).reshape(n, _ROW_WIDTH)
    if isinstance(commands, PushCommands):
        heights = np.column_stack([commands.dtp_height_um, commands.stp_height_um,
                                   commands.push_um]).astype(float)
        use_stp = np.asarray(commands.use_stp, dtype=np.bool_)
        speed = _SPEEDS[np.asarray(commands.speed_index, dtype=np.int64)]
    else:
        heights = np.array([(c.dtp_height_um, c.stp_height_um, c.push_um) for c in commands],
                           dtype=float).reshape(n, 3)
        use_stp = np.array([c.use_stp for c in commands], dtype=np.bool_)
        speed = _SPEEDS[np.array([c.speed_index for c in commands], dtype=np.int64)]
    _, top, _, stp, _ = call_kernel(
        place_batch, true + rows[:, _SENSING], true, np.ascontiguousarray(heights[:, 0]),
        np.ascontiguousarray(heights[:, 1]), use_stp,
        np.array([nominal.d4, nominal.beta, nominal.length, nominal.width]),
        np.ascontiguousarray(rows[:, _GEOMETRY]), np.ascontiguousarray(rows[:, _DTP_ERROR]),
        np.ascontiguousarray(rows[:, _STP_ERROR]), float(PROBE_STANDOFF_UM))
    duration = (heights[:, 2] + rows[:, _OVERSHOOT]) / speed  # the command's travel plus the overshoot
    if parallel is None:
        parallel = use_threads(n, PLANNER_PARALLEL_MIN_PUSHES)
    if trajectories:  # every push's PushResult, through simulate_pushes (the same pushes)
        return simulate_pushes(true, [c.params for c in cases], top, speed_um_s=speed,
                               duration_s=duration,
                               arrangement=["dtp+stp" if u else "dtp" for u in use_stp],
                               stp_um=stp, parallel=parallel, integrator=integrator,
                               record_um=record_um, trajectories=True)
    codes = np.where(use_stp, _DTP_STP, _DTP).astype(np.int64)
    return simulate_rows(true, rows[:, _PARAM_ROW], top, codes, stp, speed, duration,
                         records=records, parallel=parallel, integrator=integrator,
                         record_um=record_um)


_SPEEDS = np.array(SPEEDS_UM_S, dtype=float)
_DTP, _DTP_STP = ARRANGEMENT_CODES["dtp"], ARRANGEMENT_CODES["dtp+stp"]


def execute(true_pose, command: PushCommand, case: Case, nominal: ModelParams, *,
            record_um: float = 25.0, integrator: str = "fixed") -> PushResult:
    """The push the environment makes (``meso_gym.envs.peg_in_hole``'s step): placed
    from the sensed pose with the nominal model, displaced by the case's placement
    errors, slid out along x where a tip would land inside the true part
    (:func:`meso_gym.physics.placement.place_batch`, the env's own placement), run with the
    case's true parameters and the simulator's ``integrator``
    (:data:`~meso_gym.physics.simulator.INTEGRATORS`)."""
    true_pose = np.asarray(true_pose, float)
    params = case.params
    sensed = true_pose + case.sensing
    _, tops, _, stps, _ = place_batch(
        sensed.reshape(1, 3), true_pose.reshape(1, 3), np.array([float(command.dtp_height_um)]),
        np.array([float(command.stp_height_um)]), np.array([bool(command.use_stp)]),
        np.array([nominal.d4, nominal.beta, nominal.length, nominal.width]),
        np.array([[params.d4, params.beta, params.length, params.width]]),
        np.asarray(case.dtp_error_um, float).reshape(1, 2),
        np.asarray(case.stp_error_um, float).reshape(1, 2), PROBE_STANDOFF_UM)
    top, stp = tops[0], (stps[0] if command.use_stp else None)
    speed = SPEEDS_UM_S[command.speed_index]
    travel = command.push_um + case.overshoot_um
    return simulate_push(true_pose, case.params, top, speed_um_s=speed,
                         duration_s=travel / speed,
                         arrangement="dtp+stp" if stp is not None else "dtp", stp_um=stp,
                         record_um=record_um, integrator=integrator)


def predict(sensed_pose, command: PushCommand, nominal: ModelParams, **kw) -> PushResult:
    """The nominal prediction of a command from the sensed pose."""
    return execute(sensed_pose, command, nominal_case(nominal), nominal, **kw)


def _outside(name: str, value, bounds) -> None:
    lo, hi = bounds
    raise ValueError(f"{name} = {value!r} µm is outside the environment's [{lo}, {hi}]")


def make_command(dtp_height_um: float, push_um: float, speed_index: int = FAST,
                 stp_height_um: float | None = None) -> PushCommand:
    """A push command inside the environment's action space: the push length clipped to
    ``[0, 2000]`` µm; heights outside ``±1200`` µm (or not finite) are a planning bug and
    raise ``ValueError`` instead of being moved silently."""
    if not DTP_HEIGHT_RANGE_UM[0] <= dtp_height_um <= DTP_HEIGHT_RANGE_UM[1]:
        _outside("dtp_height_um", dtp_height_um, DTP_HEIGHT_RANGE_UM)
    if stp_height_um is not None and not STP_HEIGHT_RANGE_UM[0] <= stp_height_um <= STP_HEIGHT_RANGE_UM[1]:
        _outside("stp_height_um", stp_height_um, STP_HEIGHT_RANGE_UM)
    if not math.isfinite(push_um):
        raise ValueError(f"push_um = {push_um!r} is not finite")
    return PushCommand(speed_index=int(speed_index), dtp_height_um=float(dtp_height_um),
                       push_um=float(min(max(push_um, 0.0), MAX_PUSH_UM)),
                       use_stp=stp_height_um is not None,
                       stp_height_um=0.0 if stp_height_um is None else float(stp_height_um))


# ---- geometry of the pushed edge ----------------------------------------------------------

def pushed_edge(theta_rad: float) -> str:
    """Which edge of the part faces +x: ``"long"`` near π/2 (mod π), else ``"short"``."""
    t = math.fmod(theta_rad, math.pi) % math.pi
    return "long" if abs(t - 0.5 * math.pi) < 0.25 * math.pi else "short"


def edge_tilt(theta_rad: float) -> float:
    """Tilt ``δ`` of the +x-facing edge from the DTP's axis (its edge angle is π/2 + δ)."""
    t = math.fmod(theta_rad, math.pi) % math.pi  # [0, π)
    if pushed_edge(theta_rad) == "long":
        return t - 0.5 * math.pi
    return t - math.pi if t > 0.5 * math.pi else t  # short edge: edge angle = θ − π/2


def edge_geometry(params: ModelParams, edge: str) -> tuple[float, float]:
    """``(lever h, half edge length)`` of the long or short edge (µm)."""
    if edge == "long":
        return params.d1, 0.5 * params.length
    return 0.5 * params.length, params.d1


# ---- the primitives -----------------------------------------------------------------------

def t2_lead(delta_rad: float, beta_rad: float) -> str:
    """The tip that meets a tilted edge first: top if ``δ < β`` else bottom."""
    return "top" if delta_rad < beta_rad else "bottom"


def t2_command(sensed_pose, lead_offset_um: float, nominal: ModelParams, *,
               extra_um: float = 30.0, speed_index: int = FAST, target_x_um=None,
               lead: str | None = None, integrator: str = "fixed") -> PushCommand:
    """The t2 push: the leading tip meets the +x edge at world-y offset ``lead_offset_um``
    from the sensed centre; the push lasts until two-point contact plus ``extra_um``
    (nominal prediction with the simulator's ``integrator``), or, with ``target_x_um``,
    until the predicted final centre x is there (x translation, step 4). The one-pose
    case of :func:`t2_commands`."""
    return t2_commands([sensed_pose], [lead_offset_um], nominal, leads=[lead],
                       extra_um=extra_um, speed_index=speed_index, target_x_um=target_x_um,
                       integrator=integrator)[0]


def t2_commands(sensed_poses, lead_offsets_um, nominal: ModelParams, *, leads=None,
                extra_um: float = 30.0, speed_index: int = FAST, target_x_um=None,
                integrator: str = "fixed", with_ends: bool = False,
                tol_um: float = TARGET_X_TOL_UM):
    """:func:`t2_command` for many sensed poses (one offset and lead, None: the tip that
    meets the edge first, each), the nominal predictions of every round batched
    (:func:`execute_batch`): a full-range probe push (sampled every
    :data:`PROBE_RECORD_UM`) gives the travel to two-point contact and, with
    ``target_x_um``, the travel at which its centre first reaches the target; the x
    translation's push is then corrected by secant steps on the predicted final x (the
    first with the probe's slope there), up to 3 rounds, until within ``tol_um``
    (default :data:`TARGET_X_TOL_UM`) of the target or clipped to the push range.

    :returns: the commands; with ``with_ends``, ``(commands, ends)`` where ``ends[j]`` is
        ``(final pose, jammed)`` of command ``j``'s nominal prediction from its pose (the
        correction round that accepted it, :func:`execute_batch`'s bits), or None where
        no round predicted the command returned (no ``target_x_um``, or still correcting
        after the last round)."""
    poses = np.asarray(sensed_poses, float).reshape(-1, 3)
    n = poses.shape[0]
    tops = _t2_tops(poses, lead_offsets_um, leads, nominal)
    case = nominal_case(nominal)

    def rows(js, pushes):  # the t2 pushes of poses js as command arrays
        return PushCommands(np.full(len(js), int(speed_index), dtype=np.int64), tops[js], pushes,
                            np.zeros(len(js), dtype=np.bool_), np.zeros(len(js)))

    everyone = np.arange(n)
    speed = float(SPEEDS_UM_S[speed_index])

    def probe(js, lengths_um):  # (travel, slope, crossing s) of each pose's probe
        batch = execute_batch(poses[js], rows(js, lengths_um), [case] * len(js), nominal,
                              integrator=integrator, record_um=PROBE_RECORD_UM, records=True)
        return call_kernel(probe_travels, *batch.records,
                           0.0 if target_x_um is None else float(target_x_um),
                           target_x_um is not None, speed, float(extra_um), props.MODE_STICK,
                           *SLOPE_RANGE)

    if integrator == "ode" and target_x_um is not None:
        # a probe cut short: the ODE's steps do not depend on the push's duration but in
        # its last longest step, so its samples up to there are the full probe's, bit for
        # bit; a pose whose crossing is not found before that is probed in full
        lengths = np.clip(poses[:, 0] - target_x_um + PROBE_CUT_EXTRA_UM, 0.0, MAX_PUSH_UM)
        pushes, slopes, crossing = probe(everyone, lengths)
        safe = (lengths >= MAX_PUSH_UM) | (crossing * speed <= lengths - _ODE_LAST_STEP_UM)
        redo = everyone[~safe]
        if redo.size:
            pushes[redo], slopes[redo], _ = probe(redo, np.full(redo.size, MAX_PUSH_UM))
    else:
        pushes, slopes, _ = probe(everyone, np.full(n, MAX_PUSH_UM))
    pushes = _clipped_push(pushes)
    active = everyone if target_x_um is not None else everyone[:0]
    ends = [None] * n
    last_push = np.full(n, np.nan)  # each pose's previous round: push µm, final x µm
    last_x = np.full(n, np.nan)
    for _ in range(3):
        if not active.size:
            break
        push = pushes[active]
        batch = execute_batch(poses[active], rows(active, push), [case] * len(active), nominal,
                              integrator=integrator)
        x_end = batch.final_poses[:, 0]
        done = np.abs(x_end - target_x_um) <= tol_um
        go, k = active[~done], np.flatnonzero(~done)
        with np.errstate(divide="ignore", invalid="ignore"):
            secant = (x_end[k] - last_x[go]) / (push[k] - last_push[go])
        use = ((~np.isnan(last_push[go])) & (last_push[go] != push[k])
               & (SLOPE_RANGE[0] <= secant) & (secant <= SLOPE_RANGE[1]))  # else keep the slope
        slopes[go[use]] = secant[use]
        last_push[go], last_x[go] = push[k], x_end[k]
        pushes[go] = _clipped_push(push[k] - (x_end[k] - target_x_um) / slopes[go])
        moved = pushes[go] != push[k]  # else clipped to the push range: the command stays
        for i in np.concatenate([np.flatnonzero(done), k[~moved]]):
            ends[active[i]] = (batch.final_poses[i].copy(), bool(batch.jammed[i]))
        active = go[moved]
    commands = [make_command(top, push, speed_index)
                for top, push in zip(tops.tolist(), pushes.tolist(), strict=True)]
    return (commands, ends) if with_ends else commands


def _t2_tops(poses: np.ndarray, lead_offsets_um, leads, nominal: ModelParams) -> np.ndarray:
    """The DTP top tip's height of each of :func:`t2_commands`' pushes (its checks, with
    its messages): the lead's offset, the bottom tip's raised by ``d4 cos β``."""
    n = poses.shape[0]
    leads = [None] * n if leads is None else list(leads)
    if len(lead_offsets_um) != n or len(leads) != n:
        raise ValueError(f"t2_commands needs one offset and one lead per pose ({n})")
    tops = np.empty(n)
    for j, (pose, offset, lead) in enumerate(zip(poses, lead_offsets_um, leads, strict=True)):
        lead = lead or t2_lead(edge_tilt(pose[2]), nominal.beta)
        tops[j] = offset if lead == "top" else offset + nominal.d4 * math.cos(nominal.beta)
    bad = np.flatnonzero(~((DTP_HEIGHT_RANGE_UM[0] <= tops) & (tops <= DTP_HEIGHT_RANGE_UM[1])))
    if bad.size:  # make_command's error
        _outside("dtp_height_um", float(tops[bad[0]]), DTP_HEIGHT_RANGE_UM)
    return tops


def _clipped_push(push_um: np.ndarray) -> np.ndarray:
    """:func:`make_command`'s push lengths for an array: clipped to ``[0, MAX_PUSH_UM]``;
    one not finite raises its error."""
    bad = np.flatnonzero(~np.isfinite(push_um))
    if bad.size:
        raise ValueError(f"push_um = {float(push_um[bad[0]])!r} is not finite")
    floored = np.where(push_um < 0.0, 0.0, push_um)  # as max(push, 0.0): −0.0 stays
    return np.where(floored > MAX_PUSH_UM, MAX_PUSH_UM, floored)


def first_two_point_sample(modes: np.ndarray) -> int | None:
    """The first sample of a record's ``modes`` (rows of tip modes, the DTP's two tips
    first) with both DTP tips sticking, two-point contact; None if there is none."""
    both = np.flatnonzero(np.all(modes[:, :2] == props.MODE_STICK, axis=1))
    return int(both[0]) if both.size else None


def _tilt_frame(sensed_pose, phi_rad: float):
    """The tilt in its counter-clockwise frame: ``(θ₀, |φ|)`` with the clockwise case
    mirrored (``θ → π − θ``)."""
    theta0 = 0.5 * math.pi + edge_tilt(sensed_pose[2])
    return (math.pi - theta0 if phi_rad < 0 else theta0), abs(phi_rad)


def tilt_travel_um(sensed_pose, phi_rad: float, nominal: ModelParams, *,
                   pivot_offset_um: float = 300.0) -> float:
    """Probe travel past first contact (µm) of :func:`tilt_command`'s push: the
    closed-form sticking path (Lemma 1) to ``θ₀ + φ``, the target held 0.5° short of the
    path's end (:func:`~meso_gym.planning.properties.sticking_reach`). A start from
    which the path does not turn the right way gets the travel at the path's fastest
    rate, ``|φ| f_d/ρ``, a lower bound."""
    theta0, phi = _tilt_frame(sensed_pose, phi_rad)
    _, end = props.sticking_reach(theta0, pivot_offset_um, nominal)
    target = min(theta0 + phi, end - math.radians(0.5))
    h = nominal.d1
    f_d = nominal.e_theta_um2 / nominal.e_x + h * h + pivot_offset_um ** 2
    fastest = phi * f_d / math.hypot(h, pivot_offset_um)
    if end <= theta0 or target <= theta0:
        return fastest
    return props.sticking_travel_to(theta0, target, pivot_offset_um, nominal)


def tilt_sticks(sensed_pose, phi_rad: float, nominal: ModelParams, *,
                pivot_offset_um: float = 300.0, params=(), sensing_rad: float = 0.0,
                placement_um: float = 0.0) -> bool:
    """Whether :func:`tilt_command`'s push is a one-point sticking rotation by Lemma 1
    (corrected, :func:`~meso_gym.planning.properties.lemma1_holds`) at the nominal
    parameters and at each of ``params``, from the sensed tilt ± ``sensing_rad`` and
    with the contact ± ``placement_um`` along the edge."""
    theta0, _ = _tilt_frame(sensed_pose, phi_rad)
    travel = tilt_travel_um(sensed_pose, phi_rad, nominal, pivot_offset_um=pivot_offset_um)
    for p in (nominal, *params):
        for dt in {0.0, -sensing_rad, sensing_rad}:
            for dd in {0.0, -placement_um, placement_um}:
                if not props.lemma1_holds(theta0 + dt, pivot_offset_um + dd, travel, p):
                    return False
    return True


def tilt_command(sensed_pose, phi_rad: float, nominal: ModelParams, *,
                 pivot_offset_um: float = 300.0, speed_index: int = FAST) -> PushCommand:
    """One-point sticking rotation by ``φ`` (signed, CCW > 0) of a part near π/2.

    Clockwise (``φ < 0``): the top tip pushes ``pivot_offset_um`` below the centre, the
    bottom tip ``d4`` lower is below the part's end. Counter-clockwise: the bottom tip
    pushes ``pivot_offset_um`` above the centre and the top tip clears the part's top.
    The travel comes from the closed-form sticking path (Lemma 1,
    :func:`tilt_travel_um`); whether the push really sticks is :func:`tilt_sticks`.
    """
    if phi_rad < 0:
        height = -pivot_offset_um
    else:
        height = pivot_offset_um + nominal.d4 * math.cos(nominal.beta)
    travel = tilt_travel_um(sensed_pose, phi_rad, nominal, pivot_offset_um=pivot_offset_um)
    return make_command(height, PROBE_STANDOFF_UM + travel, speed_index)


def rotation_separation(uset) -> float:
    """The tips' vertical separation for the rotation: the corrected existence bound
    ``d_w √(1 + μ_max²)`` plus both probes' placement errors and 2 µm (eq. 6 corrected)."""
    mu_max = uset.param_bounds.get("mu", (uset.nominal.mu, uset.nominal.mu))[1]
    bound = props.existence_separation(uset.nominal.replace(mu=mu_max))
    return bound + 2.0 * uset.actuation_um + 2.0


ROTATION_OFFSET_LOW_UM = -100.0
"""The lowest offset of the rotation set-up: it keeps the DTP's top tip above the part's
rising top corner (µm)."""
HEIGHT_MARGIN_UM = 1.0
"""Margin kept inside the environment's ±1200 µm height range (µm)."""


def rotation_offset_range(dv_um: float, nominal: ModelParams) -> tuple[float, float]:
    """Offsets of :func:`rotation_command` that keep the DTP's top tip, at ``offset +
    d_v/2 + d4 cos β``, inside the environment's height range (high end) and above the
    part's rising top corner (:data:`ROTATION_OFFSET_LOW_UM`) (µm): ``(-100, 148.2)`` at
    the paper set's ``d_v = 901.6``, ``(-100, 138.8)`` at ``2x``'s 920.4."""
    high = (DTP_HEIGHT_RANGE_UM[1] - HEIGHT_MARGIN_UM - 0.5 * dv_um
            - nominal.d4 * math.cos(nominal.beta))
    return ROTATION_OFFSET_LOW_UM, high


def rotation_command(offset_um: float, dv_um: float, nominal: ModelParams,
                     push_um: float = 1900.0, speed_index: int = FAST) -> PushCommand:
    """The robust rotation (Fig. 5 left), ``offset_um`` above the paper's centred set-up:
    STP at ``offset − d_v/2``, DTP bottom tip at ``offset + d_v/2``."""
    top = offset_um + 0.5 * dv_um + nominal.d4 * math.cos(nominal.beta)
    return make_command(top, push_um, speed_index, stp_height_um=offset_um - 0.5 * dv_um)


def y_shift_estimate(l_ab_um: float, phi_rad: float) -> float:
    """The y translation's nominal net displacement ``l_AB (1 − cos φ)`` (IV-E, item 2)."""
    return l_ab_um * (1.0 - math.cos(phi_rad))


def y_error_bound(l_ab_um: float, phi_rad: float, s_p: float, c_p: float, s_theta: float):
    """The paper's step-1 error bound ``d_v^u = max{d_e1, d_e2}`` (IV-E, step 1)."""
    nominal = y_shift_estimate(l_ab_um, phi_rad)
    d1 = abs(nominal - (l_ab_um - 2 * s_p - 2 * c_p) * (1 - math.cos(phi_rad - 2 * s_theta)))
    d2 = abs(nominal - (l_ab_um + 2 * s_p + 2 * c_p) * (1 - math.cos(phi_rad + 2 * s_theta)))
    return max(d1, d2)


def step4_bounds(params: ModelParams, beta_max: float, c_p: float, d3_um=None):
    """Step 4's tolerance conditions (IV-E): ``r_max (cos(γ_max − β_max) − cos γ_max) +
    2 c_p`` (x) and ``r_max sin β_max + 2 c_p`` (y), ``γ_max = atan(d1/d3)``,
    ``r_max = √(d1² + d3²)``; returns ``(x_bound, y_bound)`` in µm."""
    d3 = 0.5 * params.length if d3_um is None else d3_um
    gamma = math.atan2(params.d1, d3)
    r = math.hypot(params.d1, d3)
    return (r * (math.cos(gamma - beta_max) - math.cos(gamma)) + 2 * c_p,
            r * math.sin(beta_max) + 2 * c_p)
