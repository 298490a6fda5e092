"""Event-driven ODE integrator of a push: a drop-in for :func:`meso_gym.physics.fixed_step.push_kernel`.

:func:`push_kernel_ode` has the signature and the 14-element return of
:func:`meso_gym.physics.fixed_step.push_kernel` and simulates the same quasi-static model, but
takes large, high-order steps where the motion is smooth (about 7 steps instead of 300
for a typical push; ``scripts/benchmark_ode.py`` measures it).

The method
----------
Between contact-mode changes the motion is an ODE. For a fixed mode set (each tip
separated, sticking, or sliding one way or the other) the part's velocity
``q̇ = (ẋ µm/s, ẏ µm/s, θ̇ rad/s)`` solves the velocity-level version of the step LCP of
:mod:`meso_gym.physics.fixed_step` (the same scaled Delassus matrix, with the same tiny compliance
``ε``):

    E q̇ = Σ_i (w_n^i λ_n^i + w_t^i λ_t^i)                  (quasi-static balance)
    w_n^iᵀ q̇ − n_i·v_i + ε λ_n^i = 0                        (an active contact stays shut)
    w_t^iᵀ q̇ − t_i·v_i + ε λ_t^i = 0  or  λ_t^i = ∓μ λ_n^i     (sticking, or sliding)

with the forces ``λ`` divided by ``e_x`` (µm/s) and ``v_i`` the tip velocities (µm/s).
Each evaluation of this right-hand side rebuilds the contact geometry (normal, arm,
gap) from the current pose and tip positions; an active contact is kept on the edge it
touched when the mode began (its normal and gap are that edge's, so the ODE is smooth up
to a corner, where an event stops it). The ODE is integrated by the Dormand–Prince 5(4)
pair with step-size control (local error ≤ :data:`ODE_TOL_PER_STEP_UM` × ``step_um``
µm, the angle counted as arc at the part's half diagonal; steps up to
:data:`MAX_STEP_PER_STEP_UM` × ``step_um`` of travel) and its quartic dense output.
After each step the active contacts are projected back onto their edges (gap 0) when
the truncation error (or the compliance) has let the gaps drift by more than 1 nm.

Events end an ODE stretch. Each is a sign change of an event function, located by the
Illinois method on the dense output (to :data:`EVENT_TOL_PER_STEP_UM` × ``step_um`` of
probe travel, keeping the bracket's valid end), never a step late:

* a contact opens: ``λ_n → 0``;
* sticking → sliding: ``μ λ_n − |λ_t| → 0``;
* sliding → sticking (or reversing): the slip velocity ``→ 0``;
* a tip lands: its gap ``→ 0`` (checked at the step's end, at the stages, and by
  conservative advancement along the step, so that a corner grazing a tip inside a
  step is caught);
* an active contact reaches the end of its edge (a corner);
* the normal force passes :data:`JAM_FORCE_RATIO` × the probe speed: the approach to a
  jam, where the forces grow like 1/distance while the velocity stays bounded.

At an event (and at the start of a push, and wherever the ODE's mode set is not
consistent) the integrator takes a short step of the existing first-order LCP kind
(:func:`meso_gym.physics.fixed_step.push_kernel`'s step: ``step_um /`` :data:`MICRO_STEP_DIVISOR`
of travel, the same solvers, mode order, tolerances and jam test), which decides the new
modes as the fixed-step kernel does; then it chooses the modes at velocity level at the
new instant (the same complete mode search) and goes on with the ODE. While no tip
touches, the part is still and the moving tips fly straight to the first landing (a
ray–rectangle intersection).

Jams. Near a jam the short steps are shortened in proportion to the force
(:data:`JAM_STEP_FORCE_RATIO`), so they close in on it geometrically. A jam is a short
step with no consistent solution (or one that only the compliance makes consistent, the
fixed-step kernel's test); that step is halved down to ``step_um /``
:data:`JAM_RESOLUTION_DIVISOR` of travel (finer than the fixed-step kernel's
``step_um/64``), and the push stops at the last valid pose with ``STATUS_JAMMED``, as
in ``push_kernel``.

Records are stored at the start, at every event (the instant, with the modes that led
to it), after each mode change, at landings, every ``record_um`` of probe travel (from
the dense output, with the velocity and forces evaluated there) and at the end; they do
not change the motion. Velocities and forces in the record are instantaneous values
(``push_kernel`` stores those of the step ending at a sample). ``n_steps`` counts
accepted ODE steps, short LCP steps and flights; ``modes_seen`` is the set of the
records' modes; ``max_normal_force`` is the largest normal force at the ends of the
segments (ODE steps, events, short LCP steps), where the forces are evaluated whether
a record is kept or not (the record's dense samples inside an ODE step are not counted).

Implementation: the hot helpers share two workspace arrays and are compiled without
reference counting (numba's ``_nrt=False``; an array argument otherwise costs two atomic
operations per call, which dominated a push), so the main loop (:func:`_run`) runs
without any; the outer function allocates, and grows the record when ``_run`` returns
for room. The contact problem (mode search, Lemke, Gaussian elimination) is
:mod:`meso_gym.physics.contact`'s, the fixed-step integrator's own, on the first rows of the
workspace; systems of one or two unknowns are solved there in closed form.

Limits: with frictionless contacts (``μ = 0``, outside the paper's 0.30–0.36) a wedge
makes the part's velocity diverge as well as the forces, so the final pose of a jammed
push depends on exactly where the jam is declared (logarithmically in the distance);
there the ODE kernel is off the fixed-step kernel at 0.004 µm steps by up to a few µm
and 0.15°, about as far as the fixed-step kernel at 0.06 µm. The first call compiles for
tens of seconds (cached on disk afterwards, ``cache=True``).

Units: µm, s, rad throughout; forces in the record are divided by ``e_x`` (µm/s).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from meso_gym.physics import contact
from meso_gym.physics.contact import (
    COMPLIANCE,
    body_motion,
    closest_local,
    delassus,
    gauss_solve,
    residuals,
    search_modes,
    set_rate_wrenches,
    solve_mode_set,
    solve_step_contacts,
    step_mode,
    tip_geometry,
)
from meso_gym.physics.fixed_step import (
    _MAX_TIPS,
    _NONE_SEEN,
    JAM_PENETRATION,
    MODE_NONE,
    MODE_SLIDE,
    MODE_STICK,
    STATUS_BAD_START,
    STATUS_DONE,
    STATUS_JAMMED,
    _max_tip_speed,
    _record_arrays,
    _starts_inside,
)

__all__ = [
    "EVENT_TOL_PER_STEP_UM",
    "JAM_FORCE_RATIO",
    "JAM_STEP_FORCE_RATIO",
    "JAM_RESOLUTION_DIVISOR",
    "MAX_STEP_PER_STEP_UM",
    "MICRO_STEP_DIVISOR",
    "ODE_TOL_PER_STEP_UM",
    "STAT_NAMES",
    "TOUCH_TOL_UM",
    "push_kernel_ode",
    "push_kernel_ode_stats",
]

ODE_TOL_PER_STEP_UM = 2.5e-4
"""Local error allowed per ODE step, as a fraction of ``step_um`` (µm per µm): 0.5 nm
for the default 2 µm step. The angle counts as its arc at the part's half diagonal."""
EVENT_TOL_PER_STEP_UM = 1e-5
"""Width, in probe travel, to which an event is bracketed, per µm of ``step_um``."""
MAX_STEP_PER_STEP_UM = 128.0
"""Longest ODE step, in probe travel, per µm of ``step_um`` (256 µm by default)."""
MICRO_STEP_DIVISOR = 4.0
"""The short LCP steps at events are ``step_um`` / this long (µm of probe travel)."""
JAM_RESOLUTION_DIVISOR = 512.0
"""A failing short step is halved down to ``step_um`` / this before a jam is declared."""
JAM_FORCE_RATIO = 1e4
"""An active contact whose scaled normal force exceeds this multiple of the probe speed
ends the ODE stretch: short LCP steps take over towards the jam (or through the wedge).
Near a jam the force grows like 1/distance while the part's velocity stays bounded, so
the ODE follows the approach to within ~0.1 µm of travel."""
JAM_STEP_FORCE_RATIO = 100.0
"""Near a jam a short LCP step is at most ``step_um / MICRO_STEP_DIVISOR`` × this ratio /
(its force / probe speed) long: a fraction of the distance left to the jam (µm)."""
TOUCH_TOL_UM = 1e-3
"""A separated tip this close to the part (µm) joins the velocity-level mode search."""
STAT_NAMES = ("rhs_evals", "ode_steps", "ode_rejected", "lcp_steps", "flights", "events",
              "lcp_failures")
