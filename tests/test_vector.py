"""The vector envs agree step for step with single envs under the same seeds."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from env_oracle import reference
from lockstep import lockstep, same_start, sampled
from recording_codec import RecordingCodec
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import meso_gym  # noqa: F401
from meso_gym.envs import ENV_ID
from meso_gym.envs.vector import PegInHoleVecEnv, PegInHoleVectorEnv
from meso_gym.wrappers import FlatBoxAction, FlatBoxCodec, MultiDiscreteAction

KWARGS = {"uncertainty": "paper", "init": "wide", "max_pushes": 3}


def test_make_vec_uses_the_vector_entry_point():
    envs = gym.make_vec(ENV_ID, num_envs=2, **KWARGS)
    assert isinstance(envs.unwrapped, PegInHoleVectorEnv)
    assert envs.unwrapped.config.max_pushes == 3
    assert envs.single_action_space == gym.make(ENV_ID).action_space


@pytest.mark.parametrize("num_envs", [1, 3])
def test_vector_env_matches_single_envs_resets_included(num_envs):
    """Next-step autoreset: the step after an episode's end resets that env."""
    vec = gym.make_vec(ENV_ID, num_envs=num_envs, **KWARGS)
    singles = [reference(gym.make(ENV_ID, max_episode_steps=3, **KWARGS)) for _ in range(num_envs)]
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
    ref = DummyVecEnv([lambda: reference(wrapper(gym.make(ENV_ID, max_episode_steps=3, **KWARGS)))
                       for _ in range(n)])
    same_start(ours, ref, 21)
    ours.action_space.seed(0)
    ends = 0
    for _, _, i1, i2 in lockstep(ours, ref, 12, sampled(ours)):
        for a, b in zip(i1, i2, strict=True):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert np.array_equal(a["true_pose"], b["true_pose"])
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                assert np.array_equal(a["terminal_observation"], b["terminal_observation"])
                ends += 1
    assert ends >= n


def _train_on_the_vecenv(log_dir):
    env = PegInHoleVecEnv(num_envs=4, action_format="box")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.set_logger(configure(str(log_dir), ["csv"]))
    model.learn(total_timesteps=512)
    return env, model


def test_sb3_vecenv_trains_ppo(tmp_path, monkeypatch):
    import tempfile

    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where SB3 puts SB3-* by default
    env, model = _train_on_the_vecenv(tmp_path / "logs")
    assert model.num_timesteps >= 512
    # its logs are under pytest's tmp_path, not in the system's temporary folder
    assert list(temp.glob("SB3-*")) == [] and (tmp_path / "logs" / "progress.csv").is_file()
    with pytest.raises(ValueError, match="sub-env 0"):
        env.step(np.full((4, 5), 2.0, dtype=np.float32))
    env.step(np.zeros((4, 5), dtype=np.float32))


# ---- issue 7: the episode length, the vector forms' rough edges ------------------------------
def _no_push(n):
    return {"speed": np.zeros(n, dtype=np.int64), "dtp_height_um": np.zeros(n, dtype=np.float32),
            "push_um": np.zeros(n, dtype=np.float32), "stp": np.zeros(n, dtype=np.int64),
            "stp_height_um": np.zeros(n, dtype=np.float32)}


def _gymnasium_episode(envs, n):
    """obs[:, 4] over one episode of a Gymnasium vector env that never terminates."""
    obs, _ = envs.reset(seed=0)
    column = [obs[:, 4].copy()]
    while True:
        obs, _, term, trunc, _ = envs.step(_no_push(n))
        column.append(obs[:, 4].copy())
        assert not term.any()
        if trunc.any():
            assert trunc.all()
            return np.array(column)


@pytest.mark.parametrize("make", [
    lambda **kw: gym.make_vec(ENV_ID, num_envs=2, **kw),
    lambda **kw: gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", **kw),
    lambda **kw: PegInHoleVectorEnv(num_envs=2, **kw),
], ids=["make_vec", "make_vec-sync", "PegInHoleVectorEnv"])
@pytest.mark.parametrize("max_pushes", [None, 4, 20])
def test_max_pushes_sets_the_length_of_every_gymnasium_vector_form(make, max_pushes):
    kwargs = {} if max_pushes is None else {"max_pushes": max_pushes}
    envs = make(uncertainty="paper", **kwargs)
    length = max_pushes or 10
    column = _gymnasium_episode(envs, 2)
    assert len(column) == length + 1
    assert column[:, 0] == pytest.approx([1.0 - k / length for k in range(length + 1)], abs=1e-7)
    assert np.all(column[-1] == 0.0)


