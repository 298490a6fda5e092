"""The event-driven ODE push integrator (:mod:`meso_gym.physics.event_driven`) against the
fixed-step kernel at a fine step, the paper's closed forms and its own invariants.

Accuracy is judged against :func:`meso_gym.physics.fixed_step.push_kernel` at ``step_um = 0.25``
(the fine reference), with the ODE kernel at the default ``step_um = 2``: within 1 µm and
0.05° on the final pose and along the path (at the ODE kernel's sample times). Worst
cases found by ``scripts/benchmark_ode.py`` (its default sets, seed 7, see
``results/benchmark_ode.md``):

* paper primitives (200 pushes: one-point STP sticking and sliding, tilts, t2 with the
  DTP, DTP + still STP rotations, 5 jams): 0.068 µm and 0.013°;
* random pushes of every arrangement (300, 45 jams, the same jams as the reference):
  0.34 µm and 0.044° on the final pose, 0.18 µm and 0.0082° along the path, except one
  push (below) at 0.32 µm and 0.20°;
* contact-rich DTP + still STP pushes (100, 84 jams, the same as the reference): 0.26 µm
  and 0.042°, except three at up to 0.30 µm and 0.057°.

The fixed-step kernel at 2 µm is off the same reference by up to 1.6 µm and 0.41°
(random) and 2.7 µm and 0.44° (contact-rich).

Where the ODE kernel is off the fine reference by more than the tolerance, the fine
reference is the one off, as the reference at finer steps shows: the first-order stepper
overshoots a jam by a fraction of its step (its jam moves by ~0.2 µm of travel, and the
final angle by ~0.05°, between 0.25 and 0.0625 µm steps, while the ODE kernel is within a
few nm and 0.001° of the 0.0625 µm reference: the three contact-rich pushes); and at
random push 107 (seed 7) the rigid model itself has two continuations, a jam where a
sliding contact's slip reaches zero, or the upper DTP tip leaving: the fixed-step kernel
takes one or the other depending on its step (jams at 1037.2 µm of travel for steps 0.5,
0.016 and 0.004 µm, at 1038.1 µm for 0.25 to 0.031 µm), and the ODE kernel jams at
1037.2 µm, within 0.002 µm of the 0.016 and 0.004 µm references. Such pushes are
accepted when the ODE kernel is within tolerance of the reference at 1/64 of the fine
step and the fine reference is not.
"""

from __future__ import annotations

import math
from unittest.mock import patch

import numpy as np
import pytest
from closed_forms import eq1, one_point_contacts
from script_module import load_script

from meso_gym.physics import contact, fixed_step
from meso_gym.physics.batch_simulator import modes_from_mask
from meso_gym.physics.event_driven import STAT_NAMES, push_kernel_ode, push_kernel_ode_stats
from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point, rotation
from meso_gym.physics.simulator import simulate_push

PI = math.pi
TOL_UM, TOL_DEG = 1.0, 0.05


@pytest.fixture(scope="module")
def bench():
    """scripts/benchmark_ode.py as a module: the push generators and the comparison."""
    return load_script("benchmark_ode")


def push_of(bench, pose, params, pusher, *, travel_um, speed=140.0, arrangement="stp", stp=None):
    return bench._push("test", pose, params, pusher, speed, travel_um, arrangement, stp)


def fine(bench, push, step_um=0.25):
    return bench.call(fixed_step.push_kernel, push, step_um, record_um=0.25)


def check_against_reference(bench, push) -> tuple[bool, dict]:
    """Whether the ODE kernel is within tolerance of the fine reference, or else of the
    reference at 1/64 of its step where the fine reference itself is not (module doc)."""
    ode = bench.call(push_kernel_ode, push, 2.0)
    d = bench.deviation(ode, fine(bench, push), push["speed"])
    if bench.within(d, TOL_UM, TOL_DEG):
        return True, d
    return bench.explained_by_the_reference(bench.finer_references(push, ode)), d


@pytest.mark.parametrize("kind", ["stp_stick", "stp_slide", "tilt", "t2", "rotation"])
def test_paper_primitives_match_the_fine_reference(bench, kind):
    pushes = [p for p in bench.paper_primitives(12, seed=1) if p["kind"] == kind and bench._start_ok(p)]
    assert len(pushes) >= 10
    jams = 0
    for j, push in enumerate(pushes):
        ode = bench.call(push_kernel_ode, push, 2.0)
        d = bench.deviation(ode, fine(bench, push), push["speed"])
        assert bench.within(d, TOL_UM, TOL_DEG), (kind, j, d)
        jams += d["jam"]
    if kind == "rotation":
        assert 0 < jams < len(pushes)  # narrow separations wedge, wide ones turn the part


