"""The quasi-static stepper against closed forms, a second solver and conservation laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_forms import eq1, one_point_contacts

from meso_gym.physics.lcp import LCP_RAY, enumerate_lcp, lemke
from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point, rotation
from meso_gym.physics.simulator import simulate_push, step_lcp

PI = math.pi
SENSING_UM, CONTROL_UM = 5.0, 5.0


def one_point_push(theta, d2, p, travel_um, speed=140.0, **kw):
    pose = np.array([0.0, 0.0, theta])
    tip = long_edge_point(pose, d2, p)
    return simulate_push(pose, p, tip, speed_um_s=speed, duration_s=travel_um / speed,
                         arrangement="stp", **kw)


def rotation_setup(dv_um, p, travel_um=2000.0, **kw):
    """STP still at the lower left, DTP's bottom tip at the upper right (eq. 6–7)."""
    pose = np.array([0.0, 0.0, PI / 2])
    stp = np.array([-p.width / 2, -dv_um / 2])
    top = dtp_top_from_bottom(np.array([p.width / 2, dv_um / 2]), p)
    return simulate_push(pose, p, top, speed_um_s=140.0, duration_s=travel_um / 140.0,
                         arrangement="dtp+stp", stp_um=stp, **kw)


def test_eq1_one_point_contact_matches_closed_form():
    p = ModelParams(mu=0.33)
    counts = {"stick": 0, "slide": 0}
    for theta, d2, omega, ratio, lam_n in one_point_contacts(p, 300):
        r = one_point_push(theta, d2, p, travel_um=0.01, step_um=0.01)
        mode = int(r.modes[0, 0])
        if abs(ratio) > 1.0 / p.mu * 1.001:
            assert mode == 1, (theta, d2, ratio)
            assert r.velocities[0, 2] == pytest.approx(omega, rel=1e-6, abs=1e-12)
            sim_ratio = r.normal_force_uN[0, 0] / r.tangential_force_uN[0, 0]
            assert sim_ratio == pytest.approx(ratio, rel=1e-6)
            assert r.normal_force_uN[0, 0] == pytest.approx(lam_n, rel=1e-6)
            counts["stick"] += 1
        elif abs(ratio) < 1.0 / p.mu * 0.999:
            assert mode == 2, (theta, d2, ratio)
            # sliding: the friction force sits on the cone
            assert abs(r.tangential_force_uN[0, 0]) == pytest.approx(p.mu * r.normal_force_uN[0, 0])
            counts["slide"] += 1
    assert counts["stick"] > 50 and counts["slide"] > 20


@pytest.mark.parametrize(("d2", "mu"), [(300.0, 0.33), (150.0, 0.30), (500.0, 0.36)])
def test_sticking_turns_to_sliding_where_the_ratio_crosses_one_over_mu(d2, mu):
    """From θ = π/2 the part turns CCW; |λn/λt| passes through a pole of eq. (1) and then
    falls, so sticking ends at θ* = π − atan((A + μN)/(B + μM)) (λn/λt = −1/μ)."""
    p = ModelParams(mu=mu)
    d1, ex, eth = p.d1, p.e_x, p.e_theta_um2
    N = B = d1 * d2 * ex
    M, A = eth + d1**2 * ex, eth + d2**2 * ex
    theta_star = PI - math.atan((A + mu * N) / (B + mu * M))
    r = one_point_push(PI / 2, d2, p, travel_um=3000.0, step_um=0.5, record_um=0.5)
    # at the start the contact slides iff eq. (1) says |λn/λt| < 1/μ (d2 = 500, μ = 0.36)
    _, ratio0, _ = eq1(PI / 2, d2, p)
    assert (r.modes[0, 0] == 2) == (abs(ratio0) < 1 / mu)
    sticking = np.flatnonzero(r.modes[:, 0] == 1)
    sliding = np.flatnonzero((r.modes[:, 0] == 2) & (np.arange(len(r.modes)) > sticking[0]))
    assert sliding.size, "sticking never ended"
    first = sliding[0]
    assert np.all(r.modes[sticking[0]:first, 0] == 1)
    # the sample before the switch is within one step's rotation of θ*
    assert r.poses[first - 1, 2] == pytest.approx(theta_star, abs=math.radians(0.1))
    omega, ratio, _ = eq1(r.poses[first - 1, 2], d2, p)
    assert abs(ratio) == pytest.approx(1 / mu, rel=0.01)