"""Names of the counters :func:`push_kernel_ode_stats` returns (in that order)."""

_N_STATS = 7
_PROJECT_TOL_UM = 1e-9
_FORCE_TOL = 1e-9  # event functions of forces and slip, relative to the probe speed
_GAP_TOL_UM = 1e-9

# The hot functions share one float and one int workspace (an array argument costs an
# atomic reference-count increment and decrement per call from reference-counted code;
# these are called ~100 times per push). Float rows (7 columns):
# the contact problem's rows first (meso_gym.physics.contact's layout): the Delassus matrix, the
# reduced system, free terms, forces, right-hand side, wrenches
_WA, _WS, _WRB = contact.ROW_A, contact.ROW_S, contact.ROW_RHS
_WQN, _WQT, _WPN, _WPT = contact.ROW_QN, contact.ROW_QT, contact.ROW_PN, contact.ROW_PT
_WWN, _WWT = contact.ROW_WN, contact.ROW_WT
_WARM = contact.ROWS  # arm of each tip slot (2 columns)
_WTIP = 26  # per tip slot: x0, y0, vx, vy, present (1/0)
_WY = 29  # the pose at which the right-hand side is evaluated
_WFLOOR = 30  # per tip slot: the gap below which a separated tip has landed (µm)
_WOUT = 32  # output slots, 9 rows each, one column per tip slot:
_LN, _LT, _SLIP, _GAP, _MARG, _GDOT, _NX, _NY, _QD = 0, 1, 2, 3, 4, 5, 6, 7, 8
_S0, _S1, _SS, _SA = 0, 1, 2, 3  # slots: current state, step end, scratch, bracket end
_WQ = _WOUT + 9 * 4  # the current pose
_WY5 = _WQ + 1  # the pose at the end of the step being tried
_WQA = _WQ + 2  # the pose at the valid end of an event's bracket
_WK = _WQ + 3  # the step's 7 stage derivatives
_WTAB = _WK + 7  # the Dormand–Prince tableau (15 rows, 7 columns, see _tableau_array)
_WGEO = _WTAB + 15  # per tip slot, in a short LCP step: gap, normal, arm at its start
_WST = _WGEO + 3  # the integrator's float state: t, t_rec, hs_cap, h_ode, max_pen, max_force
_WROWS = _WST + 1
_WCOLS = 7
# int rows (9 columns), the contact problem's first (per contact: its mode, the unknowns
# of the reduced system):
_IKM, _IIDX = contact.IROW_MODES, contact.IROW_IDX
_IMODE = contact.INT_ROWS  # per tip slot: 0 separated, 1 stick, 2 slide (ρ ≥ 0), 3 slide (ρ ≤ 0)
_IEDGE = _IMODE + 1  # per tip slot: the edge an active contact is on (0 +x, 1 −x, 2 +y, 3 −y)
_IINC = _IMODE + 2  # per contact: its tip slot
_ISM = 5  # per tip slot: MODE_* of the segment being taken
_ILAST = 6  # per tip slot: MODE_* of the last segment
_ISAVE = 7  # per tip slot: modes saved before a short step that may be retried
_IST = 8  # the integrator's int state: need_lcp, ode_ready, status, n_steps,
# lemke_fallbacks, modes_seen, first, n_rec, guard
_IROWS, _ICOLS = 9, 9

# Dormand–Prince 5(4) with Shampine's quartic dense output (as scipy's RK45)
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])


def _tableau_array() -> np.ndarray:
    """The Dormand–Prince tableau in one array: rows 0–5 the stage coefficients with
    the stage times in column 6, row 6 the 5th-order weights, row 7 the error weights,
    rows 8–14 the dense output's coefficients."""
    tab = np.zeros((15, 7))
    tab[:6, :5] = _A
    tab[:6, 6] = _C
    tab[6, :6] = _B
    tab[7, :7] = _E
    tab[8:15, :4] = _P
    return tab


_TABLEAU = _tableau_array()

_JIT = dict(cache=True, error_model="numpy")
_FAST = dict(cache=True, error_model="numpy", _nrt=False)
_FAST_INLINE = dict(cache=True, error_model="numpy", _nrt=False, inline="always")
"""Helpers that allocate nothing are compiled without reference counting: with it, each
call costs atomic increments and decrements of its array arguments, which dominated the
time of the ~100 right-hand-side evaluations of a push. The small ones are inlined into
their callers (numba compiles each function apart, so nothing is inlined otherwise)."""


@numba.njit(**_JIT)
def _tableau():
    """A copy of :data:`_TABLEAU` (a global array costs a reference count at each use)."""
    return _TABLEAU.copy()


@numba.njit(**_FAST_INLINE)
def _edge_local(px, py, half_l, half_w, edge):
    """A tip at part-frame ``(px, py)`` against one edge of the rectangle, extended as a
    line (``edge`` 0 +x, 1 −x, 2 +y, 3 −y): ``(gap, olx, oly, cx, cy, margin)``, the
    signed distance to the edge line (µm), its outward normal, the tip's foot on it, and
    how far the foot lies inside the edge's ends (µm, negative past a corner)."""
    if edge == 0:
        return px - half_l, 1.0, 0.0, half_l, py, half_w - abs(py)
    if edge == 1:
        return -px - half_l, -1.0, 0.0, -half_l, py, half_w - abs(py)
    if edge == 2:
        return py - half_w, 0.0, 1.0, px, half_w, half_l - abs(px)
    return -py - half_w, 0.0, -1.0, px, -half_w, half_l - abs(px)


@numba.njit(**_FAST)
def _edge_of(x, y, th, tx, ty, half_l, half_w):
    """The edge (0 +x, 1 −x, 2 +y, 3 −y) a tip touches: the nearest face when inside,
    the face it is off when outside (the farther-off one in a corner region)."""
    c, s = math.cos(th), math.sin(th)
    dx, dy = tx - x, ty - y
    px = c * dx + s * dy
    py = -s * dx + c * dy
    ex = abs(px) - half_l
    ey = abs(py) - half_w
    if ex <= 0.0 and ey <= 0.0:
        use_x = -ex < -ey
    else:
        use_x = ex >= ey
    if use_x:
        return 0 if px >= 0.0 else 1
    return 2 if py >= 0.0 else 3


