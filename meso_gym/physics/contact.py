"""The contact problem of the quasi-static model, one implementation for both integrators.

With ``k ≤ 3`` tips touching the part, each with its normal and tangential wrench ``w_n``,
``w_t`` (:func:`set_wrenches`) and free terms ``q_n``, ``q_t`` (the gap and slip the tips
alone would make over a step, or their rates), the contact forces ``p = (p_n, p_t)`` (scaled
by ``1/e_x``, so impulses are in µm) solve the linear complementarity problem

    0 ≤ p_n  ⊥  q_n + A_nn p_n + A_nt p_t ≥ 0,   |p_t| ≤ μ p_n,
    sticking: q_t + A_tn p_n + A_tt p_t = 0,     sliding: p_t = ∓μ p_n against the slip,

with ``A`` the scaled Delassus matrix plus the compliance ``ε`` on its diagonal
(:func:`delassus`). Two solvers:

* :func:`search_modes` (the fast path): each contact is separated, sticking, or sliding
  one way or the other; the given mode set is tried first (usually right), then every
  other in code order, each a linear system of at most ``2k`` unknowns
  (:func:`solve_mode_set`) checked for consistency (:func:`consistent`). With ``4^k ≤ 64``
  sets this is complete: if none is consistent the LCP has no solution (a jam).
* :func:`solve_lemke` (the reference): the standard ``4k``-variable LCP in
  ``(p_n, p_t⁺, p_t⁻, σ)`` by :func:`meso_gym.physics.lcp.lemke_into`.

The fixed-step integrator (:mod:`meso_gym.physics.fixed_step`) calls them once per step with the
impulses of the step; the event-driven one (:mod:`meso_gym.physics.event_driven`) with the force
rates of its right-hand side and for its short LCP steps.

Everything works on one float workspace ``cw`` (:data:`ROWS` rows of at least ``2k``
columns, laid out by the ``ROW_*`` constants) and one int workspace ``ci``
(:data:`INT_ROWS` rows): the compiled callers run without numba's reference counting,
where each array argument of a call would cost an atomic increment and decrement, and the
event-driven integrator keeps these rows at the top of its own workspace.
"""

from __future__ import annotations

import math

import numba

from meso_gym.physics.lcp import LCP_SOLVED, lemke_into

__all__ = [
    "COMPLIANCE", "ROW_A", "ROW_S", "ROW_QN", "ROW_QT", "ROW_PN", "ROW_PT", "ROW_RHS", "ROW_WN",
    "ROW_WT", "ROWS", "IROW_MODES", "IROW_IDX", "INT_ROWS", "MAX_CONTACTS", "SOLVER_MODES",
    "SOLVER_LEMKE", "closest_local", "tip_geometry_cs", "tip_geometry", "set_wrenches",
    "set_rate_wrenches", "set_step_contact", "step_mode", "delassus", "gauss_solve",
    "solve_mode_set", "residuals", "consistent", "try_modes", "search_modes", "solve_lemke",
    "body_motion", "solve_step_contacts",
]

SOLVER_MODES = 0
"""The step solver: the complete mode search (:func:`search_modes`), the fast path."""
SOLVER_LEMKE = 1
"""The step solver: Lemke (:func:`solve_lemke`), the reference, falling back to the mode
search where it fails or solves only through the compliance."""

COMPLIANCE = 1e-8
"""Relative contact compliance ``ε`` (dimensionless; scaled impulses are in µm): it makes
statically indeterminate contact sets (two sticking tips on one edge) have unique,
load-sharing forces, and changes the motion by ``ε`` relative."""

MAX_CONTACTS = 3
"""Tips that can touch the part at once (DTP top and bottom, STP)."""

