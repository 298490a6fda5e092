"""PPO training from configs: validation, the run folder, resume, the goal-frame codec, loading agents."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import meso_gym  # noqa: F401
from agents.ppo_agent import PPOAgent, load_ppo_agent
from agents.training import PPO_KEYS, load_config, ppo_signature_keys, read_scalars, train
from meso_gym.action_frames import GoalFrameAction, GoalFrameCodec
from meso_gym.envs import ENV_ID
from meso_gym.task import OBS_POSITION_SCALE_UM

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "configs" / "ppo" / "smoke.yaml"


def smoke_raw() -> dict:
    return yaml.safe_load(SMOKE.read_text())


def env_block(raw: dict) -> dict:
    return raw[next(k for k in raw if k.startswith("meso_gym/"))]


# ---- configs ---------------------------------------------------------------------------------
def test_every_shipped_config_validates():
    for path in sorted((ROOT / "configs" / "ppo").glob("*.yaml")):
        cfg = load_config(path)
        assert cfg.env_id == ENV_ID, f"{path.name} trains {cfg.env_id}, not the current {ENV_ID}"


def test_ppo_keys_are_ppo_arguments():
    assert PPO_KEYS <= ppo_signature_keys()


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda raw, b: b.update(learning_rat=1e-3), "learning_rat"),
        (lambda raw, b: b.update(n_steps=0), "n_steps"),
        (lambda raw, b: b.update(batch_size=10_000), "batch_size"),
        (lambda raw, b: b.update(gamma=1.5), "gamma"),
        (lambda raw, b: b.update(learning_rate="fast"), "learning_rate"),
        (lambda raw, b: b.update(env_wrapper=["meso_gym.nowhere.Wrapper"]), "env_wrapper"),
        (lambda raw, b: b.update(env_kwargs={"uncertainty": "8x"}), "env_kwargs"),
        (lambda raw, b: b.update(policy_kwargs={"net_arch": [64, "x"]}), "net_arch"),
        (lambda raw, b: b.update(policy_kwargs={"activation_fn": "sigmoid"}), "activation_fn"),
        (lambda raw, b: b.update(normalize={"norm_ob": True}), "norm_ob"),
        (lambda raw, b: b.pop("n_timesteps"), "n_timesteps"),
        (lambda raw, b: raw.update(evaluation={"episode": 3}), "evaluation.episode"),
        (lambda raw, b: raw.update(checkpoint={"freq": -1}), "checkpoint.freq"),
    ],
)
def test_a_bad_config_names_its_key(edit, key):
    raw = smoke_raw()
    edit(raw, env_block(raw))
    with pytest.raises(ValueError, match=key):
        load_config(raw)


def test_config_needs_one_registered_env_block(tmp_path):
    raw = smoke_raw()
    raw["meso_gym/NoSuchEnv-v0"] = env_block(raw)
    with pytest.raises(ValueError, match="exactly one environment-id block"):
        load_config(raw)
    with pytest.raises(ValueError, match="not a registered environment id"):
        load_config({"meso_gym/NoSuchEnv-v0": env_block(smoke_raw())})
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(bad)
    with pytest.raises(ValueError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")


# ---- the goal-frame codec --------------------------------------------------------------------
def test_goal_frame_codec_round_trip_and_errors():
    codec = GoalFrameCodec()
    obs = np.array([1200.0 / OBS_POSITION_SCALE_UM[0], 0.1, 1.0, 0.0, 1.0], dtype=np.float32)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, 5).astype(np.float32)
        a[2] = rng.uniform(-0.5, 0.5)  # targets whose push is inside [0, 2000] µm from x̂ = 1200 µm
        native = codec.decode(a, obs)
        back = codec.decode(codec.encode(native, obs), obs)
        for key in GoalFrameCodec.keys:
            assert np.allclose(back[key], native[key], atol=0.05), key
    # a[2] = 0: travel = x̂ + standoff, the push that would put the centre at x = 0
    assert float(codec.decode(np.zeros(5), obs)["push_um"]) == pytest.approx(1220.0, abs=1e-3)
    with pytest.raises(ValueError, match="needs the current observation"):
        codec.decode(np.zeros(5))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        codec.decode(np.full(5, 1.5), obs)
    with pytest.raises(ValueError, match="shape"):
        codec.decode(np.zeros(4), obs)
    with pytest.raises(ValueError, match="target_scale_um"):
        GoalFrameCodec(target_scale_um=0.0)


def test_goal_frame_zero_target_puts_a_horizontal_part_at_the_slot():
    """Physics check: on the exact nominal model, a two-tip push with ``a[2] = 0`` from
    a horizontal part translates it rigidly to the slot's x (the codec's promise)."""
    env = GoalFrameAction(gym.make(ENV_ID, uncertainty="nominal"))
    for x0 in (700.0, 1400.0):
        obs, _ = env.reset(seed=0, options={"pose": (x0, 0.0, 0.0)})
        # both DTP tips on the short edge: top tip 300 µm above the centre, no STP
        a = np.array([-1.0, 300.0 / 1200.0, 0.0, -1.0, 0.0], dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        x, y, theta = info["true_pose"]
        assert abs(x) < 600.0 * math.sin(math.radians(0.2)) and abs(y) < 5.0
        assert abs(math.sin(theta)) <= math.sin(math.radians(0.2)) + 1e-9
        assert info["is_success"] and terminated


# ---- a run end to end ------------------------------------------------------------------------
def test_training_run_writes_its_folder_and_a_loadable_agent(tmp_path):
    out = tmp_path / "run"
    summary = train(SMOKE, out_dir=out, progress=False)
    for name in (
        "config.yaml",
        "model.zip",
        "vecnormalize.pkl",
        "best_model.zip",
        "best_vecnormalize.pkl",
        "summary.json",
        "curve.png",
        "evaluations.jsonl",
        "checkpoints/state.json",
    ):
        assert (out / name).is_file(), name
    assert summary["timesteps"] == 2048
    scalars = read_scalars(out / "tb")
    for tag in (
        "eval/success_rate",
        "eval/mean_return",
        "eval/mean_length",
        "rollout/ep_rew_mean",
        "rollout/jam_rate",
    ):
        assert tag in scalars, tag
    evals = [json.loads(line) for line in (out / "evaluations.jsonl").read_text().splitlines()]
    assert [e["timesteps"] for e in evals] == [0, 1024, 2048]
    assert evals[-1]["success_rate"] == summary["success_rate"]
    with pytest.raises(FileExistsError):
        train(SMOKE, out_dir=out, progress=False)

    agent = PPOAgent(out)
    env = gym.make(ENV_ID, **load_config(SMOKE).env_kwargs)
    obs, _ = env.reset(seed=3)
    action, _ = agent.predict(obs)
    assert env.action_space.contains(action)
    batch, _ = agent.predict(np.stack([obs, obs]))
    assert len(batch) == 2 and all(env.action_space.contains(a) for a in batch)


class Interrupt(Exception):
    pass


def test_resume_after_an_interruption_reaches_the_same_steps(tmp_path):
    out = tmp_path / "run"

    def stop_at_1024(t, metrics):
        if t == 1024:
            raise Interrupt

    with pytest.raises(Interrupt):
        train(SMOKE, out_dir=out, progress=False, on_eval=stop_at_1024)
    state = json.loads((out / "checkpoints" / "state.json").read_text())
    assert state["num_timesteps"] == 1024
    count_at_checkpoint = pickle.loads((out / "checkpoints" / "vecnormalize.pkl").read_bytes())[
        "obs_rms"
    ].count
    with pytest.raises(FileExistsError):
        train(SMOKE, out_dir=out, progress=False)
    summary = train(SMOKE, out_dir=out, resume=True, progress=False)
    assert summary["timesteps"] == 2048
    evals = [json.loads(line)["timesteps"] for line in (out / "evaluations.jsonl").read_text().splitlines()]
    assert evals == [0, 1024, 2048]
    # the normalizer went on from the checkpoint's statistics instead of starting again
    final_count = pickle.loads((out / "vecnormalize.pkl").read_bytes())["obs_rms"].count
    assert final_count >= count_at_checkpoint + 1024
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        train(SMOKE, out_dir=tmp_path / "empty", resume=True, progress=False)


# ---- committed agents ------------------------------------------------------------------------
def test_load_ppo_agent_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no PPO model trained on 'paper'"):
        load_ppo_agent("paper", models_dir=tmp_path)
    with pytest.raises(ValueError, match="which"):
        PPOAgent(tmp_path, which="worst")
    with pytest.raises(FileNotFoundError, match="not a finished training run"):
        PPOAgent(tmp_path)


def test_goal_frame_vec_env_matches_the_wrapped_single_env():
    """The SB3 VecEnv decodes a goal-frame action against each sub-env's own observation,
    as the wrapper does on a single env."""
    from meso_gym.envs.vector import PegInHoleVecEnv

    kwargs = {"uncertainty": "paper", "init": "wide", "max_pushes": 3}
    vec = PegInHoleVecEnv(num_envs=2, action_format=GoalFrameCodec(), **kwargs)
    vec.seed(5)
    vobs = vec.reset()
    singles = [GoalFrameAction(gym.make(ENV_ID, **kwargs)) for _ in range(2)]
    obs = [env.reset(seed=5 + i)[0] for i, env in enumerate(singles)]
    rng = np.random.default_rng(1)
    for _ in range(3):
        assert np.array_equal(vobs, np.stack(obs))
        actions = rng.uniform(-1, 1, (2, 5)).astype(np.float32)
        vobs, vrew, vdone, _ = vec.step(actions)
        for i, env in enumerate(singles):
            o, r, term, trunc, _ = env.step(actions[i])
            assert r == pytest.approx(vrew[i], abs=1e-6) and (term or trunc) == vdone[i]
            obs[i] = env.reset(seed=None)[0] if (term or trunc) else o
        if vdone.any():
            break


def test_committed_paper_policy_loads_and_acts_inside_the_action_space():
    from agents import load_agent

    env = gym.make(ENV_ID, uncertainty="paper", init="wide")
    for spec in ("ppo:paper", "ppo:paper:seed0"):
        agent = load_agent(spec)
        for seed in range(3):
            obs, _ = env.reset(seed=seed)
            action, _ = agent.predict(obs, deterministic=True)
            assert env.action_space.contains(action), (spec, action)
    best = json.loads((ROOT / "models" / "ppo" / "paper" / "best.json").read_text())
    assert load_ppo_agent("paper").run_dir.name == f"seed{best['seed']}"


def test_best_seed_is_chosen_by_the_training_time_evaluation_only(tmp_path):
    """scripts/evaluate_ppo.py picks ``ppo:<set>`` from the runs' own held-out evaluation
    (success rate, then mean return), never from its test episodes."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("evaluate_ppo", ROOT / "scripts" / "evaluate_ppo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for seed, rate, ret in ((0, 0.97, 12.0), (1, 0.99, 11.0), (2, 0.99, 11.5), (3, 0.50, 20.0)):
        run = tmp_path / "paper" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "best_model.zip").write_bytes(b"")
        (run / "summary.json").write_text(json.dumps({"best_success_rate": rate, "best_mean_return": ret}))
    choice = module.select_best("paper", tmp_path)
    assert choice["seed"] == 2 and choice["candidates"] == [0, 1, 2, 3]
    assert json.loads((tmp_path / "paper" / "best.json").read_text())["seed"] == 2
    with pytest.raises(FileNotFoundError):
        module.select_best("4x", tmp_path)


