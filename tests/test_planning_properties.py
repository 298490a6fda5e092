"""The sufficient conditions of IV-B against the simulator (independent computations)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point
from meso_gym.physics.simulator import simulate_push
from meso_gym.planning import properties as P
from meso_gym.uncertainty import load_uncertainty_set

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from paper import readings  # noqa: E402  (the printed conditions, in scripts/paper/)

PAPER = load_uncertainty_set("paper")
NOM = ModelParams()
START = np.array([2000.0, 0.0, 0.5 * math.pi])


def stp_push(pose, d2, params, travel, step_um=2.0, record_um=25.0):
    tip = long_edge_point(pose, d2, params, 0.0)
    return simulate_push(pose, params, tip, speed_um_s=140.0, duration_s=travel / 140.0,
                         arrangement="stp", step_um=step_um, record_um=record_um)


def dtp_push(pose, top, params, travel):
    return simulate_push(pose, params, top, speed_um_s=140.0, duration_s=travel / 140.0,
                         record_um=5.0)


@pytest.mark.parametrize("d2", [-400.0, -150.0, 120.0, 300.0, 450.0, 600.0])
def test_eq1_rates_match_simulator(d2):
    res = stp_push(START, d2, NOM, 10.0, step_um=0.5, record_um=0.5)
    omega, lam_n, lam_t = P.one_point_sticking_rates(START[2], d2, NOM, 140.0)
    assert (res.modes[1, 0] == P.MODE_STICK) == P.eq1_holds(START[2], abs(d2), NOM)
    if res.modes[1, 0] != P.MODE_STICK:
        return
    assert res.velocities[1, 2] == pytest.approx(omega, rel=2e-3)
    assert res.normal_force_uN[1, 0] == pytest.approx(lam_n, rel=2e-3)
    assert res.tangential_force_uN[1, 0] == pytest.approx(lam_t, rel=2e-3, abs=1e-6)


@pytest.mark.parametrize("d2", [150.0, 300.0, 600.0])
def test_sticking_interval_matches_scan_and_simulated_slip(d2):
    low, high = P.sticking_interval(d2, NOM)
    thetas = np.linspace(0.01, math.pi - 0.01, 40001)
    ok = np.array([P.eq1_holds(t, d2, NOM) for t in thetas])
    assert thetas[ok].min() == pytest.approx(low, abs=1e-3)
    assert thetas[ok].max() == pytest.approx(high, abs=1e-3)
    # the simulator slips where the closed form says (start inside the interval)
    theta0 = max(low + 0.02, 0.5 * math.pi) if low < 0.5 * math.pi else low + 0.02
    pose = np.array([2000.0, 0.0, theta0])
    res = stp_push(pose, d2, NOM, 2000.0, step_um=0.5, record_um=1.0)
    slid = np.flatnonzero(res.modes[:, 0] == P.MODE_SLIDE)
    assert slid.size > 0
    assert res.poses[slid[0], 2] == pytest.approx(high, abs=math.radians(0.2))


def test_paper_lemma1_proof_fails_past_the_pole():
    """Sticking at π/2 with the ratio's derivative (3) positive, yet slip before π."""
    d2 = 300.0
    assert P.eq1_holds(0.5 * math.pi, d2, NOM)
    pole = P.eq1_pole_angle(d2, NOM)
    assert 0.5 * math.pi < pole < P.sticking_loss_angle(d2, NOM) < math.pi
    # printed bound (2) lies below the start: it cannot be where sticking ends
    assert readings.lemma1_paper_bound(d2, NOM) < 0.5 * math.pi
    res = stp_push(START, d2, NOM, 1500.0)
    assert P.MODE_SLIDE in res.modes[:, 0]


def test_sticking_path_closed_form_matches_simulation():
    res = stp_push(START, 250.0, NOM, 600.0, step_um=0.5, record_um=20.0)
    travel = res.times_s * 140.0
    closed = P.sticking_path_theta(START[2], 250.0, travel, NOM)
    assert np.max(np.abs(closed - res.poses[:, 2])) < math.radians(0.02)
    s = P.sticking_travel_to(START[2], closed[-1], 250.0, NOM)
    assert s == pytest.approx(travel[-1], rel=1e-9)