ROW_A = 0
"""Rows ``ROW_A .. ROW_A + 2k - 1``: the Delassus matrix acting on ``(p_n, p_t)``."""
ROW_S = 6
"""Rows ``ROW_S ..``: the reduced system of one mode set (overwritten by its solve)."""
ROW_QN, ROW_QT = 12, 13
"""Free terms: gap (or gap rate) and slip of each contact without contact forces (µm)."""
ROW_PN, ROW_PT = 14, 15
"""The solution: normal and tangential force of each contact (scaled by ``1/e_x``)."""
ROW_RHS = 16
"""The right-hand side of the reduced system, its solution after the solve."""
ROW_WN, ROW_WT = 17, 20
"""Rows ``ROW_WN + a``, ``ROW_WT + a``: contact ``a``'s normal and tangential wrench
``(x, y, torque arm)``, 3 columns."""
ROWS = 23
"""Rows of the float workspace the contact problem uses (from row 0)."""
IROW_MODES, IROW_IDX = 0, 1
"""Int rows: each contact's mode (0 separated, 1 stick, 2 slide with ρ ≥ 0 so
``p_t = −μ p_n``, 3 slide with ρ ≤ 0 so ``p_t = +μ p_n``), and the unknowns of the
reduced system (row or column of ``A``)."""
INT_ROWS = 2
"""Rows of the int workspace the contact problem uses (from row 0)."""

_JIT = dict(cache=True, error_model="numpy", _nrt=False)
_INLINE = dict(cache=True, error_model="numpy", _nrt=False, inline="always")


# ---- a tip against the part ---------------------------------------------------------------
@numba.njit(**_INLINE)
def closest_local(px, py, half_l, half_w):
    """The rectangle ``|x| ≤ half_l, |y| ≤ half_w`` (µm) against a tip at part-frame
    ``(px, py)``: ``(gap, olx, oly, cx, cy)``, the signed distance (µm, negative inside),
    the outward normal of the nearest feature and the closest point on the boundary
    (part frame). Inside, the nearest face (the long one on a tie)."""
    cx = min(max(px, -half_l), half_l)
    cy = min(max(py, -half_w), half_w)
    ex, ey = px - cx, py - cy
    d = math.sqrt(ex * ex + ey * ey)
    if d > 0.0:
        return d, ex / d, ey / d, cx, cy
    mx, my = half_l - abs(px), half_w - abs(py)
    if mx < my:
        olx = 1.0 if px >= 0.0 else -1.0
        return -mx, olx, 0.0, half_l * olx, cy
    oly = 1.0 if py >= 0.0 else -1.0
    return -my, 0.0, oly, cx, half_w * oly


@numba.njit(**_INLINE)
def tip_geometry_cs(x, y, c, s, tx, ty, half_l, half_w):
    """A tip at ``(tx, ty)`` against the part at ``(x, y)`` (µm) with ``cos θ = c``,
    ``sin θ = s``: ``(gap_um, nx, ny, rx, ry)``, the signed distance (negative inside),
    the contact normal from the tip into the part and the contact point relative to the
    part's centre, in world coordinates (:func:`closest_local` turned into the world).
    One ``(c, s)`` pair serves every tip at a pose, so every tip sees the same bits."""
    dx, dy = tx - x, ty - y
    gap, olx, oly, cx, cy = closest_local(c * dx + s * dy, -s * dx + c * dy, half_l, half_w)
    return gap, -(c * olx - s * oly), -(s * olx + c * oly), c * cx - s * cy, s * cx + c * cy


@numba.njit(**_INLINE)
def tip_geometry(x, y, th, tx, ty, half_l, half_w):
    """:func:`tip_geometry_cs` of the part at angle ``th`` (rad)."""
    return tip_geometry_cs(x, y, math.cos(th), math.sin(th), tx, ty, half_l, half_w)


@numba.njit(**_INLINE)
def set_wrenches(cw, a, nx, ny, rx, ry):
    """Contact ``a``'s wrenches for a tip touching at arm ``(rx, ry)`` (µm, from the part's
    centre) with normal ``(nx, ny)`` into the part; returns the tangent ``(tx, ty)``, the
    normal's left perpendicular."""
    tx, ty = -ny, nx
    cw[ROW_WN + a, 0], cw[ROW_WN + a, 1], cw[ROW_WN + a, 2] = nx, ny, rx * ny - ry * nx
    cw[ROW_WT + a, 0], cw[ROW_WT + a, 1], cw[ROW_WT + a, 2] = tx, ty, rx * ty - ry * tx
    return tx, ty