@numba.njit(**_FAST)
def _rhs(t, slot, ws, iw, mu, inv_rho2, half_l, half_w):
    """The mode ODE's right-hand side at time ``t`` (s) and the pose in row ``_WY``
    (µm, µm, rad), for the modes and edges in ``iw``.

    Fills output ``slot`` (9 rows, one column per tip slot): normal and tangential force
    (µm/s), slip velocity (µm/s), gap (µm), edge margin (µm), gap rate of separated tips
    (µm/s), contact normal, and in its row ``_QD`` the part velocity ``q̇``. False when
    the mode set's system is singular.
    """
    o = _WOUT + 9 * slot
    x, y, th = ws[_WY, 0], ws[_WY, 1], ws[_WY, 2]
    c, s = math.cos(th), math.sin(th)
    k = 0
    for i in range(_MAX_TIPS):
        ws[o + _LN, i] = 0.0
        ws[o + _LT, i] = 0.0
        ws[o + _SLIP, i] = 0.0
        ws[o + _GDOT, i] = 0.0
        ws[o + _MARG, i] = math.inf
        if ws[_WTIP + i, 4] == 0.0:
            ws[o + _GAP, i] = math.inf
            ws[o + _NX, i] = 0.0
            ws[o + _NY, i] = 0.0
            continue
        vx, vy = ws[_WTIP + i, 2], ws[_WTIP + i, 3]
        dx = ws[_WTIP + i, 0] + vx * t - x
        dy = ws[_WTIP + i, 1] + vy * t - y
        px = c * dx + s * dy
        py = -s * dx + c * dy
        m = iw[_IMODE, i]
        if m != 0:
            gap, olx, oly, cx, cy, marg = _edge_local(px, py, half_l, half_w, iw[_IEDGE, i])
            ws[o + _MARG, i] = marg
        else:
            gap, olx, oly, cx, cy = closest_local(px, py, half_l, half_w)
        nx = -(c * olx - s * oly)
        ny = -(s * olx + c * oly)
        rx = c * cx - s * cy
        ry = s * cx + c * cy
        ws[o + _GAP, i] = gap
        ws[o + _NX, i] = nx
        ws[o + _NY, i] = ny
        ws[_WARM + i, 0] = rx
        ws[_WARM + i, 1] = ry
        if m != 0:
            iw[_IINC, k] = i
            iw[_IKM, k] = m
            set_rate_wrenches(ws, k, nx, ny, rx, ry)
            ws[_WQN, k] = -(nx * vx + ny * vy)
            ws[_WQT, k] = -(-ny * vx + nx * vy)
            k += 1
    delassus(ws, k, inv_rho2)
    if k > 0 and not solve_mode_set(ws, iw, k, mu, True):
        return False
    v0, v1, v2 = body_motion(ws, k, inv_rho2)
    ws[o + _QD, 0], ws[o + _QD, 1], ws[o + _QD, 2] = v0, v1, v2
    for a in range(k):
        i = iw[_IINC, a]
        ws[o + _LN, i] = ws[_WPN, a]
        ws[o + _LT, i] = ws[_WPT, a]
        _, ws[o + _SLIP, i] = residuals(ws, k, a)
    for i in range(_MAX_TIPS):
        if ws[_WTIP + i, 4] != 0.0 and iw[_IMODE, i] == 0:
            nx, ny = ws[o + _NX, i], ws[o + _NY, i]
            rx, ry = ws[_WARM + i, 0], ws[_WARM + i, 1]
            ws[o + _GDOT, i] = (nx * v0 + ny * v1 + (rx * ny - ry * nx) * v2
                                - (nx * ws[_WTIP + i, 2] + ny * ws[_WTIP + i, 3]))
    return True


@numba.njit(**_FAST_INLINE)
def _gfun(slot, ws, iw, mu, inv_speed, fid):
    """Event function ``fid = 5 tip + kind`` of output ``slot`` (≥ 0 while the mode set
    holds): kind 0 a separated tip's gap above its floor (µm); for an active contact,
    kind 1 its normal force, 2 the jam threshold ``(J − λn)/(J + |λn|)`` (smooth in
    ``1/λn``, which is nearly linear in the travel as a jam nears), 3 its edge margin
    (µm), 4 the friction cone (sticking) or the slip's sign (sliding); forces and slips
    relative to the probe speed."""
    o = _WOUT + 9 * slot
    i = fid // 5
    kind = fid - 5 * i
    if kind == 0:
        return ws[o + _GAP, i] - ws[_WFLOOR, i]
    ln = ws[o + _LN, i] * inv_speed
    if kind == 1:
        return ln + _FORCE_TOL
    if kind == 2:
        return (JAM_FORCE_RATIO - ln) / (JAM_FORCE_RATIO + abs(ln))
    if kind == 3:
        return ws[o + _MARG, i] + _GAP_TOL_UM
    m = iw[_IMODE, i]
    if m == 1:
        return mu * ln - abs(ws[o + _LT, i]) * inv_speed + _FORCE_TOL
    if m == 2:
        return ws[o + _SLIP, i] * inv_speed + _FORCE_TOL
    return -ws[o + _SLIP, i] * inv_speed + _FORCE_TOL


@numba.njit(**_FAST)
def _gmin(slot, ws, iw, mu, inv_speed):
    """The smallest event function of output ``slot`` (:func:`_gfun`) and its id."""
    g = math.inf
    fid = -1
    for i in range(_MAX_TIPS):
        if ws[_WTIP + i, 4] == 0.0:
            continue
        if iw[_IMODE, i] == 0:
            kinds = 1
        else:
            kinds = 5
        for kind in range(kinds):
            f = 5 * i if kinds == 1 else 5 * i + kind
            if kinds == 5 and kind == 0:
                continue
            v = _gfun(slot, ws, iw, mu, inv_speed, f)
            if v < g:
                g = v
                fid = f
    return g, fid


@numba.njit(**_FAST)
def _copy_slot(ws, src, dst):
    a = _WOUT + 9 * src
    b = _WOUT + 9 * dst
    for r in range(9):
        for i in range(_MAX_TIPS):
            ws[b + r, i] = ws[a + r, i]


@numba.njit(**_FAST)
def _rate_modes(t, ws, iw, mu, inv_rho2, half_l, half_w, speed):
    """Choose the modes at velocity level at time ``t`` and the pose in row ``_WQ``:
    the touching tips (active ones and separated ones within :data:`TOUCH_TOL_UM`) on
    their edges, the current modes tried first, then every mode set in the order
    ``push_kernel`` tries them. Updates the modes and edges in ``iw``; False when no mode
    set is consistent."""
    c, s = math.cos(ws[_WQ, 2]), math.sin(ws[_WQ, 2])
    k = 0
    for i in range(_MAX_TIPS):
        if ws[_WTIP + i, 4] == 0.0:
            continue
        vx, vy = ws[_WTIP + i, 2], ws[_WTIP + i, 3]
        tx = ws[_WTIP + i, 0] + vx * t
        ty = ws[_WTIP + i, 1] + vy * t
        if iw[_IMODE, i] == 0:
            gap, _, _, _, _ = tip_geometry(ws[_WQ, 0], ws[_WQ, 1], ws[_WQ, 2], tx, ty, half_l, half_w)
            if gap >= TOUCH_TOL_UM:
                continue
            iw[_IEDGE, i] = _edge_of(ws[_WQ, 0], ws[_WQ, 1], ws[_WQ, 2], tx, ty, half_l, half_w)
        dx, dy = tx - ws[_WQ, 0], ty - ws[_WQ, 1]
        gap, olx, oly, cx, cy, _ = _edge_local(c * dx + s * dy, -s * dx + c * dy, half_l, half_w,
                                               iw[_IEDGE, i])
        nx = -(c * olx - s * oly)
        ny = -(s * olx + c * oly)
        rx = c * cx - s * cy
        ry = s * cx + c * cy
        iw[_IINC, k] = i
        iw[_IKM, k] = iw[_IMODE, i]
        set_rate_wrenches(ws, k, nx, ny, rx, ry)
        ws[_WQN, k] = -(nx * vx + ny * vy)
        ws[_WQT, k] = -(-ny * vx + nx * vy)
        k += 1
    if k == 0:
        return True
    delassus(ws, k, inv_rho2)
    tol = _FORCE_TOL * speed
    if not search_modes(ws, iw, k, mu, tol, COMPLIANCE * JAM_FORCE_RATIO * speed, True):
        return False
    for a in range(k):
        iw[_IMODE, iw[_IINC, a]] = iw[_IKM, a] if ws[_WPN, a] > tol else 0
    return True


@numba.njit(**_FAST)
def _project(t, ws, iw, inv_rho2, half_l, half_w):
    """Move the pose (row ``_WQ``) the least (in the damping metric) that puts every
    active contact back on its edge (gap 0); returns the largest gap found before (µm)."""
    first = 0.0
    for it in range(3):
        c, s = math.cos(ws[_WQ, 2]), math.sin(ws[_WQ, 2])
        k = 0
        gmax = 0.0
        for i in range(_MAX_TIPS):
            if ws[_WTIP + i, 4] == 0.0 or iw[_IMODE, i] == 0:
                continue
            dx = ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * t - ws[_WQ, 0]
            dy = ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * t - ws[_WQ, 1]
            gap, olx, oly, cx, cy, _ = _edge_local(c * dx + s * dy, -s * dx + c * dy, half_l,
                                                   half_w, iw[_IEDGE, i])
            nx = -(c * olx - s * oly)
            ny = -(s * olx + c * oly)
            rx = c * cx - s * cy
            ry = s * cx + c * cy
            ws[_WWN + k, 0], ws[_WWN + k, 1], ws[_WWN + k, 2] = nx, ny, rx * ny - ry * nx
            ws[_WRB, k] = -gap
            gmax = max(gmax, abs(gap))
            k += 1
        if it == 0:
            first = gmax
        if k == 0 or gmax <= 1e-12:
            break
        for a in range(k):
            for b in range(k):
                ws[_WS + a, b] = (ws[_WWN + a, 0] * ws[_WWN + b, 0] + ws[_WWN + a, 1] * ws[_WWN + b, 1]
                                  + inv_rho2 * ws[_WWN + a, 2] * ws[_WWN + b, 2])
            ws[_WS + a, a] += COMPLIANCE
        if not gauss_solve(ws, k):
            break
        for a in range(k):
            ws[_WQ, 0] += ws[_WWN + a, 0] * ws[_WRB, a]
            ws[_WQ, 1] += ws[_WWN + a, 1] * ws[_WRB, a]
            ws[_WQ, 2] += ws[_WWN + a, 2] * ws[_WRB, a] * inv_rho2
    return first


