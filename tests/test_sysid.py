"""System identification (meso_gym.sysid, scripts/identify.py) against independent computations.

Stated tolerances (also in docs/sysid.md):

* recovery from 9 noisy synthetic fit trials (sensing error uniform ±5 µm, ±0.3° per frame):
  μ within 0.02, e_θ/e_x within 5 %, β within 0.2°. Over 30 seeds of the same set-up the
  worst errors were 0.010, 1.1 % and 0.072°, so the bounds leave a factor of two;
* a fit to the nominal model's own noise-free trials returns the nominal values to 1e-4
  (μ), 1e-4 relative (ratio) and 1e-4° (β), from a start far outside those bounds.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from script_module import load_script

from meso_gym import sysid
from meso_gym.physics.model import ModelParams, dtp_tips, long_edge_point
from meso_gym.physics.simulator import simulate_push
from meso_gym.task import signed_angle_errors_pi_rad

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = ModelParams()
TRUE = ModelParams(mu=0.36, e_theta=55.0, e_x=160.89, beta=math.radians(0.5))
FAR_START = sysid.Kinematics(mu=0.25, e_theta_over_e_x=5.0e5, beta_deg=-0.3)


def _script():
    return load_script("identify")


def _trial(arrangement: str, pose, d2_um: float, travel_um: float, speed: float = 140.0,
           standoff_um: float = 30.0, params: ModelParams = NOMINAL) -> sysid.Trial:
    """A noise-free trial: sensed poses are the model's own at 30 Hz."""
    pose = np.asarray(pose, dtype=float)
    start = sysid.place_probe(pose, arrangement, d2_um, params, standoff_um=standoff_um)
    duration = (standoff_um + travel_um) / speed
    times = sysid.frame_times(duration)
    draft = sysid.Trial(name=f"{arrangement}{d2_um:+.0f}", arrangement=arrangement, pose0=pose,
                        probe_start_um=start, speed_um_s=speed, direction=(-1.0, 0.0), duration_s=duration,
                        times_s=times, poses=np.zeros((times.size, 3)))
    return dataclasses.replace(draft, poses=sysid.predict_poses(draft, params))


STICK = dict(arrangement="stp", pose=(2000.0, 0.0, math.pi / 2), d2_um=300.0, travel_um=500.0)
SLIDE = dict(arrangement="stp", pose=(2000.0, 0.0, math.pi / 2 + math.radians(10.0)), d2_um=-550.0,
             travel_um=500.0)
DTP = dict(arrangement="dtp", pose=(2000.0, 0.0, math.pi / 2 - math.radians(6.0)), d2_um=300.0,
           travel_um=500.0)


# --- formulas ------------------------------------------------------------------------


def test_signed_angle_errors_pi_against_atan2():
    rng = np.random.default_rng(0)
    d = rng.uniform(-20.0, 20.0, 2000)
    # independent: half the angle of the doubled angle, atan2 in (−π, π] → (−π/2, π/2]
    expected = 0.5 * np.arctan2(np.sin(2 * d), np.cos(2 * d))
    np.testing.assert_allclose(signed_angle_errors_pi_rad(d), expected, atol=1e-12)
    assert signed_angle_errors_pi_rad(np.array([math.pi]))[0] == pytest.approx(0.0, abs=1e-15)
    assert signed_angle_errors_pi_rad(np.array([math.pi / 2]))[0] == pytest.approx(-math.pi / 2)


def test_rms_error_by_hand():
    measured = np.array([[3.0, 4.0, 0.01], [0.0, 0.0, math.pi + 0.002], [1.0, -1.0, 0.0]])
    predicted = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [1.0, -1.0, 0.004]])
    L = 500.0
    squares, pos, ang = [], [], []
    for m, p in zip(measured, predicted, strict=True):
        dth = m[2] - p[2]
        dth -= math.pi * round(dth / math.pi)  # the part looks the same turned by π
        squares.append((m[0] - p[0]) ** 2 + (m[1] - p[1]) ** 2 + (L * dth) ** 2)
        pos.append((m[0] - p[0]) ** 2 + (m[1] - p[1]) ** 2)
        ang.append(dth**2)
    rms = sysid.RmsError.from_residuals(sysid.weighted_residuals(measured, predicted, L), L)
    assert rms.weighted_um == pytest.approx(math.sqrt(sum(squares) / 3), rel=1e-12)
    assert rms.position_um == pytest.approx(math.sqrt(sum(pos) / 3), rel=1e-12)
    assert rms.angle_deg == pytest.approx(math.degrees(math.sqrt(sum(ang) / 3)), rel=1e-12)
    assert rms.n_frames == 3
    # 1° at L = 500 µm weighs as 8.73 µm
    one_deg = sysid.weighted_residuals(np.array([[0, 0, math.radians(1)]]), np.zeros((1, 3)))
    assert one_deg[0, 2] == pytest.approx(8.7266, abs=1e-4)