@numba.njit(**_INLINE)
def set_rate_wrenches(cw, a, nx, ny, rx, ry):
    """:func:`set_wrenches` with the tangential torque written ``r · n`` (equal to
    ``r × t``): the event-driven integrator's right-hand side and velocity-level mode
    choice. The compiled code rounds the two forms differently (fused multiply-adds), and
    each integrator's published outcomes are its own bits, so both forms stay."""
    cw[ROW_WN + a, 0], cw[ROW_WN + a, 1], cw[ROW_WN + a, 2] = nx, ny, rx * ny - ry * nx
    cw[ROW_WT + a, 0], cw[ROW_WT + a, 1], cw[ROW_WT + a, 2] = -ny, nx, rx * nx + ry * ny


@numba.njit(**_INLINE)
def set_step_contact(cw, a, gap, nx, ny, rx, ry, dtx, dty):
    """Contact ``a`` of a time step: its wrenches (:func:`set_wrenches`) and its free terms,
    the gap (µm) less the tip's travel ``(dtx, dty)`` (µm) over the step along the normal,
    and the slip that travel makes along the tangent."""
    tx, ty = set_wrenches(cw, a, nx, ny, rx, ry)
    cw[ROW_QN, a] = gap - (nx * dtx + ny * dty)
    cw[ROW_QT, a] = -(tx * dtx + ty * dty)


@numba.njit(**_INLINE)
def step_mode(cw, k, a, tol):
    """Contact ``a``'s mode over a solved time step (0 separated, 1 stick, 2 or 3 slide
    with positive or negative slip), with its gap and slip (:func:`residuals`): separated
    when its impulse is within ``tol`` of zero, sticking when its slip is within
    ``1000 tol``."""
    gap, slip = residuals(cw, k, a)
    if cw[ROW_PN, a] <= tol:
        return 0, gap, slip
    if abs(slip) <= 1e3 * tol:
        return 1, gap, slip
    return (2 if slip > 0.0 else 3), gap, slip


@numba.njit(**_INLINE)
def _wdot(cw, ra, rb, inv_rho2):
    """Wrench product ``w_raᵀ diag(1, 1, e_x/e_θ) w_rb`` of workspace rows ``ra``, ``rb``."""
    return cw[ra, 0] * cw[rb, 0] + cw[ra, 1] * cw[rb, 1] + inv_rho2 * cw[ra, 2] * cw[rb, 2]


@numba.njit(**_INLINE)
def delassus(cw, k, inv_rho2):
    """The scaled Delassus matrix ``Wᵀ diag(1, 1, e_x/e_θ) W`` of the ``k`` contacts'
    wrenches, with the compliance on its diagonal, into rows :data:`ROW_A`."""
    for a in range(k):
        for b in range(k):
            cw[ROW_A + a, b] = _wdot(cw, ROW_WN + a, ROW_WN + b, inv_rho2)
            cw[ROW_A + a, k + b] = _wdot(cw, ROW_WN + a, ROW_WT + b, inv_rho2)
            cw[ROW_A + k + a, b] = _wdot(cw, ROW_WT + a, ROW_WN + b, inv_rho2)
            cw[ROW_A + k + a, k + b] = _wdot(cw, ROW_WT + a, ROW_WT + b, inv_rho2)
    for a in range(k):
        cw[ROW_A + a, a] += COMPLIANCE
        cw[ROW_A + k + a, k + a] += COMPLIANCE


@numba.njit(**_INLINE)
def gauss_solve(cw, n):
    """Solve the leading ``n × n`` system in rows :data:`ROW_S` with right-hand side row
    :data:`ROW_RHS` in place, by Gaussian elimination with partial pivoting (the solution
    into row :data:`ROW_RHS`); False when it is singular to working precision."""
    for col in range(n):
        piv = col
        big = abs(cw[ROW_S + col, col])
        for r in range(col + 1, n):
            if abs(cw[ROW_S + r, col]) > big:
                big = abs(cw[ROW_S + r, col])
                piv = r
        if big < 1e-14:
            return False
        if piv != col:
            for j in range(n):
                cw[ROW_S + col, j], cw[ROW_S + piv, j] = cw[ROW_S + piv, j], cw[ROW_S + col, j]
            cw[ROW_RHS, col], cw[ROW_RHS, piv] = cw[ROW_RHS, piv], cw[ROW_RHS, col]
        for r in range(col + 1, n):
            f = cw[ROW_S + r, col] / cw[ROW_S + col, col]
            if f != 0.0:
                for j in range(col, n):
                    cw[ROW_S + r, j] -= f * cw[ROW_S + col, j]
                cw[ROW_RHS, r] -= f * cw[ROW_RHS, col]
    for col in range(n - 1, -1, -1):
        acc = cw[ROW_RHS, col]
        for j in range(col + 1, n):
            acc -= cw[ROW_S + col, j] * cw[ROW_RHS, j]
        cw[ROW_RHS, col] = acc / cw[ROW_S + col, col]
    return True


