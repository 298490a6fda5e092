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
from meso_gym.envs.peg_in_hole import PegInHoleEnv, display_available
from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import simulate_push
from meso_gym.task import FOV_X_UM, PAPER_START_POSE, PUSH_OVERHEAD_S, SPEEDS_UM_S, x_extent_at_height
from meso_gym.uncertainty import load_uncertainty_set

RENDER_MODES = [None, "rgb_array", *(["human"] if display_available() else [])]


def act(speed=0, height=200.0, push=1000.0, stp=0, stp_height=0.0):
    return {"speed": speed, "dtp_height_um": np.float32(height), "push_um": np.float32(push),
            "stp": stp, "stp_height_um": np.float32(stp_height)}


def test_registered_with_entry_points_and_no_time_limit():
    spec = gym.spec(ENV_ID)
    assert ENV_ID == "meso_gym/PegInHole-v1"
    assert spec.entry_point == "meso_gym.envs.peg_in_hole:PegInHoleEnv"
    assert spec.vector_entry_point == "meso_gym.envs.vector:PegInHoleVectorEnv"
    assert spec.max_episode_steps is None  # the env truncates itself at max_pushes
    env = gym.make(ENV_ID, uncertainty="2x", init="wide", max_pushes=5, max_episode_steps=5)
    assert env.unwrapped.uncertainty.name == "2x" and env.unwrapped.config.max_pushes == 5


@pytest.mark.parametrize("render_mode", RENDER_MODES)
def test_gymnasium_check_env_without_warnings(render_mode, monkeypatch):
    # check_env makes the env in every listed render mode; "human" needs a display
    monkeypatch.setitem(PegInHoleEnv.metadata, "render_modes", [m for m in RENDER_MODES if m])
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
    params = {"mu": 0.31, "beta_deg": math.degrees(0.001), "d4": 550.0}
    with pytest.warns(UserWarning, match="outside the uncertainty set's bounds"):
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
        _, _, terminated, truncated, info = env.step(act(speed=speed_index, height=2000.0 / 2, push=100.0))
        overshoot.append(info["travel_um"] - 100.0)
        times.append(info["push_time_s"])
        if terminated or truncated:  # the part left the view: start again
            env.reset()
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
    (dict(act(), push_um=np.zeros(3)), r"one real number"),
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


def _headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert not display_available()


def test_human_render_without_display_falls_back_with_a_warning(monkeypatch):
    """Issue 26: headless, ``render_mode="human"`` warns once when made and shows nothing."""
    _headless(monkeypatch)
    with pytest.warns(UserWarning, match=r"render_mode='human' needs a display.*shows nothing"):
        env = gym.make(ENV_ID, render_mode="human")
    assert env.render_mode == "human"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once, when made
        env.reset(seed=0)
        env.step(act(push=300.0))
        assert env.render() is None
    assert env.unwrapped._viewer is None  # no window, no frame drawn
    env.close()