@pytest.mark.parametrize("mu", [0.05, 0.3])
def test_two_point_sticking_translates_with_the_probe_while_tan_beta_below_mu(mu):
    for beta_deg in (0.2, 1.0, 4.0):
        p = ModelParams(mu=mu, beta=math.radians(beta_deg))
        pose = np.array([0.0, 0.0, PI / 2 + p.beta])  # edge parallel to the tip line
        top = long_edge_point(pose, 300.0, p, standoff_um=5.0)
        r = simulate_push(pose, p, top, speed_um_s=75.0, duration_s=800.0 / 75.0)
        tan_beta = math.tan(p.beta)
        if tan_beta < mu:
            # the 5 µm standoff is along the normal, i.e. 5/cos β of travel along x
            travel_in_contact = 800.0 - 5.0 / math.cos(p.beta)
            np.testing.assert_allclose(r.final_pose, pose + [-travel_in_contact, 0.0, 0.0], atol=1e-5)
            first = int(np.argmax(r.modes[:, 0] == 1))
            assert first > 0 and np.all(r.modes[first:, :2] == 1)
        else:
            # both tips slide: v = (v_tip·n)(n − μ t), a closed form for two-point sliding
            n = np.array([-math.cos(p.beta), -math.sin(p.beta)])
            t = np.array([-n[1], n[0]])
            v_tip = np.array([-75.0, 0.0])
            expected = (v_tip @ n) * (n - mu * t)
            assert np.all(r.modes[-1, :2] == 2)
            np.testing.assert_allclose(r.velocities[-1, :2], expected, rtol=1e-6)
            assert r.final_pose[2] == pytest.approx(pose[2], abs=1e-9)


@pytest.mark.parametrize("mu", [0.30, 0.33, 0.36])
def test_rotation_at_paper_separation_jams_mid_motion(mu):
    """Eq. (6)'s minimum separation d_v = d_w + 2s + 2c satisfies the paper's existence
    remark (d_v ≥ μ d_w) at the start, but the part wedges part-way through the turn:
    the rigid LCP there has no solution by brute-force enumeration, and Lemke ends on a
    ray, although just before it has one. The paper's start-only check is not enough."""
    p = ModelParams(mu=mu)
    dv = p.width + 2 * SENSING_UM + 2 * CONTROL_UM
    assert dv >= mu * p.width  # the paper's existence remark holds at the start
    r = rotation_setup(dv, p, record_um=2.0)
    assert r.jammed
    assert PI / 2 + 0.5 < r.jam.pose[2] < PI - 0.3
    assert r.max_penetration_um < 0.01
    tips = r.jam.tips_um[1:]
    step = np.array([[-r.step_um, 0.0], [0.0, 0.0]])
    M, q, _ = step_lcp(r.jam.pose, p, tips, step)
    assert enumerate_lcp(M, q) == []
    assert lemke(M, q)[1] == LCP_RAY
    before = len(r.times_s) - 11  # 20 µm of travel earlier
    M, q, _ = step_lcp(r.poses[before], p, r.tip_positions_um[before, 1:], step)
    assert enumerate_lcp(M, q)


@pytest.mark.parametrize("mu", [0.30, 0.36])
def test_rotation_final_angle_against_eq7(mu):
    """With a wider separation the turn completes. It ends when the DTP tip slides off the
    part's corner while the STP still touches the opposite long edge at part-frame x_s:
    the final tilt α from horizontal solves (L/2 − x_s) sin α + W cos α = d_v. Eq. (7)'s
    θ_t = asin(d_v/√(L²+W²)) − atan(W/L) is the case x_s = −L/2 (contacts at diagonal
    corners), so it bounds the final tilt from below, not from above."""
    p = ModelParams(mu=mu)
    dv = 900.0
    r = rotation_setup(dv, p, record_um=1.0, step_um=1.0)
    assert not r.jammed
    touching = np.flatnonzero(r.modes[:, 2] != 0)
    last = touching[-1]
    local_stp = rotation(r.poses[last, 2]).T @ (r.tips0_um[2] - r.poses[last, :2])
    local_dtp = rotation(r.poses[last, 2]).T @ (r.tip_positions_um[last, 1] - r.poses[last, :2])
    assert local_dtp[0] == pytest.approx(p.length / 2, abs=3.0)  # released at the corner
    xs = local_stp[0]
    alpha = PI - r.final_pose[2]
    lever = p.length / 2 - xs
    f = lambda a: lever * math.sin(a) + p.width * math.cos(a) - dv  # noqa: E731
    lo, hi = 0.0, PI / 4
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if f(mid) > 0 else (mid, hi)
    assert alpha == pytest.approx(lo, abs=math.radians(0.1))
    theta_t = math.asin(dv / math.hypot(p.length, p.width)) - math.atan(p.width / p.length)
    assert alpha > theta_t