def test_sensing_noise_is_uniform_within_the_bounds():
    rng = np.random.default_rng(1)
    noise = sysid.sensing_noise(rng, 40000)
    bounds = np.array([5.0, 5.0, math.radians(0.3)])
    assert np.all(np.abs(noise) <= bounds)
    assert np.all(np.abs(noise).max(axis=0) > 0.999 * bounds)
    np.testing.assert_allclose(noise.std(axis=0), bounds / math.sqrt(3.0), rtol=0.02)
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.03
    weighted = noise * np.array([1.0, 1.0, sysid.ANGLE_LENGTH_UM])
    empirical = math.sqrt(np.mean(np.sum(weighted**2, axis=1)))
    assert sysid.noise_rms_um() == pytest.approx(empirical, rel=0.01)


def test_estimate_initial_pose_averages_frames_before_contact():
    times = np.arange(6) / 30.0
    poses = np.array([[1.0, 2.0, 0.5 * math.pi - 0.01], [3.0, 0.0, 0.5 * math.pi + 0.01 + math.pi],
                      [2.0, 1.0, 0.5 * math.pi], [50.0, 50.0, 2.0], [0, 0, 0], [0, 0, 0]])
    got = sysid.estimate_initial_pose(times, poses, before_s=0.09)  # frames 0, 1, 2
    np.testing.assert_allclose(got, [2.0, 1.0, 0.5 * math.pi - 0.01 + 0.01], atol=1e-12)
    np.testing.assert_allclose(sysid.estimate_initial_pose(times, poses, before_s=0.0), poses[0])


def test_frame_times_at_30_hz():
    t = sysid.frame_times(1.0)
    assert t.size == 31 and t[-1] == pytest.approx(1.0) and np.allclose(np.diff(t), 1 / 30)
    assert sysid.frame_times(0.99).size == 30


@pytest.mark.parametrize("arrangement,d2,tilt_deg", [("stp", 500.0, 12.0), ("dtp", 300.0, -6.0)])
def test_place_probe_first_touch_after_the_standoff(arrangement, d2, tilt_deg):
    pose = np.array([2000.0, 10.0, math.pi / 2 + math.radians(tilt_deg)])
    start = sysid.place_probe(pose, arrangement, d2, NOMINAL, standoff_um=30.0)
    r = simulate_push(pose, NOMINAL, start, speed_um_s=100.0, duration_s=2.0, arrangement=arrangement)
    # modes[i] is the mode over the step ending at sample i: the landing is the sample before
    landing = int(np.flatnonzero(np.any(r.modes != 0, axis=1))[0]) - 1
    assert r.times_s[landing] == pytest.approx(0.3, abs=1e-9)  # 30 µm at 100 µm/s
    np.testing.assert_array_equal(r.poses[landing], pose)
    assert np.abs(r.poses[landing + 1] - pose).max() > 0.0
    touched = r.tips0_um[0] + r.times_s[landing] * r.tip_velocity_um_s[0]
    if arrangement == "stp":  # the tip lands where long_edge_point says
        np.testing.assert_allclose(touched, long_edge_point(pose, d2, NOMINAL), atol=1e-6)


def test_interpolated_frames_match_pushes_that_end_at_each_frame():
    """Sampling the stored trajectory at a frame time against a push simulated exactly to it."""
    trial = _trial(**SLIDE)
    result = sysid.simulate_trial(trial, NOMINAL)
    frames = trial.times_s[::7]
    sampled = sysid.sample_poses(result, frames)
    for t, q in zip(frames, sampled, strict=True):
        exact = simulate_push(trial.pose0, NOMINAL, trial.probe_start_um, speed_um_s=trial.speed_um_s,
                              duration_s=float(t), arrangement="stp").final_pose
        assert np.abs(q[:2] - exact[:2]).max() < 0.05  # µm
        assert abs(q[2] - exact[2]) < 1e-4  # rad
    fine = sysid.sample_poses(sysid.simulate_trial(trial, NOMINAL, record_um=1.0), trial.times_s)
    assert np.abs(sysid.predict_poses(trial, NOMINAL) - fine).max() < 0.05
    # after the push the part stays where it stopped
    late = sysid.sample_poses(result, np.array([trial.duration_s + 5.0]))
    np.testing.assert_array_equal(late[0], result.final_pose)


def test_kinematics_round_trip_keeps_e_x():
    k = sysid.Kinematics(mu=0.31, e_theta_over_e_x=4.2e5, beta_deg=-0.4)
    p = k.to_params(NOMINAL)
    assert p.e_x == NOMINAL.e_x and p.d4 == NOMINAL.d4
    back = sysid.Kinematics.from_params(p)
    assert back.mu == k.mu and back.beta_deg == pytest.approx(-0.4, abs=1e-12)
    assert back.e_theta_over_e_x == pytest.approx(4.2e5, rel=1e-12)
    assert p.e_theta == pytest.approx(4.2e5 * 160.89 / 1e6, rel=1e-12)
    np.testing.assert_allclose(sysid.Kinematics.from_vector(k.to_vector()).to_vector(), k.to_vector())


# --- identifiability -----------------------------------------------------------------


