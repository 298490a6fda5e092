"""Compiled core of the quasi-static complementarity time-stepper (numba).

One call simulates one whole push. Each step moves the probes by their velocity times
the step, and solves for the part's displacement ``Δq`` and the contact impulses ``p``:

    E Δq = Σ_i (w_n^i p_n^i + w_t^i p_t^i)                         (quasi-static balance)
    0 ≤ p_n^i  ⊥  g_i + w_n^iᵀ Δq − n_i·Δtip_i + ε p_n^i ≥ 0        (non-penetration)
    |p_t^i| ≤ μ p_n^i, sticking: ρ_i + ε p_t^i = 0, sliding: p_t^i = −μ p_n^i sign(ρ_i)

with ``ρ_i = w_t^iᵀ Δq − t_i·Δtip_i`` the tangential slip of the part relative to tip
``i`` over the step, ``n_i`` the contact normal pointing into the part and ``t_i`` its
left perpendicular. Impulses are scaled by ``1/e_x`` so they are in µm, and ``ε`` is a
tiny contact compliance (:data:`COMPLIANCE`, relative): it makes statically
indeterminate contact sets (two sticking tips on one edge) have unique, load-sharing
forces, and changes the motion by ``ε`` relative (10⁻⁸).

Two solvers for the same LCP:

* ``SOLVER_MODES`` (fast path): each contact is separated, sticking, or sliding one
  way or the other; with ``k ≤ 3`` contacts that is ``4^k ≤ 64`` linear systems of size
  ``≤ 2k``. The previous step's modes are tried first (usually right), then all others.
  This is complete: if no mode set is consistent the LCP has no solution.
* ``SOLVER_LEMKE`` (reference): the standard ``4k``-variable LCP in
  ``(p_n, p_t⁺, p_t⁻, σ)`` solved by :func:`meso_gym.lcp.lemke` at every step. The
  frictional LCP matrix is copositive but not copositive-plus, so Lemke can end on a
  ray where a solution exists (seen with a separated contact whose tip slides past);
  such steps fall back to the complete mode search and are counted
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

from meso_gym.lcp import LCP_SOLVED, lemke

COMPLIANCE = 1e-8
"""Relative contact compliance ``ε`` (dimensionless, scaled impulses are in µm)."""
JAM_PENETRATION = 1e-4
"""A step whose contact forces are so large that the compliance alone lets a tip sink
deeper than this fraction of the probe's travel in that step (0.2 nm for 2 µm steps;
ordinary pushes sink ~1e-8 of it) is a jam, not a solution of the rigid model."""

SOLVER_MODES = 0
SOLVER_LEMKE = 1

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

_MAX_TIPS = 3
_NONE_SEEN = (1 << 0) | (1 << 3) | (1 << 6)
"""``modes_seen`` of a push with no step: every tip slot in :data:`MODE_NONE`."""


@numba.njit(cache=True, inline="always")
def _contact(x, y, th, tx, ty, half_l, half_w):
    """Closest feature of the rectangle to tip (tx, ty).

    Returns ``(gap_um, nx, ny, rx, ry)``: signed distance (negative inside), the contact
    normal pointing from the tip into the part, and the contact point on the part
    relative to its centre, all in world coordinates.
    """
    return _contact_cs(x, y, math.cos(th), math.sin(th), tx, ty, half_l, half_w)


@numba.njit(cache=True, inline="always")
def _contact_cs(x, y, c, s, tx, ty, half_l, half_w):
    """:func:`_contact` with the part's ``cos θ`` and ``sin θ`` given: one pair serves
    every tip at a pose (the same values, so the same bits)."""
    dx, dy = tx - x, ty - y
    px = c * dx + s * dy
    py = -s * dx + c * dy
    cx = min(max(px, -half_l), half_l)
    cy = min(max(py, -half_w), half_w)
    ex, ey = px - cx, py - cy
    d = math.sqrt(ex * ex + ey * ey)
    if d > 0.0:
        gap = d
        olx, oly = ex / d, ey / d
    else:
        mx, my = half_l - abs(px), half_w - abs(py)
        if mx < my:
            gap = -mx
            olx, oly = (1.0 if px >= 0.0 else -1.0), 0.0
            cx = half_l * olx
        else:
            gap = -my
            olx, oly = 0.0, (1.0 if py >= 0.0 else -1.0)
            cy = half_w * oly
    # outward normal in world, contact normal into the part is its negative
    nx = -(c * olx - s * oly)
    ny = -(s * olx + c * oly)
    rx = c * cx - s * cy
    ry = s * cx + c * cy
    return gap, nx, ny, rx, ry


@numba.njit(cache=True, inline="always")
def _wdot(U, a, V, b, inv_rho2):
    """Wrench product ``U[a]ᵀ diag(1, 1, e_x/e_θ) V[b]`` (the scaled Delassus entry)."""
    return U[a, 0] * V[b, 0] + U[a, 1] * V[b, 1] + inv_rho2 * U[a, 2] * V[b, 2]


# The step's solvers allocate nothing, so they are compiled without reference counting:
# with it every call made an atomic increment and decrement of each array argument, 40 %
# of a push's time (measured with perf).
@numba.njit(cache=True, _nrt=False)
def _gauss_solve(A, b, n):
    """Solve the leading n×n system in place by Gaussian elimination with partial
    pivoting; returns False when it is singular to working precision."""
    for col in range(n):
        piv = col
        big = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > big:
                big = abs(A[r, col])
                piv = r
        if big < 1e-14:
            return False
        if piv != col:
            for k in range(n):
                A[col, k], A[piv, k] = A[piv, k], A[col, k]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, n):
            f = A[r, col] / A[col, col]
            if f != 0.0:
                for k in range(col, n):
                    A[r, k] -= f * A[col, k]
                b[r] -= f * b[col]
    for col in range(n - 1, -1, -1):
        acc = b[col]
        for k in range(col + 1, n):
            acc -= A[col, k] * b[k]
        b[col] = acc / A[col, col]
    return True


@numba.njit(cache=True, _nrt=False)
def _try_modes(k, A, qn, qt, mu, modes, pn, pt, tol, max_pen, idx, S, rhs):
    """Solve the contact LCP assuming per-contact ``modes`` (0 separated, 1 stick,
    2 slide with ρ ≥ 0 so p_t = −μ p_n, 3 slide with ρ ≤ 0 so p_t = +μ p_n).

    A solution whose forces are so large that the compliance lets a tip sink deeper
    than ``max_pen`` (µm) is no solution of the rigid model and is rejected, so that the
    search goes on to the other mode sets before declaring a jam.

    ``A`` is the 2k×2k Delassus matrix (scaled, with compliance) acting on
    ``(p_n, p_t)``. Fills ``pn``, ``pt``; returns whether the result is consistent.
    """
    # unknowns: p_n of each non-separated contact, p_t of each sticking one;
    # idx, S, rhs are work arrays: row/column in A of each unknown, the system, its rhs
    nu = 0
    for i in range(k):
        if modes[i] != 0:
            idx[nu] = i
            nu += 1
    for i in range(k):
        if modes[i] == 1:
            idx[nu] = k + i
            nu += 1
    for a in range(nu):
        row = idx[a]
        rhs[a] = -(qn[row] if row < k else qt[row - k])
        for b in range(nu):
            col = idx[b]
            val = A[row, col]
            if col < k and modes[col] >= 2:  # sliding: p_t = ∓μ p_n rides on p_n's column
                sgn = -1.0 if modes[col] == 2 else 1.0
                val += sgn * mu * A[row, k + col]
            S[a, b] = val
    if nu > 0 and not _gauss_solve(S, rhs, nu):
        return False
    for i in range(k):
        pn[i] = 0.0
        pt[i] = 0.0
    for a in range(nu):
        row = idx[a]
        if row < k:
            pn[row] = rhs[a]
        else:
            pt[row - k] = rhs[a]
    for i in range(k):
        if modes[i] == 2:
            pt[i] = -mu * pn[i]
        elif modes[i] == 3:
            pt[i] = mu * pn[i]
    # consistency: forces in the cone, gaps open where separated, slip against friction
    for i in range(k):
        gap = qn[i]
        slip = qt[i]
        for j in range(k):
            gap += A[i, j] * pn[j] + A[i, k + j] * pt[j]
            slip += A[k + i, j] * pn[j] + A[k + i, k + j] * pt[j]
        m = modes[i]
        if m == 0:
            if gap < -tol:
                return False
        else:
            if pn[i] < -tol or COMPLIANCE * pn[i] > max_pen:
                return False
            if m == 1 and abs(pt[i]) > mu * pn[i] + tol:
                return False
            if m == 2 and slip < -tol:
                return False
            if m == 3 and slip > tol:
                return False
    return True


@numba.njit(cache=True)
def _solve_lemke(k, A, qn, qt, mu, pn, pt):
    """The same step LCP in the standard form ``z = (p_n, p_t⁺, p_t⁻, σ)`` by Lemke."""
    n = 4 * k
    M = np.zeros((n, n))
    q = np.zeros(n)
    for i in range(k):
        for j in range(k):
            M[i, j] = A[i, j]
            M[i, k + j] = A[i, k + j]
            M[i, 2 * k + j] = -A[i, k + j]
            M[k + i, j] = A[k + i, j]
            M[k + i, k + j] = A[k + i, k + j]
            M[k + i, 2 * k + j] = -A[k + i, k + j]
            M[2 * k + i, j] = -A[k + i, j]
            M[2 * k + i, k + j] = -A[k + i, k + j]
            M[2 * k + i, 2 * k + j] = A[k + i, k + j]
        M[k + i, 3 * k + i] = 1.0
        M[2 * k + i, 3 * k + i] = 1.0
        M[3 * k + i, i] = mu
        M[3 * k + i, k + i] = -1.0
        M[3 * k + i, 2 * k + i] = -1.0
        q[i] = qn[i]
        q[k + i] = qt[i]
        q[2 * k + i] = -qt[i]
    z, status = lemke(M, q, 50 * n + 50)
    for i in range(k):
        pn[i] = z[i]
        pt[i] = z[k + i] - z[2 * k + i]
    return status == LCP_SOLVED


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
            gap, _, _, _, _ = _contact(q[0], q[1], q[2], tips0[i, 0], tips0[i, 1], half_l, half_w)
            if gap < -START_TOLERANCE_UM:
                return True
    return False


@numba.njit(cache=True)
def push_kernel(
    q0,
    tips0,
    tip_present,
    tip_vel,
    duration_s,
    step_um,
    record_um,
    mu,
    inv_rho2,
    half_l,
    half_w,
    solver,
    keep_records=True,
):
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

    inc_tip = np.empty(_MAX_TIPS, np.int64)
    Wn = np.zeros((_MAX_TIPS, 3))
    Wt = np.zeros((_MAX_TIPS, 3))
    nrm = np.zeros((_MAX_TIPS, 2))
    qn = np.zeros(_MAX_TIPS)
    qt = np.zeros(_MAX_TIPS)
    A = np.zeros((2 * _MAX_TIPS, 2 * _MAX_TIPS))
    pn = np.zeros(_MAX_TIPS)
    pt = np.zeros(_MAX_TIPS)
    modes = np.zeros(_MAX_TIPS, np.int64)
    geo = np.zeros((_MAX_TIPS, 5))  # per tip at the step's start: gap, normal, arm
    geo_valid = False
    geo_new = np.zeros((_MAX_TIPS, 5))  # the left-out tips' geometry at the step's end
    geo_new_known = np.zeros(_MAX_TIPS, np.bool_)
    vq = np.zeros(3)  # the part's velocity over the last step (µm/s, rad/s)
    work_idx = np.empty(2 * _MAX_TIPS, np.int64)
    work_S = np.zeros((2 * _MAX_TIPS, 2 * _MAX_TIPS))
    work_rhs = np.zeros(2 * _MAX_TIPS)
    prev_tip_mode = np.zeros(_MAX_TIPS, np.int64)  # last LCP mode (0..3) of each tip
    step_modes = np.zeros(_MAX_TIPS, np.int8)
    last_modes = np.zeros(_MAX_TIPS, np.int8)
    step_dt = speed * h
    reach = 4.0 * step_dt + 1.0  # tips farther than this cannot touch within a step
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
                    gap, nx, ny, rx, ry = _contact(q[0], q[1], q[2], tips0[i, 0] + tip_vel[i, 0] * t0,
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
        t1 = t0 + hs
        ok = True
        for attempt in range(2):
            # contacts: tips near the part (all tips if the first try let a far one in)
            k = 0
            for i in range(_MAX_TIPS):
                if not tip_present[i]:
                    continue
                gap, nx, ny, rx, ry = geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4]
                if gap < reach or attempt == 1:
                    inc_tip[k] = i
                    Wn[k, 0], Wn[k, 1], Wn[k, 2] = nx, ny, rx * ny - ry * nx
                    tgx, tgy = -ny, nx
                    Wt[k, 0], Wt[k, 1], Wt[k, 2] = tgx, tgy, rx * tgy - ry * tgx
                    nrm[k, 0], nrm[k, 1] = nx, ny
                    dtx, dty = tip_vel[i, 0] * hs, tip_vel[i, 1] * hs
                    qn[k] = gap - (nx * dtx + ny * dty)
                    qt[k] = -(tgx * dtx + tgy * dty)
                    k += 1
            # Delassus matrix of the scaled impulses (µm) with compliance
            for a in range(k):
                for b in range(k):
                    A[a, b] = _wdot(Wn, a, Wn, b, inv_rho2)
                    A[a, k + b] = _wdot(Wn, a, Wt, b, inv_rho2)
                    A[k + a, b] = _wdot(Wt, a, Wn, b, inv_rho2)
                    A[k + a, k + b] = _wdot(Wt, a, Wt, b, inv_rho2)
                A[a, a] += COMPLIANCE
                A[k + a, k + a] += COMPLIANCE

            ok = k == 0
            if k > 0:
                if solver == SOLVER_LEMKE:
                    ok = _solve_lemke(k, A, qn, qt, mu, pn, pt)
                    if ok:
                        for a in range(k):
                            if COMPLIANCE * pn[a] > jam_pen:
                                ok = False  # a compliant solution through a jam
                    if not ok:
                        lemke_fallbacks += 1
                if not ok:
                    for a in range(k):
                        modes[a] = prev_tip_mode[inc_tip[a]]
                    ok = _try_modes(k, A, qn, qt, mu, modes, pn, pt, tol, jam_pen,
                                    work_idx, work_S, work_rhs)
                    if not ok:
                        guess0 = modes[0] + 4 * modes[1] + 16 * modes[2]
                        total = 4 ** k
                        for code in range(total):
                            c = code
                            g = 0
                            for a in range(k):
                                modes[a] = c % 4
                                g += modes[a] * 4 ** a
                                c //= 4
                            if g == guess0 % total:
                                continue
                            if _try_modes(k, A, qn, qt, mu, modes, pn, pt, tol, jam_pen,
                                          work_idx, work_S, work_rhs):
                                ok = True
                                break
            if not ok:
                break

            # the step's displacement and the modes it implies
            dq0 = 0.0
            dq1 = 0.0
            dq2 = 0.0
            for a in range(k):
                dq0 += Wn[a, 0] * pn[a] + Wt[a, 0] * pt[a]
                dq1 += Wn[a, 1] * pn[a] + Wt[a, 1] * pt[a]
                dq2 += (Wn[a, 2] * pn[a] + Wt[a, 2] * pt[a]) * inv_rho2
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
                    gap, nx, ny, rx, ry = _contact_cs(q[0] + dq0, q[1] + dq1, c_new, s_new,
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
        if not ok:
            if hs > h / 64.0:  # close in on the jam: the push stops within h/64 of it
                hs_cap = 0.5 * hs
                grow = 1
                continue
            status = STATUS_JAMMED
            break
        for i in range(_MAX_TIPS):
            step_modes[i] = MODE_NONE
        pen = 0.0
        for a in range(k):
            i = inc_tip[a]
            gap_new = qn[a]
            slip = qt[a]
            for b in range(k):
                gap_new += A[a, b] * pn[b] + A[a, k + b] * pt[b]
                slip += A[k + a, b] * pn[b] + A[k + a, k + b] * pt[b]
            # geometric gap: the compliance term is part of the solved constraint row
            pen = max(pen, COMPLIANCE * pn[a] - gap_new)
            if pn[a] <= tol:
                prev_tip_mode[i] = 0
            elif abs(slip) <= 1e3 * tol:
                prev_tip_mode[i] = 1
                step_modes[i] = MODE_STICK
            else:
                prev_tip_mode[i] = 2 if slip > 0.0 else 3
                step_modes[i] = MODE_SLIDE
        if pen > jam_pen:
            if hs > h / 64.0:
                hs_cap = 0.5 * hs
                grow = 1
                continue
            status = STATUS_JAMMED
            break
        hs_cap = math.inf
        for a in range(k):  # the step's forces, as the record stores them
            max_force = max(max_force, pn[a] / hs)
        for i in range(_MAX_TIPS):
            if step_modes[i] == MODE_NONE:
                prev_tip_mode[i] = 0
            seen |= 1 << (3 * i + step_modes[i])
        q[0] += dq0
        q[1] += dq1
        q[2] += dq2
        vq[0], vq[1], vq[2] = dq0 / hs, dq1 / hs, dq2 / hs
        # the geometry at the new pose: the true (nonlinear) penetration for the report,
        # and the next step's start
        if attempt == 0:  # the pose's cos and sin of the overlap check above
            c_pose, s_pose = c_new, s_new
        else:
            c_pose, s_pose = math.cos(q[2]), math.sin(q[2])
        for i in range(_MAX_TIPS):
            if tip_present[i]:
                if geo_new_known[i]:
                    gap = geo_new[i, 0]
                    for f in range(5):
                        geo[i, f] = geo_new[i, f]
                else:
                    gap, nx, ny, rx, ry = _contact_cs(q[0], q[1], c_pose, s_pose,
                                                      tips0[i, 0] + tip_vel[i, 0] * t1,
                                                      tips0[i, 1] + tip_vel[i, 1] * t1, half_l, half_w)
                    geo[i, 0], geo[i, 1], geo[i, 2], geo[i, 3], geo[i, 4] = gap, nx, ny, rx, ry
                max_pen = max(max_pen, -gap)
        geo_valid = True

        since_record += speed * hs
        changed = step == 0
        for i in range(_MAX_TIPS):
            if step_modes[i] != last_modes[i]:
                changed = True
            last_modes[i] = step_modes[i]
        n_stick = 0
        for i in range(_MAX_TIPS):
            if step_modes[i] == MODE_STICK:
                n_stick += 1
            elif step_modes[i] == MODE_SLIDE:
                n_stick = -_MAX_TIPS
        if n_stick >= 2 and not changed and abs(dq2) <= 1e-12 * speed * hs:
            grow = min(2 * grow, max_grow)  # two-point sticking: the part translates rigidly
        elif k > 0:
            grow = 1
        # store before the next step would carry the record past record_um of travel
        store = changed or landing or since_record + speed * h * grow > record_um + 1e-9
        if (store and n_rec < cap - 2) or t1 >= end_s:  # two slots kept for the end
            r = n_rec
            rec_t[r] = t1
            rec_q[r] = q
            rec_qdot[r, 0], rec_qdot[r, 1], rec_qdot[r, 2] = dq0 / hs, dq1 / hs, dq2 / hs
            rec_modes[r] = step_modes
            for a in range(k):
                i = inc_tip[a]
                rec_pn[r, i] = pn[a] / hs
                rec_pt[r, i] = pt[a] / hs
                rec_normal[r, i, 0] = nrm[a, 0]
                rec_normal[r, i, 1] = nrm[a, 1]
            n_rec += 1
            since_record = 0.0
        if step == 0:
            # record 0 (t = 0) carries the first step's modes, forces and velocity,
            # stored just above as record 1 (step 0 is always stored)
            rec_qdot[0] = rec_qdot[1]
            rec_modes[0] = rec_modes[1]
            rec_pn[0] = rec_pn[1]
            rec_pt[0] = rec_pt[1]
            rec_normal[0] = rec_normal[1]
        t0 = t1
        step += 1
    steps_done = step
    if status == STATUS_JAMMED and rec_t[n_rec - 1] < t0:
        # close the record at the jam: the last valid pose, the modes that led there
        rec_t[n_rec] = t0
        rec_q[n_rec] = q
        rec_modes[n_rec] = last_modes
        n_rec += 1
    if seen == 0:  # jammed before any step: the record holds only "none"
        seen = _NONE_SEEN
    return (n_rec, rec_t[:n_rec], rec_q[:n_rec], rec_qdot[:n_rec], rec_modes[:n_rec],
            rec_pn[:n_rec], rec_pt[:n_rec], rec_normal[:n_rec], status, steps_done, max_pen,
            lemke_fallbacks, seen, max_force)