def test_training_vec_env_is_the_batched_one_and_steps_as_dummy_vec_env():
    """``make_vec_env`` gives the batched VecEnv for a codec-wrapped env (the shipped
    configs' goal-frame action), which steps exactly as the ``DummyVecEnv`` of wrapped
    single envs it replaces (normalized observations, rewards, ends, successes), and a
    ``DummyVecEnv`` where another wrapper is stacked on the codec."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    from agents.training import batched_vec_env, make_env, make_vec_env
    from meso_gym.envs.vector import PegInHoleVecEnv

    cfg = load_config(ROOT / "configs" / "ppo" / "paper.yaml")
    ours = make_vec_env(cfg, seed=3)
    assert isinstance(ours, VecNormalize) and isinstance(ours.venv, PegInHoleVecEnv)
    hp = cfg.hyperparams
    n = cfg.n_envs
    dummy = VecMonitor(DummyVecEnv([lambda: make_env(cfg.env_id, cfg.env_kwargs, hp["env_wrapper"])] * n),
                       info_keywords=("is_success",))
    dummy.seed(3)
    ref = VecNormalize(dummy, norm_obs=True, norm_reward=False, gamma=hp["gamma"])
    assert np.array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(25):
        actions = rng.uniform(-1, 1, (n, 5)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = ref.step(actions)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert [i["is_success"] for i in i1] == [i["is_success"] for i in i2]
        ends += int(d1.sum())
    assert ends > 0
    stacked = [{"meso_gym.wrappers.FlatBoxAction": {}}, "gymnasium.wrappers.RecordEpisodeStatistics"]
    assert batched_vec_env(cfg.env_id, cfg.env_kwargs, stacked, 2) is None
