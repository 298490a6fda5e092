"""Compiled core of the quasi-static complementarity time-stepper (numba).

One call simulates one whole push. Each step moves the probes by their velocity times
the step, and solves for the part's displacement ``Δq`` and the contact impulses ``p``:

    E Δq = Σ_i (w_n^i p_n^i + w_t^i p_t^i)                         (quasi-static balance)
    0 ≤ p_n^i  ⊥  g_i + w_n^iᵀ Δq − n_i·Δtip_i + ε p_n^i ≥ 0        (non-penetration)
    |p_t^i| ≤ μ p_n^i, sticking: ρ_i + ε p_t^i = 0, sliding: p_t^i = −μ p_n^i sign(ρ_i)

with ``ρ_i = w_t^iᵀ Δq − t_i·Δtip_i`` the tangential slip of the part relative to tip
``i`` over the step, ``n_i`` the contact normal pointing into the part and ``t_i`` its
left perpendicular. Impulses are scaled by ``1/e_x`` so they are in µm, and ``ε`` is a
tiny contact compliance (:data:`meso_gym.physics.contact.COMPLIANCE`, relative): it makes statically
indeterminate contact sets (two sticking tips on one edge) have unique, load-sharing
forces, and changes the motion by ``ε`` relative (10⁻⁸).

Two solvers for the same LCP (:mod:`meso_gym.physics.contact`, shared with the event-driven
integrator):

* :data:`~meso_gym.physics.contact.SOLVER_MODES` (fast path): the complete mode search,
  :func:`meso_gym.physics.contact.search_modes`, the previous step's modes tried first.
* :data:`~meso_gym.physics.contact.SOLVER_LEMKE` (reference):
  :func:`meso_gym.physics.contact.solve_lemke` at every step. Lemke
  can end on a ray where a solution exists (seen with a separated contact whose tip slides
  past); such steps fall back to the complete mode search and are counted
  (``lemke_fallback_steps``), so a test can tell pure-Lemke runs from the rest.

Step control: the base step is ``step_um`` of probe travel. While no tip is within
reach the part cannot move, so the moving tips fly to where one could first touch in a
single step; a pushing tip that lands mid-step ends the step at its landing; during
two-point sticking (rigid translation, exact for any step) the step doubles up to
``record_um``, and falls back to the base step when another tip comes near; and a step
that would jam is halved down to ``step_um/64`` to locate the jam.

A jam (the rigid model has no solution: the part is wedged between probes whose friction
cones face each other) shows as no consistent mode, a Lemke ray, or a step whose only
solution penetrates by more than :data:`JAM_PENETRATION` of the step; the push stops at
the last valid pose and reports it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from meso_gym.physics import contact
from meso_gym.physics.contact import (
    COMPLIANCE,
    ROW_PN,
    ROW_PT,
    body_motion,
    solve_step_contacts,
    step_mode,
    tip_geometry,
    tip_geometry_cs,
)

JAM_PENETRATION = 1e-4
"""A step whose contact forces are so large that the compliance alone lets a tip sink
deeper than this fraction of the probe's travel in that step (0.2 nm for 2 µm steps;
ordinary pushes sink ~1e-8 of it) is a jam, not a solution of the rigid model."""


MODE_NONE = 0
"""Tip not touching the part (separated, or absent)."""
MODE_STICK = 1
"""Tip in sticking contact."""
MODE_SLIDE = 2
"""Tip in sliding contact."""

STATUS_DONE = 0
STATUS_JAMMED = 1
STATUS_BAD_START = 2
"""A tip starts inside the part (deeper than :data:`START_TOLERANCE_UM`); nothing ran."""
START_TOLERANCE_UM = 1e-6

_MAX_TIPS = contact.MAX_CONTACTS
"""Tip slots: the DTP's top and bottom tips and the STP."""
_GEO_ROW = contact.ROWS
"""Float workspace rows ``_GEO_ROW + i``: tip slot ``i``'s geometry at the step's start
(gap, normal, arm), the rows :func:`~meso_gym.physics.contact.solve_step_contacts` reads."""
_TIP_ROW = _GEO_ROW + _MAX_TIPS
"""Float workspace rows ``_TIP_ROW + i``: tip slot ``i``'s start (µm), velocity (µm/s)
and presence (1/0)."""
_INC_IROW, _MODE_IROW = contact.INT_ROWS, contact.INT_ROWS + 1
"""Int workspace rows: each contact's tip slot, and each tip slot's mode of the last step."""
_NONE_SEEN = (1 << 0) | (1 << 3) | (1 << 6)
"""``modes_seen`` of a push with no step: every tip slot in :data:`MODE_NONE`."""