@pytest.mark.parametrize("max_pushes", [None, 4, 20])
def test_max_pushes_sets_the_length_of_the_sb3_vecenv(max_pushes):
    kwargs = {} if max_pushes is None else {"max_pushes": max_pushes}
    vec = PegInHoleVecEnv(num_envs=2, action_format="box", uncertainty="paper", **kwargs)
    length = max_pushes or 10
    action = np.tile(FlatBoxCodec().encode(_one(_no_push(1))), (2, 1))
    obs = vec.reset()
    column = [obs[0, 4]]
    steps = 0
    while True:
        obs, _, dones, infos = vec.step(action)
        steps += 1
        if dones.any():
            break
        column.append(obs[0, 4])
    assert steps == length and dones.all() and infos[0]["TimeLimit.truncated"]
    column.append(infos[0]["terminal_observation"][4])
    assert column == pytest.approx([1.0 - k / length for k in range(length + 1)], abs=1e-7)
    assert infos[0]["episode"]["l"] == length


def _one(batched):
    return {k: v[0] for k, v in batched.items()}


@pytest.mark.parametrize("make", [
    lambda **kw: gym.make_vec(ENV_ID, num_envs=2, **kw),
    lambda **kw: PegInHoleVectorEnv(num_envs=2, **kw),
    lambda **kw: PegInHoleVecEnv(num_envs=2, **kw),
])
def test_vector_forms_refuse_a_time_limit_shorter_than_max_pushes(make):
    with pytest.raises(ValueError, match=r"max_episode_steps=5 is shorter than max_pushes=10.*max_pushes=5"):
        make(max_pushes=10, max_episode_steps=5)
    for steps, length in ((None, 10), (-1, 10), (10, 10), (5, 5), (50, 50)):  # issue 26: N sets it
        assert make(max_episode_steps=steps).unwrapped.config.max_pushes == length
    assert make(max_pushes=4, max_episode_steps=50).unwrapped.config.max_pushes == 4  # never binds
    with pytest.raises(ValueError, match="positive integer or -1"):
        make(max_episode_steps=0)


@pytest.mark.parametrize("steps", [4, 20])  # shorter and longer than the default 10
@pytest.mark.parametrize("make", [
    lambda **kw: gym.make_vec(ENV_ID, num_envs=2, **kw),
    lambda **kw: gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", **kw),
    lambda **kw: PegInHoleVectorEnv(num_envs=2, **kw),
], ids=["make_vec", "make_vec-sync", "PegInHoleVectorEnv"])
def test_max_episode_steps_sets_the_length_of_every_gymnasium_vector_form(make, steps):
    """Issue 26: ``max_episode_steps=N`` alone gives episodes of N pushes, ``obs[4]``
    counting them (the sync form's TimeLimit and its sub-envs agree)."""
    column = _gymnasium_episode(make(uncertainty="paper", max_episode_steps=steps), 2)
    assert len(column) == steps + 1
    assert column[:, 0] == pytest.approx([1.0 - k / steps for k in range(steps + 1)], abs=1e-7)
    assert np.all(column[-1] == 0.0)


def test_max_episode_steps_sets_the_length_of_the_sb3_vecenv():
    vec = PegInHoleVecEnv(num_envs=2, action_format="box", uncertainty="paper", max_episode_steps=13)
    action = np.tile(FlatBoxCodec().encode(_one(_no_push(1))), (2, 1))
    vec.reset()
    lengths = []
    while not lengths:
        _, _, dones, infos = vec.step(action)
        lengths = [info["episode"]["l"] for info in infos if "episode" in info]
    assert lengths == [13, 13] and dones.all() and infos[0]["terminal_observation"][4] == 0.0


def test_reset_mask_first_reset_all_false_and_types():
    vec = PegInHoleVectorEnv(num_envs=3, **KWARGS)
    with pytest.raises(ValueError, match=r"leaves out sub-env\(s\) \[0, 2\], which were never reset"):
        vec.reset(seed=0, options={"reset_mask": np.array([False, True, False])})
    assert vec.states == [None, None, None]
    obs, infos = vec.reset(seed=0)
    with pytest.raises(ValueError, match="at least one"):
        vec.reset(options={"reset_mask": np.zeros(3, dtype=bool)})
    with pytest.raises(TypeError, match="dtype bool"):
        vec.reset(options={"reset_mask": np.array([1, 0, 1])})
    with pytest.raises(TypeError, match="numpy array"):
        vec.reset(options={"reset_mask": [True, False, True]})
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        vec.reset(options={"reset_mask": np.ones(2, dtype=bool)})
    before = vec.states
    obs2, infos2 = vec.reset(seed=[None, 7, None], options={"reset_mask": np.array([False, True, False])})
    assert vec.states[0] is before[0] and vec.states[2] is before[2] and vec.states[1] is not before[1]
    assert np.array_equal(obs2[[0, 2]], obs[[0, 2]])
    single = gym.make(ENV_ID, **KWARGS)
    assert np.array_equal(obs2[1], single.reset(seed=7)[0])
    assert infos2["_pushes"].tolist() == [False, True, False]