def _scenarios():
    p = ModelParams()
    pose = np.array([2060.4, -9.2, PI / 2])
    tilted = np.array([2060.4, -9.2, PI / 2 - math.radians(6.0)])
    return {
        "stick_then_slide": dict(pose=pose, params=p, pusher_um=long_edge_point(pose, 300, p),
                                 arrangement="stp"),
        "t2_top_tip_first": dict(pose=tilted, params=p,
                                 pusher_um=long_edge_point(tilted, 250, p, standoff_um=40),
                                 arrangement="dtp"),
        "rotation": dict(pose=np.array([0.0, 0.0, PI / 2]), params=p,
                         pusher_um=dtp_top_from_bottom(np.array([p.width / 2, 450.0]), p),
                         arrangement="dtp+stp", stp_um=np.array([-p.width / 2, -450.0])),
    }


@pytest.mark.parametrize("name", list(_scenarios()))
def test_halving_the_step_changes_a_1000um_push_by_under_1um_and_005deg(name):
    kw = _scenarios()[name]
    a = simulate_push(**kw, speed_um_s=140.0, duration_s=1000.0 / 140.0)
    b = simulate_push(**kw, speed_um_s=140.0, duration_s=1000.0 / 140.0, step_um=a.step_um / 2)
    assert not a.jammed and not b.jammed
    assert np.linalg.norm(a.final_pose[:2] - b.final_pose[:2]) < 1.0
    assert abs(a.final_pose[2] - b.final_pose[2]) < math.radians(0.05)
    assert a.modes_seen == b.modes_seen


@pytest.mark.parametrize("name", list(_scenarios()))
def test_path_is_independent_of_speed(name):
    kw = _scenarios()[name]
    results = [simulate_push(**kw, speed_um_s=v, duration_s=900.0 / v) for v in (140.0, 75.0, 7.4)]
    for r in results[1:]:
        np.testing.assert_allclose(r.poses, results[0].poses, atol=1e-7)
        np.testing.assert_array_equal(r.modes, results[0].modes)
    # time scales with 1/speed
    assert results[2].duration_s == pytest.approx(900.0 / 7.4)


def _mirror_point(xy):
    return np.array([xy[0], -xy[1]])


def test_mirror_symmetry():
    p = ModelParams(beta=math.radians(0.3))
    mirrored_p = p.replace(beta=-p.beta)
    for name, kw in _scenarios().items():
        pose = kw["pose"]
        mpose = np.array([pose[0], -pose[1], -pose[2]])
        a = simulate_push(**{**kw, "params": p}, speed_um_s=140.0, duration_s=900.0 / 140.0)
        mkw = dict(kw, pose=mpose, params=mirrored_p)
        if kw["arrangement"] == "stp":
            mkw["pusher_um"] = _mirror_point(kw["pusher_um"])
        else:
            # mirroring swaps the DTP's tips: the new top tip is the old bottom one
            bottom = kw["pusher_um"] + p.d4 * np.array([math.sin(p.beta), -math.cos(p.beta)])
            mkw["pusher_um"] = _mirror_point(bottom)
        if "stp_um" in kw:
            mkw["stp_um"] = _mirror_point(kw["stp_um"])
        b = simulate_push(**mkw, speed_um_s=140.0, duration_s=900.0 / 140.0)
        np.testing.assert_allclose(b.poses[:, 0], a.poses[:, 0], atol=1e-6, err_msg=name)
        np.testing.assert_allclose(b.poses[:, 1], -a.poses[:, 1], atol=1e-6, err_msg=name)
        np.testing.assert_allclose(b.poses[:, 2], -a.poses[:, 2], atol=1e-9, err_msg=name)


