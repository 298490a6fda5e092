"""The contact problem (meso_gym.physics.contact) against independent computations: numpy's
linear algebra for the Delassus matrix and the linear solves, the frictional LCP's
conditions checked directly, and the brute-force enumeration of its solutions."""

from __future__ import annotations

import numpy as np
import pytest

from meso_gym.physics import contact
from meso_gym.physics.contact import (
    COMPLIANCE,
    ROW_A,
    ROW_PN,
    ROW_PT,
    ROW_QN,
    ROW_QT,
    ROW_RHS,
    ROW_S,
    ROW_WN,
    ROW_WT,
)
from meso_gym.physics.lcp import enumerate_lcp


def _problem(rng, k, mu=0.33, inv_rho2=None):
    """A workspace with ``k`` random contacts on a part: normals into it, arms on its
    boundary, free terms of a step that pushes the tips in (µm)."""
    cw = np.zeros((contact.ROWS, 2 * contact.MAX_CONTACTS))
    inv_rho2 = rng.uniform(1e-6, 1e-5) if inv_rho2 is None else inv_rho2
    for a in range(k):
        ang = rng.uniform(0, 2 * np.pi)
        nx, ny = np.cos(ang), np.sin(ang)
        rx, ry = -nx * 500 + rng.uniform(-300, 300) * -ny, -ny * 500 + rng.uniform(-300, 300) * nx
        contact.set_step_contact(cw, a, rng.uniform(0, 0.5), nx, ny, rx, ry,
                                 *rng.uniform(-2, 2, 2))
    contact.delassus(cw, k, inv_rho2)
    return cw, inv_rho2, mu


def _wrenches(cw, k):
    return cw[ROW_WN:ROW_WN + k, :3].copy(), cw[ROW_WT:ROW_WT + k, :3].copy()


@pytest.mark.parametrize("k", [1, 2, 3])
def test_delassus_is_the_wrench_gram_matrix_plus_compliance(k):
    rng = np.random.default_rng(k)
    cw, inv_rho2, _ = _problem(rng, k)
    wn, wt = _wrenches(cw, k)
    W = np.vstack([wn, wt])  # 2k × 3
    expected = W @ np.diag([1.0, 1.0, inv_rho2]) @ W.T + COMPLIANCE * np.eye(2 * k)
    np.testing.assert_allclose(cw[ROW_A:ROW_A + 2 * k, :2 * k], expected, rtol=1e-14, atol=1e-14)
    # the tangent is the normal's left perpendicular, torques are r × w
    for a in range(k):
        assert wt[a, 0] == -wn[a, 1] and wt[a, 1] == wn[a, 0]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_gauss_solve_matches_numpy(n):
    rng = np.random.default_rng(10 + n)
    cw = np.zeros((contact.ROWS, 6))
    S = rng.normal(size=(n, n)) + n * np.eye(n)
    b = rng.normal(size=n)
    cw[ROW_S:ROW_S + n, :n] = S
    cw[ROW_RHS, :n] = b
    assert contact.gauss_solve(cw, n)
    np.testing.assert_allclose(cw[ROW_RHS, :n], np.linalg.solve(S, b), rtol=1e-10, atol=1e-12)
    cw[ROW_S:ROW_S + 2, :2] = [[1.0, 2.0], [2.0, 4.0]]
    assert not contact.gauss_solve(cw, 2)  # singular