@numba.njit(cache=True)
def _record_arrays(cap):
    """A push record's arrays for ``cap`` samples: times, poses, velocities, modes, normal
    and tangential forces, contact normals."""
    return (np.zeros(cap), np.zeros((cap, 3)), np.zeros((cap, 3)),
            np.zeros((cap, _MAX_TIPS), np.int8), np.zeros((cap, _MAX_TIPS)),
            np.zeros((cap, _MAX_TIPS)), np.zeros((cap, _MAX_TIPS, 2)))


@numba.njit(cache=True)
def _max_tip_speed(tip_present, tip_vel):
    """The fastest present tip's speed (µm/s)."""
    speed = 0.0
    for i in range(_MAX_TIPS):
        if tip_present[i]:
            speed = max(speed, math.hypot(tip_vel[i, 0], tip_vel[i, 1]))
    return speed


@numba.njit(cache=True)
def _starts_inside(q, tips0, tip_present, half_l, half_w):
    """Whether a present tip starts deeper than :data:`START_TOLERANCE_UM` inside the part."""
    for i in range(_MAX_TIPS):
        if tip_present[i]:
            gap, _, _, _, _ = tip_geometry(q[0], q[1], q[2], tips0[i, 0], tips0[i, 1], half_l, half_w)
            if gap < -START_TOLERANCE_UM:
                return True
    return False


# ---- the stages of one step of push_kernel -----------------------------------------------
@numba.njit(cache=True)
def _step_length(q, tips0, tip_present, tip_vel, geo, geo_valid, prev_tip_mode, vq, t0, h, grow,
                 duration_s, hs_cap, speed, step_dt, n_steps, onset_splits, half_l, half_w):
    """The next step's length ``hs`` (s) from ``t0``: the base step times ``grow`` (two-point
    sticking), back to the base step before a new contact, one flight to where a tip could
    first come within reach while none is, or cut at the instant a moving tip lands.
    Fills ``geo`` (each tip's gap, normal and arm at ``t0``) when not ``geo_valid``.

    :returns: ``(hs, reach, grow, landing, onset_splits)``: ``reach`` (µm) the gap within
        which a tip can touch over the step, ``landing`` whether the step ends at a landing.
    """
    # pure translation (two-point sticking) is exact for any step: let it grow
    hs = min(h * grow, duration_s - t0, hs_cap)
    reach = 4.0 * speed * hs + 1.0
    # no tip within reach: the part is still, so carry the moving tips in one step
    # to where one could first come within reach (or to the end of the push)
    free = True
    newcomer = False  # a tip not yet touching comes within reach
    nearest_moving = math.inf
    for i in range(_MAX_TIPS):
        if tip_present[i]:
            if not geo_valid:  # each tip's contact geometry at the step's start
                gap, nx, ny, rx, ry = tip_geometry(q[0], q[1], q[2], tips0[i, 0] + tip_vel[i, 0] * t0,
                                               tips0[i, 1] + tip_vel[i, 1] * t0, half_l, half_w)
                geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4] = gap, nx, ny, rx, ry
            gap = geo[i, 0]
            if gap < reach:
                free = False
                newcomer = newcomer or prev_tip_mode[i] == 0
            if tip_vel[i, 0] != 0.0 or tip_vel[i, 1] != 0.0:
                nearest_moving = min(nearest_moving, gap)
    if grow > 1 and newcomer:  # back to the base step before a new contact
        grow = 1
        hs = min(h, duration_s - t0, hs_cap)
        reach = 4.0 * speed * hs + 1.0
    landing = False  # this step ends where a tip lands: store that instant
    if free:
        if nearest_moving == math.inf:
            hs = duration_s - t0
        else:
            hs = max(hs, min(duration_s - t0, (nearest_moving - reach) / speed))
    elif onset_splits < n_steps:
        # a moving tip about to touch: end the step at the instant it lands, so that
        # friction acts only from contact on (no drag over the free part of a step)
        for i in range(_MAX_TIPS):
            if not tip_present[i] or prev_tip_mode[i] != 0:
                continue
            gap, nx, ny, rx, ry = geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4]
            # closing speed: the tip's, less the part's at that point over the last step
            vx = tip_vel[i, 0] - (vq[0] - vq[2] * ry)
            vy = tip_vel[i, 1] - (vq[1] + vq[2] * rx)
            approach = (nx * vx + ny * vy) * hs
            if gap > 1e-6 * step_dt and approach > gap and gap / approach * hs > 0.01 * h:
                hs = gap / approach * hs
        if hs < min(h * grow, duration_s - t0, hs_cap):
            onset_splits += 1
            landing = True
    return hs, reach, grow, landing, onset_splits


