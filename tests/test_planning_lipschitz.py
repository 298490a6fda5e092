"""The Lipschitz comparison of IV-D: finite-difference sensitivities of STP and DTP pushes."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from meso_gym.physics.model import ModelParams
from meso_gym.planning import properties as props

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from paper import lipschitz as lip  # noqa: E402  (paper-reproduction code, in scripts/paper/)

PARAMS = ModelParams()


@pytest.mark.parametrize("probe", lip.PROBES)
@pytest.mark.parametrize("name", ["y", "d2", "e_theta"])
def test_estimate_converges_as_the_step_shrinks(probe, name):
    est = lip.sensitivity(lip.PushSetup(), PARAMS, probe, name, refinements=4)
    assert est.converged
    steps = sorted(est.by_step)
    a, b = est.by_step[steps[0]][0], est.by_step[steps[1]][0]
    assert lip.pose_norm(a - b) <= 0.01 * lip.pose_norm(a) + 1e-6


@pytest.mark.parametrize("d2", [150.0, 300.0])
@pytest.mark.parametrize("travel", [100.0, 400.0])
def test_stp_sensitivity_matches_eq1_variational_equation(d2, travel):
    """Linear regime: a sticking STP push's ∂θ/∂θ₀ and ∂θ/∂d2 from the simulator (central
    differences) against the variational equation of eq. (1) (dω/dθ integrated along
    the path) with the set-up's geometry."""
    setup = lip.PushSetup(d2_um=d2, travel_um=travel)
    res = lip.run(setup, PARAMS, "stp")
    assert res.modes_seen == {"none", "stick"}
    want_theta, want_d2 = lip.stp_theta_sensitivity_closed_form(setup, PARAMS)
    got_theta = lip.sensitivity(setup, PARAMS, "stp", "theta").final[2]
    got_d2 = lip.sensitivity(setup, PARAMS, "stp", "d2").final[2]
    assert got_theta == pytest.approx(want_theta, rel=2e-3)
    assert got_d2 == pytest.approx(want_d2, rel=5e-3)


def test_variational_equation_matches_the_closed_form_path():
    """A = ∂θ(s)/∂θ₀ and B = ∂θ(s)/∂d2 against central differences of the closed-form
    sticking path (Lemma 1's solution), and the end angle against the path itself."""
    theta0, d2, s = 0.5 * math.pi, 250.0, 300.0
    a, b, theta = lip.sticking_variational(theta0, d2, s, PARAMS)
    path = props.sticking_path_theta
    h = 1e-5
    assert theta == pytest.approx(float(path(theta0, d2, s, PARAMS)), abs=1e-9)
    assert a == pytest.approx(float(path(theta0 + h, d2, s, PARAMS) - path(theta0 - h, d2, s, PARAMS))
                              / (2 * h), rel=1e-6)
    hd = 1e-3
    assert b == pytest.approx(float(path(theta0, d2 + hd, s, PARAMS) - path(theta0, d2 - hd, s, PARAMS))
                              / (2 * hd), rel=1e-5)


@pytest.mark.parametrize("probe", lip.PROBES)
def test_only_the_damping_ratio_matters(probe):
    """e_x ∂q/∂e_x = −e_θ ∂q/∂e_θ (the motion depends on e_θ/e_x only)."""
    setup = lip.nominal_setups()[2]
    ex = lip.sensitivity(setup, PARAMS, probe, "e_x").final
    et = lip.sensitivity(setup, PARAMS, probe, "e_theta").final
    np.testing.assert_allclose(ex, -et, rtol=1e-3, atol=1e-6)


def test_dtp_two_point_push_closed_forms():
    """In two-point sticking the part ends against the DTP: its final x does not depend
    on the start's x (∂x/∂x₀ = 0), its y moves with the start's (∂y/∂y₀ = 1), and its
    final orientation is the tip line's, π/2 + β, whatever θ₀ (∂θ/∂θ₀ = 0)."""
    setup = lip.PushSetup()
    assert lip.run(setup, PARAMS, "dtp").final_pose[2] == pytest.approx(
        0.5 * math.pi + PARAMS.beta, abs=1e-9)
    np.testing.assert_allclose(lip.sensitivity(setup, PARAMS, "dtp", "x").final, [0, 0, 0],
                               atol=1e-6)
    np.testing.assert_allclose(lip.sensitivity(setup, PARAMS, "dtp", "y").final, [0, 1, 0],
                               atol=1e-2)
    assert abs(lip.sensitivity(setup, PARAMS, "dtp", "theta").final[2]) < 1e-6


def test_dtp_constants_smaller_than_stp():
    """The paper's IV-D finding: over the nominal set-ups the DTP's final-pose constants
    are smaller than the STP's for every input; on the set-ups where the corrected
    Lemma 3 holds the DTP's μ constant is 0 (see results/paper/lipschitz.md)."""
    table = lip.lipschitz_table(PARAMS, refinements=2)
    for name in lip.INPUTS:
        assert table.dtp_smaller(name, "final"), name
    robust = [s for s in lip.nominal_setups() if lip.dtp_t2_robust(s, PARAMS)]
    assert robust
    sub = lip.lipschitz_table(PARAMS, robust, inputs=("mu",), refinements=2)
    assert sub.constant("dtp", "mu", "final") < 1e-6 < sub.constant("stp", "mu", "final")


def test_bad_input_rejected():
    with pytest.raises(ValueError):
        lip.run(lip.PushSetup(), PARAMS, "three-tip")
    with pytest.raises(ValueError):
        lip.sensitivity(lip.PushSetup(), PARAMS, "stp", "colour")
    with pytest.raises(ValueError):
        lip.stp_theta_sensitivity_closed_form(lip.PushSetup(pose=(0.0, 0.0, 1.0)), PARAMS)