@pytest.mark.parametrize("setup", [STICK, SLIDE, DTP], ids=["stick", "slide", "dtp"])
def test_scale_of_e_x_is_not_identifiable(setup):
    trial = _trial(**setup)
    kw = dict(speed_um_s=trial.speed_um_s, duration_s=trial.duration_s, arrangement=trial.arrangement)
    a = simulate_push(trial.pose0, NOMINAL, trial.probe_start_um, **kw)
    b = simulate_push(trial.pose0, NOMINAL.replace(e_x=2 * NOMINAL.e_x, e_theta=2 * NOMINAL.e_theta),
                      trial.probe_start_um, **kw)
    np.testing.assert_array_equal(a.times_s, b.times_s)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_allclose(b.normal_force_uN, 2 * a.normal_force_uN, rtol=1e-12, atol=1e-12)
    c = simulate_push(trial.pose0, NOMINAL.replace(e_x=10 * NOMINAL.e_x, e_theta=10 * NOMINAL.e_theta),
                      trial.probe_start_um, **kw)
    np.testing.assert_allclose(sysid.sample_poses(c, trial.times_s), sysid.sample_poses(a, trial.times_s),
                               atol=1e-6)
    # while the ratio does move it (the comparison can fail)
    d = simulate_push(trial.pose0, NOMINAL.replace(e_theta=2 * NOMINAL.e_theta), trial.probe_start_um, **kw)
    assert sysid.trajectory_change_um(sysid.sample_poses(a, trial.times_s),
                                      sysid.sample_poses(d, trial.times_s)) > 1.0
    assert sysid.trial_sensitivity(trial, NOMINAL)["scale"] == 0.0


def test_sensitivity_says_which_push_identifies_what():
    stick, slide, dtp = _trial(**STICK), _trial(**SLIDE), _trial(**DTP)
    rows = {r["trial"]: r for r in sysid.sensitivity_table([stick, slide, dtp], NOMINAL)}
    s_stick, s_slide, s_dtp = (rows[t.name]["sensitivity_um"] for t in (stick, slide, dtp))
    assert rows[stick.name]["kind"] == "stp, sticks"
    assert "slides" in rows[slide.name]["kind"] and "two-point" in rows[dtp.name]["kind"]
    assert s_stick["mu"] == 0.0 and s_stick["beta_deg"] == 0.0 and s_stick["e_theta_over_e_x"] > 1.0
    assert s_slide["mu"] > 0.2 and s_slide["beta_deg"] == 0.0
    assert s_dtp["beta_deg"] > 0.3
    assert rows[stick.name]["identifies"] == ["e_theta_over_e_x"]
    assert "beta_deg" in rows[dtp.name]["identifies"] and "mu" in rows[slide.name]["identifies"]
    by_kind = sysid.summarize_sensitivity(list(rows.values()))
    assert sum(r["n_trials"] for r in by_kind) == 3 and all(r["max_um"]["scale"] == 0 for r in by_kind)


def test_ratio_sensitivity_matches_eq1():
    """A short sticking push from θ = π/2: the rotation rate of eq. (1),
    ω = v d2 / (e_θ/e_x + d1² + d2²), so the ratio's ±5 % change moves θ by Δω·t."""
    d2, speed, travel = 300.0, 7.4, 8.0
    trial = _trial("stp", (0.0, 0.0, math.pi / 2), d2, travel, speed=speed, standoff_um=0.0)
    big_l = 1.0e6  # weigh the angle so heavily that the position residual does not count
    got = sysid.trial_sensitivity(trial, NOMINAL, angle_length_um=big_l)["e_theta_over_e_x"]
    r = NOMINAL.e_theta_um2 / NOMINAL.e_x
    half = 0.5 * math.log(1.1)

    def omega(ratio):
        return speed * d2 / (ratio + NOMINAL.d1**2 + d2**2)

    t = np.minimum(trial.times_s, trial.duration_s)
    expected = big_l * abs(omega(r * math.exp(-half)) - omega(r * math.exp(half))) * math.sqrt(np.mean(t**2))
    assert got == pytest.approx(expected, rel=0.02)


# --- the fit -------------------------------------------------------------------------


def test_fit_returns_nominal_values_from_noise_free_nominal_data():
    trial_set = sysid.synthesize_trials(NOMINAL, 6, seed=0, noise_scale=0.0)
    result = sysid.fit_parameters(trial_set.trials, trial_set.base_params, FAR_START)
    k = sysid.Kinematics.from_params(NOMINAL)
    est = result.estimates
    assert abs(FAR_START.mu - k.mu) > 0.05  # the start is far away
    assert abs(est.mu - k.mu) < 1e-4
    assert abs(est.e_theta_over_e_x / k.e_theta_over_e_x - 1.0) < 1e-4
    assert abs(est.beta_deg - k.beta_deg) < 1e-4
    assert result.rms.weighted_um < 1e-3 and result.success
    assert result.n_evaluations > 20


