"""The pymunk engine against the quasi-static model, the drag law and its own contract."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from script_module import load_script

pymunk = pytest.importorskip("pymunk")  # a declared dependency; pymunk has no __version__
if not str(pymunk.version).startswith("7."):
    pytest.skip(f"meso_gym.backends.pymunk needs pymunk 7.x, found {pymunk.version}",
                allow_module_level=True)

from meso_gym.backends import pymunk as pb  # noqa: E402
from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point  # noqa: E402
from meso_gym.physics.simulator import PushResult, simulate_push  # noqa: E402

# the compared cases live with the comparison, not the engine
compare = load_script("compare_pymunk", "compare_pymunk")

PI = math.pi
SLOW, FAST = 7.4, 140.0
TOL_XY_UM, TOL_THETA_DEG = 1.0, 0.05
"""The stated agreement at the paper's speeds (measured: ≤ 0.34 µm and ≤ 0.013°, see
results/pymunk/agreement.md); the quasi-static stepper's own step-halving bound."""
PRIMITIVES = compare.agreement_primitives()


def _pair(name: str, speed: float, **kw) -> tuple[PushResult, PushResult]:
    case = dict(PRIMITIVES[name])
    travel = case.pop("travel_um")
    ref = simulate_push(**case, speed_um_s=speed, duration_s=travel / speed, step_um=0.5, record_um=1.0)
    pm = pb.simulate_push_pymunk(**case, speed_um_s=speed, duration_s=travel / speed, record_um=5.0, **kw)
    return ref, pm


@pytest.mark.parametrize("name", list(PRIMITIVES))
def test_paper_primitives_agree_with_the_quasi_static_model_at_slow_speed(name):
    ref, pm = _pair(name, SLOW)
    dev = compare.path_deviation(ref, pm)
    assert dev["final_xy_um"] < TOL_XY_UM and dev["final_theta_deg"] < TOL_THETA_DEG, dev
    assert dev["max_xy_um"] < TOL_XY_UM and dev["max_theta_deg"] < TOL_THETA_DEG, dev
    assert pm.modes_seen == ref.modes_seen
    assert not pm.jammed and not ref.jammed
    # the part really moved: agreement is not two engines standing still
    assert np.hypot(*(pm.final_pose[:2] - pm.poses[0, :2])) > 300.0


@pytest.mark.parametrize("name", ["stp_stick_slide", "dtp_t2", "rotation"])
def test_fast_speed_runs_without_blowing_up_and_stays_close(name):
    ref, pm = _pair(name, FAST)
    assert np.all(np.isfinite(pm.poses)) and np.all(np.isfinite(pm.normal_force_uN))
    assert pm.max_penetration_um < 0.2  # one substep's travel (0.14 µm) plus the slop
    dev = compare.path_deviation(ref, pm)
    assert dev["max_xy_um"] < TOL_XY_UM and dev["max_theta_deg"] < TOL_THETA_DEG, dev
    assert pm.modes_seen == ref.modes_seen


def test_agreement_tolerance_tells_friction_coefficients_apart():
    """The tolerance is tight: μ = 0.30 against 0.36 (the ends of the paper's fitted range)
    moves the sliding one-point push's end by several times it (5.6 µm and 0.18° in the
    quasi-static model), in pymunk alike."""
    case = dict(PRIMITIVES["stp_slide"])
    travel = case.pop("travel_um")
    finals = {}
    for mu in (0.30, 0.36):
        case["params"] = ModelParams(mu=mu)
        finals[mu] = pb.simulate_push_pymunk(**case, speed_um_s=FAST, duration_s=travel / FAST).final_pose
    assert np.hypot(*(finals[0.30][:2] - finals[0.36][:2])) > 3 * TOL_XY_UM
    assert abs(math.degrees(finals[0.30][2] - finals[0.36][2])) > 2 * TOL_THETA_DEG