@numba.njit(**_FAST)
def _landing_time(t, ws, half_l, half_w):
    """Earliest time ≥ ``t`` (s) at which a moving tip enters the still part (a tip
    sliding along an edge line, or leaving, does not); inf if never."""
    c, s = math.cos(ws[_WQ, 2]), math.sin(ws[_WQ, 2])
    hl = half_l
    hw = half_w
    best = math.inf
    for i in range(_MAX_TIPS):
        vx, vy = ws[_WTIP + i, 2], ws[_WTIP + i, 3]
        if ws[_WTIP + i, 4] == 0.0 or (vx == 0.0 and vy == 0.0):
            continue
        dx = ws[_WTIP + i, 0] + vx * t - ws[_WQ, 0]
        dy = ws[_WTIP + i, 1] + vy * t - ws[_WQ, 1]
        enter = 0.0
        leave = math.inf
        hit = True
        for axis in range(2):
            if axis == 0:
                p, v, half = c * dx + s * dy, c * vx + s * vy, hl
            else:
                p, v, half = -s * dx + c * dy, -s * vx + c * vy, hw
            if v == 0.0:
                if abs(p) >= half:
                    hit = False
            else:
                a = (-half - p) / v
                b = (half - p) / v
                if a > b:
                    a, b = b, a
                enter = max(enter, a)
                leave = min(leave, b)
        if hit and leave > enter:
            best = min(best, t + enter)
    return best


@numba.njit(**_FAST)
def _lcp_step(t0, hs, ws, iw, mu, inv_rho2, half_l, half_w, solver, speed, tol, jam_pen, M, qv, T,
              basis, z):
    """One step of :func:`meso_gym.physics.fixed_step.push_kernel`'s kind over ``hs`` (s) from
    ``t0`` and the pose in row ``_WQ``: contacts of the tips within reach, the step LCP
    (the same solvers, mode order and tolerances), the same jam test.

    On success writes output slot ``_S0`` (forces per tip divided by ``hs``, normals,
    and in row ``_QD`` the displacement divided by ``hs``), updates the modes in ``iw``
    and returns ``(True, lemke_fallbacks)``; ``(False, ...)`` where the step has no
    valid solution (a jam, or a step too long to resolve one). ``M``, ``qv``, ``T``,
    ``basis``, ``z`` are the Lemke solver's work arrays.
    """
    fallbacks = 0
    t1 = t0 + hs
    reach = 4.0 * speed * hs + 1.0
    for i in range(_MAX_TIPS):
        if ws[_WTIP + i, 4] != 0.0:
            g, nx, ny, rx, ry = tip_geometry(ws[_WQ, 0], ws[_WQ, 1], ws[_WQ, 2],
                                             ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * t0,
                                             ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * t0, half_l, half_w)
            r = _WGEO + i
            ws[r, 0], ws[r, 1], ws[r, 2], ws[r, 3], ws[r, 4] = g, nx, ny, rx, ry
    ok = True
    k = 0
    dq0 = 0.0
    dq1 = 0.0
    dq2 = 0.0
    for attempt in range(2):
        ok, k, failed = solve_step_contacts(ws, iw, _WGEO, _WTIP, _IINC, _IMODE, attempt == 1, hs,
                                            reach, mu, inv_rho2, solver, tol, jam_pen, M, qv, T,
                                            basis, z, True)
        fallbacks += failed
        if not ok:
            break
        dq0, dq1, dq2 = body_motion(ws, k, inv_rho2)
        if attempt == 1:
            break
        redo = False
        for i in range(_MAX_TIPS):
            if ws[_WTIP + i, 4] == 0.0:
                continue
            included = False
            for a2 in range(k):
                if iw[_IINC, a2] == i:
                    included = True
            if not included:
                g, _, _, _, _ = tip_geometry(ws[_WQ, 0] + dq0, ws[_WQ, 1] + dq1, ws[_WQ, 2] + dq2,
                                             ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * t1,
                                             ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * t1, half_l, half_w)
                if g < 0.0:
                    redo = True
        if not redo:
            break
    if not ok:
        return False, fallbacks
    pen = 0.0
    for a in range(k):
        _, gap_new, _ = step_mode(ws, k, a, tol)
        pen = max(pen, COMPLIANCE * ws[_WPN, a] - gap_new)
    if pen > jam_pen:
        return False, fallbacks
    o = _WOUT + 9 * _S0
    for r in range(9):
        for i in range(_MAX_TIPS):
            ws[o + r, i] = 0.0
    for i in range(_MAX_TIPS):
        iw[_IMODE, i] = 0
    for a in range(k):
        i = iw[_IINC, a]
        iw[_IMODE, i], _, _ = step_mode(ws, k, a, tol)
        ws[o + _LN, i] = ws[_WPN, a] / hs
        ws[o + _LT, i] = ws[_WPT, a] / hs
        ws[o + _NX, i] = ws[_WWN + a, 0]
        ws[o + _NY, i] = ws[_WWN + a, 1]
    ws[o + _QD, 0], ws[o + _QD, 1], ws[o + _QD, 2] = dq0 / hs, dq1 / hs, dq2 / hs
    return True, fallbacks


@numba.njit(**_FAST)
def _dense(h, sigma, ws):
    """Dormand–Prince quartic dense output at ``t + sigma h`` of the step from the pose in
    row ``_WQ`` with stages in rows ``_WK``, into row ``_WY``."""
    s1 = sigma
    s2 = s1 * sigma
    s3 = s2 * sigma
    s4 = s3 * sigma
    for c in range(3):
        acc = 0.0
        for j in range(7):
            r = _WTAB + 8 + j
            acc += ws[_WK + j, c] * (ws[r, 0] * s1 + ws[r, 1] * s2 + ws[r, 2] * s3 + ws[r, 3] * s4)
        ws[_WY, c] = ws[_WQ, c] + h * acc


@numba.njit(**_JIT)
def _grow(rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal):
    """The record's arrays with twice the capacity."""
    n = rec_t.shape[0]
    t2, q2, qd2, mo2, pn2, pt2, no2 = _record_arrays(2 * n)
    t2[:n] = rec_t
    q2[:n] = rec_q
    qd2[:n] = rec_qdot
    mo2[:n] = rec_modes
    pn2[:n] = rec_pn
    pt2[:n] = rec_pt
    no2[:n] = rec_normal
    return t2, q2, qd2, mo2, pn2, pt2, no2


@numba.njit(**_FAST)
def _put(r, t, q0, q1, q2, ws, slot, iw, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt,
         rec_normal):
    """Store record ``r``: time, pose, the segment's modes (``iw[_ISM]``) and the
    velocity, forces, normals of ``slot``."""
    o = _WOUT + 9 * slot
    rec_t[r] = t
    rec_q[r, 0], rec_q[r, 1], rec_q[r, 2] = q0, q1, q2
    rec_qdot[r, 0], rec_qdot[r, 1], rec_qdot[r, 2] = ws[o + _QD, 0], ws[o + _QD, 1], ws[o + _QD, 2]
    for i in range(_MAX_TIPS):
        rec_modes[r, i] = iw[_ISM, i]
        on = iw[_ISM, i] != MODE_NONE
        rec_pn[r, i] = ws[o + _LN, i] if on else 0.0
        rec_pt[r, i] = ws[o + _LT, i] if on else 0.0
        rec_normal[r, i, 0] = ws[o + _NX, i] if on else 0.0
        rec_normal[r, i, 1] = ws[o + _NY, i] if on else 0.0