@numba.njit(cache=True)
def _solve_step(q, tips0, tip_present, tip_vel, geo, geo_new, geo_new_known, prev_tip_mode, t1, hs,
                reach, cw, ci, inc_tip, nrm, lcp_M, lcp_q, lcp_T, lcp_basis, lcp_z, mu, inv_rho2, solver,
                tol, jam_pen, half_l, half_w):
    """The contact problem of the step to ``t1`` (:mod:`meso_gym.physics.contact`): the tips within
    ``reach`` first, all tips again if that let a left-out one end inside the part, whose
    geometry at the new pose goes to ``geo_new`` (``geo_new_known``) for the next step.

    :returns: ``(ok, k, attempt, dq0, dq1, dq2, c_new, s_new, lemke_fallbacks)``: whether the
        step has a solution, its ``k`` contacts (``inc_tip``, normals ``nrm``, forces in
        ``cw``), which try gave it, the displacement (µm, µm, rad), the cosine and sine of
        the new angle (first try only), and the Lemke steps that fell back to the search.
    """
    ok = True
    k = 0
    attempt = 0
    fallbacks = 0
    dq0 = dq1 = dq2 = 0.0
    c_new = s_new = 0.0
    for attempt in range(2):
        # contacts: tips near the part (all tips if the first try let a far one in)
        ok, k, failed = solve_step_contacts(cw, ci, _GEO_ROW, _TIP_ROW, _INC_IROW, _MODE_IROW,
                                            attempt == 1, hs, reach, mu, inv_rho2, solver, tol,
                                            jam_pen, lcp_M, lcp_q, lcp_T, lcp_basis, lcp_z, False)
        fallbacks += failed
        for a in range(k):
            nrm[a, 0], nrm[a, 1] = geo[inc_tip[a], 1], geo[inc_tip[a], 2]
        if not ok:
            break

        # the step's displacement and the modes it implies
        dq0, dq1, dq2 = body_motion(cw, k, inv_rho2)
        if attempt == 1:
            break
        # a tip left out must not end the step inside the part; its geometry at the
        # new pose is kept for the next step's start (the same operations)
        redo = False
        c_new, s_new = math.cos(q[2] + dq2), math.sin(q[2] + dq2)
        for i in range(_MAX_TIPS):
            geo_new_known[i] = False
            if not tip_present[i]:
                continue
            included = False
            for a2 in range(k):
                if inc_tip[a2] == i:
                    included = True
            if not included:
                gap, nx, ny, rx, ry = tip_geometry_cs(q[0] + dq0, q[1] + dq1, c_new, s_new,
                                                      tips0[i, 0] + tip_vel[i, 0] * t1,
                                                      tips0[i, 1] + tip_vel[i, 1] * t1, half_l, half_w)
                geo_new[i, 0], geo_new[i, 1], geo_new[i, 2] = gap, nx, ny
                geo_new[i, 3], geo_new[i, 4] = rx, ry
                geo_new_known[i] = True
                if gap < 0.0:
                    redo = True
        if not redo:
            break
        for i in range(_MAX_TIPS):
            geo_new_known[i] = False
    return ok, k, attempt, dq0, dq1, dq2, c_new, s_new, fallbacks


@numba.njit(cache=True)
def _classify_step(cw, k, inc_tip, prev_tip_mode, step_modes, tol):
    """Each tip's mode over the solved step (``prev_tip_mode`` 0..3 for the next step's
    first guess, ``step_modes`` the record's :data:`MODE_NONE`/``STICK``/``SLIDE``); returns
    the deepest penetration (µm) the step's forces make, the compliance term being part of
    the solved constraint row."""
    for i in range(_MAX_TIPS):
        step_modes[i] = MODE_NONE
    pen = 0.0
    for a in range(k):
        i = inc_tip[a]
        m, gap_new, _ = step_mode(cw, k, a, tol)
        pen = max(pen, COMPLIANCE * cw[ROW_PN, a] - gap_new)
        prev_tip_mode[i] = m
        if m == 1:
            step_modes[i] = MODE_STICK
        elif m >= 2:
            step_modes[i] = MODE_SLIDE
    return pen