def test_check_env_passes_headless(monkeypatch):
    """Issue 26: gymnasium's ``check_env`` remakes the env in every listed render mode
    ("human" included) and SB3's renders it; neither needs a display or
    ``skip_render_check=True``."""
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from meso_gym.wrappers import FlatBoxAction

    _headless(monkeypatch)
    assert "human" in PegInHoleEnv.metadata["render_modes"]
    for render_mode in (None, "rgb_array", "human"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env = gym.make(ENV_ID, render_mode=render_mode)
            check_env(env.unwrapped)
            sb3_check_env(FlatBoxAction(gym.make(ENV_ID, render_mode=render_mode)), skip_render_check=False)
        # (gymnasium's notice that v1 is not the latest version aside)
        messages = [str(w.message) for w in caught if "is out of date" not in str(w.message)]
        assert messages and all("render_mode='human' needs a display" in m for m in messages), messages


# ---- issue 7: the environment's rough edges ----------------------------------------------
def _run_to_the_end(env, action, limit=100):
    """Step ``action`` until the episode ends; the observations and the end flags."""
    observations = [env.reset(seed=0)[0]]
    for _ in range(limit):
        obs, _, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        if terminated or truncated:
            return observations, terminated, truncated
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize("make_kwargs,length", [
    ({}, 10),
    ({"max_pushes": 20}, 20),
    ({"max_pushes": 4}, 4),
    ({"max_pushes": 5, "max_episode_steps": 5}, 5),
    ({"max_pushes": 5, "max_episode_steps": 50}, 5),  # a longer TimeLimit never binds
    ({"max_episode_steps": -1}, 10),
])
def test_max_pushes_sets_the_length_of_gym_make_and_obs4_is_true(make_kwargs, length):
    env = gym.make(ENV_ID, uncertainty="paper", **make_kwargs)
    observations, terminated, truncated = _run_to_the_end(env, act(push=0.0))
    assert len(observations) == length + 1 and truncated and not terminated
    max_pushes = make_kwargs.get("max_pushes", 10)
    assert [float(o[4]) for o in observations] == pytest.approx(
        [1.0 - k / max_pushes for k in range(length + 1)], abs=1e-7)
    assert observations[-1][4] == 0.0


@pytest.mark.parametrize("steps", [4, 25])  # shorter and longer than the default 10
def test_gym_make_max_episode_steps_sets_the_episode_length(steps):
    """Issue 26: ``gym.make(id, max_episode_steps=N)`` gives episodes of N pushes, which the
    env itself truncates (``obs[4]`` reaches 0, ``info["pushes"] == N``) at the step where
    the ``TimeLimit`` does; the spec says N and remakes the same env."""
    env = gym.make(ENV_ID, uncertainty="paper", max_episode_steps=steps)
    assert env.unwrapped.config.max_pushes == steps and env.spec.max_episode_steps == steps
    observations = [env.reset(seed=0)[0]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.unwrapped.step(act(push=0.0))  # below the TimeLimit
        observations.append(obs)
    assert truncated and not terminated and info["pushes"] == steps
    assert [float(o[4]) for o in observations] == pytest.approx([1.0 - k / steps for k in range(steps + 1)],
                                                                abs=1e-7)
    observations, _, truncated = _run_to_the_end(env, act(push=0.0))
    assert len(observations) == steps + 1 and truncated and observations[-1][4] == 0.0
    for remade in (gym.make(env.spec), env.unwrapped.spec.make()):
        assert remade.unwrapped.config.max_pushes == steps


def test_gym_make_refuses_a_max_episode_steps_shorter_than_max_pushes():
    with pytest.raises(ValueError, match=r"max_episode_steps=5 is shorter than max_pushes=20.*"
                                         r"max_pushes=5 or max_episode_steps=5 alone"):
        gym.make(ENV_ID, max_pushes=20, max_episode_steps=5)
    with pytest.raises(ValueError, match="max_episode_steps must be a positive integer or -1, got 2.5"):
        gym.make(ENV_ID, max_episode_steps=2.5)
    assert gym.make(ENV_ID, max_pushes=20, max_episode_steps=-1).unwrapped.config.max_pushes == 20


def test_gym_make_adds_no_time_limit():
    env = gym.make(ENV_ID)
    wrappers = []
    while isinstance(env, gym.Wrapper):
        wrappers.append(type(env).__name__)
        env = env.env
    assert "TimeLimit" not in wrappers and isinstance(env, PegInHoleEnv)


@pytest.mark.parametrize("how", ["success", "left the view", "truncated"])
def test_step_after_the_end_raises_until_reset(how):
    env = gym.make(ENV_ID, uncertainty="nominal", max_pushes=2)
    if how == "success":
        env.reset(seed=0, options={"pose": (100.0, 0.0, 0.0)})
        steps = [act(speed=2, height=0.0, push=70.0)]
    elif how == "left the view":
        env.reset(seed=0, options={"pose": (-700.0, 0.0, 0.5 * math.pi)})
        steps = [act(speed=0, height=300.0, push=300.0)]
    else:
        env.reset(seed=0)
        steps = [act(push=0.0)] * 2
    for action in steps:
        _, reward, terminated, truncated, _ = env.step(action)
    assert terminated or truncated
    ended = env.unwrapped.state
    for _ in range(2):  # each further step is refused, and pays nothing
        with pytest.raises(gym.error.ResetNeeded, match=r"episode has ended.*call reset\(\)"):
            env.step(steps[-1])
        assert env.unwrapped.state is ended
    env.reset(seed=1)
    assert env.step(act(push=0.0))[4]["pushes"] == 1


@pytest.mark.parametrize("kwargs,message", [
    ({"progress_position_um": 0}, r"progress_position_um must be > 0"),
    ({"progress_angle_rad": -1.0}, r"progress_angle_rad must be > 0"),
    ({"time_cost_per_s": "x"}, r"time_cost_per_s must be a finite number"),
    ({"push_cost": -0.1}, r"push_cost must be >= 0"),
    ({"success_reward": float("nan")}, r"success_reward must be a finite number"),
    ({"failure_reward": float("-inf")}, r"failure_reward must be a finite number"),
    ({"record_trajectory": "no"}, r"record_trajectory must be True or False"),
    ({"record_trajectory": 0}, r"record_trajectory must be True or False"),
    ({"standoff_um": True}, r"standoff_um must be a finite number"),
    ({"push_overhead_s": None}, r"push_overhead_s must be a finite number"),
    ({"step_um": 0.0}, r"step_um must be > 0"),
    ({"record_um": "25"}, r"record_um must be a finite number"),
    ({"max_pushes": 2.5}, r"max_pushes must be a positive integer"),
    ({"max_pushes": True}, r"max_pushes must be a positive integer"),
    ({"max_pushes": 0}, r"max_pushes must be a positive integer"),
    ({"init": {"low": ("a", 0, 0), "high": (1, 0, 0)}}, r"init_low must be a finite"),
    ({"init": {"low": (0, 0, 0), "high": None}}, r"init_high must be a finite"),
])
def test_every_setting_is_checked_when_the_env_is_made(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(ENV_ID, **kwargs)
    with pytest.raises(ValueError, match=message):
        PegInHoleEnv(**kwargs)


def test_valid_settings_are_kept_as_plain_numbers():
    env = PegInHoleEnv(push_cost=np.float32(0.5), max_pushes=np.int64(3), record_trajectory=np.True_,
                       success_reward=5)
    config = env.config
    assert type(config.push_cost) is float and config.push_cost == 0.5
    assert type(config.max_pushes) is int and config.max_pushes == 3
    assert config.record_trajectory is True and type(config.success_reward) is float
    with pytest.raises(TypeError, match=r"unknown environment argument\(s\) \['push_costs'\]"):
        PegInHoleEnv(push_costs=1.0)


@pytest.mark.parametrize("params,message", [
    ({"mu": None}, r"options\['params'\]\['mu'\] must be a finite number"),
    ({"mu": "0.3"}, r"options\['params'\]\['mu'\] must be a finite number"),
    ({"d4": float("nan")}, r"options\['params'\]\['d4'\] must be a finite number"),
    ({"beta": 0.2}, r"unknown parameter\(s\) \['beta'\].*degrees, as 'beta_deg'"),
    ({"e_x": -1.0}, r"e_x must be > 0"),
    ([("mu", 0.3)], r"must be a mapping"),
])
def test_bad_reset_params_raise_value_error(params, message):
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.reset(options={"params": params})


def test_reset_params_use_the_names_and_units_of_the_set_files():
    import yaml

    from meso_gym.uncertainty import CONFIG_DIR

    env = gym.make(ENV_ID, uncertainty="paper")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # inside the set's bounds: no warning
        _, info = env.reset(seed=0, options={"params": {"beta_deg": 0.3, "mu": 0.31}})
    assert env.unwrapped.state.params.beta == pytest.approx(math.radians(0.3), abs=1e-15)
    assert info["params"]["beta_deg"] == pytest.approx(0.3) and info["params"]["mu"] == 0.31
    # info["params"] names = the YAML's names, in the YAML's units
    names = yaml.safe_load((CONFIG_DIR / "paper.yaml").read_text())["nominal"]
    assert set(names) <= set(info["params"]) and "beta" not in info["params"]
    _, info = env.reset(seed=0)
    low, high = env.unwrapped.uncertainty.param_bounds["beta"]
    assert math.radians(0.0) <= math.radians(info["params"]["beta_deg"]) <= high
    assert info["params"]["beta_deg"] == pytest.approx(math.degrees(env.unwrapped.state.params.beta))
    # a ModelParams is taken as it is (its own fields, β in rad)
    _, info = env.reset(seed=0, options={"params": ModelParams(mu=0.31, beta=math.radians(0.1))})
    assert info["params"]["beta_deg"] == pytest.approx(0.1)


@pytest.mark.parametrize("uncertainty,params,outside", [
    ("paper", {"beta_deg": 11.5}, True),   # 0.2 rad taken for degrees would be 11.5°
    ("paper", {"mu": 0.5}, True),
    ("paper", {"d4": 550.0}, True),         # not varied by the set: only its nominal value
    ("paper", {"d4": 600.0, "mu": 0.30}, False),
    ("nominal", {"mu": 0.33}, False),
    ("nominal", {"mu": 0.31}, True),
])
def test_params_outside_the_sets_bounds_warn(uncertainty, params, outside):
    env = gym.make(ENV_ID, uncertainty=uncertainty)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset(seed=0, options={"params": params})
    messages = [str(w.message) for w in caught if "uncertainty set's bounds" in str(w.message)]
    assert len(messages) == int(outside)
    if outside:
        assert next(iter(params)) in messages[0]


def test_human_render_headless_keeps_gym_make_from_wrapping(monkeypatch):
    _headless(monkeypatch)
    # gym.make must not swap in gymnasium's HumanRendering (which asks for pygame)
    with pytest.warns(UserWarning, match=r"render_mode='human' needs a display"):
        env = gym.make(ENV_ID, render_mode="human")
    assert type(env.unwrapped) is PegInHoleEnv and "HumanRendering" not in str(env)


def test_info_does_not_alias_the_envs_state():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    _, _, _, _, info = env.step(act(speed=0, height=200.0, push=800.0))
    before = env.render()
    traj = info["trajectory"]
    for array in (traj.poses, traj.times_s, traj.tip_positions_um, traj.modes):
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 0
        with pytest.raises(ValueError):
            array.flags.writeable = True
    info["true_pose"][:] = 0.0
    info["sensed_pose"][:] = 0.0
    info["backoff_um"][:] = 99.0
    assert np.array_equal(env.render(), before)
    assert env.unwrapped.state.true_pose[0] != 0.0
    copied = np.array(traj.poses)
    copied[:] = 0.0  # a copy of one's own is writeable
    assert np.array_equal(env.render(), before)


def test_reset_pose_is_copied_not_shared():
    env = gym.make(ENV_ID, uncertainty="nominal")
    pose = np.array(PAPER_START_POSE)
    env.reset(seed=0, options={"pose": pose})
    pose[0] = 0.0
    assert env.unwrapped.state.true_pose[0] == PAPER_START_POSE[0]
    assert pose.flags.writeable


@pytest.mark.parametrize("key,value,accepted", [
    ("push_um", 100.0, True), ("push_um", 100, True), ("push_um", np.float32(100.0), True),
    ("push_um", np.float64(100.0), True), ("push_um", np.array(100.0), True),
    ("push_um", np.array(100, dtype=np.int64), True), ("push_um", np.int32(5), True),
    ("push_um", "100", False), ("push_um", np.array([100.0]), False), ("push_um", [100.0], False),
    ("push_um", True, False), ("push_um", None, False), ("push_um", np.nan, False),
    ("push_um", 2000.0, True), ("push_um", 2000.001, False), ("push_um", -0.001, False),
    ("push_um", np.array("100"), False), ("push_um", 100 + 0j, False),
    ("speed", 2, True), ("speed", np.int64(1), True), ("speed", np.array(1), True),
    ("speed", 1.0, False), ("speed", np.array([1]), False), ("speed", True, False),
    ("speed", "1", False), ("speed", 3, False), ("speed", -1, False),
    ("stp", 1, True), ("stp", np.uint8(0), True), ("stp", np.bool_(True), False), ("stp", 2, False),
    ("stp_height_um", -1200, True), ("dtp_height_um", 1200.5, False),
])
def test_step_accepts_exactly_what_the_action_space_contains(key, value, accepted):
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": PAPER_START_POSE})
    action = dict(act(push=0.0), **{key: value})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and contains() does not warn about casting
        contained = env.action_space.contains(action)
        assert env.action_space[key].contains(value) == contained
    assert contained == accepted
    if accepted:
        assert env.step(action)[4]["pushes"] == 1
    else:
        with pytest.raises(ValueError, match=key):
            env.step(action)


def test_the_action_keys_have_one_canonical_order():
    from gymnasium.spaces.utils import flatten, flatten_space

    from meso_gym.task import ACTION_KEYS

    space = gym.make(ENV_ID).action_space
    assert ACTION_KEYS == ("speed", "dtp_height_um", "push_um", "stp", "stp_height_um")
    assert tuple(space.keys()) == ACTION_KEYS == tuple(space.sample())
    # flatten follows it: speed one-hot (3), dtp_height_um, push_um, stp one-hot (2), stp_height_um
    assert flatten_space(space).shape == (8,)
    flat = flatten(space, {"speed": 1, "dtp_height_um": np.float32(-5.0), "push_um": np.float32(7.0),
                           "stp": 1, "stp_height_um": np.float32(9.0)})
    assert flat.tolist() == [0, 1, 0, -5.0, 7.0, 0, 1, 9.0]


def test_reset_step_render_have_their_own_documentation():
    for method, words in ((PegInHoleEnv.reset, ["beta_deg", "ValueError", "pose"]),
                          (PegInHoleEnv.step, ["ValueError", "nothing is clipped", "ResetNeeded"]),
                          (PegInHoleEnv.render, ["rgb_array", "uint8", "human"])):
        doc = method.__doc__ or ""
        assert doc != getattr(gym.Env, method.__name__).__doc__
        for word in words:
            assert word in doc, (method.__name__, word)
    doc = PegInHoleEnv.__doc__
    assert "**nothing is clipped**" in doc and "θ continuous, *not* wrapped" in doc
    assert "## Version History" in doc and "* v1:" in doc and "* v0:" in doc


def test_batched_step_outcomes_equal_the_scalar_functions():
    """``step_outcomes`` (what the envs return) against ``observation``, ``reward``,
    ``terminal``, ``truncated`` and ``step_info`` one step at a time, on random episodes
    and on hand-made ends: success, leaving the view, the push limit."""
    import dataclasses

    from env_oracle import step_outcomes

    from meso_gym.envs import core

    env = PegInHoleEnv(uncertainty="2x", init="wide", max_pushes=6, record_trajectory=False)
    env.action_space.seed(3)
    pairs = []
    env.reset(seed=3)
    while len(pairs) < 200:
        before = env.state
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        pairs.append((before, env.state))
        if term or trunc:
            env.reset()
    state, after = pairs[0]
    for pose in ((0.0, 0.0, 0.02), (76.0, 0.0, math.pi), (3000.0, 0.0, 1.0), (0.0, -1300.0, 0.0)):
        pairs.append((state, dataclasses.replace(after, true_pose=np.array(pose))))
    pairs.append((state, dataclasses.replace(after, pushes=env.config.max_pushes)))
    cfg = env.config
    states, nexts = zip(*pairs, strict=True)
    obs, rewards, terminated, truncated, infos = step_outcomes(cfg, states, nexts)
    for j, (s, n) in enumerate(pairs):
        assert np.array_equal(obs[j], core.observation(cfg, n))
        assert rewards[j] == core.reward(cfg, s, n) and type(rewards[j]) is float
        assert terminated[j] is core.terminal(cfg, n) and truncated[j] is core.truncated(cfg, n)
        expected = core.step_info(cfg, n)
        assert infos[j].keys() == expected.keys()
        for key, value in expected.items():
            same = (np.array_equal(infos[j][key], value) if isinstance(value, np.ndarray)
                    else infos[j][key] == value)
            assert same, key
    assert any(terminated) and any(truncated) and not all(terminated)
    over = core.episodes_over(cfg, nexts)
    assert over.tolist() == [core.episode_over(cfg, n) is not None for n in nexts]


def _python_blocks(name: str) -> list[str]:
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / name).read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_docs_show_slot_true_where_it_works():
    """Issue 26: ``slot=True`` is an argument of the pymunk functions, not of the env: the
    guide's example of it runs and gives the insertion it prints, and no example passes it
    to ``gym.make``."""
    import re

    examples = [code for code in _python_blocks("docs/environment.md") if "slot=True" in code]
    assert len(examples) == 1
    namespace: dict = {}
    exec(compile(examples[0], "docs/environment.md", "exec"), namespace)
    assert namespace["check"].inserted and namespace["check"].success
    assert namespace["push"].final_pose[0] < 1300.0 and not namespace["push"].jammed
    for name in ("README.md", "docs/environment.md"):
        for code in _python_blocks(name):
            assert not re.search(r"gym\.make\([^)]*slot=", code), name
    with pytest.raises(TypeError, match=r"unknown environment argument\(s\) \['slot'\]"):
        gym.make(ENV_ID, backend="pymunk", slot=True)
