"""scripts/training_speed.py: the null env is a VecEnv of the same spaces that does no work,
and a run stops at its first evaluation at or above the target."""

from pathlib import Path

import numpy as np
import pytest
from script_module import load_script

ROOT = Path(__file__).resolve().parents[1]
ts = load_script("training_speed", "training_speed")


def test_seeds_are_parsed_and_bad_ones_refused():
    assert ts.parse_seeds("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(ValueError, match="bad seeds"):
        ts.parse_seeds("a-b")


def test_null_env_has_the_real_spaces_and_fixed_episodes():
    from agents.training import load_config, make_vec_env

    real = make_vec_env(load_config(ROOT / "configs" / "ppo" / "smoke.yaml"), 0)
    null = ts.null_vec_env(real, episode_length=3)
    assert null.observation_space == real.observation_space and null.action_space == real.action_space
    assert null.num_envs == real.num_envs
    obs = null.reset()
    ends = []
    for _ in range(6):
        obs2, reward, done, infos = null.step(np.stack([null.action_space.sample()] * null.num_envs))
        ends.append(done.copy())
        assert np.all(reward == 0) and np.array_equal(obs2, obs)
    assert [bool(d.all()) for d in ends] == [False, False, True, False, False, True]
    assert infos[0]["episode"]["l"] == 3
    real.close()


def test_limit_is_measured_on_both_envs():
    out = ts.measure_limit(ROOT / "configs" / "ppo" / "smoke.yaml", frames=64, rounds=1)
    assert out["env_frames_per_s_median"] > 0 and out["null_frames_per_s_median"] > 0
    ratio = out["env_frames_per_s_median"] / out["null_frames_per_s_median"]
    assert out["share_of_limit"] == pytest.approx(ratio)


def test_a_run_stops_at_its_first_solved_evaluation():
    run = ts.time_to_solve(ROOT / "configs" / "ppo" / "smoke.yaml", seed=0, target=0.0)
    assert run["solved"] and run["steps"] == run["evaluations"][0]["timesteps"]
    assert len(run["evaluations"]) == 1 and run["wall_s"] > 0