def test_a_batch_of_the_wrong_size_is_refused():
    vec = PegInHoleVectorEnv(num_envs=3, **KWARGS)
    vec.reset(seed=0)
    states = vec.states
    with pytest.raises(ValueError, match=r"actions\['speed'\] must have shape \(3,\).*\(5,\)"):
        vec.step(_no_push(5))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        vec.step({**_no_push(3), "push_um": np.zeros((3, 1), dtype=np.float32)})
    assert vec.states == states
    sb3 = PegInHoleVecEnv(num_envs=3, **KWARGS)
    sb3.reset()
    with pytest.raises(ValueError, match=r"batch of 3 actions, shape \(3, 5\), got shape \(5, 5\)"):
        sb3.step(np.zeros((5, 5), dtype=np.float32))
    with pytest.raises(ValueError, match=r"got shape \(5,\)"):
        sb3.step(np.zeros(5, dtype=np.float32))
    sb3.step(np.zeros((3, 5), dtype=np.float32))


def test_call_get_attr_set_attr_reach_the_sub_envs():
    vec = PegInHoleVectorEnv(num_envs=2, render_mode="rgb_array", **KWARGS)
    vec.reset(seed=3)
    assert vec.get_attr("config") == (vec.config, vec.config)
    assert [s.true_pose[0] for s in vec.get_attr("state")] == [s.true_pose[0] for s in vec.states]
    frames = vec.call("render")
    assert len(frames) == 2 and frames[0].dtype == np.uint8
    seeds = vec.get_attr("np_random_seed")
    assert seeds == (3, 4)
    generators = [np.random.default_rng(1), np.random.default_rng(2)]
    vec.set_attr("np_random", generators)
    assert all(a is b for a, b in zip(vec.get_attr("np_random"), generators, strict=True))
    vec.set_attr("np_random", np.random.default_rng(9))  # one value for all
    assert vec.get_attr("np_random")[0] is vec.get_attr("np_random")[1]
    with pytest.raises(ValueError, match="one value per sub-env"):
        vec.set_attr("np_random", [np.random.default_rng(1)])
    with pytest.raises(AttributeError):
        vec.get_attr("no_such_attribute")

    sb3 = PegInHoleVecEnv(num_envs=2, **KWARGS)
    sb3.seed(5)
    sb3.reset()
    assert sb3.get_attr("np_random_seed") == [5, 6]
    assert sb3.get_attr("config", indices=[1]) == [sb3.config]
    sb3.set_attr("marker", "x", indices=[0])
    assert sb3.get_attr("marker", indices=[0]) == ["x"]
    assert sb3.env_method("close") == [None, None]


def test_make_vec_with_wrappers_needs_sync_mode():
    with pytest.raises(gym.error.Error, match="wrappers"):
        gym.make_vec(ENV_ID, num_envs=2, wrappers=[FlatBoxAction])
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", wrappers=[FlatBoxAction], **KWARGS)
    assert envs.single_action_space == FlatBoxCodec().space
    envs.reset(seed=0)
    obs, rewards, term, trunc, infos = envs.step(np.zeros((2, 5), dtype=np.float32))
    assert obs.shape == (2, 5) and infos["pushes"].tolist() == [1, 1]


def test_sb3_vecenv_fills_episode_statistics_like_vec_monitor():
    n = 3
    ours = PegInHoleVecEnv(num_envs=n, action_format="box", **KWARGS)
    ref = VecMonitor(DummyVecEnv([lambda: reference(FlatBoxAction(gym.make(ENV_ID, **KWARGS)))
                                  for _ in range(n)]))
    ours.seed(2)
    ref.seed(2)
    ours.reset()
    ref.reset()
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(12):
        actions = rng.uniform(-1, 1, size=(n, 5)).astype(np.float32)
        actions[:, 2] = rng.uniform(-1.0, -0.6, size=n)  # short pushes: episodes of several steps
        _, r1, d1, i1 = ours.step(actions)
        _, r2, d2, i2 = ref.step(actions)
        assert np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert ("episode" in a) == ("episode" in b)
            if "episode" in a:
                assert a["episode"]["r"] == b["episode"]["r"] and a["episode"]["l"] == b["episode"]["l"]
                assert type(a["episode"]["r"]) is type(b["episode"]["r"])
                assert 0.0 <= a["episode"]["t"] < 600.0
                episodes += 1
    assert episodes >= n
    assert ours.env_is_wrapped(Monitor) == [True] * n
    assert ours.env_is_wrapped(FlatBoxAction) == [False] * n


