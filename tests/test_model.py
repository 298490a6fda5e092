"""Model parameters, the damping reading, and contact geometry."""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest

from meso_gym.physics import contact
from meso_gym.physics.model import (
    ModelParams,
    dtp_tips,
    dtp_top_from_bottom,
    long_edge_point,
    part_corners,
)


def test_damping_reading_matches_the_part_geometry():
    """e_θ/e_x for a uniformly wetted rectangle is J/A = (L² + W²)/12: integrate it."""
    p = ModelParams()
    n = 400
    xs = (np.arange(n) + 0.5) / n * p.length - p.length / 2
    ys = (np.arange(n) + 0.5) / n * p.width - p.width / 2
    gx, gy = np.meshgrid(xs, ys)
    uniform_gyration_um = math.sqrt(np.mean(gx**2 + gy**2))
    assert uniform_gyration_um == pytest.approx(math.hypot(p.length, p.width) / math.sqrt(12), rel=1e-4)
    # our reading: within a factor 1.5 of the geometry; the other readings are absurd
    assert 1.0 < p.gyration_radius_um / uniform_gyration_um < 1.5
    assert p.gyration_radius_um == pytest.approx(math.sqrt(60.64 / 160.89 * 1e6), rel=1e-12)
    for factor in (1.0, 1e12):  # e_θ/e_x read directly in µm², or as m² converted to µm²
        other = math.sqrt(60.64 / 160.89 * factor)
        assert not 0.1 < other / uniform_gyration_um < 10


@pytest.mark.parametrize(
    ("field", "value"),
    [("mu", -0.1), ("e_x", 0.0), ("e_theta", -1.0), ("d4", 0.0), ("beta", 1.0), ("mu", math.nan),
     ("width", math.inf)],
)
def test_params_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        ModelParams(**{field: value})


def test_params_replace():
    p = ModelParams().replace(mu=0.3)
    assert p.mu == 0.3
    with pytest.raises(TypeError, match="unknown"):
        ModelParams().replace(friction=0.3)


def test_dtp_tip_geometry():
    p = ModelParams(beta=math.radians(3.0), d4=500.0)
    top, bottom = dtp_tips(np.array([100.0, 50.0]), p)
    assert np.linalg.norm(top - bottom) == pytest.approx(500.0)
    # tip line tilted by β from +y, top tip ahead (smaller x) for β > 0
    assert math.atan2(-(top - bottom)[0], (top - bottom)[1]) == pytest.approx(p.beta)
    np.testing.assert_allclose(dtp_top_from_bottom(bottom, p), top)


def test_long_edge_point_lies_on_the_edge():
    p = ModelParams()
    pose = np.array([10.0, -20.0, 1.1])
    point = long_edge_point(pose, 200.0, p)
    gap = contact.tip_geometry(*pose, *point, p.length / 2, p.width / 2)[0]
    assert abs(gap) < 1e-9


def test_contact_geometry_against_pymunk():
    """Signed distance and closest point of a tip to the part against pymunk's query."""
    p = ModelParams()
    rng = np.random.default_rng(0)
    body = pymunk.Body(body_type=pymunk.Body.STATIC)
    for _ in range(300):
        pose = np.array([rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(-4, 4)])
        corners = part_corners(pose, p)
        shape = pymunk.Poly(body, [tuple(c) for c in corners])
        shape.cache_bb()  # a shape outside a space needs its world geometry computed
        tip = pose[:2] + rng.uniform(-1200, 1200, size=2)
        gap, nx, ny, rx, ry = contact.tip_geometry(*pose, *tip, p.length / 2, p.width / 2)
        info = shape.point_query(tuple(tip))
        assert gap == pytest.approx(info.distance, abs=1e-6)
        np.testing.assert_allclose(pose[:2] + np.array([rx, ry]), np.array(info.point), atol=1e-6)
        if gap > 1e-6:
            # normal into the part: from the tip towards the closest point
            towards = (np.array(info.point) - tip) / gap
            np.testing.assert_allclose([nx, ny], towards, atol=1e-9)
