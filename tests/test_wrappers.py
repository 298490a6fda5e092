"""Action wrappers for stable-baselines3, and a PPO smoke training."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import meso_gym  # noqa: F401
from meso_gym.envs import ENV_ID
from meso_gym.envs.peg_in_hole import parse_action
from meso_gym.wrappers import (
    FlatBoxAction,
    FlatBoxCodec,
    MultiDiscreteAction,
    MultiDiscreteCodec,
)

WRAPPERS = [FlatBoxAction, MultiDiscreteAction]


@pytest.mark.parametrize("wrapper", WRAPPERS)
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_sb3_check_env_without_warnings(wrapper, render_mode):
    env = wrapper(gym.make(ENV_ID, render_mode=render_mode))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


def test_flat_box_decoding():
    codec = FlatBoxCodec()
    native = codec.decode(np.array([-1.0, -1.0, -1.0, -0.1, 1.0], dtype=np.float32))
    assert native["speed"] == 0 and native["stp"] == 0
    assert native["dtp_height_um"] == -1200.0 and native["push_um"] == 0.0
    assert native["stp_height_um"] == 1200.0
    native = codec.decode(np.array([0.0, 0.0, 0.5, 0.1, 0.25], dtype=np.float32))
    assert native["speed"] == 1 and native["stp"] == 1
    assert native["dtp_height_um"] == 0.0 and native["push_um"] == 1500.0
    assert native["stp_height_um"] == 300.0
    speeds = [codec.decode(np.array([u, 0, 0, 0, 0]))["speed"] for u in (-0.34, -0.33, 0.33, 0.34, 1.0)]
    assert speeds == [0, 1, 1, 2, 2]
    space = gym.make(ENV_ID).action_space
    for _ in range(50):
        assert space.contains(codec.decode(codec.space.sample()))


def test_flat_box_round_trip():
    codec = FlatBoxCodec()
    native = {"speed": 2, "dtp_height_um": np.float32(-350.0), "push_um": np.float32(1234.0),
              "stp": 1, "stp_height_um": np.float32(640.0)}
    again = parse_action(codec.decode(codec.encode(native)))
    assert again.speed_index == 2 and again.use_stp
    assert again.dtp_height_um == pytest.approx(-350.0, abs=1e-3)
    assert again.push_um == pytest.approx(1234.0, abs=1e-3)
    assert again.stp_height_um == pytest.approx(640.0, abs=1e-3)


@pytest.mark.parametrize("bad,message", [
    (np.array([0.0, 0.0, 1.5, 0.0, 0.0]), r"\[-1, 1\]"),
    (np.array([0.0, np.nan, 0.0, 0.0, 0.0]), "finite"),
    (np.zeros(4), r"shape \(5,\)"),
])
def test_flat_box_bad_action(bad, message):
    env = FlatBoxAction(gym.make(ENV_ID))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(bad)
    assert env.step(env.action_space.sample())[4]["pushes"] == 1


def test_multidiscrete_grid():
    codec = MultiDiscreteCodec(height_bins=25, push_bins=21)
    assert codec.space.nvec.tolist() == [3, 25, 21, 2, 25]
    native = codec.decode(np.array([2, 0, 20, 1, 13]))
    assert native["speed"] == 2 and native["stp"] == 1
    assert native["dtp_height_um"] == -1200.0 and native["push_um"] == 2000.0
    assert native["stp_height_um"] == 100.0
    for _ in range(50):
        idx = codec.space.sample()
        assert np.array_equal(codec.encode(codec.decode(idx)), idx)
    with pytest.raises(ValueError, match="must lie in"):
        codec.decode(np.array([3, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="5 integers"):
        codec.decode(np.array([0.5, 0, 0, 0, 0]))


def test_wrapped_step_equals_native_step():
    wrapped = MultiDiscreteAction(gym.make(ENV_ID))
    native = gym.make(ENV_ID)
    wrapped.reset(seed=9)
    native.reset(seed=9)
    wrapped.action_space.seed(0)
    for _ in range(5):
        a = wrapped.action_space.sample()
        w = wrapped.step(a)
        n = native.step(wrapped.codec.decode(a))
        assert np.array_equal(w[0], n[0]) and w[1] == n[1]
        if w[2] or w[3]:
            break


@pytest.mark.parametrize("wrapper", WRAPPERS)
def test_ppo_smoke_training(wrapper):
    env = wrapper(gym.make(ENV_ID, uncertainty="paper"))
    model = PPO("MlpPolicy", env, n_steps=250, batch_size=125, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=2000)
    assert model.num_timesteps >= 2000
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)