@pytest.mark.parametrize("k", [1, 2, 3])
def test_closed_form_and_elimination_agree(k):
    """Cramer's rule for one or two unknowns (the event-driven integrator's) and Gaussian
    elimination (the fixed-step one's) solve the same mode sets to rounding."""
    rng = np.random.default_rng(20 + k)
    for _ in range(30):
        cw, _, mu = _problem(rng, k)
        ci = np.zeros((contact.INT_ROWS, 6), np.int64)
        ci[contact.IROW_MODES, :k] = rng.integers(0, 4, k)
        a, b = cw.copy(), cw.copy()
        ok_a = contact.solve_mode_set(a, ci.copy(), k, mu, True)
        ok_b = contact.solve_mode_set(b, ci.copy(), k, mu, False)
        assert ok_a == ok_b
        if ok_a:
            scale = 1.0 + np.abs(b[ROW_PN, :k]).max()
            np.testing.assert_allclose(a[ROW_PN, :k], b[ROW_PN, :k], atol=1e-9 * scale)
            np.testing.assert_allclose(a[ROW_PT, :k], b[ROW_PT, :k], atol=1e-9 * scale)


def _standard_lcp(cw, k, mu):
    """The frictional LCP in ``z = (p_n, p_t⁺, p_t⁻, σ)`` built with numpy."""
    A = cw[ROW_A:ROW_A + 2 * k, :2 * k]
    Ann, Ant, Atn, Att = A[:k, :k], A[:k, k:], A[k:, :k], A[k:, k:]
    Z, eye = np.zeros((k, k)), np.eye(k)
    M = np.block([
        [Ann, Ant, -Ant, Z],
        [Atn, Att, -Att, eye],
        [-Atn, -Att, Att, eye],
        [mu * eye, -eye, -eye, Z],
    ])
    q = np.concatenate([cw[ROW_QN, :k], cw[ROW_QT, :k], -cw[ROW_QT, :k], np.zeros(k)])
    return M, q


def _conditions_hold(cw, k, mu, tol):
    """The frictional contact conditions of the forces in the workspace, checked directly
    (``tol`` relative to the largest force: a wedge's forces are large)."""
    pn, pt = cw[ROW_PN, :k], cw[ROW_PT, :k]
    tol = tol * (1.0 + np.abs(pn).max())
    for a in range(k):
        gap, slip = contact.residuals(cw, k, a)
        assert pn[a] >= -tol and gap >= -tol and abs(pn[a] * gap) <= tol * (1 + abs(pn[a]))
        assert abs(pt[a]) <= mu * pn[a] + tol
        if pn[a] <= tol:  # separated: no friction
            assert abs(pt[a]) <= tol
        elif abs(pt[a]) < mu * pn[a] - tol:  # inside the cone: sticking
            assert abs(slip) <= 1e3 * tol
        elif abs(slip) > 1e3 * tol:  # sliding: friction against the slip
            assert np.sign(pt[a]) == -np.sign(slip)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_mode_search_solves_the_lcp(k):
    """Whenever the brute-force enumeration finds a solution, the mode search finds one
    too, and its forces satisfy the contact conditions; Lemke, where it ends solved,
    satisfies them as well."""
    rng = np.random.default_rng(30 + k)
    n = 4 * k
    M_w, q_w, T = np.zeros((n, n)), np.zeros(n), np.zeros((n, 2 * n + 2))
    basis, z = np.zeros(n, np.int64), np.zeros(n)
    found = 0
    for _ in range(40):
        cw, _, mu = _problem(rng, k)
        M, q = _standard_lcp(cw, k, mu)
        exists = bool(enumerate_lcp(M, q))
        ci = np.zeros((contact.INT_ROWS, 6), np.int64)
        tol = 1e-10
        ok = contact.search_modes(cw, ci, k, mu, tol, np.inf, False)
        assert ok == exists
        if ok:
            found += 1
            _conditions_hold(cw, k, mu, 1e-8)
        lw = cw.copy()
        if contact.solve_lemke(lw, k, mu, M_w, q_w, T, basis, z):
            _conditions_hold(lw, k, mu, 1e-8)
    assert found > 10