def _power_terms(r, p):
    """Per step: probe power F·v_tip, viscous q̇ᵀEq̇ and friction −λ_t·slip (µN·µm/s)."""
    speed = np.linalg.norm(r.tip_velocity_um_s[0])
    h = r.step_um / speed
    forces = r.contact_force_vectors_uN()
    E = np.array([p.e_x, p.e_x, p.e_theta_um2])
    rows = []
    for j in range(2, len(r.times_s)):
        if np.any(r.modes[j] != r.modes[j - 1]):
            continue  # a contact arriving mid-step adds its closing gap to the balance
        qdot = r.velocities[j]
        q_start = r.poses[j] - qdot * h
        tips_start = r.tips0_um + (r.times_s[j] - h) * r.tip_velocity_um_s
        p_in = p_friction = 0.0
        for i in np.flatnonzero(r.modes[j]):
            v_tip = r.tip_velocity_um_s[i]
            p_in += forces[j, i] @ v_tip
            arm = tips_start[i] - q_start[:2]
            v_point = qdot[:2] + qdot[2] * np.array([-arm[1], arm[0]])
            n = r.normals[j, i]
            p_friction += -r.tangential_force_uN[j, i] * ((v_point - v_tip) @ np.array([-n[1], n[0]]))
        rows.append((p_in, float(qdot @ (E * qdot)), p_friction))
    return np.array(rows)


@pytest.mark.parametrize("name", list(_scenarios()))
def test_power_balance_and_dissipation_are_non_negative(name):
    """Probe power = viscous dissipation q̇ᵀEq̇ + friction dissipation, each ≥ 0; the
    discrete balance is first order in the step, so its error halves with the step."""
    kw = _scenarios()[name]
    errors = []
    for step in (1.0, 0.5):
        r = simulate_push(**kw, speed_um_s=140.0, duration_s=1000.0 / 140.0, record_um=0.1,
                          step_um=step)
        terms = _power_terms(r, kw["params"])
        assert len(terms) > 500
        p_in, p_viscous, p_friction = terms.T
        scale = 1e-6 * (1.0 + p_viscous)
        assert np.all(p_in >= -scale) and np.all(p_friction >= -scale)
        errors.append(np.max(np.abs(p_in - p_viscous - p_friction) / (p_in + 1.0)))
    assert errors[1] < 2e-3
    assert errors[1] < 0.6 * errors[0] + 1e-9


@pytest.mark.parametrize("name", list(_scenarios()))
def test_fast_solver_matches_reference_lemke_stepper(name):
    kw = _scenarios()[name]
    a = simulate_push(**kw, speed_um_s=140.0, duration_s=1000.0 / 140.0)
    b = simulate_push(**kw, speed_um_s=140.0, duration_s=1000.0 / 140.0, solver="lemke")
    assert b.lemke_fallback_steps == 0  # Lemke alone answered every step
    np.testing.assert_allclose(a.poses, b.poses, atol=1e-6)
    np.testing.assert_array_equal(a.modes, b.modes)


def test_jam_stops_the_push_without_penetration():
    p = ModelParams(mu=0.33)
    r = rotation_setup(p.width + 20.0, p)
    assert r.jammed and r.jam is not None
    assert r.duration_s < 2000.0 / 140.0
    np.testing.assert_array_equal(r.final_pose, r.jam.pose)
    assert r.max_penetration_um < 0.01
    b = rotation_setup(p.width + 20.0, p, solver="lemke")
    assert b.jammed and b.jam.time_s == pytest.approx(r.jam.time_s)


def test_result_is_a_few_kilobytes():
    kw = _scenarios()["stick_then_slide"]
    r = simulate_push(**kw, speed_um_s=140.0, duration_s=1000.0 / 140.0)
    assert r.nbytes < 8192
    assert r.tip_positions_um.shape == (len(r.times_s), 3, 2)
    assert np.isnan(r.tip_positions_um[:, 1:]).all()  # only the pushing STP is present