def test_random_and_contact_rich_pushes_match_the_fine_reference(bench):
    """Random pushes of every arrangement (probes clear of the part, many jams) and
    contact-rich ones (DTP and still STP both touching within 20 µm)."""
    pushes = bench.random_pushes(300, seed=3) + bench.contact_rich_pushes(60, seed=3)
    pushes = [p for p in pushes if bench._start_ok(p)]
    jams = 0
    direct = 0
    for j, push in enumerate(pushes):
        ok, d = check_against_reference(bench, push)
        assert ok, (j, push["kind"], d)
        direct += bench.within(d, TOL_UM, TOL_DEG)
        jams += d["ref_jam"]
    assert jams > 20
    assert direct >= len(pushes) - 3  # the rest: the fine reference is unconverged


def test_angular_velocity_matches_eq1_at_the_start_and_along_sticking(bench):
    """Record 0 holds the first (short LCP) step's velocity; the record at the end of a
    sticking push holds the ODE's instantaneous velocity, which is eq. (1) at the final
    angle exactly (the contact point stays put on the part while it sticks)."""
    p = ModelParams(mu=0.33)
    counts = {"stick": 0, "slide": 0}
    for theta, d2, omega, ratio, _ in one_point_contacts(p, 250):
        pose = np.array([0.0, 0.0, theta])
        push = push_of(bench, pose, p, long_edge_point(pose, d2, p), travel_um=0.01)
        out = bench.call(push_kernel_ode, push, 0.01)
        mode, w = int(out[4][0, 0]), out[3][0, 2]
        if abs(ratio) > 1.0 / p.mu * 1.001:
            assert mode == 1
            assert w == pytest.approx(omega, rel=1e-5, abs=1e-12)
            assert out[5][0, 0] / out[6][0, 0] == pytest.approx(ratio, rel=1e-5)
            counts["stick"] += 1
            # 60 µm on: the ODE's own velocity at the end of a push that still sticks
            long = bench.call(push_kernel_ode, push_of(bench, pose, p, long_edge_point(pose, d2, p),
                                                       travel_um=60.0), 2.0)
            if np.all(long[4][:, 0] == 1):
                omega_end, ratio_end, lam_end = eq1(long[2][-1, 2], d2, p)
                assert long[3][-1, 2] == pytest.approx(omega_end, rel=1e-7, abs=1e-12)
                assert long[5][-1, 0] * p.e_x == pytest.approx(lam_end, rel=1e-6)
        elif abs(ratio) < 1.0 / p.mu * 0.999:
            assert mode == 2
            assert abs(out[6][0, 0]) == pytest.approx(p.mu * out[5][0, 0])
            counts["slide"] += 1
    assert counts["stick"] > 30 and counts["slide"] > 10


