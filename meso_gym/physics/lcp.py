"""Linear complementarity problems: Lemke's method and brute-force enumeration.

An LCP(M, q) asks for ``z ≥ 0`` with ``w = M z + q ≥ 0`` and ``zᵀw = 0``.

We write Lemke's complementary pivoting ourselves: the problems here have at most 12
unknowns and are solved hundreds of times a push inside a compiled loop, where a call
into a general library (Siconos, or the unmaintained pure-Python ``lemkelcp``) costs far
more than the pivoting itself. It uses the lexicographic ratio test, so degenerate
problems (ties, zeros in ``q``, singular ``M``) cannot cycle, and it reports ray
termination: for a copositive-plus ``M`` that proves no solution exists.

:func:`enumerate_lcp` tries all ``2ⁿ`` complementary bases; it is the independent check
the tests compare Lemke against.
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

__all__ = [
    "LCP_SOLVED", "LCP_RAY", "LCP_MAX_ITER", "lemke_into", "lemke", "is_lcp_solution", "enumerate_lcp"
]

LCP_SOLVED = 0
"""Lemke found a solution."""
LCP_RAY = 1
"""Lemke ended on a secondary ray: no solution (proved for copositive-plus ``M``)."""
LCP_MAX_ITER = 2
"""Lemke ran out of pivots (never seen with the lexicographic rule; kept as a guard)."""


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _ratio_test(T, n, entering, basis, tol):
    """The pivot row for the ``entering`` column of the tableau ``T``: the least ratio of
    right-hand side to the column's positive entries, ties broken in favour of the
    artificial variable ``z0`` leaving, then lexicographically; -1 when the column has no
    positive entry (a ray)."""
    r = -1
    for i in range(n):
        if T[i, entering] > 1e-11:
            if r < 0:
                r = i
                continue
            ci, cr = T[i, entering], T[r, entering]
            ri, rr = T[i, 2 * n + 1] / ci, T[r, 2 * n + 1] / cr
            if ri < rr - tol:
                r = i
            elif abs(ri - rr) <= tol:
                if basis[i] == 2 * n:
                    r = i
                elif basis[r] != 2 * n:
                    for k in range(n):
                        a, b = T[i, k] / ci, T[r, k] / cr
                        if a < b - 1e-15:
                            r = i
                            break
                        if a > b + 1e-15:
                            break
    return r


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def lemke_into(M, q, n, max_iter, T, basis, z):
    """Solve LCP(M[:n, :n], q[:n]) by Lemke's method with the lexicographic ratio test, in
    preallocated work arrays (no allocation, so compiled code without numba's runtime can
    call it): ``T`` at least n × (2n + 2) (the tableau ``[I | -M | -e | q]``; columns w_i
    → i, z_i → n + i, z0 → 2n, rhs → 2n + 1), ``basis`` (n int64) and ``z`` (n).

    :returns: the status, :data:`LCP_SOLVED`, :data:`LCP_RAY` or :data:`LCP_MAX_ITER`;
        ``z[:n]`` holds the solution when solved.
    """
    for i in range(n):
        z[i] = 0.0
    if n == 0:
        return LCP_SOLVED
    qmin = q[0]
    qmax = abs(q[0])
    for i in range(n):
        qmin = min(qmin, q[i])
        qmax = max(qmax, abs(q[i]))
    if qmin >= 0.0:
        return LCP_SOLVED
    ncol = 2 * n + 2
    for i in range(n):
        for k in range(ncol):
            T[i, k] = 0.0
        T[i, i] = 1.0
        for j in range(n):
            T[i, n + j] = -M[i, j]
        T[i, 2 * n] = -1.0
        T[i, 2 * n + 1] = q[i]
        basis[i] = i
    tol = 1e-12 * (1.0 + qmax)
    r = 0
    for i in range(1, n):
        if T[i, 2 * n + 1] < T[r, 2 * n + 1] - tol:
            r = i
        elif abs(T[i, 2 * n + 1] - T[r, 2 * n + 1]) <= tol:
            for k in range(n):
                a, b = -T[i, k], -T[r, k]
                if a < b - 1e-15:
                    r = i
                    break
                if a > b + 1e-15:
                    break
    entering = 2 * n
    for it in range(max_iter + 1):
        if it > 0:
            r = _ratio_test(T, n, entering, basis, tol)
            if r < 0:
                return LCP_RAY
        piv = T[r, entering]
        for k in range(ncol):
            T[r, k] /= piv
        for i in range(n):
            if i != r:
                f = T[i, entering]
                if f != 0.0:
                    for k in range(ncol):
                        T[i, k] -= f * T[r, k]
        leaving = basis[r]
        basis[r] = entering
        if leaving == 2 * n:
            for i in range(n):
                if basis[i] >= n and basis[i] < 2 * n:
                    z[basis[i] - n] = max(T[i, 2 * n + 1], 0.0)
            return LCP_SOLVED
        entering = leaving + n if leaving < n else leaving - n
    return LCP_MAX_ITER



@numba.njit(cache=True)
def lemke(M: np.ndarray, q: np.ndarray, max_iter: int = 200) -> tuple[np.ndarray, int]:
    """Solve LCP(M, q) by Lemke's method with the lexicographic ratio test
    (:func:`lemke_into` on fresh work arrays).

    :returns: ``(z, status)`` with status :data:`LCP_SOLVED`, :data:`LCP_RAY` or
        :data:`LCP_MAX_ITER`; ``z`` is meaningful only when solved.
    """
    n = q.shape[0]
    z = np.zeros(n)
    status = lemke_into(M, q, n, max_iter, np.zeros((n, 2 * n + 2)), np.zeros(n, np.int64), z)
    return z, status


def is_lcp_solution(M: np.ndarray, q: np.ndarray, z: np.ndarray, tol: float = 1e-8) -> bool:
    """Whether ``z`` solves LCP(M, q) to a tolerance relative to the data's scale."""
    w = M @ z + q
    scale = 1.0 + np.max(np.abs(q)) + np.max(np.abs(M)) * np.max(np.abs(z), initial=0.0)
    return bool(
        np.all(z >= -tol * scale)
        and np.all(w >= -tol * scale)
        and np.all(np.abs(z * w) <= tol * scale * scale)
    )


def enumerate_lcp(M: np.ndarray, q: np.ndarray, tol: float = 1e-9) -> list[np.ndarray]:
    """All solutions of LCP(M, q) found on complementary bases, by brute force (n ≤ 14).

    For each subset ``S`` of indices with ``z_S`` basic, solve ``M_SS z_S = −q_S`` (least
    squares where ``M_SS`` is singular, keeping only exact solutions) and keep the
    feasible ones. Every solution at a vertex of the solution set is found; for a
    P-matrix there is exactly one.
    """
    M = np.asarray(M, dtype=float)
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    if n > 14:
        raise ValueError(f"enumerate_lcp is brute force; n={n} is too large")
    solutions: list[np.ndarray] = []
    for size in range(n + 1):
        for subset in itertools.combinations(range(n), size):
            idx = list(subset)
            z = np.zeros(n)
            if idx:
                sub = M[np.ix_(idx, idx)]
                sol, *_ = np.linalg.lstsq(sub, -q[idx], rcond=None)
                z[idx] = sol
            if is_lcp_solution(M, q, z, tol):
                if not any(np.allclose(z, s, atol=1e-7 * (1 + np.abs(s).max())) for s in solutions):
                    solutions.append(z)
    return solutions
