"""Many pushes in one compiled call: the batched form of :mod:`meso_gym.physics.simulator`.

:func:`simulate_pushes` runs ``N`` pushes through the compiled batch kernels of
:mod:`meso_gym.physics.batch`, each exactly :func:`~meso_gym.physics.simulator.simulate_push`'s push (the
same kernel, bit for bit), and returns a :class:`PushBatch`; :func:`simulate_rows` and
:func:`run_tip_batch` are its forms for inputs already built as arrays (the planner's
look-ahead, the vector envs' step). It lives beside the one-push simulator, which it
builds on, so that each module holds one of the two interfaces.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from meso_gym.physics import batch, contact, fixed_step
from meso_gym.physics.model import ModelParams, dtp_bottom_offset_um
from meso_gym.physics.simulator import (
    ARRANGEMENTS,
    DEFAULT_RECORD_UM,
    DEFAULT_STEP_UM,
    INTEGRATORS,
    MODE_NAMES,
    SOLVERS,
    TIP_NAMES,
    Jam,
    PushResult,
    _check_integrator,
    call_kernel,
)

__all__ = ["ARRANGEMENT_CODES", "PARALLEL_MIN_PUSHES", "PushBatch", "modes_from_mask", "param_row",
           "run_tip_batch", "simulate_pushes", "simulate_rows", "use_threads"]


PARALLEL_MIN_PUSHES = 4
"""Batches of at least this many pushes run on all cores by default (:func:`simulate_pushes`,
the vector envs' step). The threads share a batch push by push
(:func:`meso_gym.physics.batch.push_batch`), and from 4 up that pays: the training set-up's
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
    :param modes_seen_mask: bit ``3 i + m`` set when tip slot ``i``
        (:data:`~meso_gym.physics.simulator.TIP_NAMES`) was in mode ``m``
        (:data:`~meso_gym.physics.simulator.MODE_NAMES`) during the push, shape (N,).
    :param max_normal_force_uN: each push's largest tip normal force
        (:attr:`~meso_gym.physics.simulator.PushResult.max_normal_force_uN`), shape (N,); None from
        :func:`simulate_rows`, whose parameter rows do not carry ``e_x``.
    :param results: each push's whole :class:`~meso_gym.physics.simulator.PushResult` when asked for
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
        :class:`~meso_gym.physics.simulator.PushResult` (the same values; read-only views, nothing
        else built), for a batch simulated with ``records=True``."""
        if self.records is None:
            raise ValueError("this batch kept no records: simulate it with records=True")
        rec_t, rec_q, rec_modes, offsets, n_rec = self.records
        rows = slice(offsets[index], offsets[index] + n_rec[index])
        return rec_t[rows], rec_q[rows], rec_modes[rows]

    def modes_seen(self, index: int) -> set[str]:
        """Names of the contact modes push ``index`` went through, as
        :attr:`~meso_gym.physics.simulator.PushResult.modes_seen`."""
        return modes_from_mask(int(self.modes_seen_mask[index]))


def modes_from_mask(mask: int) -> set[str]:
    """The mode names (:data:`~meso_gym.physics.simulator.MODE_NAMES`) of a ``modes_seen`` bit
    mask (any tip)."""
    return {name for code, name in MODE_NAMES.items()
            if any(mask >> (3 * slot + code) & 1 for slot in range(3))}


ARRANGEMENT_CODES = {"dtp": batch.ARRANGEMENT_DTP, "dtp+stp": batch.ARRANGEMENT_DTP_STP,
                      "stp": batch.ARRANGEMENT_STP}


@functools.lru_cache(maxsize=4096)
def param_row(params: ModelParams) -> tuple[float, ...]:
    """What the batched kernel reads of one push's parameters: ``(μ, e_x/e_θ (1/µm²),
    L/2 µm, W/2 µm, the DTP's bottom tip offset x, y µm)``. The offset comes from
    :func:`~meso_gym.physics.model.dtp_bottom_offset_um` (``math.sin``/``cos``, the same bits as
    :func:`~meso_gym.physics.simulator.simulate_push`; numpy's vector sine may differ by an ulp)."""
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
    :param params: one :class:`~meso_gym.physics.model.ModelParams` for every push, or a
        sequence of N.
    :param pushers_um: each pushing probe's start (µm), shape (N, 2); see
        :func:`~meso_gym.physics.simulator.simulate_push`.
    :param speed_um_s: probe speed (µm/s), > 0: a number or shape (N,).
    :param duration_s: push duration (s), ≥ 0: a number or shape (N,).
    :param arrangement: one of :data:`~meso_gym.physics.simulator.ARRANGEMENTS`, or one per push.
    :param stp_um: the still STP's tip (µm), shape (N, 2), for the pushes with
        ``"dtp+stp"`` (rows of the others are ignored and may be NaN).
    :param direction: unit push direction, shape (2,) or (N, 2).
    :param trajectories: also return every push's whole
        :class:`~meso_gym.physics.simulator.PushResult`.
    :param records: keep the records without building a
        :class:`~meso_gym.physics.simulator.PushResult` per push (read them with
        :meth:`PushBatch.record`; the same samples as ``trajectories``, for callers that
        need only times, poses and modes).
    :param parallel: spread the pushes over the cores (numba threads); None: when
        :func:`use_threads` says so (at least :data:`PARALLEL_MIN_PUSHES` of them and
        more than one numba thread). Threads only contend in a process that shares the
        cores with others (a benchmark's workers): limit numba to one thread there.
    :param integrator: ``"fixed"`` or ``"ode"`` (:data:`~meso_gym.physics.simulator.INTEGRATORS`).
    :raises ValueError: as :func:`~meso_gym.physics.simulator.simulate_push`, naming the push.
    """
    q0, plist, pushers, arrangements = _checked_batch(poses, params, pushers_um, arrangement, solver,
                                                      integrator)
    n = q0.shape[0]
    speed, duration, dirs_x, dirs_y, norm = _checked_motion(speed_um_s, duration_s, step_um,
                                                            record_um, direction, n)
    codes, stp = _arrangement_codes(arrangements, stp_um, n)
    rows = _param_rows(plist)  # (n, 6)
    out, tips, present, velocity, offsets = _push_arrays(
        q0, rows, pushers, codes, stp, speed, duration, dirs_x, dirs_y, norm, step_um, record_um,
        SOLVERS[solver], INTEGRATORS[integrator], parallel, trajectories or records)
    results = None
    e_x = np.array([p.e_x for p in plist])
    max_force = out[14] * e_x
    if trajectories:
        results = _push_results(out, tips, present, velocity, offsets, plist, arrangements, step_um,
                                max_force)
    return _push_batch(out, offsets, records, results, max_force)


def _checked_batch(poses, params, pushers_um, arrangement, solver: str, integrator: str):
    """:func:`simulate_pushes`' checks of the poses, parameters, pushers, arrangements,
    solver and integrator, in its order and with its messages: ``(poses (N, 3), N params,
    pushers (N, 2), N arrangements)``."""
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
    return q0, plist, pushers, arrangements


def _checked_motion(speed_um_s, duration_s, step_um: float, record_um: float, direction, n: int):
    """:func:`simulate_pushes`' checks of the probes' motion, in its order and with its
    messages: ``(speeds (N,), durations (N,), direction x, direction y, its norm)``, the
    direction one for all or one per push."""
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
    return speed, duration, dirs_x, dirs_y, norm


def _arrangement_codes(arrangements: list[str], stp_um, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each push's arrangement code (:data:`ARRANGEMENT_CODES`) and the still STP's tips
    (zeros without any ``"dtp+stp"`` push), checked as :func:`simulate_pushes` does."""
    codes = np.array([ARRANGEMENT_CODES[a] for a in arrangements], dtype=np.int64)
    use_stp = codes == batch.ARRANGEMENT_DTP_STP
    stp = np.zeros((n, 2))
    if use_stp.any():
        if stp_um is None:
            raise ValueError("arrangement 'dtp+stp' needs stp_um, the still probe's tips")
        stp = np.array(stp_um, dtype=float)
        if stp.shape != (n, 2) or not np.isfinite(stp[use_stp]).all():
            raise ValueError(f"stp_um must be finite for the 'dtp+stp' pushes, shape ({n}, 2)")
    return codes, stp


def _param_rows(plist: list[ModelParams]) -> np.ndarray:
    """The :func:`param_row` of each push, shape (N, 6)."""
    distinct = {id(p): p for p in plist}  # a batch shares a few params objects: hash each once
    row_of = {key: param_row(p) for key, p in distinct.items()}
    return np.array([row_of[id(p)] for p in plist])


def _push_results(out, tips, present, velocity, offsets, plist: list[ModelParams],
                  arrangements: list[str], step_um: float, max_force) -> list[PushResult]:
    """Each push's whole :class:`~meso_gym.physics.simulator.PushResult` from the kernel's
    outputs (:func:`simulate_pushes` with ``trajectories``)."""
    jammed = out[1] == fixed_step.STATUS_JAMMED
    n_steps, max_pen, n_rec = out[3], out[4], out[6]
    rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal = out[7:14]
    max_force_list = max_force.tolist()
    results = []
    for j in range(len(plist)):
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
    return results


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
        _MINUS_X[1], _MINUS_X_NORM, step_um, record_um, contact.SOLVER_MODES,
        INTEGRATORS[integrator], parallel, records)
    return _push_batch(out, offsets, records, None, None)


_MINUS_X = np.array((-1.0, 0.0))
_MINUS_X_NORM = np.hypot(_MINUS_X[0], _MINUS_X[1])
"""The default push direction of :func:`simulate_pushes` and its norm, as it computes them."""


def _push_arrays(q0, rows, pushers, codes, stp, speed, duration, dirs_x, dirs_y, norm, step_um,
                 record_um, solver_code, integrator_code, parallel, keep_records):
    """The compiled pushes of :func:`simulate_pushes` and :func:`simulate_rows`, with the
    records' row offsets (room for every push's records when ``keep_records``).

    The tips are placed (:func:`meso_gym.physics.batch.tips_batch`), then pushed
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
    tips, present, velocity = batch.tips_batch(pushers, np.ascontiguousarray(rows[:, 4:6]), codes,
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
    return PushBatch(final_poses=final_q, jammed=status == fixed_step.STATUS_JAMMED,
                     duration_s=elapsed, n_steps=n_steps, max_penetration_um=max_pen,
                     modes_seen_mask=seen, results=results, records=kept, max_normal_force_uN=max_force)


def run_tip_batch(q0, rows, tips, present, velocity, duration, step_um, record_um, solver_code,
                  offsets, integrator_code, parallel):
    """The compiled pushes of checked tips (:func:`meso_gym.physics.batch.tips_batch`'s arrays),
    on all cores when ``parallel`` is None and :func:`use_threads` says so; a push
    whose tip starts inside the part raises ``ValueError`` naming it.

    :returns: the kernel's outputs (``final poses, status, time pushed, steps, deepest
        penetration, modes seen, records, ...``).
    """
    n = q0.shape[0]
    mu, inv_rho2, half_l, half_w = (np.ascontiguousarray(rows[:, k]) for k in range(4))
    if parallel is None:
        parallel = use_threads(n)
    kernel = batch.push_batch if parallel else batch.push_batch_serial
    out = call_kernel(kernel, q0, tips, present, velocity, duration, float(step_um),
                      float(record_um), mu, inv_rho2, half_l, half_w, solver_code, offsets,
                      integrator_code)
    status = out[1]
    for j in np.flatnonzero(status == fixed_step.STATUS_BAD_START):  # nothing ran for it
        for slot in np.flatnonzero(present[j]):
            gap = contact.tip_geometry(q0[j, 0], q0[j, 1], q0[j, 2], tips[j, slot, 0], tips[j, slot, 1],
                                   half_l[j], half_w[j])[0]
            if gap < -fixed_step.START_TOLERANCE_UM:
                raise ValueError(f"push {j}: tip {TIP_NAMES[slot]} at {tips[j, slot].tolist()} µm "
                                 f"starts {-gap:.3g} µm inside the part")
    return out