def test_one_point_sticking_path_matches_an_ode_solution(bench):
    """In one-point sticking the path solves dθ/ds = e_x (d2 sin θ − d1 cos θ)/f_d per µm
    of travel s, centre = tip − R(θ)(d2, −d1) (scipy's DOP853 at 1e-11): the ODE kernel
    at the default step follows it to a few nm (the fixed-step kernel at 2 µm is off by
    ~0.1 µm, tests/test_simulator.py)."""
    from scipy.integrate import solve_ivp

    p = ModelParams(mu=0.33)
    d2 = 250.0
    fd = p.e_theta_um2 + (p.d1**2 + d2**2) * p.e_x
    pose = np.array([0.0, 0.0, PI / 2])
    push = push_of(bench, pose, p, long_edge_point(pose, d2, p), travel_um=1200.0)
    out = bench.call(push_kernel_ode, push, 2.0, record_um=10.0)
    t, q, modes = out[1], out[2], out[4]
    travel = t * 140.0
    end = np.flatnonzero(modes[:, 0] == 1)[-1]
    assert np.all(modes[1:end + 1, 0] == 1) and travel[end] > 800.0
    sol = solve_ivp(lambda s, th: p.e_x * (d2 * np.sin(th) - p.d1 * np.cos(th)) / fd, (0.0, travel[end]),
                    [PI / 2], method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    theta = sol.sol(travel[: end + 1])[0]
    tip0 = push["args"][0][1][0]
    centres = np.array([tip0 + np.array([-s, 0.0]) - rotation(th) @ np.array([d2, -p.d1])
                        for s, th in zip(travel[: end + 1], theta, strict=True)])
    assert np.max(np.abs(q[: end + 1, 2] - theta)) < 1e-5
    assert np.max(np.linalg.norm(q[: end + 1, :2] - centres, axis=1)) < 0.01


@pytest.mark.parametrize(("d2", "mu"), [(300.0, 0.33), (150.0, 0.30), (400.0, 0.36)])
def test_sticking_turns_to_sliding_at_the_closed_form_angle(bench, d2, mu):
    """From θ = π/2 sticking ends at θ* = π − atan((A + μN)/(B + μM)) (λn/λt = −1/μ,
    tests/test_simulator.py): the event is located to 1e-6 rad (the fixed-step
    reference at 0.25 µm to within its step's rotation, ~0.01°), and the sample at the
    event is stored with the sticking mode, the next with sliding."""
    p = ModelParams(mu=mu)
    d1, ex, eth = p.d1, p.e_x, p.e_theta_um2
    N = B = d1 * d2 * ex
    M, A = eth + d1**2 * ex, eth + d2**2 * ex
    theta_star = PI - math.atan((A + mu * N) / (B + mu * M))
    pose = np.array([0.0, 0.0, PI / 2])
    push = push_of(bench, pose, p, long_edge_point(pose, d2, p), travel_um=3000.0)
    out = bench.call(push_kernel_ode, push, 2.0)
    modes, q = out[4][:, 0], out[2]
    first_slide = int(np.flatnonzero((modes == 2) & (np.arange(len(modes)) > 0))[0])
    assert np.all(modes[:first_slide] == 1)
    assert q[first_slide - 1, 2] == pytest.approx(theta_star, abs=1e-6)
    ref = fine(bench, push)
    rm = ref[4][:, 0]
    ref_switch = ref[2][int(np.flatnonzero((rm == 2) & (np.arange(len(rm)) > 0))[0]) - 1, 2]
    assert ref_switch == pytest.approx(theta_star, abs=math.radians(0.02))


@pytest.mark.parametrize("mu", [0.30, 0.33, 0.36])
def test_rotation_at_the_paper_separation_jams_like_the_reference(bench, mu):
    """The rotation at eq. (6)'s minimum separation wedges part-way through the turn
    (tests/test_simulator.py): the ODE kernel jams too, at the reference's pose within
    tolerance, without penetration."""
    p = ModelParams(mu=mu)
    dv = p.width + 20.0
    stp = np.array([-p.width / 2, -dv / 2])
    top = dtp_top_from_bottom(np.array([p.width / 2, dv / 2]), p)
    push = push_of(bench, np.array([0.0, 0.0, PI / 2]), p, top, travel_um=2000.0,
                   arrangement="dtp+stp", stp=stp)
    ode = bench.call(push_kernel_ode, push, 2.0)
    ref = fine(bench, push)
    assert ode[8] == ref[8] == fixed_step.STATUS_JAMMED
    assert PI / 2 + 0.5 < ode[2][-1, 2] < PI - 0.3
    assert ode[10] < 0.01
    assert bench.within(bench.deviation(ode, ref, 140.0), TOL_UM, TOL_DEG)
    # located at least as finely as the fixed-step kernel promises (step_um/64 of travel)
    assert abs(ode[1][-1] - ref[1][-1]) * 140.0 < 0.5


def test_a_squeeze_jams_the_moment_the_part_touches_the_still_probe(bench):
    """The DTP's top tip and the STP on one horizontal line: the part jams the moment it
    touches the STP, 20 µm of travel after contact (30 µm into the push); located within
    step_um/64 like the fixed-step kernel (tests/test_simulator.py)."""
    p = ModelParams(beta=0.0)
    top = np.array([p.width / 2 + 10.0, 0.0])
    stp = np.array([-p.width / 2 - 20.0, 0.0])
    push = push_of(bench, np.array([0.0, 0.0, PI / 2]), p, top, travel_um=200.0, arrangement="dtp+stp",
                   stp=stp)
    out = bench.call(push_kernel_ode, push, 2.0)
    assert out[8] == fixed_step.STATUS_JAMMED
    assert out[2][-1, 0] == pytest.approx(-20.0, abs=2.0 / 64)
    assert out[1][-1] * 140.0 == pytest.approx(30.0, abs=2.0 / 64)


def _mask_of_records(modes: np.ndarray) -> int:
    mask = 0
    for row in modes:
        for slot, m in enumerate(row):
            mask |= 1 << (3 * slot + int(m))
    return mask


def test_records_are_well_formed(bench):
    """Times start at 0, increase, and end at the duration or the jam; samples are at
    most ``record_um`` of travel apart except over a flight (no tip touching, the part
    still); ``modes_seen`` is the set of the records' modes; without a kept record the
    push is the same (bit for bit) with at most three samples."""
    pushes = [p for p in bench.random_pushes(90, seed=5) if bench._start_ok(p)]
    for j, push in enumerate(pushes):
        out = bench.call(push_kernel_ode_stats, push, 2.0, record_um=25.0)
        n_rec, t, q, qdot, modes, pn, pt, normals, status, n_steps, max_pen, fb, seen, stats = out
        duration = push["args"][0][4]
        assert n_rec == len(t) == len(q) == len(modes)
        assert t[0] == 0.0 and np.all(np.diff(t) > 0.0), j
        if status == fixed_step.STATUS_DONE:
            assert t[-1] == pytest.approx(duration, rel=1e-12, abs=1e-12)
        else:
            assert status == fixed_step.STATUS_JAMMED and t[-1] < duration
        gaps = np.diff(t) * push["speed"]
        flight = np.all(modes[1:] == 0, axis=1) & np.all(np.diff(q, axis=0) == 0.0, axis=1)
        assert np.all((gaps <= 25.0 * (1 + 1e-9)) | flight), j
        assert seen == _mask_of_records(modes), j
        assert np.all(pn[modes == 0] == 0.0) and np.all(pn[modes != 0] >= -1e-6)
        assert np.all(np.isfinite(qdot)) and np.all(np.isfinite(normals))
        assert max_pen < 0.01 and fb == 0
        assert n_steps <= sum(stats[STAT_NAMES.index(k)] for k in ("ode_steps", "lcp_steps", "flights"))
        lean = bench.call(push_kernel_ode, push, 2.0, keep_records=False)
        assert lean[0] <= 3 and np.array_equal(lean[2][-1], q[-1]) and lean[1][-1] == t[-1]
        assert (lean[8], lean[9], lean[12]) == (status, n_steps, seen)
        assert np.array_equal(lean[2][:2], q[:2]) and np.array_equal(lean[4][:2], modes[:2])


def test_the_record_and_the_step_size(bench):
    """The record (``record_um``, ``keep_records``) does not change the motion, and a
    record far longer than the first guess grows; a smaller ``step_um`` (tighter
    tolerance, shorter LCP steps) stays within tolerance of the fine reference."""
    pushes = [p for p in bench.random_pushes(24, seed=8) if bench._start_ok(p)]
    for push in pushes:
        fine_rec = bench.call(push_kernel_ode, push, 2.0, record_um=0.5)
        coarse = bench.call(push_kernel_ode, push, 2.0, record_um=25.0)
        assert np.array_equal(fine_rec[2][-1], coarse[2][-1]) and fine_rec[8] == coarse[8]
        d = bench.deviation(bench.call(push_kernel_ode, push, 0.5), fine(bench, push), push["speed"])
        assert d["jam"] == d["ref_jam"] and d["final_um"] < TOL_UM and d["final_deg"] < TOL_DEG
    # a dense record outgrows its first allocation (2 travel/record_um + 16 samples) and grows
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2])
    push = push_of(bench, pose, p, long_edge_point(pose, 300.0, p), travel_um=120.0)
    dense = bench.call(push_kernel_ode, push, 2.0, record_um=0.1)
    # (samples at most record_um apart, or a short LCP step, step_um/4, where that is longer)
    assert dense[0] >= 1150 and np.all(np.diff(dense[1]) * 140.0 <= 0.5 * (1 + 1e-9))
    assert np.median(np.diff(dense[1]) * 140.0) == pytest.approx(0.1)
    assert np.array_equal(dense[2][-1], bench.call(push_kernel_ode, push, 2.0)[2][-1])