def test_fit_recovers_hidden_parameters_from_noisy_trials():
    trial_set = sysid.synthesize_trials(TRUE, 12, seed=5)
    fit, held = sysid.split_trials(trial_set.trials, 0.25, seed=5)
    assert len(fit) == 9 and {t.arrangement for t in held} == {"stp", "dtp"}
    k = sysid.Kinematics.from_params(TRUE)
    start_rms = sysid.rms_error(fit, FAR_START.to_params(trial_set.base_params)).weighted_um
    result = sysid.fit_parameters(fit, trial_set.base_params, FAR_START)
    est = result.estimates
    # the start is outside the tolerances, the estimate inside
    assert abs(FAR_START.mu - k.mu) > 0.02 and abs(FAR_START.beta_deg - k.beta_deg) > 0.2
    assert abs(est.mu - k.mu) < 0.02
    assert abs(est.e_theta_over_e_x / k.e_theta_over_e_x - 1.0) < 0.05
    assert abs(est.beta_deg - k.beta_deg) < 0.2
    # the fit reaches the noise floor, on the fit trials and on the held-out ones
    at_true = sysid.rms_error(fit, TRUE).weighted_um
    assert result.rms.weighted_um <= at_true + 1e-9 < start_rms
    assert result.rms.weighted_um == pytest.approx(sysid.noise_rms_um(), rel=0.1)
    held_rms = sysid.rms_error(held, est.to_params(trial_set.base_params)).weighted_um
    assert held_rms == pytest.approx(sysid.rms_error(held, TRUE).weighted_um, rel=0.02)


def test_fit_penalizes_out_of_bounds_and_bad_starts():
    trial = _trial(**DTP, params=NOMINAL)
    objective = sysid.make_objective([trial], NOMINAL)
    k = sysid.Kinematics.from_params(NOMINAL)
    assert objective(k.to_vector()) < 1e-6
    assert objective(np.array([-0.1, math.log(3e5), 0.0])) > sysid.PENALTY_UM
    assert objective(np.array([0.3, math.log(3e5), 3.0])) > sysid.PENALTY_UM
    # the bottom tip starts 95 µm from the edge: a β of −15° swings it 155 µm towards −x, inside
    bottom = dtp_tips(trial.probe_start_um, NOMINAL)[1]
    assert sysid.travel_to_long_edge_um(trial.pose0, bottom, np.array([-1.0, 0.0]), NOMINAL) < 100.0
    loose = {**sysid.DEFAULT_BOUNDS, "beta_deg": (-20.0, 20.0)}
    assert sysid.make_objective([trial], NOMINAL, loose)(np.array([0.3, math.log(3e5), -15.0])) \
        == sysid.PENALTY_UM
    assert sysid.make_objective([trial], NOMINAL, loose)(np.array([0.3, math.log(3e5), 15.0])) \
        < sysid.PENALTY_UM
    with pytest.raises(ValueError, match="outside the bounds"):
        sysid.fit_parameters([trial], NOMINAL, sysid.Kinematics(0.3, 3e5, 5.0))
    with pytest.raises(ValueError, match="at least one trial"):
        sysid.fit_parameters([], NOMINAL)


def test_split_is_stratified_and_disjoint():
    trials = sysid.synthesize_trials(NOMINAL, 9, seed=2).trials
    fit, held = sysid.split_trials(trials, 0.25, seed=2)
    names = [t.name for t in fit] + [t.name for t in held]
    assert sorted(names) == sorted(t.name for t in trials) and len(set(names)) == 9
    assert {t.arrangement for t in held} == {"stp", "dtp"} and len(held) == 3
    assert sysid.split_trials(trials, 0.0, seed=2)[1] == []
    held_sets = {tuple(t.name for t in sysid.split_trials(trials, 0.25, seed=s)[1]) for s in range(10)}
    assert len(held_sets) > 1  # the seed picks them
    with pytest.raises(ValueError, match="holdout"):
        sysid.split_trials(trials, 1.0, seed=2)


# --- files and input -----------------------------------------------------------------


def test_trials_file_round_trip(tmp_path):
    trial_set = sysid.synthesize_trials(TRUE, 3, seed=4)
    path = sysid.save_trials(tmp_path / "sub" / "trials.json", trial_set)
    back = sysid.load_trials(path)
    assert back.true_params == TRUE and back.base_params == trial_set.base_params
    assert back.noise == trial_set.noise
    for a, b in zip(trial_set.trials, back.trials, strict=True):
        assert (a.name, a.arrangement, a.speed_um_s, a.duration_s) == (b.name, b.arrangement, b.speed_um_s,
                                                                       b.duration_s)
        for attr in ("pose0", "probe_start_um", "direction", "times_s", "poses", "true_pose0"):
            np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    doc = json.loads(path.read_text())
    assert doc["format"] == sysid.TRIALS_FORMAT and doc["version"] == 1
    assert doc["true_params"]["beta_deg"] == pytest.approx(0.5)
    assert sysid.rms_error(back.trials, TRUE) == sysid.rms_error(trial_set.trials, TRUE)