def test_mode_classification_and_forces_follow_the_contact():
    """One-point sticking: the force ratio is eq. (1)'s and inside the cone; once sliding,
    the friction force sits on the cone, opposite the slip."""
    ref, pm = _pair("stp_stick_slide", FAST)
    stick = np.flatnonzero(pm.modes[1:, 0] == 1) + 1
    slide = np.flatnonzero(pm.modes[1:, 0] == 2) + 1
    assert stick.size > 20 and slide.size > 5 and stick[-1] < slide[0]
    ratio = np.abs(pm.tangential_force_uN[stick, 0] / pm.normal_force_uN[stick, 0])
    assert np.all(ratio <= 0.33 + 1e-6)
    np.testing.assert_allclose(np.abs(pm.tangential_force_uN[slide, 0]), 0.33 * pm.normal_force_uN[slide, 0],
                               rtol=1e-3)
    idx = np.searchsorted(ref.times_s, pm.times_s[stick])
    np.testing.assert_allclose(pm.normal_force_uN[stick, 0], ref.normal_force_uN[idx, 0], rtol=0.02)
    # normals point into the part: from the tip towards its centre, here along −x
    assert np.all(pm.normals[stick, 0] @ np.array([1.0, 0.0]) < -0.5)


def test_separated_probe_leaves_the_part_still():
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2])
    r = pb.simulate_push_pymunk(pose, p, [2000.0, 0.0], speed_um_s=FAST, duration_s=5.0)
    np.testing.assert_array_equal(r.final_pose, pose)
    assert r.modes_seen == {"none"}
    assert np.all(r.normal_force_uN == 0.0)


@pytest.mark.parametrize("speed", [SLOW, FAST])
def test_drag_law_two_point_sticking_translates_with_the_probe(speed):
    """A constant-velocity DTP in two-point sticking contact (eq. 5, tan β < μ) moves the
    part rigidly with it, and the tips' total force balances the drag: Σ F = E q̇ (µN)."""
    p = ModelParams()
    pose = np.array([0.0, 0.0, PI / 2 + p.beta])  # long edge parallel to the tip line
    top = long_edge_point(pose, 300.0, p, standoff_um=5.0)
    r = pb.simulate_push_pymunk(pose, p, top, speed_um_s=speed, duration_s=800.0 / speed)
    travel_in_contact = 800.0 - 5.0 / math.cos(p.beta)
    np.testing.assert_allclose(r.final_pose, pose + [-travel_in_contact, 0.0, 0.0], atol=0.02)
    np.testing.assert_allclose(r.velocities[-1], [-speed, 0.0, 0.0], atol=1e-6 * speed)
    assert np.all(r.modes[-1, :2] == 1)
    total = r.contact_force_vectors_uN()[-1, :2].sum(axis=0)
    np.testing.assert_allclose(total, p.e_x * r.velocities[-1, :2], rtol=1e-4, atol=1e-4 * p.e_x * speed)


def test_inertial_time_constant_is_far_below_the_push_time():
    p = ModelParams()
    mass, moment = pb.part_inertia(p)
    assert mass / p.e_x == pytest.approx(pb.TIME_CONSTANT_S)
    assert moment / p.e_theta_um2 == pytest.approx(pb.TIME_CONSTANT_S)
    # under 1e-3 of the shortest push the primitives make (600 µm at the fast speed)
    assert pb.TIME_CONSTANT_S / (600.0 / FAST) < 1e-3


@pytest.mark.parametrize("substep_s", [pb.DEFAULT_SUBSTEP_S, 5 * pb.TIME_CONSTANT_S])
def test_drag_is_an_exact_exponential_decay_of_both_velocities(substep_s):
    """A free part, set moving, decays as e^{−t/τ_i} in v and ω alike, for a substep below
    or above τ_i (the implicit drag is unconditionally stable)."""
    p = ModelParams()
    scene = pb.build_scene([0.0, 0.0, 0.3], p, np.full((3, 2), np.nan), np.zeros((3, 2)),
                           substep_s=substep_s)
    scene.part.velocity = (100.0, -50.0)
    scene.part.angular_velocity = 0.2
    n = 8
    scene.step(n)
    decay = math.exp(-n * substep_s / pb.TIME_CONSTANT_S)
    assert scene.part.velocity.x == pytest.approx(100.0 * decay, rel=1e-9)
    assert scene.part.velocity.y == pytest.approx(-50.0 * decay, rel=1e-9)
    assert scene.part.angular_velocity == pytest.approx(0.2 * decay, rel=1e-9)
    assert math.isfinite(scene.part.position.x)