def test_body_motion_is_the_weighted_wrench_sum():
    rng = np.random.default_rng(5)
    cw, inv_rho2, _ = _problem(rng, 3)
    cw[ROW_PN, :3] = rng.uniform(0, 1, 3)
    cw[ROW_PT, :3] = rng.uniform(-0.3, 0.3, 3)
    wn, wt = _wrenches(cw, 3)
    expected = (wn.T @ cw[ROW_PN, :3] + wt.T @ cw[ROW_PT, :3]) * np.array([1.0, 1.0, inv_rho2])
    np.testing.assert_allclose(contact.body_motion(cw, 3, inv_rho2), expected, rtol=1e-13)


def test_step_mode_classifies_by_force_and_slip():
    cw = np.zeros((contact.ROWS, 6))
    contact.set_wrenches(cw, 0, 1.0, 0.0, -500.0, 0.0)
    contact.delassus(cw, 1, 1e-6)
    cw[ROW_QN, 0], cw[ROW_QT, 0] = 0.0, 0.0
    cw[ROW_PN, 0], cw[ROW_PT, 0] = 0.0, 0.0
    assert contact.step_mode(cw, 1, 0, 1e-9)[0] == 0
    cw[ROW_PN, 0] = 1.0
    cw[ROW_QT, 0] = -cw[ROW_A + 1, 0] * 1.0  # no slip with this force
    assert contact.step_mode(cw, 1, 0, 1e-9)[0] == 1
    cw[ROW_QT, 0] += 1.0
    assert contact.step_mode(cw, 1, 0, 1e-9)[0] == 2
    cw[ROW_QT, 0] -= 2.0
    assert contact.step_mode(cw, 1, 0, 1e-9)[0] == 3


def test_rate_wrenches_equal_the_step_wrenches_to_rounding():
    """The event-driven integrator's form of the tangential torque (``r · n``) is the
    fixed-step one's (``r × t``) up to rounding."""
    rng = np.random.default_rng(8)
    for _ in range(200):
        a, b = np.zeros((contact.ROWS, 6)), np.zeros((contact.ROWS, 6))
        ang = rng.uniform(0, 2 * np.pi)
        nx, ny, rx, ry = np.cos(ang), np.sin(ang), *rng.uniform(-800, 800, 2)
        contact.set_wrenches(a, 0, nx, ny, rx, ry)
        contact.set_rate_wrenches(b, 0, nx, ny, rx, ry)
        np.testing.assert_array_equal(a[ROW_WN], b[ROW_WN])
        np.testing.assert_allclose(a[ROW_WT, :3], b[ROW_WT, :3], rtol=0, atol=1e-12 * 800)
        assert b[ROW_WT, 2] == pytest.approx(rx * nx + ry * ny, abs=1e-9)