@pytest.mark.parametrize("sign", [1, -1])
def test_lemma1_monte_carlo_inside_and_just_outside(sign):
    rng = np.random.default_rng(1)
    d2 = sign * 300.0
    n_ok = 0
    for _ in range(200):
        params = PAPER.sample_params(rng)
        err = PAPER.sample_sensing_error(rng)
        theta0 = START[2] + err[2]
        d2_true = d2 + PAPER.sample_actuation_error(rng)[1] + err[1]
        high = P.sticking_loss_angle(abs(d2_true), params)
        target = high - math.radians(1.0)  # push to 1° short of slip (mirrored for CW)
        t0 = theta0 if sign > 0 else math.pi - theta0
        travel = P.sticking_travel_to(t0, target, abs(d2_true), params)
        assert P.lemma1_holds(theta0, d2_true, travel, params)
        res = stp_push(np.array([2000.0, 0.0, theta0]), d2_true, params, travel)
        assert P.is_one_point_sticking_ccw(res, 0, direction=sign)
        n_ok += 1
        # just outside: 3° further than the slip angle
        beyond = P.sticking_travel_to(t0, high + math.radians(3.0), abs(d2_true), params)
        assert not P.lemma1_holds(theta0, d2_true, beyond, params)
        res = stp_push(np.array([2000.0, 0.0, theta0]), d2_true, params, beyond)
        assert not P.is_one_point_sticking_ccw(res, 0, direction=sign)
    assert n_ok == 200


def aligned_dtp(pose, d2_top, params, standoff=1.0):
    top = long_edge_point(pose, d2_top, params, standoff)
    return top


def test_eq5_two_point_forces_and_monte_carlo():
    rng = np.random.default_rng(2)
    for _ in range(200):
        params = PAPER.sample_params(rng)
        d2 = 300.0 + rng.uniform(-10, 10)
        pose = np.array([2000.0, 0.0, 0.5 * math.pi + params.beta])
        assert P.lemma2_holds(d2, params)
        res = dtp_push(pose, aligned_dtp(pose, d2, params), params, 300.0)
        assert P.is_two_point_sticking(res)
    params = NOM
    pose = np.array([2000.0, 0.0, 0.5 * math.pi + params.beta])
    res = dtp_push(pose, aligned_dtp(pose, 300.0, params), params, 300.0)
    top, bottom = P.two_point_normal_forces(300.0, params, 140.0)
    assert res.normal_force_uN[-1, 0] == pytest.approx(top, rel=1e-3)
    assert res.normal_force_uN[-1, 1] == pytest.approx(bottom, rel=1e-3)


def test_eq5_just_outside_friction_cone_slides():
    for mu in (0.30, 0.36):
        beta = math.atan(mu) + math.radians(0.5)
        params = NOM.replace(mu=mu, beta=beta)
        assert not P.eq5_holds(params)
        pose = np.array([2000.0, 0.0, 0.5 * math.pi + beta])
        res = dtp_push(pose, aligned_dtp(pose, 300.0, params), params, 200.0)
        assert not P.is_two_point_sticking(res)
        inside = params.replace(beta=math.atan(mu) - math.radians(1.0))
        pose = np.array([2000.0, 0.0, 0.5 * math.pi + inside.beta])
        res = dtp_push(pose, aligned_dtp(pose, 300.0, inside), inside, 200.0)
        assert P.is_two_point_sticking(res)


def test_lemma2_tips_must_straddle_the_centre():
    """Outside −d1 tan β < d2 < d4 − d1 tan β the part turns away (correction to Lemma 2)."""
    params = NOM
    for d2 in (-20.0, 640.0):
        assert not P.lemma2_holds(d2, params)
        pose = np.array([2000.0, 0.0, 0.5 * math.pi + params.beta])
        assert not P.is_two_point_sticking(dtp_push(pose, aligned_dtp(pose, d2, params), params, 200.0))


def test_lemma3_monte_carlo_and_just_outside():
    rng = np.random.default_rng(3)
    d2 = 250.0
    for _ in range(200):
        params = PAPER.sample_params(rng)
        delta = rng.uniform(-math.radians(8.0), params.beta - math.radians(0.05))
        pose = np.array([2000.0, 0.0, 0.5 * math.pi + delta])
        assert P.lemma3_holds(delta, d2, params)
        res = dtp_push(pose, aligned_dtp(pose, d2, params), params, 400.0)
        assert P.is_t2(res, direction=1), (params, delta)
    # just outside: a start tilt below the sticking interval's lower end
    low, _ = P.sticking_interval(d2, NOM)
    delta = low - 0.5 * math.pi - math.radians(1.0)
    assert not P.lemma3_holds(delta, d2, NOM)
    pose = np.array([2000.0, 0.0, 0.5 * math.pi + delta])
    assert not P.is_t2(dtp_push(pose, aligned_dtp(pose, d2, NOM), NOM, 600.0), direction=1)
    # the printed eq. (8) is conservative: it rejects a d2 that works
    assert not readings.lemma3_paper_holds(40.0, NOM.replace(beta=math.radians(3.0)))
    assert P.lemma3_holds(0.0, 40.0, NOM.replace(beta=math.radians(3.0)))


