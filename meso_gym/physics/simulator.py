"""One push of the probes against the part: the pure simulator core.

:func:`simulate_push` is the single entry point that the environment, the planner and
system identification call. It validates its input, runs the compiled time-stepper of
:mod:`meso_gym.physics.fixed_step` and returns a :class:`PushResult`, a small record of the whole
trajectory that later code reads without re-simulating. Many pushes in one compiled call:
:mod:`meso_gym.physics.batch_simulator`.

Probe arrangements (``arrangement``):

``"dtp"``
    The dual-tip probe pushes; ``pusher_um`` is its top tip, the bottom tip is
    ``d4`` below it on a line tilted by ``β`` (:func:`meso_gym.physics.model.dtp_tips`).
``"stp"``
    The single-tip probe pushes; ``pusher_um`` is its tip (the paper's system
    identification and its STP-versus-DTP comparison push with it).
``"dtp+stp"``
    The DTP pushes while the STP, at ``stp_um``, is held still (the robust rotation).

Tip slots in the result are always ``0`` = DTP top tip (or the pushing STP),
``1`` = DTP bottom tip, ``2`` = the still STP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from meso_gym.physics import batch, contact, fixed_step
from meso_gym.physics.model import ModelParams, dtp_tips

__all__ = [
    "ARRANGEMENTS", "SOLVERS", "INTEGRATORS", "DEFAULT_STEP_UM", "DEFAULT_RECORD_UM", "MODE_NAMES",
    "TIP_NAMES", "Jam", "PushResult", "probe_tips", "simulate_push", "call_kernel", "step_lcp"
]

ARRANGEMENTS = ("dtp", "stp", "dtp+stp")
"""Probe arrangements :func:`simulate_push` knows."""
SOLVERS = {"modes": contact.SOLVER_MODES, "lemke": contact.SOLVER_LEMKE}
"""Step solvers: the fast contact-mode solver and the reference Lemke solver."""
INTEGRATORS = {"fixed": batch.INTEGRATOR_FIXED, "ode": batch.INTEGRATOR_ODE}
"""Push integrators: ``"fixed"``, first-order LCP steps of ``step_um``
(:func:`meso_gym.physics.fixed_step.push_kernel`, the default and the env's), and ``"ode"``, each
contact mode's ODE integrated by Dormand–Prince 5(4) between mode events located by root
finding (:func:`meso_gym.physics.event_driven.push_kernel_ode`): 3–8× faster and closer to a fine
reference (``results/benchmark_ode.md``)."""

DEFAULT_STEP_UM = 2.0
"""Default probe travel per time step (µm); halving it moves a 1000 µm push's final
pose by well under 1 µm and 0.05° (``scripts/benchmark_push.py`` measures it)."""
DEFAULT_RECORD_UM = 25.0
"""Default probe travel between stored samples (µm); mode changes are always stored."""

MODE_NAMES = {fixed_step.MODE_NONE: "none", fixed_step.MODE_STICK: "stick", fixed_step.MODE_SLIDE: "slide"}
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
    q0 = _checked_push_args(pose, params, arrangement, solver, integrator, speed_um_s, duration_s,
                            step_um, record_um)
    hx, hy = (float(v) for v in direction)
    tips, present, velocity = probe_tips(pusher_um, params, arrangement, stp_um, (hx, hy),
                                         speed_um_s)

    half_l, half_w = 0.5 * params.length, 0.5 * params.width
    kernel = batch.push_kernel_ode if integrator == "ode" else fixed_step.push_kernel
    out = call_kernel(
        kernel, q0, tips, present, velocity, float(duration_s), float(step_um),
        float(record_um), float(params.mu), params.e_x / params.e_theta_um2, half_l, half_w,
        SOLVERS[solver],
    )
    if out[8] == fixed_step.STATUS_BAD_START:
        _check_start(q0, tips, present, half_l, half_w)
    return _push_result(out, tips, present, velocity, params, arrangement, step_um)


def _checked_push_args(pose, params, arrangement: str, solver: str, integrator: str,
                       speed_um_s: float, duration_s: float, step_um: float,
                       record_um: float) -> np.ndarray:
    """:func:`simulate_push`'s checks of everything but the probes, in its order and with
    its messages; returns the initial pose as an array."""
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
    return q0


def _check_start(q0: np.ndarray, tips: np.ndarray, present: np.ndarray, half_l: float,
                 half_w: float) -> None:
    """Raise ``ValueError`` naming the first present tip that starts inside the part."""
    for slot in np.flatnonzero(present):
        gap = contact.tip_geometry(q0[0], q0[1], q0[2], tips[slot, 0], tips[slot, 1], half_l, half_w)[0]
        if gap < -fixed_step.START_TOLERANCE_UM:
            raise ValueError(f"tip {TIP_NAMES[slot]} at {tips[slot].tolist()} µm starts "
                             f"{-gap:.3g} µm inside the part")


def _push_result(out, tips: np.ndarray, present: np.ndarray, velocity: np.ndarray,
                 params: ModelParams, arrangement: str, step_um: float) -> PushResult:
    """The :class:`PushResult` of :func:`simulate_push`'s kernel outputs ``out``."""
    tips0 = np.where(present[:, None], tips, np.nan)
    n_rec, t, q, qdot, modes, pn, pt, normals, status, n_steps, max_pen, fallbacks, _, max_force = out
    jam = None
    if status == fixed_step.STATUS_JAMMED:
        jam = Jam(time_s=float(t[-1]), pose=q[-1].copy(),
                  tips_um=tips0 + t[-1] * velocity)
    return PushResult(
        times_s=t, poses=q, velocities=qdot, modes=modes,
        normal_force_uN=pn * params.e_x, tangential_force_uN=pt * params.e_x, normals=normals,
        tips0_um=tips0, tip_velocity_um_s=velocity, params=params, arrangement=arrangement,
        jam=jam, n_steps=int(n_steps), max_penetration_um=float(max_pen), step_um=float(step_um),
        lemke_fallback_steps=int(fallbacks), max_normal_force_uN=float(max_force) * params.e_x,
    )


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