@numba.njit(cache=True)
def _advance_geometry(q, c_pose, s_pose, tips0, tip_present, tip_vel, t1, geo, geo_new, geo_new_known,
                      max_pen, half_l, half_w):
    """Each tip's geometry at the new pose ``q`` and time ``t1`` into ``geo`` (the next
    step's start; ``geo_new`` where the overlap check already has it); returns the deepest
    true (nonlinear) penetration so far (µm)."""
    for i in range(_MAX_TIPS):
        if tip_present[i]:
            if geo_new_known[i]:
                gap = geo_new[i, 0]
                for f in range(5):
                    geo[i, f] = geo_new[i, f]
            else:
                gap, nx, ny, rx, ry = tip_geometry_cs(q[0], q[1], c_pose, s_pose,
                                                  tips0[i, 0] + tip_vel[i, 0] * t1,
                                                  tips0[i, 1] + tip_vel[i, 1] * t1, half_l, half_w)
                geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4] = gap, nx, ny, rx, ry
            max_pen = max(max_pen, -gap)
    return max_pen


@numba.njit(cache=True)
def _tally_modes(step_modes, last_modes, prev_tip_mode, seen, changed):
    """Fold an accepted step's modes into ``seen`` (bit ``3 i + m``) and ``last_modes``;
    a tip out of contact starts the next step separated. :returns: ``(seen, changed)``,
    ``changed`` true when a tip's mode differs from the last step's (or was given true)."""
    for i in range(_MAX_TIPS):
        if step_modes[i] == MODE_NONE:
            prev_tip_mode[i] = 0
        seen |= 1 << (3 * i + step_modes[i])
    for i in range(_MAX_TIPS):
        if step_modes[i] != last_modes[i]:
            changed = True
        last_modes[i] = step_modes[i]
    return seen, changed


@numba.njit(cache=True)
def _next_grow(step_modes, changed, dq2, speed, hs, grow, max_grow, k):
    """The next step's multiple of the base step: doubled (up to ``max_grow``) while two
    tips stick and the part translates rigidly, back to 1 after any other contact step."""
    n_stick = 0
    for i in range(_MAX_TIPS):
        if step_modes[i] == MODE_STICK:
            n_stick += 1
        elif step_modes[i] == MODE_SLIDE:
            n_stick = -_MAX_TIPS
    if n_stick >= 2 and not changed and abs(dq2) <= 1e-12 * speed * hs:
        return min(2 * grow, max_grow)  # two-point sticking: the part translates rigidly
    if k > 0:
        return 1
    return grow


@numba.njit(cache=True)
def _store_record(r, t1, q, dq0, dq1, dq2, hs, step_modes, k, inc_tip, cw, nrm, rec_t, rec_q, rec_qdot,
                  rec_modes, rec_pn, rec_pt, rec_normal):
    """Record ``r``: the step's end time and pose, its velocity, modes, forces (divided by
    ``hs``: µm/s) and contact normals."""
    rec_t[r] = t1
    rec_q[r] = q
    rec_qdot[r, 0], rec_qdot[r, 1], rec_qdot[r, 2] = dq0 / hs, dq1 / hs, dq2 / hs
    rec_modes[r] = step_modes
    for a in range(k):
        i = inc_tip[a]
        rec_pn[r, i] = cw[ROW_PN, a] / hs
        rec_pt[r, i] = cw[ROW_PT, a] / hs
        rec_normal[r, i, 0] = nrm[a, 0]
        rec_normal[r, i, 1] = nrm[a, 1]


@numba.njit(cache=True)
def _workspace(tips0, tip_present, tip_vel):
    """A push's work arrays: the float and int workspaces of the contact problem
    (:mod:`meso_gym.physics.contact`'s rows, then the tips' geometry rows
    :data:`_GEO_ROW` and rows :data:`_TIP_ROW` filled from ``tips0``, ``tip_vel`` and
    ``tip_present``; the int rows :data:`_INC_IROW` and :data:`_MODE_IROW`), the contact
    normals and Lemke's work arrays ``(M, q, T, basis, z)``."""
    cw = np.zeros((_TIP_ROW + _MAX_TIPS, 2 * _MAX_TIPS))
    ci = np.zeros((_MODE_IROW + 1, 2 * _MAX_TIPS), np.int64)
    for i in range(_MAX_TIPS):
        cw[_TIP_ROW + i, 0], cw[_TIP_ROW + i, 1] = tips0[i, 0], tips0[i, 1]
        cw[_TIP_ROW + i, 2], cw[_TIP_ROW + i, 3] = tip_vel[i, 0], tip_vel[i, 1]
        cw[_TIP_ROW + i, 4] = 1.0 if tip_present[i] else 0.0
    n_lcp = 4 * _MAX_TIPS
    return (cw, ci, np.zeros((_MAX_TIPS, 2)), np.zeros((n_lcp, n_lcp)), np.zeros(n_lcp),
            np.zeros((n_lcp, 2 * n_lcp + 2)), np.zeros(n_lcp, np.int64), np.zeros(n_lcp))