def test_load_trials_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        sysid.load_trials(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not readable JSON"):
        sysid.load_trials(bad)
    good = sysid.save_trials(tmp_path / "good.json", sysid.synthesize_trials(NOMINAL, 1, seed=0))
    doc = json.loads(good.read_text())

    def write(mutate) -> Path:
        d = json.loads(json.dumps(doc))
        mutate(d)
        bad.write_text(json.dumps(d))
        return bad

    cases = [
        (lambda d: d.update(format="other"), "not a trials file"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d.update(trials=[]), "non-empty"),
        (lambda d: d["trials"][0].pop("speed_um_s"), "lacks"),
        (lambda d: d["trials"][0].update(arrangement="dtp+stp"), "arrangement"),
        (lambda d: d["trials"][0].update(times_s=d["trials"][0]["times_s"][::-1]), "increasing"),
        (lambda d: d["trials"][0].update(poses=[p[:2] for p in d["trials"][0]["poses"]]), r"\(m, 3\)"),
        (lambda d: d["trials"][0].update(speed_um_s=-1.0), "speed_um_s > 0"),
        (lambda d: d["true_params"].update(gamma=1.0), "true_params"),
    ]
    for mutate, message in cases:
        with pytest.raises(ValueError, match=message):
            sysid.load_trials(write(mutate))


def test_parse_true_params():
    p = sysid.parse_true_params("mu=0.36, e_theta=55,e_x=160.89,beta_deg=0.5")
    assert p == TRUE
    assert sysid.parse_true_params("mu=0.3") == NOMINAL.replace(mu=0.3)
    for text, message in [("mu=0.3,gamma=1", "unknown key 'gamma'"), ("mu", "key=value"),
                          ("mu=abc", "not a number"), ("mu=0.3,mu=0.4", "twice"), ("", "key=value"),
                          ("mu=nan", "finite"), ("e_x=-1", "e_x must be > 0"), ("=3", "key=value")]:
        with pytest.raises(ValueError, match=message):
            sysid.parse_true_params(text)
    k = sysid.parse_kinematics("beta_deg=0", sysid.Kinematics(0.3, 4e5, 0.2))
    assert k == sysid.Kinematics(0.3, 4e5, 0.0)
    with pytest.raises(ValueError, match="> 0"):
        sysid.parse_kinematics("e_theta_over_e_x=0", k)


def test_script_errors(tmp_path, capsys):
    script = _script()
    for argv, message in [
        (["--synthetic", "--true", "mu=0.3,foo=1", "--out", str(tmp_path)], "unknown key 'foo'"),
        (["--synthetic", "--true", "mu=x", "--out", str(tmp_path)], "not a number"),
        (["--trials-file", str(tmp_path / "nope.json"), "--out", str(tmp_path)], "does not exist"),
        (["--synthetic", "--holdout", "1.5"], "--holdout"),
        (["--trials-file", "f.json", "--true", "mu=0.3"], "only for --synthetic"),
        (["--trials-file", "f.json", "--repeat", "3"], "--repeat"),
        (["--synthetic", "--trials", "0"], "--trials"),
    ]:
        with pytest.raises(SystemExit) as exc:
            script.main(argv)
        assert exc.value.code == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "fit.json").exists()


def test_script_end_to_end_and_refit_from_its_file(tmp_path):
    script = _script()
    out = tmp_path / "run"
    argv = ["--synthetic", "--true", "mu=0.34,e_theta=70,beta_deg=-0.2", "--trials", "6", "--seed", "0",
            "--repeat", "2", "--out", str(out), "--no-progress"]
    report = script.main(argv)
    for name in ("fit.json", "trajectories.png", "sensitivity.md", "README.md", "trials.json"):
        assert (out / name).stat().st_size > 0
    fit = json.loads((out / "fit.json").read_text())
    assert set(fit["estimates"]) == {"mu", "e_theta_over_e_x", "beta_deg"}
    assert fit["n_evaluations"] == report["n_evaluations"] > 0
    assert fit["success"] is True and fit["at_bound"] == [] and fit["not_identifiable"] == []
    assert all(fit["information_um"][n] > 0.1 for n in sysid.FIT_PARAMETERS)
    assert fit["command"].endswith("scripts/identify.py " + " ".join(argv))
    assert fit["true"]["mu"] == 0.34 and fit["true"]["beta_deg"] == pytest.approx(-0.2)
    assert fit["rms_holdout"]["n_frames"] > 0 and len(fit["trials"]["holdout"]) == 2
    assert all(r["max_um"]["scale"] == 0.0 for r in fit["sensitivity"]["by_kind"])
    readme = (out / "README.md").read_text()
    assert fit["command"] in readme and "Recovery study" in readme and "Outcome: success." in readme
    study = fit["recovery_study"]
    assert [r["seed"] for r in study["per_seed"]] == [0, 1]
    assert study["per_seed"][0]["errors"] == fit["errors"]  # seed 0 is the main fit
    assert study["max_abs"]["mu"] == max(abs(r["errors"]["mu"]) for r in study["per_seed"])
    # refit from the written file: the same split, the same estimates
    again = script.main(["--trials-file", str(out / "trials.json"), "--out", str(tmp_path / "refit"),
                         "--no-progress"])
    assert again["estimates"] == report["estimates"] and again["true"] == report["true"]


