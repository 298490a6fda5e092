"""The paper's closed forms for one-point contact, shared by the tests of the push kernels."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from meso_gym.physics.model import ModelParams


def eq1(theta, d2, p: ModelParams, vp=-140.0):
    """The paper's eq. (1) for sticking contact at part-frame (d2, −d1), the probe moving at
    ``vp`` µm/s along x: ``(ω rad/s, λn/λt, λn µN)`` (the ratio does not depend on ``vp``)."""
    d1, ex, eth = p.d1, p.e_x, p.e_theta_um2
    fd = eth + (d1**2 + d2**2) * ex
    omega = ex * vp * (d1 * math.cos(theta) - d2 * math.sin(theta)) / fd
    num = d1 * d2 * ex * math.cos(theta) + (eth + d1**2 * ex) * math.sin(theta)
    den = (eth + d2**2 * ex) * math.cos(theta) + d1 * d2 * ex * math.sin(theta)
    lam_n = -ex * vp * num / fd
    return omega, num / den, lam_n


def one_point_contacts(p: ModelParams, n: int, seed: int = 1,
                       vp=-140.0) -> Iterator[tuple[float, float, float, float, float]]:
    """Random one-point contacts on the long edge: of ``n`` draws (``default_rng(seed)``) of
    θ in [0.05, π − 0.05] and d2 in [−700, 700] µm, those where eq. (1) presses the tip
    on (λn > 1 µN), as ``(θ, d2, ω, λn/λt, λn)``."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        theta = rng.uniform(0.05, math.pi - 0.05)
        d2 = rng.uniform(-700.0, 700.0)
        omega, ratio, lam_n = eq1(theta, d2, p, vp)
        if lam_n <= 1.0:  # the tip would leave the edge; eq. (1) does not apply
            continue
        yield theta, d2, omega, ratio, lam_n