@numba.njit(**_FAST)
def _dp5_step(t, h, ws, iw, mu, inv_rho2, half_l, half_w, radius, inv_speed):
    """One Dormand–Prince 5(4) step of ``h`` (s) from ``(t, q)`` (``q`` in row
    ``_WQ``, slot ``_S0`` holding ``f(t, q)``): the stages in rows ``_WK``, the new pose
    in row ``_WY5`` and ``f`` there in slot ``_S1``.

    Returns ``(good, error_um, sigma_dip, evaluations)``: whether every stage was
    solvable, the local error estimate (µm, the angle as arc at ``radius``), the first
    stage fraction at which an event function was negative (2 if none), and the
    right-hand sides evaluated."""
    o0 = _WOUT + 9 * _S0
    o1 = _WOUT + 9 * _S1
    oS = _WOUT + 9 * _SS
    for c in range(3):
        ws[_WK + 0, c] = ws[o0 + _QD, c]
    sig_dip = 2.0
    for s in range(1, 6):
        for c in range(3):
            acc = 0.0
            for j in range(s):
                acc += ws[_WTAB + s, j] * ws[_WK + j, c]
            ws[_WY, c] = ws[_WQ, c] + h * acc
        if not _rhs(t + ws[_WTAB + s, 6] * h, _SS, ws, iw, mu, inv_rho2, half_l, half_w):
            return False, 0.0, sig_dip, s
        for c in range(3):
            ws[_WK + s, c] = ws[oS + _QD, c]
        if sig_dip > 1.0 and _gmin(_SS, ws, iw, mu, inv_speed)[0] < 0.0:
            sig_dip = ws[_WTAB + s, 6]
    for c in range(3):
        acc = 0.0
        for j in range(6):
            acc += ws[_WTAB + 6, j] * ws[_WK + j, c]
        ws[_WY5, c] = ws[_WQ, c] + h * acc
        ws[_WY, c] = ws[_WY5, c]
    if not _rhs(t + h, _S1, ws, iw, mu, inv_rho2, half_l, half_w):
        return False, 0.0, sig_dip, 6
    err = 0.0
    for c in range(3):
        ws[_WK + 6, c] = ws[o1 + _QD, c]
    for c in range(3):
        acc = 0.0
        for j in range(7):
            acc += ws[_WTAB + 7, j] * ws[_WK + j, c]
        err = max(err, abs(h * acc) * (radius if c == 2 else 1.0))
    return True, err, sig_dip, 6


@numba.njit(**_FAST)
def _gap_dip(t, h, radius, speed, ws, iw, half_l, half_w):
    """The first fraction of the step (2 if none) at which a separated tip may have
    landed inside it, though its gap is positive at both ends (a corner grazing it).

    Conservative advancement along the dense output: the gap cannot close faster than
    the tip's speed plus the part's (its largest stage velocity at ``radius``, with a
    margin), so from a point at gap ``g`` no landing happens within ``g`` / that speed;
    the walk stops where the gap is negative (an event to locate) or past the step.
    """
    o0 = _WOUT + 9 * _S0
    o1 = _WOUT + 9 * _S1
    vpart = 0.0
    for j in range(7):
        vpart = max(vpart, math.hypot(ws[_WK + j, 0], ws[_WK + j, 1]) + abs(ws[_WK + j, 2]) * radius)
    vmax = 1.5 * (speed + vpart)
    sig = 2.0
    for i in range(_MAX_TIPS):
        if ws[_WTIP + i, 4] == 0.0 or iw[_IMODE, i] != 0:
            continue
        floor = ws[_WFLOOR, i]
        a0 = ws[o0 + _GAP, i] - floor
        a1 = ws[o1 + _GAP, i] - floor
        if not (a0 > 0.0 and a1 > 0.0) or a0 + a1 > h * vmax:
            continue  # an end already shows it, or the tip is out of reach all along
        sg = 0.0
        g = a0
        safe_end = 1.0 - a1 / (h * vmax)  # nor can it land this close to the step's end
        for _ in range(200):
            sg += max(g / (h * vmax), 1e-4)
            if sg >= safe_end or sg >= sig:
                break
            _dense(h, sg, ws)
            tt = t + sg * h
            gap, _, _, _, _ = tip_geometry(ws[_WY, 0], ws[_WY, 1], ws[_WY, 2],
                                       ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * tt,
                                       ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * tt, half_l, half_w)
            g = gap - floor
            if g < 0.0:
                sig = sg
                break
    return sig


@numba.njit(**_FAST)
def _find_event(t, h, sig_dip, h_loc, ws, iw, mu, inv_rho2, half_l, half_w, inv_speed, radius):
    """The first event in an accepted step of ``h`` (s) from ``(t, q)``.

    An event function negative at the step's end, at a stage (``sig_dip``, confirmed on
    the dense output) or a tip's gap closing inside the step (:func:`_gap_dip`)
    brackets an event; the Illinois method on the smallest event function then narrows
    the bracket to ``h_loc`` (s). Returns ``(sigma, evaluations)``: 1 if the step has no
    event, else the bracket's valid left end as a fraction of the step, its pose in
    row ``_WQA`` and its right-hand side in slot ``_SA``.
    """
    evals = 0
    speed = 1.0 / inv_speed
    gb, fid = _gmin(_S1, ws, iw, mu, inv_speed)
    sig_b = 1.0 if gb < 0.0 else 2.0
    sig_g = _gap_dip(t, h, radius, speed, ws, iw, half_l, half_w)
    for sig_c in (sig_dip, sig_g):
        if sig_c < sig_b:  # confirm on the dense output
            _dense(h, sig_c, ws)
            good = _rhs(t + sig_c * h, _SS, ws, iw, mu, inv_rho2, half_l, half_w)
            evals += 1
            gc, fc = _gmin(_SS, ws, iw, mu, inv_speed) if good else (-1.0, -1)
            if gc < 0.0:
                sig_b = sig_c
                gb = gc
                fid = fc
    if sig_b > 1.0:
        return 1.0, evals
    # Illinois on the event function found negative at the bracket's right end (another
    # one negative at a new point takes over), keeping the valid left end (pose in row
    # _WQA, right-hand side in slot _SA)
    sa = 0.0
    for c in range(3):
        ws[_WQA, c] = ws[_WQ, c]
    _copy_slot(ws, _S0, _SA)
    # (gb is the value of function fid at sig_b; fid < 0: an unsolvable mode set there)
    ga = _gfun(_SA, ws, iw, mu, inv_speed, fid) if fid >= 0 else 1.0
    side = 0
    for _ in range(100):
        w = sig_b - sa
        if w * h <= h_loc:
            break
        if fid < 0 or not ga > 0.0 or not gb < 0.0:
            sc = sa + 0.5 * w
        else:
            sc = sig_b - gb * w / (gb - ga)
            # step a little past the estimate, away from the end that moved last, so that
            # an accurate estimate closes the bracket from both sides
            nudge = 0.4 * h_loc / h
            if side == 1:
                sc += nudge
            elif side == -1:
                sc -= nudge
            if not sa < sc < sig_b:
                sc = sa + 0.5 * w
            sc = min(max(sc, sa + 1e-7 * w), sig_b - 1e-7 * w)
        _dense(h, sc, ws)
        good = _rhs(t + sc * h, _SS, ws, iw, mu, inv_rho2, half_l, half_w)
        evals += 1
        if good:
            g_all, f_all = _gmin(_SS, ws, iw, mu, inv_speed)
        else:
            g_all, f_all = -1.0, -1
        if g_all < 0.0:
            if f_all != fid:  # another event comes first: track it from here
                fid = f_all
                ga = _gfun(_SA, ws, iw, mu, inv_speed, fid) if fid >= 0 else 1.0
                side = 0
            gc = _gfun(_SS, ws, iw, mu, inv_speed, fid) if fid >= 0 else -1.0
            sig_b = sc
            gb = gc
            if side == -1:
                ga *= 0.5
            side = -1
        else:
            gc = _gfun(_SS, ws, iw, mu, inv_speed, fid) if fid >= 0 else 1.0
            sa = sc
            ga = gc
            for c in range(3):
                ws[_WQA, c] = ws[_WY, c]
            _copy_slot(ws, _SS, _SA)
            if side == 1:
                gb *= 0.5
            side = 1
    return sa, evals