def test_docs_examples_run_and_the_documented_file_loads(tmp_path, capsys):
    text = (ROOT / "docs" / "sysid.md").read_text(encoding="utf-8")
    (code,) = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    exec(compile(code, "docs/sysid.md", "exec"), {})
    assert "'mu':" in capsys.readouterr().out
    (example,) = re.findall(r"```json\n(.*?)```", text, flags=re.S)
    path = tmp_path / "example.json"
    path.write_text(example)
    loaded = sysid.load_trials(path)
    assert len(loaded.trials) == 1 and loaded.trials[0].poses.shape == (3, 3)
    assert loaded.true_params.beta == pytest.approx(math.radians(0.5))
    # the module docstring documents the same format tag and version
    assert f'"format": "{sysid.TRIALS_FORMAT}"' in sysid.__doc__ and '"version": 1' in sysid.__doc__


# --- bad input (issue 26): a clear error naming the problem, before any fitting --------


def _no_contact_trial() -> sysid.Trial:
    """An STP push that stops 50 µm short of the part: its poses depend on no parameter."""
    return dataclasses.replace(_trial(**{**STICK, "travel_um": -50.0}, standoff_um=100.0), name="short")


@pytest.fixture(scope="module")
def trials_doc(tmp_path_factory) -> dict:
    """A valid trials file's content: a sticking STP push ("stp+300") and a DTP push ("dtp+300")."""
    trial_set = sysid.TrialSet(trials=[_trial(**STICK), _trial(**DTP)])
    path = sysid.save_trials(tmp_path_factory.mktemp("sysid") / "trials.json", trial_set)
    return json.loads(path.read_text())


def _write(tmp_path: Path, doc: dict, mutate=None, name: str = "trials.json") -> Path:
    d = json.loads(json.dumps(doc))
    if mutate is not None:
        mutate(d)
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path


def _refuse(path: Path, *fragments: str) -> str:
    """load_trials raises a ValueError whose message names the file and every fragment."""
    with pytest.raises(ValueError) as exc:
        sysid.load_trials(path)
    message = str(exc.value)
    for fragment in (str(path), *fragments):
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def _no_fit(*args, **kwargs):
    raise AssertionError("the fit ran on bad input")