def test_zero_length_and_missing_pushes(bench):
    p = ModelParams()
    pose = np.array([2000.0, 0.0, PI / 2])
    out = bench.call(push_kernel_ode, push_of(bench, pose, p, [3000.0, 0.0], travel_um=0.0), 2.0)
    assert out[0] == 1 and out[8] == fixed_step.STATUS_DONE and out[9] == 0
    assert out[12] == fixed_step._NONE_SEEN and np.array_equal(out[2][0], pose)
    # a probe passing above the part: one flight, the part still
    out = bench.call(push_kernel_ode, push_of(bench, pose, p, [3000.0, 900.0], travel_um=420.0,
                                              arrangement="dtp"), 2.0)
    assert out[8] == fixed_step.STATUS_DONE and out[9] == 1 and np.array_equal(out[2][-1], pose)
    assert modes_from_mask(out[12]) == {"none"} and out[1][-1] == pytest.approx(3.0)


def test_a_tip_starting_inside_the_part_is_a_bad_start(bench):
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2])
    out = bench.call(push_kernel_ode, push_of(bench, pose, p, [100.0, 0.0], travel_um=100.0), 2.0)
    assert out[8] == fixed_step.STATUS_BAD_START and out[0] == 1 and out[9] == 0


def test_the_landing_instant_is_stored(bench):
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2])
    out = bench.call(push_kernel_ode, push_of(bench, pose, p, long_edge_point(pose, 200.0, p, 37.3),
                                              travel_um=300.0), 2.0)
    landing = int(np.flatnonzero(out[4][:, 0] != 0)[0]) - 1
    assert out[1][landing] * 140.0 == pytest.approx(37.3, abs=1e-9)
    np.testing.assert_array_equal(out[2][landing], pose)


