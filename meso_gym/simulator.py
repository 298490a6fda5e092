"""One push of the probes against the part: the pure simulator core.

:func:`simulate_push` is the single entry point that the environment, the planner and
system identification call. It validates its input, runs the compiled time-stepper of
:mod:`meso_gym._kernel` and returns a :class:`PushResult`, a small record of the whole
trajectory that later code reads without re-simulating.

Probe arrangements (``arrangement``):

``"dtp"``
    The dual-tip probe pushes; ``pusher_um`` is its top tip, the bottom tip is
    ``d4`` below it on a line tilted by ``β`` (:func:`meso_gym.model.dtp_tips`).
``"stp"``
    The single-tip probe pushes; ``pusher_um`` is its tip (the paper's system
    identification and its STP-versus-DTP comparison push with it).
``"dtp+stp"``
    The DTP pushes while the STP, at ``stp_um``, is held still (the robust rotation).

Tip slots in the result are always ``0`` = DTP top tip (or the pushing STP),
``1`` = DTP bottom tip, ``2`` = the still STP.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from meso_gym import _batch, _kernel
from meso_gym.model import ModelParams, dtp_bottom_offset_um, dtp_tips

ARRANGEMENTS = ("dtp", "stp", "dtp+stp")
"""Probe arrangements :func:`simulate_push` knows."""
SOLVERS = {"modes": _kernel.SOLVER_MODES, "lemke": _kernel.SOLVER_LEMKE}
"""Step solvers: the fast contact-mode solver and the reference Lemke solver."""
INTEGRATORS = {"fixed": _batch.INTEGRATOR_FIXED, "ode": _batch.INTEGRATOR_ODE}
"""Push integrators: ``"fixed"``, first-order LCP steps of ``step_um``
(:func:`meso_gym._kernel.push_kernel`, the default and the env's), and ``"ode"``, each
contact mode's ODE integrated by Dormand–Prince 5(4) between mode events located by root
finding (:func:`meso_gym._ode_kernel.push_kernel_ode`): 3–8× faster and closer to a fine
reference (``results/benchmark_ode.md``)."""

DEFAULT_STEP_UM = 2.0
"""Default probe travel per time step (µm); halving it moves a 1000 µm push's final
pose by well under 1 µm and 0.05° (``scripts/benchmark_push.py`` measures it)."""
DEFAULT_RECORD_UM = 25.0
"""Default probe travel between stored samples (µm); mode changes are always stored."""

MODE_NAMES = {_kernel.MODE_NONE: "none", _kernel.MODE_STICK: "stick", _kernel.MODE_SLIDE: "slide"}
TIP_NAMES = ("dtp_top", "dtp_bottom", "stp")


@dataclass(frozen=True)
class Jam:
    """Where a push stopped because the rigid model has no solution.

    :param time_s: time into the push (s).
    :param pose: part pose ``(x µm, y µm, θ rad)`` at the jam.
    :param tips_um: tip positions (µm), shape (3, 2), NaN for absent tips.
    """

    time_s: float
    pose: np.ndarray
    tips_um: np.ndarray


@dataclass(frozen=True)
class PushResult:
    """The trajectory of one push, sampled at the start, at every contact-mode change,
    at the instant each tip lands, at least every ``record_um`` of probe travel while a
    tip is near the part (a flight with no tip in reach is one sample: the part is still
    and the tips move in straight lines), and at the end.

    :param times_s: sample times (s), shape (n,).
    :param poses: part poses ``(x µm, y µm, θ rad)``, shape (n, 3); θ is continuous.
    :param velocities: part velocity over the step ending at each sample
        ``(µm/s, µm/s, rad/s)``, shape (n, 3); sample 0 holds the first step's.
    :param modes: contact mode of each tip slot, shape (n, 3), codes in
        :data:`MODE_NAMES` (0 none, 1 stick, 2 slide).
    :param normal_force_uN: normal contact force ``λ_n`` on the part (µN), shape (n, 3).
    :param tangential_force_uN: tangential force ``λ_t`` (µN) along ``t = (−n_y, n_x)``.
    :param normals: contact normal (into the part) of each touching tip, shape (n, 3, 2).
    :param tips0_um: tip positions at t = 0 (µm), shape (3, 2), NaN where absent.
    :param tip_velocity_um_s: tip velocities (µm/s), shape (3, 2).
    :param jam: where the push jammed, or ``None`` if it ran to its end.
    :param n_steps: time steps taken.
    :param max_penetration_um: deepest tip penetration seen after any step (µm).
    :param step_um: probe travel per time step (µm).
    :param lemke_fallback_steps: with ``solver="lemke"``, steps where Lemke ended on a ray
        and the complete mode search answered instead (0 for a pure-Lemke run).
    :param max_normal_force_uN: the largest normal force of any tip during the push, in
        the unit of ``normal_force_uN`` (``e_x`` × µm/s), over every step the kernel took
        (recorded or not: the fixed-step kernel's every step, the ODE kernel's segment
        ends), so at least the record's largest; None where the engine does not report
        it (the pymunk backend).
    """

    times_s: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray
    modes: np.ndarray
    normal_force_uN: np.ndarray
    tangential_force_uN: np.ndarray
    normals: np.ndarray
    tips0_um: np.ndarray
    tip_velocity_um_s: np.ndarray
    params: ModelParams
    arrangement: str
    jam: Jam | None = None
    n_steps: int = 0
    max_penetration_um: float = 0.0
    step_um: float = DEFAULT_STEP_UM
    lemke_fallback_steps: int = 0
    max_normal_force_uN: float | None = None

    @property
    def jammed(self) -> bool:
        """Whether the push stopped early on a jam."""
        return self.jam is not None

    @property
    def final_pose(self) -> np.ndarray:
        """The part's pose at the end of the push (or at the jam)."""
        return self.poses[-1]

    @property
    def duration_s(self) -> float:
        """Time actually pushed (s): the requested duration, or less after a jam."""
        return float(self.times_s[-1])

    @property
    def tip_positions_um(self) -> np.ndarray:
        """Tip positions at each sample (µm), shape (n, 3, 2), NaN where absent."""
        return self.tips0_um[None] + self.times_s[:, None, None] * self.tip_velocity_um_s[None]

    @property
    def modes_seen(self) -> set[str]:
        """Names of the contact modes that occurred (``"stick"``, ``"slide"``, ...)."""
        return {MODE_NAMES[int(m)] for m in np.unique(self.modes)}

    @property
    def nbytes(self) -> int:
        """Memory held by the trajectory arrays (bytes)."""
        arrays = (self.times_s, self.poses, self.velocities, self.modes, self.normal_force_uN,
                  self.tangential_force_uN, self.normals, self.tips0_um, self.tip_velocity_um_s)
        return int(sum(a.nbytes for a in arrays))

    def contact_force_vectors_uN(self) -> np.ndarray:
        """World-frame force of each tip on the part (µN), shape (n, 3, 2)."""
        n = self.normals
        t = np.stack([-n[..., 1], n[..., 0]], axis=-1)
        return self.normal_force_uN[..., None] * n + self.tangential_force_uN[..., None] * t


def _as_point(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"{name} must be an (x, y) point in µm, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def probe_tips(pusher_um, params: ModelParams, arrangement: str, stp_um, direction,
               speed_um_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tips of a push, checked: ``(tips (3, 2) µm, zeros where absent; present (3,);
    velocities (3, 2) µm/s)`` in the slots of :data:`TIP_NAMES` (the still STP's
    velocity is 0).

    :raises ValueError: a non-point probe, a zero direction, or ``stp_um`` missing for
        (or given without) ``"dtp+stp"``.
    """
    hx, hy = (float(v) for v in direction)
    norm = math.hypot(hx, hy)
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError(f"direction must be a non-zero (x, y) vector, got {direction!r}")
    pusher = _as_point(pusher_um, "pusher_um")
    tips = np.zeros((3, 2))
    present = np.zeros(3, dtype=np.bool_)
    velocity = np.zeros((3, 2))
    if arrangement == "stp":
        tips[0] = pusher
        present[0] = True
    else:
        tips[:2] = dtp_tips(pusher, params)
        present[:2] = True
    velocity[present] = (speed_um_s * hx / norm, speed_um_s * hy / norm)
    if arrangement == "dtp+stp":
        if stp_um is None:
            raise ValueError("arrangement 'dtp+stp' needs stp_um, the still probe's tip")
        tips[2] = _as_point(stp_um, "stp_um")
        present[2] = True
    elif stp_um is not None:
        raise ValueError(f"stp_um is only used with arrangement 'dtp+stp', not {arrangement!r}")
    return tips, present, velocity


def simulate_push(
    pose,
    params: ModelParams,
    pusher_um,
    *,
    speed_um_s: float,
    duration_s: float,
    arrangement: str = "dtp",
    stp_um=None,
    direction=(-1.0, 0.0),
    step_um: float = DEFAULT_STEP_UM,
    record_um: float = DEFAULT_RECORD_UM,
    solver: str = "modes",
    integrator: str = "fixed",
) -> PushResult:
    """Push the part from ``pose`` and return the whole trajectory.

    :param pose: initial part pose ``(x µm, y µm, θ rad)``.
    :param params: the model's parameters.
    :param pusher_um: start of the pushing probe: the DTP's top tip, or the STP's tip.
    :param speed_um_s: probe speed ``|v_p|`` (µm/s), > 0.
    :param duration_s: push duration ``p_t`` (s), ≥ 0.
    :param arrangement: one of :data:`ARRANGEMENTS`.
    :param stp_um: the still STP's tip for ``"dtp+stp"``.
    :param direction: unit push direction in the world; the paper pushes along −x.
    :param step_um: probe travel per time step (µm).
    :param record_um: probe travel between stored samples (µm).
    :param solver: ``"modes"`` (fast) or ``"lemke"`` (reference).
    :param integrator: ``"fixed"`` or ``"ode"`` (:data:`INTEGRATORS`).
    :raises ValueError: on non-finite or out-of-range input, an unknown arrangement,
        solver or integrator, or a tip that starts inside the part.
    """
    q0 = np.array(pose, dtype=float)
    if q0.shape != (3,) or not (math.isfinite(q0[0]) and math.isfinite(q0[1]) and math.isfinite(q0[2])):
        raise ValueError(f"pose must be a finite (x µm, y µm, θ rad) triple, got {pose!r}")
    if not isinstance(params, ModelParams):
        raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
    if arrangement not in ARRANGEMENTS:
        raise ValueError(f"unknown probe arrangement {arrangement!r}; expected one of {ARRANGEMENTS}")
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; expected one of {tuple(SOLVERS)}")
    _check_integrator(integrator)
    for name, value in (("speed_um_s", speed_um_s), ("duration_s", duration_s),
                        ("step_um", step_um), ("record_um", record_um)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    if speed_um_s <= 0.0:
        raise ValueError(f"speed_um_s must be > 0, got {speed_um_s}")
    if duration_s < 0.0:
        raise ValueError(f"duration_s must be >= 0, got {duration_s}")
    if step_um <= 0.0 or record_um <= 0.0:
        raise ValueError(f"step_um and record_um must be > 0, got {step_um}, {record_um}")
    hx, hy = (float(v) for v in direction)
    tips, present, velocity = probe_tips(pusher_um, params, arrangement, stp_um, (hx, hy),
                                         speed_um_s)

    half_l, half_w = 0.5 * params.length, 0.5 * params.width
    kernel = _batch.push_kernel_ode if integrator == "ode" else _kernel.push_kernel
    out = call_kernel(
        kernel, q0, tips, present, velocity, float(duration_s), float(step_um),
        float(record_um), float(params.mu), params.e_x / params.e_theta_um2, half_l, half_w,
        SOLVERS[solver],
    )
    if out[8] == _kernel.STATUS_BAD_START:
        for slot in np.flatnonzero(present):
            gap = _kernel._contact(q0[0], q0[1], q0[2], tips[slot, 0], tips[slot, 1], half_l, half_w)[0]
            if gap < -_kernel.START_TOLERANCE_UM:
                raise ValueError(f"tip {TIP_NAMES[slot]} at {tips[slot].tolist()} µm starts "
                                 f"{-gap:.3g} µm inside the part")
    tips0 = np.where(present[:, None], tips, np.nan)
    n_rec, t, q, qdot, modes, pn, pt, normals, status, n_steps, max_pen, fallbacks, _, max_force = out
    jam = None
    if status == _kernel.STATUS_JAMMED:
        jam = Jam(time_s=float(t[-1]), pose=q[-1].copy(),
                  tips_um=tips0 + t[-1] * velocity)
    return PushResult(
        times_s=t, poses=q, velocities=qdot, modes=modes,
        normal_force_uN=pn * params.e_x, tangential_force_uN=pt * params.e_x, normals=normals,
        tips0_um=tips0, tip_velocity_um_s=velocity, params=params, arrangement=arrangement,
        jam=jam, n_steps=int(n_steps), max_penetration_um=float(max_pen), step_um=float(step_um),
        lemke_fallback_steps=int(fallbacks), max_normal_force_uN=float(max_force) * params.e_x,
    )


PARALLEL_MIN_PUSHES = 4
"""Batches of at least this many pushes run on all cores by default (:func:`simulate_pushes`,
the vector envs' step). The threads share a batch push by push
(:func:`meso_gym._batch.push_batch`), and from 4 up that pays: the training set-up's
vector env alone (the goal-frame codec, actions drawn with PPO's initial spread, 2
threads, best of 3 at 12c939e) stepped 4 sub-envs in 32.6 µs per frame with threads
against 39.8 serial, 8 in 23.9 against 34.8, and 2 in 48.8 against 48.3; with
``integrator="ode"`` 21.5 against 23.4 (4), 15.0 against 18.9 (8) and 32.7 against 31.3
(2). A process that shares the cores with others (parallel training runs, a benchmark's
workers) should limit numba to one thread (``numba.set_num_threads(1)``, or
``NUMBA_NUM_THREADS=1`` before numba is imported), as the benchmark's and the planner
evaluation's workers do: with one thread the default is the serial kernel
(:func:`use_threads`)."""


def use_threads(n: int, min_pushes: int = PARALLEL_MIN_PUSHES) -> bool:
    """Whether a batch of ``n`` pushes runs on numba's threads by default: at least
    ``min_pushes`` pushes (default :data:`PARALLEL_MIN_PUSHES`) and more than one thread
    allowed (``numba.get_num_threads()``). The pushes are the same either way, bit for
    bit."""
    return n >= min_pushes and numba.get_num_threads() > 1


@dataclass(frozen=True)
class PushBatch:
    """The outcomes of ``N`` pushes simulated in one call (:func:`simulate_pushes`).

    :param final_poses: part pose at the end of each push, or at its jam ``(x µm, y µm,
        θ rad)``, shape (N, 3).
    :param jammed: whether each push stopped early on a jam, shape (N,).
    :param duration_s: time actually pushed (s), shape (N,).
    :param n_steps: time steps taken, shape (N,).
    :param max_penetration_um: deepest tip penetration after any step (µm), shape (N,).
    :param modes_seen_mask: bit ``3 i + m`` set when tip slot ``i`` (:data:`TIP_NAMES`)
        was in mode ``m`` (:data:`MODE_NAMES`) during the push, shape (N,).
    :param max_normal_force_uN: each push's largest tip normal force
        (:attr:`PushResult.max_normal_force_uN`), shape (N,); None from
        :func:`simulate_rows`, whose parameter rows do not carry ``e_x``.
    :param results: each push's whole :class:`PushResult` when asked for
        (``trajectories=True``), else None.
    :param records: with ``records=True``, the kernel's records ``(times s, poses,
        modes, offsets, counts)`` behind :meth:`record`, else None.
    """

    final_poses: np.ndarray
    jammed: np.ndarray
    duration_s: np.ndarray
    n_steps: np.ndarray
    max_penetration_um: np.ndarray
    modes_seen_mask: np.ndarray
    results: list[PushResult] | None = None
    records: tuple | None = None
    max_normal_force_uN: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.final_poses)

    def record(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(times_s, poses, modes)`` of push ``index``'s record, the arrays of its
        :class:`PushResult` (the same values; read-only views, nothing else built), for a
        batch simulated with ``records=True``."""
        if self.records is None:
            raise ValueError("this batch kept no records: simulate it with records=True")
        rec_t, rec_q, rec_modes, offsets, n_rec = self.records
        rows = slice(offsets[index], offsets[index] + n_rec[index])
        return rec_t[rows], rec_q[rows], rec_modes[rows]

    def modes_seen(self, index: int) -> set[str]:
        """Names of the contact modes push ``index`` went through, as
        :attr:`PushResult.modes_seen`."""
        return modes_from_mask(int(self.modes_seen_mask[index]))


def modes_from_mask(mask: int) -> set[str]:
    """The mode names (:data:`MODE_NAMES`) of a ``modes_seen`` bit mask (any tip)."""
    return {name for code, name in MODE_NAMES.items()
            if any(mask >> (3 * slot + code) & 1 for slot in range(3))}


ARRANGEMENT_CODES = {"dtp": _batch.ARRANGEMENT_DTP, "dtp+stp": _batch.ARRANGEMENT_DTP_STP,
                      "stp": _batch.ARRANGEMENT_STP}


@functools.lru_cache(maxsize=4096)
def param_row(params: ModelParams) -> tuple[float, ...]:
    """What the batched kernel reads of one push's parameters: ``(μ, e_x/e_θ (1/µm²),
    L/2 µm, W/2 µm, the DTP's bottom tip offset x, y µm)``. The offset comes from
    :func:`~meso_gym.model.dtp_bottom_offset_um` (``math.sin``/``cos``, the same bits as
    :func:`simulate_push`; numpy's vector sine may differ by an ulp)."""
    return (params.mu, params.e_x / params.e_theta_um2, 0.5 * params.length, 0.5 * params.width,
            *dtp_bottom_offset_um(params))


def _per_push(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or one per push, shape ({n},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def simulate_pushes(
    poses,
    params,
    pushers_um,
    *,
    speed_um_s,
    duration_s,
    arrangement="dtp",
    stp_um=None,
    direction=(-1.0, 0.0),
    step_um: float = DEFAULT_STEP_UM,
    record_um: float = DEFAULT_RECORD_UM,
    solver: str = "modes",
    trajectories: bool = False,
    records: bool = False,
    parallel: bool | None = None,
    integrator: str = "fixed",
) -> PushBatch:
    """``N`` pushes in one compiled call, in parallel over the cores: push ``j`` is
    exactly ``simulate_push(poses[j], params[j], pushers_um[j], ...)`` (the same
    kernel, bit for bit), without the per-call Python cost.

    :param poses: initial part poses ``(x µm, y µm, θ rad)``, shape (N, 3).
    :param params: one :class:`ModelParams` for every push, or a sequence of N.
    :param pushers_um: each pushing probe's start (µm), shape (N, 2); see
        :func:`simulate_push`.
    :param speed_um_s: probe speed (µm/s), > 0: a number or shape (N,).
    :param duration_s: push duration (s), ≥ 0: a number or shape (N,).
    :param arrangement: one of :data:`ARRANGEMENTS`, or one per push.
    :param stp_um: the still STP's tip (µm), shape (N, 2), for the pushes with
        ``"dtp+stp"`` (rows of the others are ignored and may be NaN).
    :param direction: unit push direction, shape (2,) or (N, 2).
    :param trajectories: also return every push's whole :class:`PushResult`.
    :param records: keep the records without building a :class:`PushResult` per push
        (read them with :meth:`PushBatch.record`; the same samples as ``trajectories``,
        for callers that need only times, poses and modes).
    :param parallel: spread the pushes over the cores (numba threads); None: when
        :func:`use_threads` says so (at least :data:`PARALLEL_MIN_PUSHES` of them and
        more than one numba thread). Threads only contend in a process that shares the
        cores with others (a benchmark's workers): limit numba to one thread there.
    :param integrator: ``"fixed"`` or ``"ode"`` (:data:`INTEGRATORS`).
    :raises ValueError: as :func:`simulate_push`, naming the push.
    """
    q0 = np.array(poses, dtype=float)
    if q0.ndim != 2 or q0.shape[1] != 3 or not np.isfinite(q0).all():
        raise ValueError(f"poses must be finite (x µm, y µm, θ rad) rows, shape (N, 3), got "
                         f"shape {q0.shape}" if q0.ndim != 2 or q0.shape[1] != 3 else
                         "poses must be finite")
    n = q0.shape[0]
    plist = [params] * n if isinstance(params, ModelParams) else list(params)
    if len(plist) != n or not all(isinstance(p, ModelParams) for p in plist):
        raise ValueError(f"params must be a ModelParams or {n} of them")
    pushers = np.array(pushers_um, dtype=float)
    if pushers.shape != (n, 2) or not np.isfinite(pushers).all():
        raise ValueError(f"pushers_um must be finite, shape ({n}, 2), got shape {pushers.shape}")
    arrangements = [arrangement] * n if isinstance(arrangement, str) else list(arrangement)
    if len(arrangements) != n:
        raise ValueError(f"arrangement must be a name or {n} of them, got {len(arrangements)}")
    for a in set(arrangements):
        if a not in ARRANGEMENTS:
            raise ValueError(f"unknown probe arrangement {a!r}; expected one of {ARRANGEMENTS}")
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; expected one of {tuple(SOLVERS)}")
    _check_integrator(integrator)
    speed = _per_push(speed_um_s, n, "speed_um_s")
    duration = _per_push(duration_s, n, "duration_s")
    if (speed <= 0.0).any():
        raise ValueError(f"speed_um_s must be > 0 (push {int(np.argmax(speed <= 0.0))})")
    if (duration < 0.0).any():
        raise ValueError(f"duration_s must be >= 0 (push {int(np.argmax(duration < 0.0))})")
    for name, value in (("step_um", step_um), ("record_um", record_um)):
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"{name} must be finite and > 0, got {value}")
    dirs = np.array(direction, dtype=float)
    if dirs.shape != (2,) and dirs.shape != (n, 2):
        raise ValueError(f"direction must be shape (2,) or ({n}, 2), got {dirs.shape}")
    dirs_x, dirs_y = dirs[..., 0], dirs[..., 1]  # one direction for all, or one per push
    norm = np.hypot(dirs_x, dirs_y)
    if not (np.isfinite(norm) & (norm > 0.0)).all():
        raise ValueError("direction must be a non-zero (x, y) vector for every push")
    codes = np.array([ARRANGEMENT_CODES[a] for a in arrangements], dtype=np.int64)
    use_stp = codes == _batch.ARRANGEMENT_DTP_STP
    stp = np.zeros((n, 2))
    if use_stp.any():
        if stp_um is None:
            raise ValueError("arrangement 'dtp+stp' needs stp_um, the still probe's tips")
        stp = np.array(stp_um, dtype=float)
        if stp.shape != (n, 2) or not np.isfinite(stp[use_stp]).all():
            raise ValueError(f"stp_um must be finite for the 'dtp+stp' pushes, shape ({n}, 2)")

    distinct = {id(p): p for p in plist}  # a batch shares a few params objects: hash each once
    row_of = {key: param_row(p) for key, p in distinct.items()}
    rows = np.array([row_of[id(p)] for p in plist])  # (n, 6)
    out, tips, present, velocity, offsets = _push_arrays(
        q0, rows, pushers, codes, stp, speed, duration, dirs_x, dirs_y, norm, step_um, record_um,
        SOLVERS[solver], INTEGRATORS[integrator], parallel, trajectories or records)
    results = None
    e_x = np.array([p.e_x for p in plist])
    max_force = out[14] * e_x
    if trajectories:
        jammed = out[1] == _kernel.STATUS_JAMMED
        n_steps, max_pen, n_rec = out[3], out[4], out[6]
        rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal = out[7:14]
        max_force_list = max_force.tolist()
        results = []
        for j in range(n):
            rows = slice(offsets[j], offsets[j] + n_rec[j])
            tips0 = np.where(present[j, :, None], tips[j], np.nan)
            t, q = rec_t[rows].copy(), rec_q[rows].copy()
            jam = (Jam(time_s=float(t[-1]), pose=q[-1].copy(), tips_um=tips0 + t[-1] * velocity[j])
                   if jammed[j] else None)
            p = plist[j]
            results.append(PushResult(
                times_s=t, poses=q, velocities=rec_qdot[rows].copy(), modes=rec_modes[rows].copy(),
                normal_force_uN=rec_pn[rows] * p.e_x, tangential_force_uN=rec_pt[rows] * p.e_x,
                normals=rec_normal[rows].copy(), tips0_um=tips0, tip_velocity_um_s=velocity[j].copy(),
                params=p, arrangement=arrangements[j], jam=jam, n_steps=int(n_steps[j]),
                max_penetration_um=float(max_pen[j]), step_um=float(step_um),
                max_normal_force_uN=max_force_list[j]))
    return _push_batch(out, offsets, records, results, max_force)


def simulate_rows(poses, param_rows, pushers_um, codes, stp_um, speed_um_s, duration_s, *,
                  step_um: float = DEFAULT_STEP_UM, record_um: float = DEFAULT_RECORD_UM,
                  records: bool = False, parallel: bool | None = None,
                  integrator: str = "fixed") -> PushBatch:
    """:func:`simulate_pushes` along −x with the ``"modes"`` solver for inputs already
    built and checked as arrays (the planner's batched prediction,
    :func:`meso_gym.planning.primitives.execute_batch`): no per-push Python, the same
    kernel and the same bits.

    :param poses: initial part poses ``(x µm, y µm, θ rad)``, finite, shape (N, 3).
    :param param_rows: each push's parameters as the kernel reads them (the rows of
        :func:`param_row`: μ, e_x/e_θ (1/µm²), L/2, W/2, the DTP bottom tip's offset, µm),
        shape (N, 6).
    :param pushers_um: the pushing probe's start (µm), finite, shape (N, 2).
    :param codes: each push's arrangement code (``ARRANGEMENT_CODES``), int64, shape (N,).
    :param stp_um: the still STP's tip (µm), shape (N, 2) (rows without the STP ignored).
    :param speed_um_s: probe speeds (µm/s), > 0, shape (N,); ``duration_s`` (s), ≥ 0.
    """
    q0 = np.ascontiguousarray(poses, dtype=float)
    out, _, _, _, offsets = _push_arrays(
        q0, np.ascontiguousarray(param_rows, dtype=float), np.ascontiguousarray(pushers_um, dtype=float),
        codes, np.ascontiguousarray(stp_um, dtype=float), speed_um_s, duration_s, _MINUS_X[0],
        _MINUS_X[1], _MINUS_X_NORM, step_um, record_um, _kernel.SOLVER_MODES,
        INTEGRATORS[integrator], parallel, records)
    return _push_batch(out, offsets, records, None, None)


_MINUS_X = np.array((-1.0, 0.0))
_MINUS_X_NORM = np.hypot(_MINUS_X[0], _MINUS_X[1])
"""The default push direction of :func:`simulate_pushes` and its norm, as it computes them."""


def _push_arrays(q0, rows, pushers, codes, stp, speed, duration, dirs_x, dirs_y, norm, step_um,
                 record_um, solver_code, integrator_code, parallel, keep_records):
    """The compiled pushes of :func:`simulate_pushes` and :func:`simulate_rows`, with the
    records' row offsets (room for every push's records when ``keep_records``).

    The tips are placed (:func:`meso_gym._batch.tips_batch`), then pushed
    (:func:`run_tip_batch`); a push whose tip starts inside the part raises
    ``ValueError`` naming it.

    :returns: ``(the kernel's outputs, tips, present, velocity, offsets)``.
    """
    n = q0.shape[0]
    offsets = np.zeros(n + 1, dtype=np.int64)
    if keep_records:
        travel = speed * duration
        steps = np.where(travel > 0.0, np.maximum(1, np.ceil(travel / step_um - 1e-9)), 0)
        offsets[1:] = np.cumsum(2 * steps.astype(np.int64) + 10)
    unit = np.empty((n, 2))
    unit[:, 0] = speed * dirs_x / norm
    unit[:, 1] = speed * dirs_y / norm
    tips, present, velocity = _batch.tips_batch(pushers, np.ascontiguousarray(rows[:, 4:6]), codes,
                                                stp, unit)
    out = run_tip_batch(q0, rows, tips, present, velocity, duration, step_um, record_um, solver_code,
                        offsets, integrator_code, parallel)
    return out, tips, present, velocity, offsets


def _push_batch(out, offsets, records: bool, results, max_force) -> PushBatch:
    """The :class:`PushBatch` of the kernel's outputs (the records kept, read-only, with
    ``records``)."""
    final_q, status, elapsed, n_steps, max_pen, seen, n_rec = out[:7]
    kept = None
    if records:
        rec_t, rec_q, rec_modes = out[7], out[8], out[10]
        for arr in (rec_t, rec_q, rec_modes):
            arr.flags.writeable = False
        kept = (rec_t, rec_q, rec_modes, offsets, n_rec)
    return PushBatch(final_poses=final_q, jammed=status == _kernel.STATUS_JAMMED,
                     duration_s=elapsed, n_steps=n_steps, max_penetration_um=max_pen,
                     modes_seen_mask=seen, results=results, records=kept, max_normal_force_uN=max_force)


def run_tip_batch(q0, rows, tips, present, velocity, duration, step_um, record_um, solver_code,
                  offsets, integrator_code, parallel):
    """The compiled pushes of checked tips (:func:`meso_gym._batch.tips_batch`'s arrays),
    on all cores when ``parallel`` is None and :func:`use_threads` says so; a push
    whose tip starts inside the part raises ``ValueError`` naming it.

    :returns: the kernel's outputs (``final poses, status, time pushed, steps, deepest
        penetration, modes seen, records, ...``).
    """
    n = q0.shape[0]
    mu, inv_rho2, half_l, half_w = (np.ascontiguousarray(rows[:, k]) for k in range(4))
    if parallel is None:
        parallel = use_threads(n)
    kernel = _batch.push_batch if parallel else _batch.push_batch_serial
    out = call_kernel(kernel, q0, tips, present, velocity, duration, float(step_um),
                      float(record_um), mu, inv_rho2, half_l, half_w, solver_code, offsets,
                      integrator_code)
    status = out[1]
    for j in np.flatnonzero(status == _kernel.STATUS_BAD_START):  # nothing ran for it
        for slot in np.flatnonzero(present[j]):
            gap = _kernel._contact(q0[j, 0], q0[j, 1], q0[j, 2], tips[j, slot, 0], tips[j, slot, 1],
                                   half_l[j], half_w[j])[0]
            if gap < -_kernel.START_TOLERANCE_UM:
                raise ValueError(f"push {j}: tip {TIP_NAMES[slot]} at {tips[j, slot].tolist()} µm "
                                 f"starts {-gap:.3g} µm inside the part")
    return out


def _check_integrator(integrator: str) -> None:
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; expected one of {tuple(INTEGRATORS)}")


def call_kernel(kernel, *args):
    """Run a compiled kernel; an interrupt (Ctrl-C, SIGTERM as KeyboardInterrupt) raised
    while it ran surfaces as numba's SystemError, and is handed on as it was."""
    try:
        return kernel(*args)
    except Exception as exc:
        cause, depth = exc.__context__, 0  # numba may nest it in errors of its own helpers
        while cause is not None and depth < 20:
            if isinstance(cause, KeyboardInterrupt):
                raise cause from None
            cause, depth = cause.__context__, depth + 1
        raise


def step_lcp(pose, params: ModelParams, tips_um, tip_steps_um, compliance: float = 0.0):
    """The LCP of one time step in its standard form, built in plain numpy.

    This is the textbook construction (``z = (p_n, p_t⁺, p_t⁻, σ)`` per contact, impulses
    scaled by ``1/e_x``, in µm), written independently of the compiled stepper so that
    tests can check the stepper's steps against it with a second solver.

    :param pose: part pose ``(x µm, y µm, θ rad)``.
    :param tips_um: tip positions (µm), shape (k, 2); all are treated as contacts.
    :param tip_steps_um: each tip's displacement over the step (µm), shape (k, 2).
    :param compliance: relative compliance added to the Delassus diagonal.
    :returns: ``(M, q, W)`` with ``W`` (3, 2k) the wrenches of ``(p_n, p_t)`` so that the
        part's displacement is ``diag(1, 1, e_x/e_θ) @ W @ (p_n, p_t)``.
    """
    x, y, th = (float(v) for v in pose)
    tips = np.atleast_2d(np.asarray(tips_um, dtype=float))
    steps = np.atleast_2d(np.asarray(tip_steps_um, dtype=float))
    k = tips.shape[0]
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    half = np.array([0.5 * params.length, 0.5 * params.width])
    wn, wt, gaps, dn, dt = [], [], [], [], []
    for tip, step in zip(tips, steps, strict=True):
        local = rot.T @ (tip - np.array([x, y]))
        closest = np.clip(local, -half, half)
        if np.any(local != closest):
            gap = float(np.linalg.norm(local - closest))
            outward = (local - closest) / gap
        else:  # inside: nearest face
            margins = half - np.abs(local)
            axis = int(np.argmin(margins))
            gap = -float(margins[axis])
            outward = np.zeros(2)
            outward[axis] = 1.0 if local[axis] >= 0 else -1.0
            closest = local.copy()
            closest[axis] = half[axis] * outward[axis]
        n = -(rot @ outward)
        t = np.array([-n[1], n[0]])
        r = rot @ closest
        wn.append([n[0], n[1], r[0] * n[1] - r[1] * n[0]])
        wt.append([t[0], t[1], r[0] * t[1] - r[1] * t[0]])
        gaps.append(gap)
        dn.append(n @ step)
        dt.append(t @ step)
    W = np.array(wn + wt).T  # (3, 2k)
    inv_e = np.diag([1.0, 1.0, params.e_x / params.e_theta_um2])
    G = W.T @ inv_e @ W + compliance * np.eye(2 * k)
    Gnn, Gnt, Gtn, Gtt = G[:k, :k], G[:k, k:], G[k:, :k], G[k:, k:]
    eye, zero = np.eye(k), np.zeros((k, k))
    M = np.block([
        [Gnn, Gnt, -Gnt, zero],
        [Gtn, Gtt, -Gtt, eye],
        [-Gtn, -Gtt, Gtt, eye],
        [params.mu * eye, -eye, -eye, zero],
    ])
    q = np.concatenate([np.array(gaps) - np.array(dn), -np.array(dt), np.array(dt), np.zeros(k)])
    return M, q, W