def test_separated_probe_leaves_the_part_still():
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2])
    r = simulate_push(pose, p, [2000.0, 0.0], speed_um_s=140.0, duration_s=5.0)
    np.testing.assert_array_equal(r.final_pose, pose)
    assert r.modes_seen == {"none"}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(pose=[math.nan, 0.0, 0.0]), "pose"),
        (dict(pose=[0.0, 0.0]), "pose"),
        (dict(duration_s=-1.0), "duration_s"),
        (dict(speed_um_s=0.0), "speed_um_s"),
        (dict(arrangement="triple"), "unknown probe arrangement"),
        (dict(pusher_um=[0.0, 0.0]), "inside the part"),
        (dict(arrangement="dtp+stp"), "needs stp_um"),
        (dict(stp_um=[0.0, 1000.0]), "only used with"),
        (dict(solver="pivot"), "unknown solver"),
        (dict(step_um=0.0), "step_um"),
        (dict(pusher_um=[math.inf, 0.0]), "finite"),
    ],
)
def test_bad_input_raises_clear_errors(kwargs, match):
    args = dict(pose=[0.0, 0.0, PI / 2], params=ModelParams(), pusher_um=[600.0, 0.0],
                speed_um_s=140.0, duration_s=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        simulate_push(**args)


def test_random_pushes_never_penetrate_and_both_solvers_agree():
    """Random poses, tip placements (edges, corners, the STP anywhere near) and lengths:
    every push ends (done or jammed) with no tip more than 0.05 µm inside the part (the
    first-order stepper's linearisation error; it does not accumulate), and the reference
    Lemke stepper gives the same trajectory (on some steps of most random pushes Lemke
    ends on a ray where a solution exists, and the complete mode search answers)."""
    rng = np.random.default_rng(11)
    p = ModelParams(mu=0.33)
    outcomes = {"done": 0, "jammed": 0}
    pure_lemke = 0
    for trial in range(150):
        pose = np.array([0.0, 0.0, rng.uniform(0.0, 2 * PI)])
        top = np.array([rng.uniform(900.0, 1100.0), rng.uniform(-900.0, 900.0)])
        stp = np.array([rng.uniform(-1100.0, -300.0), rng.uniform(-900.0, 900.0)])
        kw = dict(speed_um_s=140.0, duration_s=rng.uniform(500.0, 2500.0) / 140.0, record_um=50.0)
        try:
            r = simulate_push(pose, p, top, arrangement="dtp+stp", stp_um=stp, **kw)
        except ValueError as err:
            assert "inside the part" in str(err)
            continue
        assert r.max_penetration_um < 0.05, trial
        outcomes["jammed" if r.jammed else "done"] += 1
        if trial % 5 == 0:
            b = simulate_push(pose, p, top, arrangement="dtp+stp", stp_um=stp, solver="lemke", **kw)
            assert b.jammed == r.jammed
            np.testing.assert_allclose(b.final_pose, r.final_pose, atol=1e-3)  # 1 nm
            pure_lemke += b.lemke_fallback_steps == 0
    assert outcomes["done"] > 50
    assert pure_lemke >= 8  # 11 of the 30 compared pushes need no fallback at all


def test_one_point_sticking_path_matches_an_ode_solution():
    """In one-point sticking the contact point rides with the tip, so the whole path
    follows from dθ/ds = e_x (d2 sin θ − d1 cos θ)/f_d per µm of travel s (eq. 1 with
    v_p = −1) and centre = tip − R(θ)(d2, −d1): integrate it with scipy's DOP853. The
    stepper is first order, so its error shrinks in proportion to the step."""
    from scipy.integrate import solve_ivp

    p = ModelParams(mu=0.33)
    d2 = 250.0
    fd = p.e_theta_um2 + (p.d1**2 + d2**2) * p.e_x
    errors = []
    for step in (2.0, 0.5):
        r = one_point_push(PI / 2, d2, p, travel_um=1200.0, record_um=10.0, step_um=step)
        travel = r.times_s * 140.0
        end = np.flatnonzero(r.modes[:, 0] == 1)[-1]
        assert np.all(r.modes[1:end + 1, 0] == 1) and travel[end] > 800.0
        sol = solve_ivp(lambda s, th: p.e_x * (d2 * np.sin(th) - p.d1 * np.cos(th)) / fd,
                        (0.0, travel[end]), [PI / 2], method="DOP853", rtol=1e-11, atol=1e-12,
                        dense_output=True)
        theta = sol.sol(travel[: end + 1])[0]
        tips = r.tip_positions_um[: end + 1, 0]
        centres = np.array([tip - rotation(th) @ np.array([d2, -p.d1])
                            for tip, th in zip(tips, theta, strict=True)])
        errors.append((np.max(np.abs(r.poses[: end + 1, 2] - theta)),
                       np.max(np.linalg.norm(r.poses[: end + 1, :2] - centres, axis=1))))
    (th_coarse, xy_coarse), (th_fine, xy_fine) = errors
    assert th_coarse < math.radians(0.05) and xy_coarse < 1.0
    assert th_fine < 0.3 * th_coarse and xy_fine < 0.3 * xy_coarse


def test_contact_onset_is_not_mislabelled_as_sliding():
    """A tip that lands mid-step must not be dragged over the free part of the step: the
    step is cut at the landing, so a push that eq. (1) says sticks reads stick from the
    first contact on (a case reported against an earlier version)."""
    p = ModelParams(mu=0.305139, e_x=156.6555, e_theta=62.4669, beta=0.0040643)
    pose = np.array([2000.0, 0.0, PI / 2 - 0.11681])
    top = long_edge_point(pose, 250.0, p, standoff_um=1.0)
    _, ratio, lam_n = eq1(pose[2], 250.0, p, vp=-140.0)
    assert lam_n > 0 and abs(ratio) > 1 / p.mu
    r = simulate_push(pose, p, top, speed_um_s=140.0, duration_s=400.0 / 140.0, record_um=5.0)
    touching = np.flatnonzero(r.modes[:, 0] != 0)
    assert touching.size and np.all(r.modes[touching[0]:, 0] == 1)


def test_free_flight_and_grown_steps_do_not_change_the_motion():
    """Steps are skipped while no tip can reach the part and grow during two-point
    sticking (exact rigid translation): the motion equals the base-step one."""
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2 + p.beta])
    near = long_edge_point(pose, 300.0, p, standoff_um=0.5)
    far = near + np.array([600.0, 0.0])
    a = simulate_push(pose, p, far, speed_um_s=140.0, duration_s=1600.0 / 140.0)
    b = simulate_push(pose, p, near, speed_um_s=140.0, duration_s=1000.0 / 140.0, record_um=2.0)
    np.testing.assert_allclose(a.final_pose, b.final_pose, atol=1e-6)
    assert a.n_steps < 150 < b.n_steps  # 1600 µm of travel, base step 2 µm
    gaps_um = np.diff(a.times_s) * 140.0
    assert np.sum(gaps_um > 25.0 + 1e-9) == 1 and gaps_um[0] > 500.0  # the flight, then ≤ record_um