def test_sb3_logs_ep_rew_mean_and_evaluates_without_vec_monitor(tmp_path):
    env = PegInHoleVecEnv(num_envs=2, action_format="box", max_pushes=3)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_timesteps=64)
    assert len(model.ep_info_buffer) > 0
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert "rollout/ep_rew_mean" in header and "rollout/ep_len_mean" in header
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not wrapped with a Monitor" warning
        rewards, lengths = evaluate_policy(model, env, n_eval_episodes=4, return_episode_rewards=True)
    assert len(rewards) == 4 and all(1 <= n <= 3 for n in lengths)


def test_sb3_vecenv_metadata_lists_what_it_renders():
    assert PegInHoleVecEnv(num_envs=1).metadata["render_modes"] == []
    vec = PegInHoleVecEnv(num_envs=2, render_mode="rgb_array")
    assert vec.metadata["render_modes"] == ["rgb_array"]
    vec.reset()
    assert vec.render(mode="rgb_array").ndim == 3
    with pytest.raises(ValueError, match="'rgb_array' only"):
        vec.render(mode="human")
    assert PegInHoleVectorEnv.metadata["render_modes"] == ["rgb_array"]


def test_sb3_vecenv_passes_each_sub_envs_observation_to_a_codec_that_needs_it():
    codec = RecordingCodec()
    vec = PegInHoleVecEnv(num_envs=2, action_format=codec, **KWARGS)
    obs = vec.reset()
    for _ in range(5):
        codec.seen.clear()
        actions = np.zeros((2, 5), dtype=np.float32)
        actions[:, 2] = -1.0
        next_obs, _, _, _ = vec.step(actions)
        assert len(codec.seen) == 2
        for i in range(2):
            assert codec.seen[i].dtype == np.float32 and codec.seen[i].shape == (5,)
            assert np.array_equal(codec.seen[i], obs[i])  # after autoreset: the reset obs
        obs = next_obs
    plain = PegInHoleVecEnv(num_envs=1, action_format=FlatBoxCodec(), **KWARGS)
    assert plain._needs_observation is False


@pytest.mark.parametrize("record, uncertainty, integrator", [
    (False, "paper", "fixed"), (True, "4x", "fixed"), (False, "worst", "fixed"), (False, "paper", "ode")])
def test_batched_step_of_many_sub_envs_equals_single_envs(record, uncertainty, integrator):
    """20 sub-envs (their pushes on all cores) equal 20 single envs step for step: the
    observations, rewards, ends, true poses, contact modes and jams, and the
    trajectories when recorded; also under a worst-case set (corner draws)."""
    from meso_gym.uncertainty import load_uncertainty_set

    uset = load_uncertainty_set("paper").as_worst_case() if uncertainty == "worst" else uncertainty
    n = 20
    kwargs = {"uncertainty": uset, "init": "wide", "record_trajectory": record,
              "integrator": integrator}
    ours = PegInHoleVecEnv(num_envs=n, action_format="box", **kwargs)
    ref = DummyVecEnv([lambda: reference(FlatBoxAction(gym.make(ENV_ID, **kwargs))) for _ in range(n)])
    same_start(ours, ref, 5)
    ours.action_space.seed(1)
    modes = set()
    for _, _, i1, i2 in lockstep(ours, ref, 6, sampled(ours)):
        for a, b in zip(i1, i2, strict=True):
            assert np.array_equal(a["true_pose"], b["true_pose"])
            assert a["contact_modes"] == b["contact_modes"] and a["jammed"] == b["jammed"]
            assert ("trajectory" in a) == record and a.get("trajectory") == b.get("trajectory")
            modes.update(a["contact_modes"])
    assert {"stick", "slide"} <= modes


def test_an_unknown_integrator_is_refused():
    with pytest.raises(ValueError, match="unknown integrator 'euler'"):
        gym.make(ENV_ID, integrator="euler")