@numba.njit(**_INLINE)
def _solve_small(cw, nu):
    """The reduced system of one or two unknowns in closed form (Cramer's rule); False
    when singular (or not a number)."""
    if nu == 1:
        if not abs(cw[ROW_S, 0]) >= 1e-14:
            return False
        cw[ROW_RHS, 0] /= cw[ROW_S, 0]
        return True
    a00, a01, a10, a11 = cw[ROW_S, 0], cw[ROW_S, 1], cw[ROW_S + 1, 0], cw[ROW_S + 1, 1]
    det = a00 * a11 - a01 * a10
    if not abs(det) > 1e-14 * max(abs(a00 * a11), abs(a01 * a10)):
        return False
    r0, r1 = cw[ROW_RHS, 0], cw[ROW_RHS, 1]
    cw[ROW_RHS, 0] = (r0 * a11 - a01 * r1) / det
    cw[ROW_RHS, 1] = (a00 * r1 - a10 * r0) / det
    return True


@numba.njit(**_INLINE)
def solve_mode_set(cw, ci, k, mu, closed_form):
    """The forces of the mode set in ``ci[IROW_MODES]`` (no consistency check): the unknowns
    are ``p_n`` of each non-separated contact and ``p_t`` of each sticking one, a sliding
    contact's ``p_t = ∓μ p_n`` riding on its ``p_n`` column. The forces go to rows
    :data:`ROW_PN`, :data:`ROW_PT`; False when the system is singular.

    ``closed_form``: systems of one or two unknowns by Cramer's rule (the event-driven
    integrator, which solves many); else Gaussian elimination at every size (the
    fixed-step one, whose published outcomes are its bits).
    """
    nu = 0
    for i in range(k):
        if ci[IROW_MODES, i] != 0:
            ci[IROW_IDX, nu] = i
            nu += 1
    for i in range(k):
        if ci[IROW_MODES, i] == 1:
            ci[IROW_IDX, nu] = k + i
            nu += 1
    for a in range(nu):
        row = ci[IROW_IDX, a]
        cw[ROW_RHS, a] = -(cw[ROW_QN, row] if row < k else cw[ROW_QT, row - k])
        for b in range(nu):
            col = ci[IROW_IDX, b]
            val = cw[ROW_A + row, col]
            if col < k and ci[IROW_MODES, col] >= 2:  # sliding: p_t = ∓μ p_n rides on p_n's column
                sgn = -1.0 if ci[IROW_MODES, col] == 2 else 1.0
                val += sgn * mu * cw[ROW_A + row, k + col]
            cw[ROW_S + a, b] = val
    if closed_form and 0 < nu <= 2:
        if not _solve_small(cw, nu):
            return False
    elif nu > 0 and not gauss_solve(cw, nu):
        return False
    for i in range(k):
        cw[ROW_PN, i] = 0.0
        cw[ROW_PT, i] = 0.0
    for a in range(nu):
        row = ci[IROW_IDX, a]
        if row < k:
            cw[ROW_PN, row] = cw[ROW_RHS, a]
        else:
            cw[ROW_PT, row - k] = cw[ROW_RHS, a]
    for i in range(k):
        if ci[IROW_MODES, i] == 2:
            cw[ROW_PT, i] = -mu * cw[ROW_PN, i]
        elif ci[IROW_MODES, i] == 3:
            cw[ROW_PT, i] = mu * cw[ROW_PN, i]
    return True