def test_far_fewer_steps_than_the_fixed_step_kernel(bench):
    pushes = [p for p in bench.paper_primitives(6, seed=2) if bench._start_ok(p)]
    ode = np.mean([bench.call(push_kernel_ode, p, 2.0, keep_records=False)[9] for p in pushes])
    fixed = np.mean([bench.call(fixed_step.push_kernel, p, 2.0, keep_records=False)[9] for p in pushes])
    assert ode * 10 < fixed


def test_the_lemke_solver_gives_the_same_pushes(bench):
    pushes = [p for p in bench.paper_primitives(2, seed=4) if bench._start_ok(p)]
    for push in pushes:
        a = bench.call(push_kernel_ode, push, 2.0)
        b = bench.call(push_kernel_ode, push, 2.0, solver=contact.SOLVER_LEMKE)
        assert a[8] == b[8]
        np.testing.assert_allclose(b[2][-1], a[2][-1], atol=1e-6)


def test_drop_in_for_push_kernel_in_simulate_push():
    """With ``push_kernel`` swapped for ``push_kernel_ode``, :func:`simulate_push` builds
    the same kind of :class:`PushResult`, within tolerance of the fine reference."""
    p = ModelParams()
    pose = np.array([2060.4, -9.2, PI / 2])
    tilted = np.array([2060.4, -9.2, PI / 2 - math.radians(6.0)])
    cases = [dict(pose=pose, pusher_um=long_edge_point(pose, 300, p), arrangement="stp"),
             dict(pose=tilted, pusher_um=long_edge_point(tilted, 250, p, standoff_um=40), arrangement="dtp"),
             dict(pose=np.array([0.0, 0.0, PI / 2]), arrangement="dtp+stp",
                  pusher_um=dtp_top_from_bottom(np.array([p.width / 2, 450.0]), p),
                  stp_um=np.array([-p.width / 2, -450.0]))]
    for kw in cases:
        ref = simulate_push(params=p, speed_um_s=140.0, duration_s=1000.0 / 140.0, step_um=0.25, **kw)
        with patch.object(fixed_step, "push_kernel", push_kernel_ode):
            r = simulate_push(params=p, speed_um_s=140.0, duration_s=1000.0 / 140.0, **kw)
        assert not r.jammed and r.n_steps < ref.n_steps / 50
        assert np.linalg.norm(r.final_pose[:2] - ref.final_pose[:2]) < TOL_UM
        assert abs(r.final_pose[2] - ref.final_pose[2]) < math.radians(TOL_DEG)
        assert r.modes_seen == ref.modes_seen
        assert r.duration_s == pytest.approx(ref.duration_s)