def test_tip_inside_the_part_is_refused_before_any_fit(tmp_path, trials_doc, monkeypatch, capsys):
    def inside(d):  # the STP tip at the part's centre, 418 µm deep
        d["trials"][0]["probe_start_um"] = d["trials"][0]["pose0"][:2]

    path = _write(tmp_path, trials_doc, inside)
    message = _refuse(path, "'stp+300'", "inside the part")
    assert "dtp+300" not in message  # only the bad trial is named
    bad = dataclasses.replace(_trial(**STICK), probe_start_um=(2000.0, 0.0))
    monkeypatch.setattr(sysid.fit, "minimize", _no_fit)
    with pytest.raises(ValueError, match=r"'stp\+300' \(418 µm deep\)"):
        sysid.fit_parameters([bad], NOMINAL)
    script = _script()
    monkeypatch.setattr(sysid, "fit_parameters", _no_fit)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        script.main(["--trials-file", str(path), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "error:" in err and "'stp+300'" in err and str(path) in err
    assert not out.exists()


def test_a_start_that_puts_a_dtp_tip_inside_is_refused_before_any_fit(tmp_path, monkeypatch, capsys):
    """The DTP's bottom tip starts 9.9 µm from the edge at the nominal β = 0.2°, 12.9 µm inside
    at β = −2°: the file loads, but a fit started at β = −2° is refused, held-out trials included."""
    near = _trial("dtp", (2000.0, 0.0, math.pi / 2 + math.radians(6.0)), 300.0, 500.0, standoff_um=10.0)
    trial_set = sysid.TrialSet(trials=[_trial(**STICK), near])
    path = sysid.save_trials(tmp_path / "near.json", trial_set)
    assert len(sysid.load_trials(path).trials) == 2
    monkeypatch.setattr(sysid, "fit_parameters", _no_fit)
    with pytest.raises(SystemExit) as exc:
        _script().main(["--trials-file", str(path), "--initial", "beta_deg=-2", "--holdout", "0",
                        "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and str(path) in err and "'dtp+300' (12.9 µm deep)" in err
    assert "β = -2°" in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("units,fragments", [
    ({"position": "furlong"}, ["position", "'furlong'"]),
    ({"angle": "grad"}, ["angle", "'grad'"]),
    ({"time": "min"}, ["time", "'min'"]),
    ({"speed": "mph"}, ["speed", "'mph'"]),
    ({"angle": None}, ["angle", "None"]),
    ({"length": "um"}, ["unknown key", "'length'"]),
    (None, ['"units" must be an object']),
    ("um", ['"units" must be an object']),
], ids=["furlong", "grad", "min", "mph", "null-unit", "unknown-key", "null", "string"])
def test_units_other_than_the_documented_ones_are_refused(tmp_path, trials_doc, units, fragments):
    _refuse(_write(tmp_path, trials_doc, lambda d: d.update(units=units)), *fragments)


def test_units_deg_ms_and_um_per_ms_are_converted(tmp_path, trials_doc):
    reference = sysid.load_trials(_write(tmp_path, trials_doc, name="reference.json"))

    def to_deg_ms(d):
        d["units"] = {"position": "µm", "angle": "deg", "time": "ms", "speed": "um/ms"}
        for row in d["trials"]:
            row["pose0"][2] = math.degrees(row["pose0"][2])
            row["poses"] = [[x, y, math.degrees(theta)] for x, y, theta in row["poses"]]
            row["times_s"] = [1000.0 * t for t in row["times_s"]]
            row["duration_s"] *= 1000.0
            row["speed_um_s"] /= 1000.0

    converted = sysid.load_trials(_write(tmp_path, trials_doc, to_deg_ms))
    assert converted.trials[0].speed_um_s == pytest.approx(140.0, rel=1e-12)
    for a, b in zip(reference.trials, converted.trials, strict=True):
        for attr in ("pose0", "poses", "times_s", "probe_start_um"):
            np.testing.assert_allclose(getattr(b, attr), getattr(a, attr), rtol=1e-12, atol=1e-12)
        assert b.duration_s == pytest.approx(a.duration_s, rel=1e-12)
    # a file without a units block reads as µm, rad, s, µm/s
    bare = sysid.load_trials(_write(tmp_path, trials_doc, lambda d: d.pop("units"), name="bare.json"))
    np.testing.assert_array_equal(bare.trials[1].poses, reference.trials[1].poses)


def test_frame_times_must_lie_within_the_push(tmp_path, trials_doc):
    def in_ms(d):  # the case: frame times in ms, duration_s in s
        d["trials"][1]["times_s"] = [1000.0 * t for t in d["trials"][1]["times_s"]]

    _refuse(_write(tmp_path, trials_doc, in_ms), "'dtp+300'", "duration_s", "ms?")
    last = trials_doc["trials"][0]["times_s"][-1]
    for past_s, ok in ((0.05, True), (0.2, False)):
        path = _write(tmp_path, trials_doc, lambda d, p=past_s: d["trials"][0].update(duration_s=last - p))
        if ok:
            assert sysid.load_trials(path).trials[0].duration_s == pytest.approx(last - past_s)
        else:
            _refuse(path, "'stp+300'", "past the push's duration_s")
    with pytest.raises(ValueError, match="'late'.*past the push's duration_s"):
        sysid.Trial(name="late", arrangement="stp", pose0=(0, 0, 0), probe_start_um=(900, 0), speed_um_s=1.0,
                    direction=(-1, 0), duration_s=1.0, times_s=[0.0, 1.5], poses=np.zeros((2, 3)))


@pytest.mark.parametrize("key,value,fragments", [
    ("model", None, ['"model" must be an object']),
    ("model", [600.0], ['"model" must be an object']),
    ("model", {"d4_um": None}, ['"model" d4_um must be a finite number', "None"]),
    ("model", {"d4_um": "600"}, ['"model" d4_um must be a finite number', "'600'"]),
    ("model", {"width_um": -5.0}, ['"model" width_um must be > 0']),
    ("model", {"depth_um": 3.0}, ["unknown key", "'depth_um'"]),
    ("true_params", None, ['"true_params" must be an object']),
    ("true_params", {"mu": None}, ['"true_params" mu must be a finite number']),
    ("true_params", {"mu": "0.3"}, ['"true_params" mu must be a finite number', "'0.3'"]),
    ("true_params", {"e_x": -1.0}, ['"true_params"', "e_x must be > 0"]),
], ids=["model-null", "model-list", "model-null-value", "model-text", "model-negative", "model-unknown",
        "true-null", "true-null-value", "true-text", "true-negative"])
def test_model_and_true_params_values_are_checked(tmp_path, trials_doc, key, value, fragments):
    _refuse(_write(tmp_path, trials_doc, lambda d: d.update({key: value})), *fragments)


def test_script_exits_2_on_a_null_model(tmp_path, trials_doc, capsys):
    path = _write(tmp_path, trials_doc, lambda d: d.update(model=None))
    with pytest.raises(SystemExit) as exc:
        _script().main(["--trials-file", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    assert exc.value.code == 2 and '"model" must be an object' in capsys.readouterr().err


@pytest.mark.parametrize("field,value,fragments", [
    ("poses", "ragged", ["'dtp+300'", "poses has rows of unequal lengths"]),
    ("poses", "abc", ["'dtp+300'", "poses holds 'abc', which is not a number"]),
    ("poses", "text cell", ["'dtp+300'", "poses holds '1.0', which is not a number"]),
    ("pose0", "abc", ["'dtp+300'", "pose0 holds 'abc'"]),
    ("times_s", "null cell", ["'dtp+300'", "times_s holds None"]),
    ("direction", [True, 0], ["'dtp+300'", "direction holds True"]),
    ("name", 3, ["trial 1", "name must be a non-empty string, got 3"]),
], ids=["ragged", "string", "text-cell", "pose0-string", "null-time", "bool-direction", "number-name"])
def test_malformed_trial_arrays_name_the_trial(tmp_path, trials_doc, field, value, fragments):
    def mutate(d):
        row = d["trials"][1]
        if value == "ragged":
            row["poses"][1] = row["poses"][1][:2]
        elif value == "text cell":
            row["poses"][2][0] = "1.0"
        elif value == "null cell":
            row["times_s"][3] = None
        else:
            row[field] = value

    _refuse(_write(tmp_path, trials_doc, mutate), *fragments)


def test_duplicate_trial_names_are_refused(tmp_path, trials_doc):
    _refuse(_write(tmp_path, trials_doc, lambda d: d["trials"][1].update(name="stp+300")),
            "more than once", "['stp+300']")
    with pytest.raises(ValueError, match="more than once"):
        sysid.fit_parameters([_trial(**STICK), _trial(**STICK)], NOMINAL)


def test_trials_without_information_are_not_a_success(monkeypatch):
    short = _no_contact_trial()
    monkeypatch.setattr(sysid.fit, "minimize", _no_fit)  # nothing to search: no search
    result = sysid.fit_parameters([short], NOMINAL, FAR_START)
    assert not result.success and not result.converged and result.n_evaluations == 0
    assert result.not_identifiable == sysid.FIT_PARAMETERS and result.estimates == FAR_START
    assert result.uninformative_trials == ("short",) and "not identifiable" in result.message
    assert result.information_um == {"mu": 0.0, "e_theta_over_e_x": 0.0, "beta_deg": 0.0}
    monkeypatch.undo()
    # a sticking STP push identifies the ratio only: μ and β are held at the start, not wandered
    stick = _trial(**STICK)
    result = sysid.fit_parameters([stick, short], NOMINAL, FAR_START)
    assert result.not_identifiable == ("mu", "beta_deg") and result.uninformative_trials == ("short",)
    assert (result.estimates.mu, result.estimates.beta_deg) == (FAR_START.mu, FAR_START.beta_deg)
    k = sysid.Kinematics.from_params(NOMINAL)
    assert abs(result.estimates.e_theta_over_e_x / k.e_theta_over_e_x - 1.0) < 1e-4
    assert result.converged and not result.success


def test_estimate_at_a_search_bound_is_flagged_by_fit_and_script(tmp_path, capsys):
    """True β = 3° lies outside the ±2° bounds: the estimate stops at 2° and is flagged."""
    tilted = NOMINAL.replace(beta=math.radians(3.0))
    trial_set = sysid.TrialSet(trials=[_trial(**DTP, params=tilted)], true_params=tilted)
    path = sysid.save_trials(tmp_path / "tilted.json", trial_set)
    out = tmp_path / "out"
    report = _script().main(["--trials-file", str(path), "--out", str(out), "--no-progress"])
    fit = json.loads((out / "fit.json").read_text())
    assert fit["estimates"]["beta_deg"] == pytest.approx(2.0, abs=1e-3)
    assert fit["at_bound"] == ["beta_deg"] and fit["success"] is False and fit["converged"] is True
    assert report["at_bound"] == ["beta_deg"]
    printed = capsys.readouterr().out
    assert "fit: NOT a success (estimate at a search bound: beta_deg" in printed
    assert "is at its search bound [-2.0, 2.0]" in printed
    assert "Outcome: NOT a success (estimate at a search bound: beta_deg" in (out / "README.md").read_text()
    k = sysid.Kinematics(mu=0.3, e_theta_over_e_x=4e5, beta_deg=0.0)
    assert sysid.at_bounds(k, sysid.DEFAULT_BOUNDS) == ()
    assert sysid.at_bounds(dataclasses.replace(k, mu=0.001), sysid.DEFAULT_BOUNDS) == ("mu",)
    assert sysid.at_bounds(dataclasses.replace(k, e_theta_over_e_x=9.99e6), sysid.DEFAULT_BOUNDS) \
        == ("e_theta_over_e_x",)
    assert sysid.at_bounds(dataclasses.replace(k, beta_deg=-2.0), sysid.DEFAULT_BOUNDS, ["mu"]) == ()


def test_script_reports_trials_without_information(tmp_path, capsys):
    path = sysid.save_trials(tmp_path / "short.json", sysid.TrialSet(trials=[_no_contact_trial()]))
    out = tmp_path / "out"
    _script().main(["--trials-file", str(path), "--out", str(out), "--no-progress"])
    fit = json.loads((out / "fit.json").read_text())
    assert fit["success"] is False and fit["n_evaluations"] == 0
    assert fit["not_identifiable"] == list(sysid.FIT_PARAMETERS) and fit["uninformative_trials"] == ["short"]
    printed = capsys.readouterr().out
    assert "fit: NOT a success (not identifiable from these trials: mu, e_theta_over_e_x, beta_deg)" \
        in printed