@numba.njit(**_INLINE)
def residuals(cw, k, a):
    """Contact ``a``'s gap and slip under the forces in rows :data:`ROW_PN`/:data:`ROW_PT`:
    ``q + A p`` (the compliance term included)."""
    gap = cw[ROW_QN, a]
    slip = cw[ROW_QT, a]
    for j in range(k):
        gap += cw[ROW_A + a, j] * cw[ROW_PN, j] + cw[ROW_A + a, k + j] * cw[ROW_PT, j]
        slip += cw[ROW_A + k + a, j] * cw[ROW_PN, j] + cw[ROW_A + k + a, k + j] * cw[ROW_PT, j]
    return gap, slip


@numba.njit(**_INLINE)
def consistent(cw, ci, k, mu, tol, max_pen):
    """Whether the forces fit their mode set: forces in the cone, gaps open where
    separated, slip against friction, within ``tol``. A solution whose forces are so large
    that the compliance lets a tip sink deeper than ``max_pen`` (µm) is no solution of the
    rigid model: it is rejected, so that the search goes on to the other mode sets before
    declaring a jam."""
    for i in range(k):
        gap, slip = residuals(cw, k, i)
        m = ci[IROW_MODES, i]
        p_n = cw[ROW_PN, i]
        if m == 0:
            if gap < -tol:
                return False
        else:
            if p_n < -tol or COMPLIANCE * p_n > max_pen:
                return False
            if m == 1 and abs(cw[ROW_PT, i]) > mu * p_n + tol:
                return False
            if m == 2 and slip < -tol:
                return False
            if m == 3 and slip > tol:
                return False
    return True


@numba.njit(**_INLINE)
def try_modes(cw, ci, k, mu, tol, max_pen, closed_form):
    """:func:`solve_mode_set` then :func:`consistent`: whether the mode set in
    ``ci[IROW_MODES]`` holds (its forces filled)."""
    if not solve_mode_set(cw, ci, k, mu, closed_form):
        return False
    return consistent(cw, ci, k, mu, tol, max_pen)


@numba.njit(**_JIT)
def search_modes(cw, ci, k, mu, tol, max_pen, closed_form):
    """The complete mode search: the mode set in ``ci[IROW_MODES]`` first, then every
    other in code order (contact ``a``'s mode the ``a``-th base-4 digit); True with the
    forces of the first consistent one (its modes left in ``ci[IROW_MODES]``)."""
    if try_modes(cw, ci, k, mu, tol, max_pen, closed_form):
        return True
    guess = 0
    for a in range(k):
        guess += ci[IROW_MODES, a] * 4 ** a
    for code in range(4 ** k):
        if code == guess:
            continue
        cc = code
        for a in range(k):
            ci[IROW_MODES, a] = cc % 4
            cc //= 4
        if try_modes(cw, ci, k, mu, tol, max_pen, closed_form):
            return True
    return False


@numba.njit(**_JIT)
def solve_lemke(cw, k, mu, M, qv, T, basis, z):
    """The same LCP in the standard form ``z = (p_n, p_t⁺, p_t⁻, σ)`` by Lemke's method,
    in preallocated work arrays (``M`` and ``T`` at least ``4k × 4k`` and ``4k × (8k + 2)``,
    ``qv``, ``basis`` and ``z`` at least ``4k``); the forces into rows
    :data:`ROW_PN`/:data:`ROW_PT`. True when solved (Lemke can end on a ray where a
    solution exists: the frictional LCP matrix is copositive but not copositive-plus)."""
    n = 4 * k
    for i in range(n):
        qv[i] = 0.0
        for j in range(n):
            M[i, j] = 0.0
    for i in range(k):
        for j in range(k):
            M[i, j] = cw[ROW_A + i, j]
            M[i, k + j] = cw[ROW_A + i, k + j]
            M[i, 2 * k + j] = -cw[ROW_A + i, k + j]
            M[k + i, j] = cw[ROW_A + k + i, j]
            M[k + i, k + j] = cw[ROW_A + k + i, k + j]
            M[k + i, 2 * k + j] = -cw[ROW_A + k + i, k + j]
            M[2 * k + i, j] = -cw[ROW_A + k + i, j]
            M[2 * k + i, k + j] = -cw[ROW_A + k + i, k + j]
            M[2 * k + i, 2 * k + j] = cw[ROW_A + k + i, k + j]
        M[k + i, 3 * k + i] = 1.0
        M[2 * k + i, 3 * k + i] = 1.0
        M[3 * k + i, i] = mu
        M[3 * k + i, k + i] = -1.0
        M[3 * k + i, 2 * k + i] = -1.0
        qv[i] = cw[ROW_QN, i]
        qv[k + i] = cw[ROW_QT, i]
        qv[2 * k + i] = -cw[ROW_QT, i]
    status = lemke_into(M, qv, n, 50 * n + 50, T, basis, z)
    for i in range(k):
        cw[ROW_PN, i] = z[i]
        cw[ROW_PT, i] = z[k + i] - z[2 * k + i]
    return status == LCP_SOLVED


