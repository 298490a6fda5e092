"""Lemke's method against brute-force enumeration of complementary bases."""

from __future__ import annotations

import numpy as np
import pytest

from meso_gym.physics.lcp import LCP_RAY, LCP_SOLVED, enumerate_lcp, is_lcp_solution, lemke


def _random_p_matrix(rng, n):
    # positive definite (hence a P-matrix) plus a skew part: still a P-matrix
    a = rng.normal(size=(n, n))
    skew = rng.normal(size=(n, n))
    return a @ a.T + 0.1 * np.eye(n) + 0.5 * (skew - skew.T)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7])
def test_lemke_matches_unique_solution_of_p_matrix_lcps(n):
    rng = np.random.default_rng(n)
    for _ in range(40):
        M = _random_p_matrix(rng, n)
        q = rng.normal(size=n)
        solutions = enumerate_lcp(M, q)
        assert len(solutions) == 1  # P-matrix: exactly one solution
        z, status = lemke(M, q)
        assert status == LCP_SOLVED
        np.testing.assert_allclose(z, solutions[0], atol=1e-8)


def test_lemke_on_degenerate_psd_problems():
    """Singular PSD M, zeros and ties in q: Lemke must solve whenever a solution exists."""
    rng = np.random.default_rng(7)
    solved = 0
    for trial in range(120):
        n = int(rng.integers(2, 7))
        rank = int(rng.integers(1, n))
        a = rng.normal(size=(n, rank))
        M = a @ a.T  # PSD, singular: copositive-plus
        q = rng.normal(size=n)
        if trial % 3 == 0:
            q[rng.integers(0, n, size=2)] = 0.0  # degenerate right-hand side
        if trial % 4 == 0:
            q[1] = q[0]  # ties in the first ratio test
            M[1] = M[0]
            M[:, 1] = M[:, 0]
        solutions = enumerate_lcp(M, q)
        z, status = lemke(M, q)
        if solutions:
            assert status == LCP_SOLVED, f"trial {trial}: Lemke missed an existing solution"
            assert is_lcp_solution(M, q, z)
            # for PSD M, w = Mz + q is the same at every solution
            np.testing.assert_allclose(M @ z + q, M @ solutions[0] + q, atol=1e-7)
            solved += 1
        else:
            # copositive-plus: ray termination proves infeasibility
            assert status == LCP_RAY
    assert solved > 40


def test_lemke_reports_a_ray_on_infeasible_problems():
    # w = -z - 1 < 0 for every z >= 0
    z, status = lemke(np.array([[-1.0]]), np.array([-1.0]))
    assert status == LCP_RAY
    assert enumerate_lcp(np.array([[-1.0]]), np.array([-1.0])) == []
    # a PSD but infeasible problem: z1 - z2 + ... has no solution
    M = np.array([[0.0, 1.0], [-1.0, 0.0]])
    q = np.array([-1.0, -1.0])
    assert enumerate_lcp(M, q) == []
    assert lemke(M, q)[1] == LCP_RAY


def test_lemke_trivial_and_empty():
    z, status = lemke(np.eye(3), np.array([1.0, 0.0, 2.0]))
    assert status == LCP_SOLVED and np.all(z == 0)
    z, status = lemke(np.zeros((0, 0)), np.zeros(0))
    assert status == LCP_SOLVED and z.shape == (0,)


def test_lemke_on_frictional_contact_lcps():
    """Random contact LCPs of the stepper's own form: Lemke's answer is a solution; with
    one contact the motion is unique and Lemke's equals the enumeration's. (With two,
    frictional LCPs can have several solutions; those are checked for validity only.)"""
    from meso_gym.physics.model import ModelParams
    from meso_gym.physics.simulator import step_lcp

    rng = np.random.default_rng(3)
    params = ModelParams()
    inv_e = np.diag([1.0, 1.0, params.e_x / params.e_theta_um2])
    checked = 0
    for _ in range(60):
        pose = np.array([0.0, 0.0, rng.uniform(0, np.pi)])
        k = int(rng.integers(1, 3))
        angles = rng.uniform(0, 2 * np.pi, size=k)
        # tips on the boundary: project random directions onto the rectangle
        tips = []
        for a in angles:
            d = np.array([np.cos(a), np.sin(a)])
            scale = min(808 / max(abs(d[0]), 1e-9), 418.5 / max(abs(d[1]), 1e-9))
            local = d * scale
            c, s = np.cos(pose[2]), np.sin(pose[2])
            tips.append(np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]]) * 1.0001)
        steps = rng.normal(size=(k, 2)) * 2.0
        M, q, W = step_lcp(pose, params, np.array(tips), steps, compliance=1e-8)
        solutions = enumerate_lcp(M, q)
        z, status = lemke(M, q)
        if not solutions:
            continue
        assert status == LCP_SOLVED
        assert is_lcp_solution(M, q, z, tol=1e-7)
        checked += 1
        if k > 1:
            continue
        p = np.concatenate([z[:k], z[k:2 * k] - z[2 * k:3 * k]])
        for s in solutions:
            ps = np.concatenate([s[:k], s[k:2 * k] - s[2 * k:3 * k]])
            np.testing.assert_allclose(inv_e @ W @ p, inv_e @ W @ ps, atol=1e-6)
    assert checked > 30


def test_enumerate_rejects_large_problems():
    with pytest.raises(ValueError, match="brute force"):
        enumerate_lcp(np.eye(15), np.ones(15))