# ---- the stages of _run --------------------------------------------------------------------
_ADVANCED, _AGAIN, _JAMMED = 0, 1, 2
"""What a short LCP step did: took its segment, is to be tried again (shorter), or jammed."""


@numba.njit(**_FAST)
def _touching(iw):
    """Whether any tip slot is in an active contact mode."""
    for i in range(_MAX_TIPS):
        if iw[_IMODE, i] != 0:
            return True
    return False


@numba.njit(**_FAST)
def _ode_segment(t, h_ode, h_max, h_micro, h_loc, ode_tol, duration_s, ws, iw, stats, mu, inv_rho2,
                 half_l, half_w, radius, inv_speed, keep_records, t_rec, rec_dt, n_rec, rec_t, rec_q,
                 rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal):
    """One Dormand–Prince step from ``t`` (s) in the current mode set, cut at its first
    event; the records due inside it stored from the dense output.

    :returns: ``(advanced, t1, event_rec, h_ode, ode_ready, need_lcp, n_rec, t_rec)``:
        whether a segment ``[t, t1]`` was taken (its end state in row ``_WQ`` and slot
        ``_S0``), whether it ends at an event, the next step size, and the mode flags.
    """
    q = ws[_WQ]
    ode_ready, need_lcp = True, False
    h = min(h_ode, h_max, duration_s - t)
    if duration_s - t - h < 1e-3 * h:
        h = duration_s - t
    good, err, sig_dip, evals = _dp5_step(t, h, ws, iw, mu, inv_rho2, half_l, half_w, radius, inv_speed)
    stats[0] += evals
    if not good or err > ode_tol:
        stats[2] += 1
        h_ode = h * (0.25 if not good else max(0.2, 0.9 * (ode_tol / err) ** 0.2))
        if h_ode < h_micro:  # the ODE cannot resolve this: short LCP steps
            h_ode = h_micro
            ode_ready, need_lcp = False, True
        return False, t, False, h_ode, ode_ready, need_lcp, n_rec, t_rec
    # events in the step: at its end, at a stage, or a gap dipping inside it
    sa, evals = _find_event(t, h, sig_dip, h_loc, ws, iw, mu, inv_rho2, half_l, half_w, inv_speed, radius)
    stats[0] += evals
    event_rec = False
    if sa < 1.0:
        stats[5] += 1
        ode_ready, need_lcp = False, True
        if sa <= 0.0:
            return False, t, False, h_ode, ode_ready, need_lcp, n_rec, t_rec
        t1 = t + sa * h
        event_rec = True
    else:
        t1 = t + h
    # records due inside the step, from the dense output
    while keep_records and t_rec + rec_dt < t1 - 1e-9 * rec_dt:
        tr = t_rec + rec_dt
        _dense(h, (tr - t) / h, ws)
        _rhs(tr, _SS, ws, iw, mu, inv_rho2, half_l, half_w)
        stats[0] += 1
        _put(n_rec, tr, ws[_WY, 0], ws[_WY, 1], ws[_WY, 2], ws, _SS, iw, rec_t, rec_q,
             rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal)
        n_rec += 1
        t_rec = tr
    if event_rec:
        for c in range(3):
            ws[_WQ, c] = ws[_WQA, c]
        _copy_slot(ws, _SA, _S0)
    else:
        for c in range(3):
            ws[_WQ, c] = ws[_WY5, c]
        _copy_slot(ws, _S1, _S0)
        h_ode = h * min(5.0, max(0.2, 0.9 * (ode_tol / max(err, 1e-300)) ** 0.2))
        drift = _project(t1, ws, iw, inv_rho2, half_l, half_w)
        if drift > _PROJECT_TOL_UM:
            for c in range(3):
                ws[_WY, c] = q[c]
            good = _rhs(t1, _S0, ws, iw, mu, inv_rho2, half_l, half_w)
            stats[0] += 1
            if not good:
                ode_ready, need_lcp = False, True
        if ode_ready and _gmin(_S0, ws, iw, mu, inv_speed)[0] <= 0.0:
            ode_ready, need_lcp = False, True
    stats[1] += 1
    return True, t1, event_rec, h_ode, ode_ready, need_lcp, n_rec, t_rec


@numba.njit(**_FAST)
def _flight(t, duration_s, h_micro, ws, iw, stats, half_l, half_w):
    """Nothing touches, so the part is still: fly from ``t`` to the first landing (or the
    end of the push). :returns: ``(advanced, t1, event_rec)``; not advanced when a tip
    lands at once (a short LCP step is due)."""
    t_land = _landing_time(t, ws, half_l, half_w)
    if not t_land > t + 0.01 * h_micro:
        return False, t, False
    o0 = _WOUT + 9 * _S0
    for r in range(9):
        for i in range(_MAX_TIPS):
            ws[o0 + r, i] = 0.0
    for i in range(_MAX_TIPS):
        iw[_ISM, i] = MODE_NONE
    stats[4] += 1
    return True, min(t_land, duration_s), t_land < duration_s


@numba.njit(**_FAST)
def _short_step(t, duration_s, h_micro, h_jam_min, hs_cap, step_um, ws, iw, stats, mu, inv_rho2,
                half_l, half_w, solver, speed, inv_speed, tol, jam_pen, M, qv, T, basis, z):
    """A short step of the fixed-step kernel's kind from ``t`` (:func:`_lcp_step`), no longer
    than the contact forces allow near a jam, cut where a tip lands.

    :returns: ``(flow, t1, event_rec, hs_cap, need_lcp, lemke_fallbacks)``, ``flow`` one of
        :data:`_ADVANCED` (the pose in row ``_WQ`` moved to ``t1``), :data:`_AGAIN` (try
        again with the new ``hs_cap``) and :data:`_JAMMED`.
    """
    o0 = _WOUT + 9 * _S0
    q = ws[_WQ]
    # near a jam the forces grow like 1/distance: shorten the step to match
    lam_max = 0.0
    for i in range(_MAX_TIPS):
        lam_max = max(lam_max, ws[o0 + _LN, i] * inv_speed)
    hs = h_micro * min(1.0, JAM_STEP_FORCE_RATIO / max(lam_max, 1e-300))
    hs = min(max(hs, h_jam_min), hs_cap, duration_s - t)
    hs_full = hs
    for i in range(_MAX_TIPS):  # end the step where a tip lands
        if ws[_WTIP + i, 4] == 0.0 or iw[_IMODE, i] != 0:
            continue
        gap, nx, ny, rx, ry = tip_geometry(q[0], q[1], q[2], ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * t,
                                       ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * t, half_l, half_w)
        vx = ws[_WTIP + i, 2] - (ws[o0 + _QD, 0] - ws[o0 + _QD, 2] * ry)
        vy = ws[_WTIP + i, 3] - (ws[o0 + _QD, 1] + ws[o0 + _QD, 2] * rx)
        approach = (nx * vx + ny * vy) * hs
        if gap > 1e-6 * step_um and approach > gap and gap / approach * hs > 0.01 * h_micro:
            hs = gap / approach * hs
    for i in range(_MAX_TIPS):
        iw[_ISAVE, i] = iw[_IMODE, i]
    ok, fb = _lcp_step(t, hs, ws, iw, mu, inv_rho2, half_l, half_w, solver, speed, tol, jam_pen,
                       M, qv, T, basis, z)
    stats[3] += 1
    if ok and hs > h_jam_min:
        # the step's own forces: no longer than the step their size allows
        lam_step = 0.0
        for i in range(_MAX_TIPS):
            lam_step = max(lam_step, ws[o0 + _LN, i] * inv_speed)
        if lam_step * hs > 1.1 * JAM_STEP_FORCE_RATIO * h_micro:
            hs_cap = max(JAM_STEP_FORCE_RATIO * h_micro / lam_step, h_jam_min)
            for i in range(_MAX_TIPS):
                iw[_IMODE, i] = iw[_ISAVE, i]
            return _AGAIN, t, False, hs_cap, True, fb
    if not ok:
        stats[6] += 1
        if hs > h_jam_min:  # close in on the jam
            return _AGAIN, t, False, 0.5 * hs, True, fb
        return _JAMMED, t, False, hs_cap, True, fb
    q[0] += ws[o0 + _QD, 0] * hs
    q[1] += ws[o0 + _QD, 1] * hs
    q[2] += ws[o0 + _QD, 2] * hs
    for i in range(_MAX_TIPS):
        m = iw[_IMODE, i]
        iw[_ISM, i] = MODE_NONE if m == 0 else (MODE_STICK if m == 1 else MODE_SLIDE)
    # while the forces are past the jam threshold the ODE cannot start: go on
    # with short steps (and skip the velocity-level search that would fail)
    need_lcp = False
    for i in range(_MAX_TIPS):
        if ws[o0 + _LN, i] * inv_speed > JAM_FORCE_RATIO:
            need_lcp = True
    return _ADVANCED, t + hs, hs < hs_full, math.inf, need_lcp, fb  # hs < hs_full: a landing