# ---- a tip against the part ---------------------------------------------------------------
def _segment_oracle(part, tip, half_l, half_w):
    """The signed distance, normal into the part and contact arm of a tip against the
    rectangle, from its four edges as segments (numpy projections, world frame)."""
    x, y, th = part
    c, s = np.cos(th), np.sin(th)
    R = np.array([[c, -s], [s, c]])
    corners = [R @ np.array(v) + (x, y) for v in
               ((half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w))]
    best = None
    for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
        t = np.clip(np.dot(tip - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        foot = a + t * (b - a)
        d = np.linalg.norm(tip - foot)
        if best is None or d < best[0]:
            best = (d, foot)
    local = R.T @ (tip - (x, y))
    inside = abs(local[0]) < half_l and abs(local[1]) < half_w
    d, foot = best
    normal = (foot - tip) / d if not inside else (tip - foot) / d  # into the part
    return (-d if inside else d), normal, foot - (x, y)


def test_tip_geometry_matches_the_edges_as_segments():
    rng = np.random.default_rng(7)
    half_l, half_w = 600.0, 250.0
    for _ in range(300):
        part = (rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-np.pi, np.pi))
        tip = np.array(part[:2]) + rng.uniform(-900, 900, 2)
        gap, nx, ny, rx, ry = contact.tip_geometry(*part, *tip, half_l, half_w)
        want_gap, want_n, want_r = _segment_oracle(part, tip, half_l, half_w)
        assert gap == pytest.approx(want_gap, abs=1e-9)
        if abs(gap) > 1e-6:
            np.testing.assert_allclose([nx, ny], want_n, atol=1e-9)
            np.testing.assert_allclose([rx, ry], want_r, atol=1e-8)
        c, s = np.cos(part[2]), np.sin(part[2])
        assert contact.tip_geometry_cs(part[0], part[1], c, s, *tip, half_l, half_w) == (gap, nx, ny, rx, ry)


# ---- the contact problem of one time step -----------------------------------------------
_GEO, _TIP = contact.ROWS, contact.ROWS + contact.MAX_CONTACTS  # the test's workspace rows
_INC, _MODE = contact.INT_ROWS, contact.INT_ROWS + 1


def _step_workspace(rng, present):
    """Three tip slots on a 1200 × 500 µm part at the origin: each on a random boundary
    point, 0–3 µm off it, moving 2 µm/s towards the part's centre with some spread."""
    cw = np.zeros((_TIP + contact.MAX_CONTACTS, 2 * contact.MAX_CONTACTS))
    ci = np.zeros((_MODE + 1, 2 * contact.MAX_CONTACTS), np.int64)
    for i in range(contact.MAX_CONTACTS):
        ang = rng.uniform(-np.pi, np.pi)
        foot = np.array([600.0 * np.cos(ang), 250.0 * np.sin(ang)])
        foot = np.clip(foot * 2.0, [-600, -250], [600, 250])
        out = foot / np.linalg.norm(foot)
        tip = foot + out * rng.uniform(0.0, 3.0)
        vel = -out * 2.0 + rng.uniform(-0.5, 0.5, 2)
        cw[_GEO + i, :5] = contact.tip_geometry(0.0, 0.0, 0.0, *tip, 600.0, 250.0)
        cw[_TIP + i, :5] = (*tip, *vel, 1.0 if present[i] else 0.0)
        ci[_MODE, i] = rng.integers(0, 4)
    return cw, ci


@pytest.mark.parametrize("solver", [contact.SOLVER_MODES, contact.SOLVER_LEMKE])
def test_step_contacts_take_the_tips_in_reach_and_solve_their_lcp(solver):
    """The contacts of a step are the present tips within reach (every present tip with
    ``all_tips``), in slot order; its forces satisfy the frictional contact conditions,
    and it finds a solution exactly when the brute-force enumeration of the assembled
    LCP does."""
    rng = np.random.default_rng(40 + solver)
    n = 4 * contact.MAX_CONTACTS
    work = (np.zeros((n, n)), np.zeros(n), np.zeros((n, 2 * n + 2)), np.zeros(n, np.int64), np.zeros(n))
    mu, inv_rho2, hs, tol = 0.33, 4e-6, 1.0, 1e-10
    solved = 0
    for trial in range(60):
        present = rng.random(contact.MAX_CONTACTS) < 0.8
        cw, ci = _step_workspace(rng, present)
        reach = rng.uniform(0.5, 3.5)
        all_tips = trial % 4 == 0
        ok, k, failed = contact.solve_step_contacts(cw, ci, _GEO, _TIP, _INC, _MODE, all_tips, hs, reach,
                                                    mu, inv_rho2, solver, tol, np.inf, *work,
                                                    trial % 2 == 0)
        want = [i for i in range(contact.MAX_CONTACTS)
                if present[i] and (all_tips or cw[_GEO + i, 0] < reach)]
        assert list(ci[_INC, :k]) == want
        assert failed in (0, 1) and (failed == 0 or solver == contact.SOLVER_LEMKE)
        M, q = _standard_lcp(cw, k, mu)
        assert ok == (k == 0 or bool(enumerate_lcp(M, q)))
        if ok and k:
            solved += 1
            _conditions_hold(cw, k, mu, 1e-8)
    assert solved > 20
