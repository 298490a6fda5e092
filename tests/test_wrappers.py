"""Action wrappers for stable-baselines3, and a PPO smoke training."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from recording_codec import RecordingCodec
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.logger import configure

import meso_gym  # noqa: F401
from meso_gym.envs import ENV_ID
from meso_gym.task import parse_action
from meso_gym.wrappers import (
    CodecAction,
    FlatBoxAction,
    FlatBoxCodec,
    MultiDiscreteAction,
    MultiDiscreteCodec,
    make_codec,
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


def _smoke_train(wrapper, log_dir):
    env = wrapper(gym.make(ENV_ID, uncertainty="paper"))
    model = PPO("MlpPolicy", env, n_steps=250, batch_size=125, n_epochs=2, seed=0, device="cpu")
    model.set_logger(configure(str(log_dir), ["csv"]))
    model.learn(total_timesteps=2000)
    return env, model


@pytest.mark.parametrize("wrapper", WRAPPERS)
def test_ppo_smoke_training(wrapper, tmp_path, monkeypatch):
    import tempfile

    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where SB3 puts SB3-* by default
    env, model = _smoke_train(wrapper, tmp_path / "logs")
    assert model.num_timesteps >= 2000
    # its logs are under pytest's tmp_path, not in the system's temporary folder
    assert list(temp.glob("SB3-*")) == [] and (tmp_path / "logs" / "progress.csv").is_file()
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


# ---- issue 7: the codecs' order and the observation they may use ---------------------------
@pytest.mark.parametrize("codec", [FlatBoxCodec(), MultiDiscreteCodec()])
def test_codecs_show_their_order_and_follow_the_canonical_one(codec):
    from meso_gym.task import ACTION_KEYS

    assert codec.keys == ACTION_KEYS == tuple(gym.make(ENV_ID).action_space.keys())
    assert codec.needs_observation is False
    native = {"speed": 2, "dtp_height_um": np.float32(-1200.0), "push_um": np.float32(2000.0),
              "stp": 1, "stp_height_um": np.float32(1200.0)}
    flat = codec.encode(native)
    # component i of the flat action is key i (each key at a different extreme shows it)
    if isinstance(codec, FlatBoxCodec):
        assert flat.tolist() == pytest.approx([2 / 3, -1.0, 1.0, 0.5, 1.0])
    else:
        nvec = codec.space.nvec.tolist()
        assert flat.tolist() == [2, 0, nvec[2] - 1, 1, nvec[4] - 1]
    assert list(codec.decode(flat)) == list(ACTION_KEYS)


@pytest.mark.parametrize("codec", [FlatBoxCodec(), MultiDiscreteCodec()])
def test_plain_codecs_accept_and_ignore_the_observation(codec):
    obs = np.array([0.5, 0.1, -1.0, 0.0, 1.0], dtype=np.float32)
    for _ in range(10):
        action = codec.space.sample()
        a, b = codec.decode(action), codec.decode(action, obs)
        assert all(np.array_equal(a[k], b[k]) for k in a)
        assert np.array_equal(codec.encode(a, obs), codec.encode(a))


def test_codec_action_passes_the_last_observation_to_a_codec_that_needs_it():
    codec = RecordingCodec()
    env = CodecAction(gym.make(ENV_ID), codec)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(5, dtype=np.float32))
    obs, _ = env.reset(seed=0)
    assert np.array_equal(env.last_observation, obs)
    for _ in range(3):
        action = np.zeros(5, dtype=np.float32)
        action[2] = -0.9
        next_obs, _, terminated, truncated, _ = env.step(action)
        assert np.array_equal(codec.seen[-1], obs) and codec.seen[-1].dtype == np.float32
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    # the flat wrappers are CodecActions too; their codecs never get the observation
    assert isinstance(FlatBoxAction(gym.make(ENV_ID)), CodecAction)
    assert make_codec(codec) is codec
    with pytest.raises(ValueError, match="unknown action format"):
        make_codec(object())


def test_batched_box_decode_equals_decode_then_parse_action():
    from meso_gym.task import parse_action
    from meso_gym.wrappers import FlatBoxCodec

    codec = FlatBoxCodec()
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.0, 1.0, (300, 5)).astype(np.float32)
    actions[:20] = rng.choice([-1.0, -1.0 / 3.0, 0.0, 1.0 / 3.0, 1.0], (20, 5))  # the edges
    got = codec.decode_commands(actions)
    assert got == [parse_action(codec.decode(a)) for a in actions]
    bad = actions.copy()
    bad[7, 2] = 1.5
    with pytest.raises(ValueError, match="sub-env 7: a flat action must lie in"):
        codec.decode_commands(bad)
    with pytest.raises(ValueError, match=r"shape \(N, 5\)"):
        codec.decode_commands(actions[:, :4])