def test_jam_is_located_to_a_fraction_of_a_step():
    """The DTP's top tip and the STP on one horizontal line squeeze the part: it jams
    the moment it touches the STP, 20 µm of travel after contact."""
    p = ModelParams(beta=0.0)
    pose = np.array([0.0, 0.0, PI / 2])
    top = np.array([p.width / 2 + 10.0, 0.0])
    stp = np.array([-p.width / 2 - 20.0, 0.0])
    r = simulate_push(pose, p, top, speed_um_s=140.0, duration_s=200.0 / 140.0,
                      arrangement="dtp+stp", stp_um=stp)
    assert r.jammed
    assert r.jam.pose[0] == pytest.approx(-20.0, abs=r.step_um / 32)
    assert r.jam.time_s * 140.0 == pytest.approx(30.0, abs=r.step_um / 32)


def test_the_landing_instant_is_stored():
    """A tip's landing is a sample, so interpolating the stored path is exact up to it."""
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2])
    tip = long_edge_point(pose, 200.0, p, standoff_um=37.3)
    r = simulate_push(pose, p, tip, speed_um_s=140.0, duration_s=300.0 / 140.0, arrangement="stp")
    landing = int(np.flatnonzero(r.modes[:, 0] != 0)[0]) - 1
    assert r.times_s[landing] * 140.0 == pytest.approx(37.3, abs=1e-9)
    np.testing.assert_array_equal(r.poses[landing], pose)



def test_an_interrupt_during_a_push_stays_a_keyboard_interrupt(monkeypatch):
    """A signal handler that raises KeyboardInterrupt (Ctrl-C, or the sweep's SIGTERM
    handler) while numba's dispatcher runs the kernel comes out of the dispatcher as
    ``SystemError: ... returned a result with an exception set`` (seen killing a sweep
    worker); simulate_push hands on the KeyboardInterrupt itself, so workers stop cleanly."""
    from meso_gym.physics import fixed_step
    from meso_gym.physics.model import ModelParams, long_edge_point

    def interrupted_kernel(*args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("CPUDispatcher(push_kernel) returned a result with an exception set")  # noqa: B904

    def failing_kernel(*args):
        raise SystemError("some other failure")

    params = ModelParams()
    pose = (2060.4, -9.2, math.pi / 2)
    tip = long_edge_point(pose, 300.0, params)
    monkeypatch.setattr(fixed_step, "push_kernel", interrupted_kernel)
    with pytest.raises(KeyboardInterrupt):
        simulate_push(pose, params, tip, speed_um_s=140.0, duration_s=1.0, arrangement="stp")
    monkeypatch.setattr(fixed_step, "push_kernel", failing_kernel)
    with pytest.raises(SystemError, match="some other failure"):
        simulate_push(pose, params, tip, speed_um_s=140.0, duration_s=1.0, arrangement="stp")