def test_samples_every_record_um_and_at_the_end():
    case = dict(PRIMITIVES["stp_stick"])
    case.pop("travel_um")
    r = pb.simulate_push_pymunk(**case, speed_um_s=FAST, duration_s=103.0 / FAST, record_um=10.0)
    travel = r.times_s * FAST
    np.testing.assert_allclose(np.diff(travel[:-1]), 10.0, atol=0.5 * FAST * pb.DEFAULT_SUBSTEP_S)
    assert travel[-1] == pytest.approx(103.0)
    assert r.poses.shape == (len(r.times_s), 3) and r.modes.shape == (len(r.times_s), 3)
    assert r.n_steps == math.ceil(103.0 / FAST / pb.DEFAULT_SUBSTEP_S - 1e-9)
    assert np.isnan(r.tips0_um[1:]).all()


def test_interface_is_simulate_push_s():
    """Every argument of simulate_push but its stepper's (step_um, solver, integrator) is
    accepted, by the same name and kind, with the same default."""
    ours = inspect.signature(pb.simulate_push_pymunk).parameters
    for name, param in inspect.signature(simulate_push).parameters.items():
        if name in ("step_um", "solver", "integrator"):
            continue
        assert name in ours, name
        assert ours[name].kind == param.kind and ours[name].default == param.default, name
    assert inspect.signature(pb.simulate_push_pymunk).return_annotation in (PushResult, "PushResult")


@pytest.mark.parametrize("mu", [0.30, 0.36])
def test_wedge_at_the_paper_separation_is_reported_as_a_jam(mu):
    """Where the quasi-static model jams (eq. 6's d_v = d_w + 2s + 2c), the contact forces
    in pymunk explode and the jam rule stops the push within a few µm of the same place."""
    p = ModelParams(mu=mu)
    dv = p.width + 20.0
    pose = np.array([0.0, 0.0, PI / 2])
    top = dtp_top_from_bottom(np.array([p.width / 2, dv / 2]), p)
    kw = dict(speed_um_s=SLOW, duration_s=2000.0 / SLOW, arrangement="dtp+stp",
              stp_um=np.array([-p.width / 2, -dv / 2]))
    ref = simulate_push(pose, p, top, **kw)
    pm = pb.simulate_push_pymunk(pose, p, top, **kw)
    assert ref.jammed and pm.jammed
    assert pm.jam.time_s * SLOW == pytest.approx(ref.jam.time_s * SLOW, abs=5.0)
    np.testing.assert_array_equal(pm.final_pose, pm.jam.pose)
    assert np.linalg.norm(pm.jam.pose[:2] - ref.jam.pose[:2]) < 2.0
    assert pm.max_penetration_um < 0.1


def test_insertion_into_the_slot():
    p = ModelParams()
    centred = pb.insertion_check([950.0, 10.0, 0.0], p)
    assert centred.inserted and centred.success and centred.wall_contacts == 0
    x_min, x_max, y_half = pb.slot_pocket_um(p)
    assert x_min < centred.final_pose[0] - p.length / 2 and centred.final_pose[0] + p.length / 2 < x_max
    # 30 µm high against a 20 µm clearance: the part's corner meets the wall's end, and
    # the DTP pushes it into the wall: a jam, not an insertion
    high = pb.insertion_check([1700.0, 30.0, 0.0], p, speed_um_s=FAST)
    assert not high.inserted and not high.success and high.push.jammed and high.wall_contacts >= 1
    assert high.final_pose[0] > 1500.0


