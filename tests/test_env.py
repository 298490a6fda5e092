"""The single environment: registration, checkers, exactness, noise, bad input, episode end."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import meso_gym  # noqa: F401  (registers the env)
from meso_gym.envs import ENV_ID
from meso_gym.envs.peg_in_hole import (
    FOV_X_UM,
    PAPER_START_POSE,
    PUSH_OVERHEAD_S,
    SPEEDS_UM_S,
    PegInHoleEnv,
    x_extent_at_height,
)
from meso_gym.model import ModelParams
from meso_gym.simulator import simulate_push
from meso_gym.uncertainty import load_uncertainty_set

RENDER_MODES = [None, *PegInHoleEnv.metadata["render_modes"]]


def act(speed=0, height=200.0, push=1000.0, stp=0, stp_height=0.0):
    return {"speed": speed, "dtp_height_um": np.float32(height), "push_um": np.float32(push),
            "stp": stp, "stp_height_um": np.float32(stp_height)}


def test_registered_with_entry_points_and_limit():
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "meso_gym.envs.peg_in_hole:PegInHoleEnv"
    assert spec.vector_entry_point == "meso_gym.envs.vector:PegInHoleVectorEnv"
    assert spec.max_episode_steps == 10
    env = gym.make(ENV_ID, uncertainty="2x", init="wide", max_pushes=5, max_episode_steps=5)
    assert env.unwrapped.uncertainty.name == "2x" and env.unwrapped.config.max_pushes == 5


@pytest.mark.parametrize("render_mode", RENDER_MODES)
def test_gymnasium_check_env_without_warnings(render_mode):
    env = gym.make(ENV_ID, render_mode=render_mode).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


def test_same_seed_same_episode_and_different_seeds_differ():
    def rollout(seed):
        env = gym.make(ENV_ID, uncertainty="paper", init="wide")
        env.action_space.seed(123)
        obs, info = env.reset(seed=seed)
        out = [obs, info["true_pose"]]
        for _ in range(6):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            out += [obs, reward, info["true_pose"], info["trajectory"].poses]
            if terminated or truncated:
                obs, info = env.reset()
                out += [obs, info["true_pose"]]
        return out

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])


def test_noise_free_push_equals_the_simulator():
    env = gym.make(ENV_ID, uncertainty="nominal")
    pose = np.array(PAPER_START_POSE)
    obs, info = env.reset(seed=0, options={"pose": pose})
    assert np.array_equal(info["true_pose"], pose) and np.allclose(info["sensed_pose"], pose)
    _, _, _, _, info = env.step(act(speed=0, height=200.0, push=1000.0))
    # independent placement: at θ = π/2 the +x edge is at x + W/2; both tips cross it
    top = np.array([pose[0] + 837.0 / 2 + 20.0, pose[1] + 200.0])
    expected = simulate_push(pose, ModelParams(), top, speed_um_s=140.0, duration_s=1000.0 / 140.0)
    assert np.array_equal(info["true_pose"], expected.final_pose)
    assert np.array_equal(info["trajectory"].poses, expected.poses)
    assert np.array_equal(info["trajectory"].tip_positions_um, expected.tip_positions_um, equal_nan=True)
    assert np.array_equal(info["trajectory"].modes, expected.modes)
    assert info["sensed_pose"][:2].tolist() == expected.final_pose[:2].tolist()
    assert info["sensed_pose"][2] == pytest.approx(expected.final_pose[2] % math.pi, abs=1e-12)
    assert info["elapsed_s"] == pytest.approx(1000.0 / 140.0 + PUSH_OVERHEAD_S)
    assert info["travel_um"] == 1000.0 and info["contact_modes"] == tuple(sorted(expected.modes_seen))
    assert not info["jammed"]


def test_noise_free_push_with_the_still_stp_equals_the_simulator():
    env = gym.make(ENV_ID, uncertainty="nominal")
    pose = np.array([1500.0, 30.0, 0.5 * math.pi])
    params = {"mu": 0.31, "beta": 0.001, "d4": 550.0}
    _, info = env.reset(seed=1, options={"pose": pose, "params": params})
    assert info["params"]["mu"] == 0.31 and info["params"]["d4"] == 550.0
    _, _, _, _, info = env.step(act(speed=2, height=700.0, push=300.0, stp=1, stp_height=-700.0))
    true_params = ModelParams(mu=0.31, beta=0.001, d4=550.0)
    # the controller places the DTP from the nominal model: with β > 0 the bottom tip
    # trails the top one by 600 sin(0.2°) in x, so the top tip is the one at the standoff
    top = np.array([pose[0] + 418.5 + 20.0, pose[1] + 700.0])
    stp = np.array([pose[0] - 418.5 - 20.0, pose[1] - 700.0])
    expected = simulate_push(pose, true_params, top, speed_um_s=7.4, duration_s=300.0 / 7.4,
                             arrangement="dtp+stp", stp_um=stp)
    assert np.array_equal(info["true_pose"], expected.final_pose)
    assert np.array_equal(info["trajectory"].tip_positions_um[0, 2], stp)


def test_paper_sensing_error_stays_in_its_box_and_fills_it():
    env = gym.make(ENV_ID, uncertainty="paper")
    env.reset(seed=0)
    errors = []
    for _ in range(1500):
        _, info = env.reset()
        d = info["sensed_pose"] - info["true_pose"]
        d[2] = (d[2] + 0.5 * math.pi) % math.pi - 0.5 * math.pi
        errors.append(d)
    errors = np.array(errors)
    for k, bound in ((0, 5.0), (1, 5.0), (2, math.radians(0.3))):
        assert np.all(np.abs(errors[:, k]) <= bound + 1e-9)
        assert errors[:, k].max() > 0.95 * bound and errors[:, k].min() < -0.95 * bound
        assert np.std(errors[:, k]) == pytest.approx(bound / math.sqrt(3), rel=0.08)
    assert 0.4 < np.mean(np.abs(errors[:, 0]) < 2.5) < 0.6  # not stuck at the corners


def test_paper_probe_placement_error_stays_in_its_box_and_fills_it():
    env = gym.make(ENV_ID, uncertainty="paper", max_pushes=400, max_episode_steps=-1).unwrapped
    env.reset(seed=0)
    errors = []
    for _ in range(400):
        env.step(act(speed=1, height=100.0, push=0.0, stp=1, stp_height=-300.0))
        push = env.state.last_push
        if push.backoff_um == (0.0, 0.0):
            errors.append(push.dtp_top_um - push.dtp_top_command_um)
            errors.append(push.stp_um - push.stp_command_um)
    errors = np.array(errors)
    assert len(errors) > 600
    assert np.all(np.abs(errors) <= 5.0 + 1e-9)
    assert errors.max() > 4.9 and errors.min() < -4.9
    assert np.std(errors, axis=0) == pytest.approx([5.0 / math.sqrt(3)] * 2, rel=0.08)


@pytest.mark.parametrize("speed_index", [0, 1, 2])
def test_speed_sets_time_and_stopping_overshoot(speed_index):
    speed = SPEEDS_UM_S[speed_index]
    env = gym.make(ENV_ID, uncertainty="paper", max_pushes=60, max_episode_steps=-1)
    env.reset(seed=speed_index)
    overshoot, times = [], []
    for _ in range(60):
        _, _, _, _, info = env.step(act(speed=speed_index, height=2000.0 / 2, push=100.0))
        overshoot.append(info["travel_um"] - 100.0)
        times.append(info["push_time_s"])
    overshoot = np.array(overshoot)
    assert overshoot.min() >= 0.0 and overshoot.max() <= speed / 30.0 + 1e-9
    assert overshoot.max() > 0.8 * speed / 30.0
    assert np.allclose(times, (100.0 + overshoot) / speed + PUSH_OVERHEAD_S)


def test_nominal_push_has_no_overshoot():
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0)
    _, _, _, _, info = env.step(act(speed=0, push=500.0))
    assert info["travel_um"] == 500.0


def test_observation_encodes_the_sensed_pose():
    env = gym.make(ENV_ID, uncertainty="4x", init="wide")
    obs, info = env.reset(seed=3)
    for _ in range(4):
        x, y, theta = info["sensed_pose"]
        assert 0.0 <= theta < math.pi
        expected = [x / 1685.0, y / 1260.0, math.cos(2 * theta), math.sin(2 * theta)]
        assert obs.dtype == np.float32 and obs[:4] == pytest.approx(expected, abs=1e-6)
        assert obs[4] == pytest.approx(1.0 - info["pushes"] / 10)
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break


@pytest.mark.parametrize("bad,message", [
    (dict(act(), push_um=np.float32(5000.0)), r"push_um.*outside its range"),
    (dict(act(), dtp_height_um=np.float32(np.nan)), r"dtp_height_um.*finite"),
    (dict(act(), speed=3), r"speed.*\[0, 2\]"),
    (dict(act(), speed=1.5), r"speed.*integer"),
    ({k: v for k, v in act().items() if k != "stp"}, r"exactly the keys"),
    (np.zeros(5, dtype=np.float32), r"must be a dict"),
    (dict(act(), push_um=np.zeros(3)), r"one number"),
])
def test_bad_action_raises_and_env_stays_usable(bad, message):
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": PAPER_START_POSE})
    before = env.unwrapped.state
    with pytest.raises(ValueError, match=message):
        env.step(bad)
    assert env.unwrapped.state is before
    _, _, _, _, info = env.step(act())
    assert info["pushes"] == 1


def test_bad_construction_and_reset_input():
    with pytest.raises(ValueError, match=r"unknown uncertainty set 'loud'"):
        gym.make(ENV_ID, uncertainty="loud")
    with pytest.raises(ValueError, match=r"unknown init 'far'"):
        gym.make(ENV_ID, init="far")
    with pytest.raises(ValueError, match=r"unknown render_mode 'ascii'"), \
            pytest.warns(UserWarning, match="not in the possible render_modes"):
        gym.make(ENV_ID, render_mode="ascii")
    # gymnasium's PassiveEnvChecker cannot recover from a failing *first* reset (its
    # data-reuse check then compares with None), so the bad resets come after a good one
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"outside the field of view"):
        env.reset(seed=0, options={"pose": (FOV_X_UM[1] + 10.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match=r"finite"):
        env.reset(options={"pose": (np.nan, 0.0, 0.0)})
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['viscosity'\]"):
        env.reset(options={"params": {"viscosity": 1.0}})
    with pytest.raises(ValueError, match=r"mu must be >= 0"):
        env.reset(options={"params": {"mu": -1.0}})
    with pytest.raises(ValueError, match=r"unknown reset option"):
        env.reset(options={"goal": (0, 0, 0)})
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.step(act())
    raw = PegInHoleEnv()
    with pytest.raises(ValueError, match=r"outside the field of view"):
        raw.reset(seed=0, options={"pose": (0.0, 2000.0, 0.0)})
    raw.reset(seed=0)
    assert raw.step(act())[4]["pushes"] == 1


def test_success_terminates_with_bonus():
    env = gym.make(ENV_ID, uncertainty="nominal")
    # θ = 0: the +x edge at x = 100 + 808; only the top tip's line (y = 0) crosses the part
    env.reset(seed=0, options={"pose": (100.0, 0.0, 0.0)})
    _, reward, terminated, truncated, info = env.step(act(speed=2, height=0.0, push=70.0))
    assert info["true_pose"][0] == pytest.approx(50.0, abs=0.5)
    assert terminated and not truncated and info["is_success"]
    assert reward > 10.0


def test_leaving_the_view_terminates_with_penalty():
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": (-700.0, 0.0, 0.5 * math.pi)})
    _, reward, terminated, _, info = env.step(act(speed=0, height=300.0, push=300.0))
    assert info["true_pose"][0] < FOV_X_UM[0]
    assert terminated and not info["is_success"] and not info["in_view"]
    assert reward < -10.0


def test_push_limit_truncates():
    env = gym.make(ENV_ID, uncertainty="nominal", max_pushes=3, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(act(push=10.0))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_jam_ends_the_step_and_is_counted():
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": PAPER_START_POSE})
    # the DTP's top tip and the still STP on one horizontal line squeeze the part
    _, _, terminated, _, info = env.step(act(speed=0, height=0.0, push=200.0, stp=1, stp_height=0.0))
    assert info["jammed"] and info["jams"] == 1 and not terminated
    # it moved across the STP's 20 µm standoff, then wedged
    assert info["true_pose"][0] == pytest.approx(PAPER_START_POSE[0] - 20.0, abs=1.0)


def test_probe_landing_inside_the_true_part_is_backed_off():
    sloppy = load_uncertainty_set("nominal").__class__(
        name="sloppy", sensing_position_um=30.0, sensing_angle_rad=0.0, actuation_um=0.0)
    env = gym.make(ENV_ID, uncertainty=sloppy, standoff_um=0.0, max_pushes=200,
                   max_episode_steps=-1).unwrapped
    env.reset(seed=0)
    shifts = 0
    for _ in range(200):
        state = env.state
        env.step(act(speed=0, height=100.0, push=0.0, stp=1, stp_height=-100.0))
        push = env.state.last_push
        for tip, side, shift in ((push.result.tips0_um[0], 1, push.backoff_um[0]),
                                 (push.result.tips0_um[2], 0, push.backoff_um[1])):
            span = x_extent_at_height(state.true_pose, tip[1], 1616.0, 837.0)
            if span is not None:
                assert (tip[0] >= span[1]) if side else (tip[0] <= span[0])
            shifts += shift > 0.0
    assert shifts > 50


def test_info_carries_the_trajectory_and_modes():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    _, _, _, _, info = env.step(act(speed=1, height=600.0, push=800.0))
    traj = info["trajectory"]
    n = len(traj.times_s)
    assert traj.poses.shape == (n, 3) and traj.tip_positions_um.shape == (n, 3, 2)
    assert traj.modes.shape == (n, 3) and np.array_equal(traj.poses[-1], info["true_pose"])
    assert set(info["contact_modes"]) <= {"none", "stick", "slide"} and "stick" in info["contact_modes"]
    assert info["elapsed_s"] == pytest.approx(info["push_time_s"])


def test_render_rgb_array_draws_the_scene():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape[0] > 500 and first.shape[1] > 650
    env.step(act(speed=0, height=200.0, push=800.0))
    second = env.render()
    assert first.shape == second.shape and np.mean(first != second) > 0.01


def test_human_render_without_display_is_a_clear_error():
    if "human" in PegInHoleEnv.metadata["render_modes"]:
        pytest.skip("a display is available here")
    with pytest.raises(ValueError, match="needs one"):
        PegInHoleEnv(render_mode="human")
