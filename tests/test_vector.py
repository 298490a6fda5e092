"""The vector envs agree step for step with single envs under the same seeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import meso_gym  # noqa: F401
from meso_gym.envs import ENV_ID
from meso_gym.envs.vector import PegInHoleVecEnv, PegInHoleVectorEnv
from meso_gym.wrappers import FlatBoxAction, MultiDiscreteAction

KWARGS = {"uncertainty": "paper", "init": "wide", "max_pushes": 3}


def test_make_vec_uses_the_vector_entry_point():
    envs = gym.make_vec(ENV_ID, num_envs=2, **KWARGS)
    assert isinstance(envs.unwrapped, PegInHoleVectorEnv)
    assert envs.unwrapped._subs.time_limit == 10  # the registered max_episode_steps
    assert envs.single_action_space == gym.make(ENV_ID).action_space


@pytest.mark.parametrize("num_envs", [1, 3])
def test_vector_env_matches_single_envs_resets_included(num_envs):
    """Next-step autoreset: the step after an episode's end resets that env."""
    vec = gym.make_vec(ENV_ID, num_envs=num_envs, **KWARGS)
    singles = [gym.make(ENV_ID, max_episode_steps=3, **KWARGS) for _ in range(num_envs)]
    vobs, vinfo = vec.reset(seed=11)
    for i, env in enumerate(singles):
        obs, info = env.reset(seed=11 + i)
        assert np.array_equal(vobs[i], obs) and np.array_equal(vinfo["true_pose"][i], info["true_pose"])
    rng = np.random.default_rng(0)
    done = [False] * num_envs
    resets = 0
    for _ in range(14):
        actions = [singles[0].action_space.sample() for _ in range(num_envs)]
        for a in actions:  # push lengths that keep the parts in view more often
            a["push_um"] = np.float32(rng.uniform(0.0, 400.0))
        batched = {k: np.stack([np.asarray(a[k]) for a in actions]) for k in actions[0]}
        vobs, vrew, vterm, vtrunc, vinfo = vec.step(batched)
        for i, env in enumerate(singles):
            if done[i]:
                obs, info = env.reset()
                reward, terminated, truncated = 0.0, False, False
                resets += 1
            else:
                obs, reward, terminated, truncated, info = env.step(actions[i])
            assert np.array_equal(vobs[i], obs)
            assert vrew[i] == reward and vterm[i] == terminated and vtrunc[i] == truncated
            assert np.array_equal(vinfo["true_pose"][i], info["true_pose"])
            done[i] = terminated or truncated
    assert resets >= num_envs


def test_vector_env_reset_mask_and_bad_actions():
    vec = PegInHoleVectorEnv(num_envs=2, **KWARGS)
    obs, _ = vec.reset(seed=0)
    actions = vec.action_space.sample()
    actions["push_um"] = np.array([100.0, np.nan], dtype=np.float32)
    states = vec.states
    with pytest.raises(ValueError, match=r"sub-env 1: .*push_um.*finite"):
        vec.step(actions)
    assert all(a is b for a, b in zip(vec.states, states, strict=True))
    actions["push_um"] = np.array([100.0, 100.0], dtype=np.float32)
    vec.step(actions)
    before = vec.states
    obs2, info = vec.reset(options={"reset_mask": np.array([False, True])})
    assert vec.states[0] is before[0] and vec.states[1] is not before[1]
    assert info["_true_pose"].tolist() == [False, True]


def test_vector_render_returns_a_frame_per_env():
    vec = PegInHoleVectorEnv(num_envs=2, render_mode="rgb_array")
    vec.reset(seed=0)
    frames = vec.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8 and not np.array_equal(frames[0], frames[1])


@pytest.mark.parametrize("wrapper,fmt", [(FlatBoxAction, "box"), (MultiDiscreteAction, "multidiscrete")])
def test_sb3_vecenv_matches_dummy_vec_env(wrapper, fmt):
    """Same-step autoreset, terminal_observation and TimeLimit.truncated as DummyVecEnv."""
    n = 3
    ours = PegInHoleVecEnv(num_envs=n, action_format=fmt, **KWARGS)
    ref = DummyVecEnv([lambda: wrapper(gym.make(ENV_ID, max_episode_steps=3, **KWARGS)) for _ in range(n)])
    ours.seed(21)
    ref.seed(21)
    assert np.array_equal(ours.reset(), ref.reset())
    ours.action_space.seed(0)
    ends = 0
    for _ in range(12):
        actions = np.stack([ours.action_space.sample() for _ in range(n)])
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = ref.step(actions)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert np.array_equal(a["true_pose"], b["true_pose"])
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                assert np.array_equal(a["terminal_observation"], b["terminal_observation"])
                ends += 1
    assert ends >= n


def test_sb3_vecenv_trains_ppo():
    env = PegInHoleVecEnv(num_envs=4, action_format="box")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    with pytest.raises(ValueError, match="sub-env 0"):
        env.step(np.full((4, 5), 2.0, dtype=np.float32))
    env.step(np.zeros((4, 5), dtype=np.float32))