@numba.njit(cache=True)
def _first_step_at_start(rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal):
    """Record 0 (t = 0) carries the first step's modes, forces and velocity, which record 1
    holds."""
    rec_qdot[0] = rec_qdot[1]
    rec_modes[0] = rec_modes[1]
    rec_pn[0] = rec_pn[1]
    rec_pt[0] = rec_pt[1]
    rec_normal[0] = rec_normal[1]


@numba.njit(cache=True)
def _close_at_jam(n_rec, t0, q, last_modes, rec_t, rec_q, rec_modes):
    """Close the record at a jam: the last valid pose at ``t0`` (s) and the modes that
    led there; returns the record's new length."""
    rec_t[n_rec] = t0
    rec_q[n_rec] = q
    rec_modes[n_rec] = last_modes
    return n_rec + 1


@numba.njit(cache=True)
def push_kernel(q0, tips0, tip_present, tip_vel, duration_s, step_um, record_um, mu, inv_rho2,
                half_l, half_w, solver, keep_records=True):
    """Simulate one push; see the module docstring. Arrays are µm, s, rad.

    ``keep_records=False`` stores only the first two samples and the last (the end, or
    the jam): the physics is the same, only the record is shorter (what
    :func:`push_batch` uses when no trajectory is asked for).

    :returns: ``(n_rec, rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal,
        status, n_steps, max_penetration_um, lemke_fallbacks, modes_seen, max_normal_force)`` where
        ``rec_pn``/``rec_pt`` are the normal and tangential contact forces divided by
        ``e_x`` (µm/s), ``rec_normal`` the contact normals (into the part) of touching
        tips, and ``modes_seen`` has bit ``3 i + m`` set when tip slot ``i`` was in mode
        ``m`` during a step (what the record's ``modes`` hold; absent tips are
        :data:`MODE_NONE`), and ``max_normal_force`` is the largest normal force of any tip
        over the push's accepted steps, divided by ``e_x`` (µm/s) as ``rec_pn`` (every step's,
        recorded or not: the record's largest with every step recorded, ``record_um <=
        step_um``; 0 without contact).
    """
    speed = _max_tip_speed(tip_present, tip_vel)
    travel = speed * duration_s
    n_steps = max(1, int(math.ceil(travel / step_um - 1e-9))) if travel > 0.0 else 0
    h = duration_s / n_steps if n_steps > 0 else 0.0
    cap = 2 * n_steps + 10 if keep_records else 4  # every step, plus contact-onset sub-steps
    rec_t, rec_q, rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal = _record_arrays(cap)

    q = q0.copy()
    rec_q[0] = q
    n_rec = 1
    status = STATUS_DONE
    max_pen = 0.0
    max_force = 0.0
    if _starts_inside(q, tips0, tip_present, half_l, half_w):
        return (n_rec, rec_t[:1], rec_q[:1], rec_qdot[:1], rec_modes[:1], rec_pn[:1],
                rec_pt[:1], rec_normal[:1], STATUS_BAD_START, 0, max_pen, 0, _NONE_SEEN, max_force)
    if n_steps == 0:
        return (n_rec, rec_t[:1], rec_q[:1], rec_qdot[:1], rec_modes[:1], rec_pn[:1],
                rec_pt[:1], rec_normal[:1], status, 0, max_pen, 0, _NONE_SEEN, max_force)

    cw, ci, nrm, lcp_M, lcp_q, lcp_T, lcp_basis, lcp_z = _workspace(tips0, tip_present, tip_vel)
    geo = cw[_GEO_ROW:_GEO_ROW + _MAX_TIPS]  # per tip at the step's start: gap, normal, arm
    inc_tip = ci[_INC_IROW]  # each contact's tip slot
    prev_tip_mode = ci[_MODE_IROW]  # last LCP mode (0..3) of each tip
    geo_valid = False
    geo_new = np.zeros((_MAX_TIPS, 5))  # the left-out tips' geometry at the step's end
    geo_new_known = np.zeros(_MAX_TIPS, np.bool_)
    vq = np.zeros(3)  # the part's velocity over the last step (µm/s, rad/s)
    step_modes = np.zeros(_MAX_TIPS, np.int8)
    last_modes = np.zeros(_MAX_TIPS, np.int8)
    step_dt = speed * h
    max_grow = max(1, int(record_um / step_um))  # grown steps never outstride the record
    grow = 1
    hs_cap = math.inf  # shortened while closing in on a jam
    tol = 1e-10 + 1e-9 * step_dt
    jam_pen = JAM_PENETRATION * step_dt
    since_record = 0.0
    lemke_fallbacks = 0
    end_s = duration_s * (1.0 - 1e-12)
    t0 = 0.0
    step = 0
    onset_splits = 0
    seen = 0

    while t0 < end_s:
        hs, reach, grow, landing, onset_splits = _step_length(
            q, tips0, tip_present, tip_vel, geo, geo_valid, prev_tip_mode, vq, t0, h, grow, duration_s,
            hs_cap, speed, step_dt, n_steps, onset_splits, half_l, half_w)
        t1 = t0 + hs
        ok, k, attempt, dq0, dq1, dq2, c_new, s_new, fallbacks = _solve_step(
            q, tips0, tip_present, tip_vel, geo, geo_new, geo_new_known, prev_tip_mode, t1, hs, reach,
            cw, ci, inc_tip, nrm, lcp_M, lcp_q, lcp_T, lcp_basis, lcp_z, mu, inv_rho2, solver, tol,
            jam_pen, half_l, half_w)
        lemke_fallbacks += fallbacks
        if ok and _classify_step(cw, k, inc_tip, prev_tip_mode, step_modes, tol) > jam_pen:
            ok = False  # a solution only through the compliance: a jam
        if not ok:
            if hs > h / 64.0:  # close in on the jam: the push stops within h/64 of it
                hs_cap = 0.5 * hs
                grow = 1
                continue
            status = STATUS_JAMMED
            break
        hs_cap = math.inf
        for a in range(k):  # the step's forces, as the record stores them
            max_force = max(max_force, cw[ROW_PN, a] / hs)
        seen, changed = _tally_modes(step_modes, last_modes, prev_tip_mode, seen, step == 0)
        q[0] += dq0
        q[1] += dq1
        q[2] += dq2
        vq[0], vq[1], vq[2] = dq0 / hs, dq1 / hs, dq2 / hs
        if attempt == 0:  # the pose's cos and sin of the overlap check
            c_pose, s_pose = c_new, s_new
        else:
            c_pose, s_pose = math.cos(q[2]), math.sin(q[2])
        max_pen = _advance_geometry(q, c_pose, s_pose, tips0, tip_present, tip_vel, t1, geo, geo_new,
                                    geo_new_known, max_pen, half_l, half_w)
        geo_valid = True
        since_record += speed * hs
        grow = _next_grow(step_modes, changed, dq2, speed, hs, grow, max_grow, k)
        # store before the next step would carry the record past record_um of travel
        store = changed or landing or since_record + speed * h * grow > record_um + 1e-9
        if (store and n_rec < cap - 2) or t1 >= end_s:  # two slots kept for the end
            _store_record(n_rec, t1, q, dq0, dq1, dq2, hs, step_modes, k, inc_tip, cw, nrm, rec_t, rec_q,
                          rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal)
            n_rec += 1
            since_record = 0.0
        if step == 0:  # step 0 is always stored, as record 1
            _first_step_at_start(rec_qdot, rec_modes, rec_pn, rec_pt, rec_normal)
        t0 = t1
        step += 1
    steps_done = step
    if status == STATUS_JAMMED and rec_t[n_rec - 1] < t0:
        n_rec = _close_at_jam(n_rec, t0, q, last_modes, rec_t, rec_q, rec_modes)
    if seen == 0:  # jammed before any step: the record holds only "none"
        seen = _NONE_SEEN
    return (n_rec, rec_t[:n_rec], rec_q[:n_rec], rec_qdot[:n_rec], rec_modes[:n_rec],
            rec_pn[:n_rec], rec_pt[:n_rec], rec_normal[:n_rec], status, steps_done, max_pen,
            lemke_fallbacks, seen, max_force)