def rotation_push(params, dv, push=1900.0, offset=0.0):
    pose = np.array([1000.0, 0.0, 0.5 * math.pi])
    stp = np.array([pose[0] - params.d1 - 1.0, offset - 0.5 * dv])
    bottom = np.array([pose[0] + params.d1 + 1.0, offset + 0.5 * dv])
    return simulate_push(pose, params, dtp_top_from_bottom(bottom, params), speed_um_s=140.0,
                         duration_s=push / 140.0, arrangement="dtp+stp", stp_um=stp,
                         record_um=50.0)


def test_rotation_existence_bound_corrects_eq6():
    for mu in (0.30, 0.33, 0.36):
        params = NOM.replace(mu=mu)
        bound = P.existence_separation(params)
        printed = P.eq6_separation(5.0, 5.0, params)
        assert printed < bound
        assert rotation_push(params, bound - 3.0).jammed
        assert not rotation_push(params, bound + 3.0).jammed


def test_rotation_final_angle_above_eq7_lower_bound():
    rng = np.random.default_rng(4)
    dv = P.existence_separation(NOM.replace(mu=0.36)) + 12.0
    theta_t = readings.eq7_theta_t(dv, NOM)
    for _ in range(30):
        params = PAPER.sample_params(rng)
        res = rotation_push(params, dv + rng.uniform(-10, 10))
        dev = float(P.horizontal_deviation(res.final_pose[2]))
        assert not res.jammed
        assert theta_t <= dev < math.radians(7.0)
        # the exact exit angle from where the STP touches at the end
        assert P.final_orientation_near_horizontal(res, math.radians(7.0))


def test_lemma3_for_many_cases_equals_it_case_by_case():
    """``lemma3_holds_cases`` (one compiled call, the planner's robust t2 table) row by row
    against ``lemma3_holds_many``: 4x corners, mirrored β, shifted and mirrored offsets,
    cases that fail eq. (5) or the lead condition as a whole."""
    rng = np.random.default_rng(9)
    uset = load_uncertainty_set("4x")
    corners = uset.param_corners()
    base = uset.nominal
    for j in range(12):
        lever, half = ((base.d1, 0.5 * base.length) if j % 2 else (0.5 * base.length, base.d1))
        sign = -1.0 if j % 3 == 0 else 1.0
        params = [c.replace(beta=-c.beta) if k % 5 == 0 else c for k, c in enumerate(corners)]
        params.append(base.replace(mu=0.0))  # eq. (5) fails: no offset holds
        deltas = rng.uniform(-0.2, 0.03, len(params))
        shifts = rng.uniform(-40.0, 40.0, len(params))
        points = rng.uniform(-1.1 * half, 1.1 * half, 50)
        table = P.lemma3_holds_cases(deltas, shifts, params, points, lever, half, sign)
        assert table.shape == (len(params), len(points))
        for row, p, delta, dd in zip(table, params, deltas, shifts, strict=True):
            assert row.tolist() == P.lemma3_holds_many(delta, sign * points + dd, p, lever,
                                                       half).tolist()
        assert not table[-1].any() and table.any()
    with pytest.raises(ValueError):
        P.lemma3_holds_cases([0.0], [0.0, 1.0], [base], [0.0], base.d1, 0.5 * base.length)


def test_lemma3_at_many_offsets_equals_the_scalar_lemma():
    """``lemma3_holds_many`` (the planner's search) against ``lemma3_holds``, offset by
    offset, over tilts, parameter corners of the 4x set, both edges' geometry and offsets
    across and beyond each edge, boundaries included."""
    rng = np.random.default_rng(8)
    uset = load_uncertainty_set("4x")
    corners = uset.param_corners()
    base = uset.nominal
    count = holds = 0
    for j in range(120):
        params = corners[j % len(corners)]
        if j % 7 == 0:
            params = params.replace(beta=-params.beta)
        lever, half = ((base.d1, 0.5 * base.length) if j % 2 else (0.5 * base.length, base.d1))
        delta = float(rng.uniform(-0.2, 0.05))
        d2 = np.concatenate([rng.uniform(-1.2 * half, 1.2 * half, 60),
                             [half, -half + params.d4 * math.cos(params.beta), 0.0]])
        many = P.lemma3_holds_many(delta, d2, params, lever, half)
        scalar = [P.lemma3_holds(delta, float(v), params, lever, half, "top") for v in d2]
        assert many.tolist() == scalar
        count += len(d2)
        holds += int(many.sum())
    assert 0 < holds < count