@numba.njit(**_FAST)
def _start_stretch(t, ws, iw, stats, mu, inv_rho2, half_l, half_w, speed, inv_speed):
    """Set up an ODE stretch at ``t``: the modes at velocity level, the state in slot
    ``_S0``. :returns: ``(need_lcp, ode_ready)``; neither when every tip leaves (fly)."""
    o0 = _WOUT + 9 * _S0
    q = ws[_WQ]
    for i in range(_MAX_TIPS):
        if iw[_IMODE, i] != 0:
            iw[_IEDGE, i] = _edge_of(q[0], q[1], q[2], ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * t,
                                     ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * t, half_l, half_w)
    if not _rate_modes(t, ws, iw, mu, inv_rho2, half_l, half_w, speed):
        return True, False
    if not _touching(iw):
        return False, False  # every tip leaves: fly
    _project(t, ws, iw, inv_rho2, half_l, half_w)
    for c in range(3):
        ws[_WY, c] = q[c]
    good = _rhs(t, _S0, ws, iw, mu, inv_rho2, half_l, half_w)
    stats[0] += 1
    for i in range(_MAX_TIPS):
        ws[_WFLOOR, i] = min(ws[o0 + _GAP, i], 0.0) - _GAP_TOL_UM
    if not good or _gmin(_S0, ws, iw, mu, inv_speed)[0] <= 0.0:
        return True, False
    for i in range(_MAX_TIPS):
        m = iw[_IMODE, i]
        iw[_ISM, i] = MODE_NONE if m == 0 else (MODE_STICK if m == 1 else MODE_SLIDE)
    return False, True


@numba.njit(**_FAST)
def _close_segment(t1, first, event_rec, end_s, rec_dt, keep_records, ws, iw, n_steps, seen, max_force,
                   max_pen, n_rec, t_rec, half_l, half_w, rec_t, rec_q, rec_qdot, rec_modes, rec_pn,
                   rec_pt, rec_normal):
    """Close the segment ending at ``t1``: count it, its modes, forces and penetration, and
    store a record where one is due. :returns: ``(n_steps, seen, max_force, max_pen, n_rec,
    t_rec)``."""
    o0 = _WOUT + 9 * _S0
    q = ws[_WQ]
    smodes = iw[_ISM]
    last_modes = iw[_ILAST]
    n_steps += 1
    for i in range(_MAX_TIPS):
        seen |= 1 << (3 * i + smodes[i])
        if smodes[i] != MODE_NONE:  # the segment end's forces, as _put stores them
            max_force = max(max_force, ws[o0 + _LN, i])
        if ws[_WTIP + i, 4] != 0.0:
            gap, _, _, _, _ = tip_geometry(q[0], q[1], q[2], ws[_WTIP + i, 0] + ws[_WTIP + i, 2] * t1,
                                       ws[_WTIP + i, 1] + ws[_WTIP + i, 3] * t1, half_l, half_w)
            max_pen = max(max_pen, -gap)
    changed = first
    for i in range(_MAX_TIPS):
        if smodes[i] != last_modes[i]:
            changed = True
        last_modes[i] = smodes[i]
    at_end = t1 >= end_s
    store = changed or event_rec or t1 - t_rec >= rec_dt * (1.0 - 1e-9)
    if (store and (keep_records or n_rec < 2)) or at_end:
        _put(n_rec, t1, q[0], q[1], q[2], ws, _S0, iw, rec_t, rec_q, rec_qdot, rec_modes,
             rec_pn, rec_pt, rec_normal)
        n_rec += 1
        t_rec = t1
        if first:  # record 0 carries the first segment's modes, forces and velocity
            for c in range(3):
                rec_qdot[0, c] = rec_qdot[1, c]
                rec_modes[0, c] = rec_modes[1, c]
                rec_pn[0, c] = rec_pn[1, c]
                rec_pt[0, c] = rec_pt[1, c]
                rec_normal[0, c, 0] = rec_normal[1, c, 0]
                rec_normal[0, c, 1] = rec_normal[1, c, 1]
    return n_steps, seen, max_force, max_pen, n_rec, t_rec


@numba.njit(**_FAST)
def _run(ws, iw, stats, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal, duration_s,
         step_um, record_um, mu, inv_rho2, half_l, half_w, solver, keep_records, speed, M, qv, T,
         basis, z):
    """The integrator's main loop (module docstring), from and back to the state kept in
    ``ws`` and ``iw``: returns 0 when the push has ended (done or jammed), 1 when the
    record is too full for another pass (grow it and call again)."""
    inv_speed = 1.0 / speed
    travel = speed * duration_s
    h_micro = step_um / MICRO_STEP_DIVISOR / speed
    h_jam_min = step_um / JAM_RESOLUTION_DIVISOR / speed
    tol = 1e-10 + 1e-9 * step_um
    jam_pen = JAM_PENETRATION * step_um
    ode_tol = ODE_TOL_PER_STEP_UM * step_um
    h_max = MAX_STEP_PER_STEP_UM * step_um / speed
    h_loc = EVENT_TOL_PER_STEP_UM * step_um / speed
    radius = math.hypot(half_l, half_w)
    rec_dt = record_um / speed
    end_s = duration_s * (1.0 - 1e-12)
    guard_max = 64 * min(int(travel / step_um), 1 << 40) + 100000
    cap = rec_t.shape[0]
    # the most records one pass stores: the dense ones of a longest step, its end, a jam
    room = (int(MAX_STEP_PER_STEP_UM * step_um / record_um) + 4) if keep_records else 0
    t, t_rec, hs_cap, h_ode, max_pen = ws[_WST, 0], ws[_WST, 1], ws[_WST, 2], ws[_WST, 3], ws[_WST, 4]
    max_force = ws[_WST, 5]
    need_lcp = iw[_IST, 0] != 0  # take a short LCP step next
    ode_ready = iw[_IST, 1] != 0  # the mode set is established, slot _S0 holds the state
    status = iw[_IST, 2]
    n_steps = iw[_IST, 3]
    lemke_fallbacks = iw[_IST, 4]
    seen = iw[_IST, 5]
    first = iw[_IST, 6] != 0
    n_rec = iw[_IST, 7]
    guard = iw[_IST, 8]

    code = 0
    while t < end_s:
        if n_rec + room > cap:
            code = 1  # the record is full: the caller grows it and calls again
            break
        guard += 1
        if guard > guard_max:  # not reached: every other pass advances or halves a step
            break
        if ode_ready:
            advanced, t1, event_rec, h_ode, ode_ready, need_lcp, n_rec, t_rec = _ode_segment(
                t, h_ode, h_max, h_micro, h_loc, ode_tol, duration_s, ws, iw, stats, mu, inv_rho2,
                half_l, half_w, radius, inv_speed, keep_records, t_rec, rec_dt, n_rec, rec_t, rec_q,
                rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal)
            if not advanced:
                continue
        else:
            advanced, t1, event_rec = False, t, False
            if not need_lcp and not _touching(iw):
                advanced, t1, event_rec = _flight(t, duration_s, h_micro, ws, iw, stats, half_l, half_w)
                need_lcp = not advanced
            if not advanced and need_lcp:
                flow, t1, event_rec, hs_cap, need_lcp, fb = _short_step(
                    t, duration_s, h_micro, h_jam_min, hs_cap, step_um, ws, iw, stats, mu, inv_rho2,
                    half_l, half_w, solver, speed, inv_speed, tol, jam_pen, M, qv, T, basis, z)
                lemke_fallbacks += fb
                if flow == _AGAIN:
                    continue
                if flow == _JAMMED:
                    status = STATUS_JAMMED
                    break
                advanced = True
            if not advanced:
                need_lcp, ode_ready = _start_stretch(t, ws, iw, stats, mu, inv_rho2, half_l, half_w,
                                                     speed, inv_speed)
                continue
        n_steps, seen, max_force, max_pen, n_rec, t_rec = _close_segment(
            t1, first, event_rec, end_s, rec_dt, keep_records, ws, iw, n_steps, seen, max_force,
            max_pen, n_rec, t_rec, half_l, half_w, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt,
            rec_normal)
        first = False
        t = t1
    ws[_WST, 0], ws[_WST, 1], ws[_WST, 2], ws[_WST, 3], ws[_WST, 4] = t, t_rec, hs_cap, h_ode, max_pen
    ws[_WST, 5] = max_force
    iw[_IST, 0] = 1 if need_lcp else 0
    iw[_IST, 1] = 1 if ode_ready else 0
    iw[_IST, 2] = status
    iw[_IST, 3] = n_steps
    iw[_IST, 4] = lemke_fallbacks
    iw[_IST, 5] = seen
    iw[_IST, 6] = 1 if first else 0
    iw[_IST, 7] = n_rec
    iw[_IST, 8] = guard
    return code