@numba.njit(**_JIT)
def body_motion(cw, k, inv_rho2):
    """The part's motion ``diag(1, 1, e_x/e_θ) Σ (w_n p_n + w_t p_t)`` of the ``k``
    contacts' forces: a velocity for force rates, a displacement for impulses."""
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for a in range(k):
        pn, pt = cw[ROW_PN, a], cw[ROW_PT, a]
        v0 += cw[ROW_WN + a, 0] * pn + cw[ROW_WT + a, 0] * pt
        v1 += cw[ROW_WN + a, 1] * pn + cw[ROW_WT + a, 1] * pt
        v2 += (cw[ROW_WN + a, 2] * pn + cw[ROW_WT + a, 2] * pt) * inv_rho2
    return v0, v1, v2


# ---- the contact problem of one time step -----------------------------------------------
@numba.njit(**_INLINE)
def solve_step_contacts(cw, ci, geo_row, tip_row, inc_irow, mode_irow, all_tips, hs, reach,
                        mu, inv_rho2, solver, tol, jam_pen, M, qv, T, basis, z, closed_form):
    """The contact problem of one time step of ``hs`` (s), as both integrators pose it.

    The tips are :data:`MAX_CONTACTS` slots in the caller's workspace rows: tip slot ``i``
    has its geometry at the step's start in ``cw[geo_row + i, :5]`` (gap µm, normal into
    the part, contact arm, as :func:`tip_geometry` gives), its velocity (µm/s) in
    ``cw[tip_row + i, 2:4]`` and its presence in ``cw[tip_row + i, 4]`` (0: absent), and
    its mode of the last step in ``ci[mode_irow, i]``. The contacts are the present tips
    within ``reach`` (µm) of the part, or all present tips with ``all_tips``; contact
    ``a``'s tip slot goes to ``ci[inc_irow, a]``. With ``solver`` :data:`SOLVER_LEMKE`,
    Lemke first (``M``, ``qv``, ``T``, ``basis``, ``z`` its work arrays), a solution whose
    compliance alone sinks a tip deeper than ``jam_pen`` (µm) rejected; then, or with
    :data:`SOLVER_MODES`, the mode search from the last modes (``closed_form``: see
    :func:`solve_mode_set`).

    :returns: ``(ok, k, lemke_failed)``: whether the step has a solution (the forces in
        ``cw``'s ``ROW_PN``/``ROW_PT``), its ``k`` contacts, and 1 when Lemke failed and
        the search was used (0 otherwise).
    """
    k = 0
    for i in range(MAX_CONTACTS):
        if cw[tip_row + i, 4] == 0.0:
            continue
        g = cw[geo_row + i, 0]
        if g < reach or all_tips:
            ci[inc_irow, k] = i
            set_step_contact(cw, k, g, cw[geo_row + i, 1], cw[geo_row + i, 2], cw[geo_row + i, 3],
                             cw[geo_row + i, 4], cw[tip_row + i, 2] * hs, cw[tip_row + i, 3] * hs)
            k += 1
    delassus(cw, k, inv_rho2)  # of the scaled impulses (µm), with compliance
    ok = k == 0
    lemke_failed = 0
    if k > 0:
        if solver == SOLVER_LEMKE:
            ok = solve_lemke(cw, k, mu, M, qv, T, basis, z)
            if ok:
                for a in range(k):
                    if COMPLIANCE * cw[ROW_PN, a] > jam_pen:
                        ok = False  # a compliant solution through a jam
            if not ok:
                lemke_failed = 1
        if not ok:
            for a in range(k):
                ci[IROW_MODES, a] = ci[mode_irow, ci[inc_irow, a]]
            ok = search_modes(cw, ci, k, mu, tol, jam_pen, closed_form)
    return ok, k, lemke_failed