def test_slot_walls_touch_only_the_part_and_reject_an_overlapping_start():
    p = ModelParams()
    with pytest.raises(ValueError, match="overlapping the slot's walls"):
        pb.simulate_push_pymunk([950.0, 30.0, 0.0], p, [1800.0, 300.0], speed_um_s=FAST,
                                duration_s=1.0, slot=True)
    # a probe sweeping over a wall far from the part is not stopped by it (kinematic vs
    # static bodies do not collide), and the part stays put
    r = pb.simulate_push_pymunk([2500.0, 0.0, PI / 2], p, [100.0, 439.0], speed_um_s=FAST,
                                duration_s=2.0, slot=True, arrangement="stp")
    np.testing.assert_array_equal(r.final_pose, [2500.0, 0.0, PI / 2])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(pose=[math.nan, 0.0, 0.0]), "pose"),
        (dict(pose=[0.0, 0.0]), "pose"),
        (dict(duration_s=-1.0), "duration_s"),
        (dict(speed_um_s=0.0), "speed_um_s"),
        (dict(speed_um_s=math.inf), "speed_um_s"),
        (dict(arrangement="triple"), "unknown probe arrangement"),
        (dict(pusher_um=[0.0, 0.0]), "inside the part"),
        (dict(arrangement="dtp+stp"), "needs stp_um"),
        (dict(stp_um=[0.0, 1000.0]), "only used with"),
        (dict(pusher_um=[math.inf, 0.0]), "finite"),
        (dict(direction=(0.0, 0.0)), "direction"),
        (dict(record_um=0.0), "record_um"),
        (dict(substep_s=0.0), "substep_s"),
        (dict(substep_s=0.01), "per substep"),  # 1.4 µm of travel per substep at 140 µm/s
        (dict(time_constant_s=1e-4), "time_constant_s"),
        (dict(iterations=0), "iterations"),
    ],
)
def test_bad_input_raises_clear_errors(kwargs, match):
    args = dict(pose=[0.0, 0.0, PI / 2], params=ModelParams(), pusher_um=[600.0, 0.0],
                speed_um_s=FAST, duration_s=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        pb.simulate_push_pymunk(**args)


def test_params_must_be_model_params():
    with pytest.raises(TypeError, match="ModelParams"):
        pb.simulate_push_pymunk([0.0, 0.0, PI / 2], {"mu": 0.3}, [600.0, 0.0], speed_um_s=FAST,
                                duration_s=1.0)


def test_zero_duration_returns_the_start():
    p = ModelParams()
    r = pb.simulate_push_pymunk([0.0, 0.0, PI / 2], p, [600.0, 0.0], speed_um_s=FAST, duration_s=0.0)
    assert r.n_steps == 0 and len(r.times_s) == 1
    np.testing.assert_array_equal(r.final_pose, [0.0, 0.0, PI / 2])


def test_env_runs_on_the_pymunk_backend_like_the_quasi_static_one():
    """``gym.make(..., backend="pymunk")``: the same episode draws, the same planned pushes,
    poses within the engines' agreement (a few µm over a push), and a bad name refused."""
    import gymnasium as gym

    import meso_gym  # noqa: F401
    from meso_gym.envs import ENV_ID
    from meso_gym.task import PushCommand

    qs = gym.make(ENV_ID, uncertainty="paper", record_trajectory=False)
    pm = gym.make(ENV_ID, uncertainty="paper", record_trajectory=False, backend="pymunk")
    assert pm.unwrapped.config.backend == "pymunk"
    oa, ia = qs.reset(seed=4)
    ob, ib = pm.reset(seed=4)
    assert np.array_equal(oa, ob) and ia["params"] == ib["params"]
    command = PushCommand(0, 150.0, 600.0, False, 0.0).as_action()
    _, _, _, _, ia = qs.step(command)
    _, _, _, _, ib = pm.step(command)
    assert np.hypot(*(ia["true_pose"][:2] - ib["true_pose"][:2])) < 2.0
    assert abs(ia["true_pose"][2] - ib["true_pose"][2]) < np.radians(0.1)
    with pytest.raises(ValueError, match="unknown backend"):
        gym.make(ENV_ID, backend="bullet")