@numba.njit(**_JIT)
def push_kernel_ode_stats(q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu,
                          inv_rho2, half_l, half_w, solver, keep_records=True):
    """:func:`push_kernel_ode`'s first 13 elements and a 14th, an int64 array of the work
    counters named in :data:`STAT_NAMES`."""
    keep = True if keep_records else False  # a bool, also where the argument is omitted
    (n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal, status, n_steps,
     max_pen, fallbacks, seen, _, stats) = _push_ode(
        q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu, inv_rho2, half_l,
        half_w, solver, keep)
    return (n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal, status, n_steps,
            max_pen, fallbacks, seen, stats)


@numba.njit(**_JIT)
def _push_ode(q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu, inv_rho2,
              half_l, half_w, solver, keep_records):
    """:func:`push_kernel_ode`'s 14 elements and a 15th, the work counters."""
    stats = np.zeros(_N_STATS, np.int64)
    speed = _max_tip_speed(tip_present, tip_vel)
    travel = speed * duration_s
    cap = 4
    if keep_records:
        cap = 16 + 2 * min(int(travel / record_um), 1 << 20)
    rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal = _record_arrays(cap)
    q = q0.copy()
    rec_q[0] = q
    n_rec = 1
    max_pen = 0.0
    if _starts_inside(q, tips0, tip_present, half_l, half_w):
        return (n_rec, rec_t[:1], rec_q[:1], rec_qdot[:1], rec_modes[:1], rec_pn[:1],
                rec_pt[:1], rec_normal[:1], STATUS_BAD_START, 0, max_pen, 0, _NONE_SEEN, 0.0, stats)
    if not travel > 0.0:
        return (n_rec, rec_t[:1], rec_q[:1], rec_qdot[:1], rec_modes[:1], rec_pn[:1],
                rec_pt[:1], rec_normal[:1], STATUS_DONE, 0, max_pen, 0, _NONE_SEEN, 0.0, stats)

    ws = np.zeros((_WROWS, _WCOLS))
    iw = np.zeros((_IROWS, _ICOLS), np.int64)
    for c in range(3):
        ws[_WQ, c] = q[c]
    for i in range(_MAX_TIPS):
        if tip_present[i]:
            ws[_WTIP + i, 0], ws[_WTIP + i, 1] = tips0[i, 0], tips0[i, 1]
            ws[_WTIP + i, 2], ws[_WTIP + i, 3] = tip_vel[i, 0], tip_vel[i, 1]
            ws[_WTIP + i, 4] = 1.0
    tab = _tableau()
    for r in range(15):
        for c in range(7):
            ws[_WTAB + r, c] = tab[r, c]
    ws[_WST, 2] = math.inf  # hs_cap
    ws[_WST, 3] = 8.0 * step_um / speed  # h_ode
    iw[_IST, 2] = STATUS_DONE
    iw[_IST, 6] = 1  # first
    iw[_IST, 7] = 1  # n_rec
    # work arrays of the reference Lemke solver (4k ≤ 12 unknowns)
    M = np.zeros((4 * _MAX_TIPS, 4 * _MAX_TIPS))
    qv = np.zeros(4 * _MAX_TIPS)
    T = np.zeros((4 * _MAX_TIPS, 8 * _MAX_TIPS + 2))
    basis = np.zeros(4 * _MAX_TIPS, np.int64)
    z = np.zeros(4 * _MAX_TIPS)
    keep = True if keep_records else False  # a bool, also where the argument is omitted
    while _run(ws, iw, stats, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal,
               float(duration_s), float(step_um), float(record_um), float(mu), float(inv_rho2),
               float(half_l), float(half_w), solver, keep, speed, M, qv, T, basis, z) == 1:
        rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal = _grow(
            rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal)
    t = ws[_WST, 0]
    max_pen = ws[_WST, 4]
    max_force = ws[_WST, 5]
    status = iw[_IST, 2]
    n_steps = iw[_IST, 3]
    lemke_fallbacks = iw[_IST, 4]
    seen = iw[_IST, 5]
    n_rec = iw[_IST, 7]
    if status == STATUS_JAMMED and rec_t[n_rec - 1] < t:
        if n_rec >= rec_t.shape[0]:
            rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal = _grow(
                rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal)
        rec_t[n_rec] = t
        rec_q[n_rec, 0], rec_q[n_rec, 1], rec_q[n_rec, 2] = ws[_WQ, 0], ws[_WQ, 1], ws[_WQ, 2]
        for i in range(_MAX_TIPS):
            rec_modes[n_rec, i] = iw[_ILAST, i]
        n_rec += 1
    if seen == 0:  # jammed before any segment: the record holds only "none"
        seen = _NONE_SEEN
    return (n_rec, rec_t[:n_rec], rec_q[:n_rec], rec_qdot[:n_rec], rec_modes[:n_rec],
            rec_pn[:n_rec], rec_pt[:n_rec], rec_normal[:n_rec], status, n_steps, max_pen,
            lemke_fallbacks, seen, max_force, stats)


@numba.njit(**_JIT)
def push_kernel_ode(q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu, inv_rho2,
                    half_l, half_w, solver, keep_records=True):
    """Simulate one push by the event-driven ODE method (module docstring); a drop-in
    for :func:`meso_gym.physics.fixed_step.push_kernel`, with the same arguments and return.

    :param q0: initial pose ``(x µm, y µm, θ rad)``, shape (3,).
    :param tips0: tip positions at t = 0 (µm), shape (3, 2); rows of absent tips unused.
    :param tip_present: which tip slots exist, shape (3,) bool.
    :param tip_vel: tip velocities (µm/s), shape (3, 2).
    :param duration_s: push duration (s).
    :param step_um: base step (µm of probe travel): it scales the ODE's error tolerance
        and longest step, the short LCP steps at events and the jam resolution.
    :param record_um: probe travel between stored samples (µm).
    :param mu: friction coefficient; ``inv_rho2``: ``e_x/e_θ`` (1/µm²);
        ``half_l``, ``half_w``: the part's half length and half width (µm).
    :param solver: the short LCP steps' solver (``SOLVER_MODES`` or ``SOLVER_LEMKE``).
    :param keep_records: ``False`` keeps only the first two samples and the last.
    :returns: ``(n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal,
        status, n_steps, max_penetration_um, lemke_fallbacks, modes_seen, max_normal_force)``
        as :func:`meso_gym.physics.fixed_step.push_kernel`; ``n_steps`` counts ODE steps, short LCP
        steps and flights, the record's velocities and forces are instantaneous, and
        ``max_normal_force`` (divided by ``e_x``, µm/s) is taken at the segments' ends
        (module docstring).
    """
    keep = True if keep_records else False  # a bool, also where the argument is omitted
    (n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal, status, n_steps,
     max_pen, fallbacks, seen, max_force, _) = _push_ode(
        q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu, inv_rho2, half_l,
        half_w, solver, keep)
    return (n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal, status, n_steps,
            max_pen, fallbacks, seen, max_force)
