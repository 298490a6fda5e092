"""PPO training from configs: validation, the run folder, resume, the goal-frame codec, loading agents."""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from lockstep import lockstep
from script_module import load_script

import agents.training
import meso_gym  # noqa: F401
from agents import config, run_files
from agents.ppo_agent import PPOAgent, load_ppo_agent
from agents.signals import stop_run
from agents.training import (
    PPO_KEYS,
    convert_normalizer,
    load_config,
    load_normalizer,
    make_vec_env,
    ppo_signature_keys,
    read_normalizer,
    train,
)
from agents.training.curves import read_scalars
from meso_gym.action_frames import GoalFrameAction, GoalFrameCodec
from meso_gym.envs import ENV_ID
from meso_gym.schema import ConfigError, field_docs
from meso_gym.task import OBS_POSITION_SCALE_UM

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "configs" / "ppo" / "smoke.yaml"


def smoke_raw() -> dict:
    return yaml.safe_load(SMOKE.read_text())


def env_block(raw: dict) -> dict:
    return raw[next(k for k in raw if k.startswith("meso_gym/"))]


# ---- configs ---------------------------------------------------------------------------------
def test_every_shipped_config_validates():
    """Every shipped config loads; those named ``*-v2`` (flat PPO fine-tuned on v2) and
    ``hybrid-*`` (PPO over the primitives) train PegInHole-v2, the others v1 (the committed
    v1 runs)."""
    for path in sorted((ROOT / "configs" / "ppo").glob("*.yaml")):
        cfg = load_config(path)
        v2 = path.stem.endswith("-v2") or path.stem.startswith("hybrid-")
        want = "meso_gym/PegInHole-v2" if v2 else ENV_ID
        assert cfg.env_id == want, f"{path.name} trains {cfg.env_id}, not {want}"


def test_ppo_keys_are_ppo_arguments():
    assert PPO_KEYS <= ppo_signature_keys()


def test_ppo_keys_are_every_ppo_argument_a_config_sets():
    """Each keyword PPO takes is checked by a rule, but those a config does not set (the
    env, the policy and its ``policy_kwargs`` block, the run's seed, device and logging)."""
    not_config = {"self", "policy", "env", "policy_kwargs", "seed", "device", "verbose", "tensorboard_log",
                  "_init_setup_model", "rollout_buffer_class", "rollout_buffer_kwargs"}
    assert PPO_KEYS == ppo_signature_keys() - not_config


def set_key(key, value):
    """An edit of the smoke config: ``key`` (``a.b`` inside the env block, ``/a.b`` at the top) := value."""

    def edit(raw, block):
        where, path = (raw, key[1:]) if key.startswith("/") else (block, key)
        *parents, last = path.split(".")
        for name in parents:
            where = where.setdefault(name, {})
        where[last] = value

    return edit


BAD_VALUES = [
    # (edit, what the message must name)
    (lambda raw, b: b.update(learning_rat=1e-3), "learning_rat"),
    (lambda raw, b: b.pop("n_timesteps"), "n_timesteps"),
    (lambda raw, b: b.update(env_wrapper=["meso_gym.nowhere.Wrapper"]), "env_wrapper"),
    (lambda raw, b: b.update(env_wrapper=[{"meso_gym.action_frames.GoalFrameAction": {"scale": 1}}]),
     "env_wrapper"),
    (lambda raw, b: b.update(env_kwargs={"uncertainty": "8x"}), "env_kwargs"),
    (lambda raw, b: b.update(normalize={"norm_ob": True}), "norm_ob"),
    (lambda raw, b: raw.update(evaluation={"episode": 3}), "evaluation.episode"),
    (lambda raw, b: raw.update(evaluation=[5]), "evaluation"),
    (set_key("/checkpoint.freq", -1), "checkpoint.freq"),
    (set_key("/torch_threads", 0), "torch_threads"),
    (set_key("n_timesteps", "2e3"), r"n_timesteps.*did you mean 2000\?"),
    (set_key("n_timesteps", 0), "n_timesteps"),
    (set_key("n_envs", 0), "n_envs"),
    (set_key("seed", -1), "seed"),
    (set_key("policy", "CnnPolicy"), "policy"),
    (set_key("learning_rate", "fast"), "learning_rate"),
    (set_key("learning_rate", 0.0), "learning_rate"),
    (set_key("learning_rate", "3e-4"), r"learning_rate.*did you mean 0.0003\?"),
    (set_key("learning_rate", "lin_-1"), "learning_rate"),
    (set_key("n_steps", 0), "n_steps"),
    (set_key("n_steps", 2.5), "n_steps"),
    (set_key("batch_size", 10_000), "batch_size"),
    (set_key("batch_size", 1), "batch_size"),
    (set_key("n_epochs", True), "n_epochs"),
    (set_key("gamma", 1.5), "gamma"),
    (set_key("gamma", True), "gamma"),
    (set_key("gae_lambda", -0.1), "gae_lambda"),
    (set_key("clip_range", 0.0), "clip_range"),
    (set_key("clip_range", "lin_x"), "clip_range"),
    (set_key("clip_range_vf", -1.0), "clip_range_vf"),
    (set_key("normalize_advantage", "true"), "normalize_advantage"),
    (set_key("ent_coef", -0.01), "ent_coef"),
    (set_key("vf_coef", "half"), "vf_coef"),
    (set_key("max_grad_norm", 0.0), "max_grad_norm"),
    (set_key("max_grad_norm", math.inf), "max_grad_norm"),
    (set_key("use_sde", "yes"), "use_sde"),
    (set_key("sde_sample_freq", -2), "sde_sample_freq"),
    (set_key("target_kl", "abc"), "target_kl"),
    (set_key("target_kl", 0.0), "target_kl"),
    (set_key("stats_window_size", 0), "stats_window_size"),
    (set_key("policy_kwargs.net_arch", [64, "x"]), "net_arch"),
    (set_key("policy_kwargs.net_arch", [64, True]), "net_arch"),
    (set_key("policy_kwargs.net_arch", {"pi": [8], "q": [8]}), "net_arch"),
    (set_key("policy_kwargs.activation_fn", "sigmoid"), "activation_fn"),
    (set_key("policy_kwargs.log_std_init", "a"), "log_std_init"),
    (set_key("policy_kwargs.ortho_init", "no"), "ortho_init"),
    (set_key("policy_kwargs.squash_output", True), "squash_output"),
    (set_key("policy_kwargs.features_extractor_class", "x"), "features_extractor_class"),
    (set_key("normalize.norm_obs", "yes"), "normalize.norm_obs"),
    (set_key("normalize.clip_obs", 0.0), "normalize.clip_obs"),
    (set_key("normalize.gamma", 2.0), "normalize.gamma"),
    (lambda raw, b: b.update(use_sde=True, env_wrapper=["meso_gym.wrappers.MultiDiscreteAction"]), "use_sde"),
]


@pytest.mark.parametrize("edit, key", BAD_VALUES)
def test_a_bad_config_names_its_key_and_makes_no_run_folder(edit, key, tmp_path):
    raw = smoke_raw()
    edit(raw, env_block(raw))
    with pytest.raises(ValueError, match=key):
        load_config(raw)
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=key):
        train(raw, out_dir=out, progress=False)
    assert not out.exists()


def test_a_bad_config_file_is_named_and_yaml_exponents_get_a_hint(tmp_path):
    """PyYAML (YAML 1.1) reads ``2e3`` as the string '2e3': the message says what was meant."""
    text = SMOKE.read_text().replace("n_timesteps: 2048", "n_timesteps: 2e3")
    assert text != SMOKE.read_text()
    path = tmp_path / "typo.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"typo\.yaml.*n_timesteps.*did you mean 2000\?"):
        load_config(path)
    path.write_text(SMOKE.read_text().replace("n_timesteps: 2048", "n_timesteps: 2.0e+3"))
    assert load_config(path).n_timesteps == 2000


def test_every_ppo_value_a_config_allows_builds_ppo(tmp_path):
    """The other side of the checks: the edge values they let through are ones PPO takes
    (schedules, nulls, gSDE on the Box action), and train would not fail on them later."""
    from stable_baselines3 import PPO

    from agents.training import ppo_kwargs

    raw = smoke_raw()
    env_block(raw).update(learning_rate="lin_1e-3", clip_range="lin_0.2", clip_range_vf=None, target_kl=None,
                          gae_lambda=0.0, ent_coef=0.0, use_sde=True, sde_sample_freq=-1, n_epochs=1.0,
                          policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}, "squash_output": True,
                                         "activation_fn": "relu", "log_std_init": -1})
    cfg = load_config(raw)
    kwargs = ppo_kwargs(cfg)
    assert callable(kwargs["learning_rate"]) and kwargs["learning_rate"](0.5) == pytest.approx(5e-4)
    venv = make_vec_env(cfg, 0)
    model = PPO("MlpPolicy", venv, device="cpu", **kwargs)
    assert model.use_sde and model.clip_range_vf is None
    venv.close()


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


def test_a_config_files_error_names_the_file_the_key_and_the_valid_keys(tmp_path):
    for old, new, message in [
        ("learning_rate:", "learning_rat:", r"config file '.*typo\.yaml': config key "
         r"'meso_gym/PegInHole-v1\.learning_rat': is unknown .*valid keys are \[.*'learning_rate'"),
        ("n_envs: 2", "n_envs: two", r"typo\.yaml.*'meso_gym/PegInHole-v1\.n_envs': must be a positive "
         r"integer, got 'two'"),
        ("gamma: 0.95", "gamma: 1.5", r"typo\.yaml.*'meso_gym/PegInHole-v1\.gamma': must be a finite number "
         r"> 0\.0 and <= 1\.0, got 1\.5"),
        ("freq: 1024}\ncheckpoint", "frequency: 1024}\ncheckpoint",
         r"typo\.yaml.*'evaluation\.frequency': is unknown"),
    ]:
        text = SMOKE.read_text()
        assert old in text, old
        path = tmp_path / "typo.yaml"
        path.write_text(text.replace(old, new))
        with pytest.raises(ConfigError, match=message):
            load_config(path)


@pytest.mark.parametrize("schema", config.SCHEMAS, ids=lambda s: s.__name__)
def test_every_config_key_is_documented(schema):
    assert schema.__doc__ and all(doc.strip() for doc in field_docs(schema).values()), field_docs(schema)


def test_the_schemas_defaults_are_sb3s():
    """What the schemas document as defaults is what PPO, VecNormalize and the MLP policy
    take when a config leaves a key out."""
    import inspect

    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import VecNormalize

    for schema, target in ((config.PPOArgs, PPO), (config.Normalize, VecNormalize),
                           (config.PolicyKwargs, ActorCriticPolicy)):
        sb3 = inspect.signature(target.__init__).parameters
        for f in dataclasses.fields(schema):
            if f.name != "activation_fn":  # by name here (None: SB3's tanh)
                assert f.default == sb3[f.name].default, (schema.__name__, f.name)


def test_agents_and_configs_do_not_import_the_trainer():
    """The agents read run folders with agents.config and agents.run_files only (a module of
    agents/training/ would load the trainer, its package)."""
    for name in ("ppo_agent", "run_files", "config", "tuning/config"):
        imported = set()
        for node in ast.walk(ast.parse((ROOT / "agents" / f"{name}.py").read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom):
                imported |= {node.module} | {f"{node.module}.{alias.name}" for alias in node.names}
        assert not {m for m in imported if m == "agents.training" or m.startswith("agents.training.")}, name


def test_the_old_names_stay_importable_from_the_trainer():
    from agents import training

    for name in ("TrainConfig", "load_config", "make_env", "load_normalizer", "read_normalizer",
                 "convert_normalizer", "NORMALIZER_FIELDS", "RUN_FILES", "PPO_KEYS", "ppo_kwargs"):
        assert hasattr(training, name), name
    assert training.load_config is config.load_config and training.make_env is run_files.make_env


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
@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """One finished run of the smoke config (2 envs × 256 steps per update, 4 updates);
    the tests that read it must not change it (copy it first)."""
    out = tmp_path_factory.mktemp("smoke") / "run"
    return out, train(SMOKE, out_dir=out, progress=False)


def test_training_run_writes_its_folder_and_a_loadable_agent(smoke_run):
    out, summary = smoke_run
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


def test_train_scalars_are_logged_once_per_update_at_its_step(smoke_run):
    """Every ``train/*`` tag has one event per PPO update, at ``n_envs × n_steps × k``
    (read from the event files themselves: :func:`read_scalars` keeps one value a step)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out, _ = smoke_run
    steps: dict[str, list[int]] = {}
    for events in sorted((out / "tb").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            steps.setdefault(tag, []).extend(int(e.step) for e in acc.Scalars(tag))
    hp = load_config(SMOKE).hyperparams
    per_update = hp["n_envs"] * hp["n_steps"]
    updates = [per_update * k for k in range(1, hp["n_timesteps"] // per_update + 1)]
    train_tags = [tag for tag in steps if tag.startswith("train/")]
    assert {"train/loss", "train/approx_kl", "train/learning_rate"} <= set(train_tags)
    for tag in train_tags:
        assert sorted(steps[tag]) == updates, tag
    assert sorted(steps["eval/success_rate"]) == [0, 1024, 2048]


def test_a_runs_normalizer_is_sb3s_own_vecnormalize_save(smoke_run):
    from stable_baselines3.common.vec_env import VecNormalize

    out, _ = smoke_run
    cfg = load_config(out / "config.yaml")
    # the best model may be the one at step 0, whose normalizer has seen the first reset only
    for name, seen in (("vecnormalize.pkl", 2048), ("checkpoints/vecnormalize.pkl", 2048),
                       ("best_vecnormalize.pkl", 1)):
        venv = make_vec_env(cfg, seed=0)
        loaded = VecNormalize.load(str(out / name), venv.venv)
        assert loaded.norm_obs and not loaded.norm_reward and loaded.obs_rms.count > seen, name
        obs = np.random.default_rng(0).normal(size=(7, loaded.observation_space.shape[0])).astype(np.float32)
        loaded.training = False
        assert np.array_equal(load_normalizer(out / name)(obs), loaded.normalize_obs(obs)), name
        venv.close()


def test_an_older_runs_normalizer_dict_converts_and_acts_identically(smoke_run, tmp_path):
    """:func:`convert_normalizer` turns the dict older runs saved into SB3's save: the same
    statistics bit for bit, the same normalized observations and agent actions."""
    from stable_baselines3.common.vec_env import VecNormalize

    run = tmp_path / "run"
    shutil.copytree(smoke_run[0], run)
    state = read_normalizer(run / "best_vecnormalize.pkl")
    (run / "best_vecnormalize.pkl").write_bytes(pickle.dumps(dict(state)))  # the older format
    env = gym.make(ENV_ID, **load_config(SMOKE).env_kwargs)
    observations = [env.reset(seed=s)[0] for s in range(20)]
    old_agent = PPOAgent(run)
    before = [old_agent.predict(o, deterministic=True)[0] for o in observations]
    norm_before = load_normalizer(run / "best_vecnormalize.pkl")(np.stack(observations))

    assert convert_normalizer(run / "best_vecnormalize.pkl", run / "config.yaml")
    assert not convert_normalizer(run / "best_vecnormalize.pkl", run / "config.yaml")  # already
    venv = make_vec_env(load_config(run / "config.yaml"), seed=0)
    loaded = VecNormalize.load(str(run / "best_vecnormalize.pkl"), venv.venv)
    for key in ("obs_rms", "ret_rms"):
        a, b = state[key], getattr(loaded, key)
        assert a.mean.tobytes() == b.mean.tobytes() and a.var.tobytes() == b.var.tobytes()
        assert a.count == b.count
    assert np.array_equal(load_normalizer(run / "best_vecnormalize.pkl")(np.stack(observations)), norm_before)
    new_agent = PPOAgent(run)
    after = [new_agent.predict(o, deterministic=True)[0] for o in observations]
    for a, b in zip(before, after, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    venv.close()
    with pytest.raises(ValueError, match="neither a VecNormalize save"):
        (run / "junk.pkl").write_bytes(pickle.dumps({"mean": 0}))
        read_normalizer(run / "junk.pkl")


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
    count_at_checkpoint = read_normalizer(out / "checkpoints" / "vecnormalize.pkl")["obs_rms"].count
    with pytest.raises(FileExistsError):
        train(SMOKE, out_dir=out, progress=False)
    summary = train(SMOKE, out_dir=out, resume=True, progress=False)
    assert summary["timesteps"] == 2048
    evals = [json.loads(line)["timesteps"] for line in (out / "evaluations.jsonl").read_text().splitlines()]
    assert evals == [0, 1024, 2048]
    # the normalizer went on from the checkpoint's statistics instead of starting again
    final_count = read_normalizer(out / "vecnormalize.pkl")["obs_rms"].count
    assert final_count >= count_at_checkpoint + 1024


def test_resume_before_the_first_checkpoint_starts_afresh(tmp_path):
    """A run stopped before its first checkpoint is neither refused by --resume nor left
    half-written: it starts again in its folder, from its own config.yaml and seed."""
    out = tmp_path / "run"

    def stop_at_0(t, metrics):
        raise Interrupt

    with pytest.raises(Interrupt):
        train(SMOKE, out_dir=out, seed=4, progress=False, on_eval=stop_at_0)
    assert (out / "evaluations.jsonl").is_file() and not (out / "checkpoints").exists()
    with pytest.raises(FileExistsError, match="not empty"):
        train(SMOKE, out_dir=out, progress=False)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt"):
        train(SMOKE, out_dir=out, resume=True, progress=False)
    assert (out / "evaluations.jsonl").is_file()  # nothing was cleared
    (out / "notes.txt").unlink()
    summary = train(SMOKE, out_dir=out, resume=True, n_timesteps=1024, progress=False)
    assert summary["timesteps"] == 1024 and summary["seed"] == 4
    evals = [json.loads(line)["timesteps"] for line in (out / "evaluations.jsonl").read_text().splitlines()]
    assert evals == [0, 1024]  # the stale evaluation at 0 is gone
    # a folder that does not exist yet is a run not started: --resume starts it
    summary = train(SMOKE, out_dir=tmp_path / "new", resume=True, n_timesteps=512, progress=False)
    assert summary["timesteps"] == 512


def test_a_signal_during_a_checkpoint_lands_after_it():
    from agents.signals import signals_deferred

    def raise_interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, raise_interrupt)
    written = []
    try:
        with pytest.raises(KeyboardInterrupt):
            with signals_deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                written.append("state.json")
        assert written == ["state.json"]
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_a_stop_that_a_finalizer_swallowed_still_stops_the_run(tmp_path, monkeypatch):
    """Python drops an exception raised in a ``__del__`` (it prints "Exception ignored");
    a Ctrl-C whose handler ran there must still stop the run, at its next env step."""

    class Finalized:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, inside the finalizer

    steps = []
    on_step = agents.training._Run.on_step

    def on_step_with_a_finalizer(self, local_vars):
        steps.append(1)
        if len(steps) == 20:
            Finalized()  # dropped at once: its KeyboardInterrupt goes nowhere
        on_step(self, local_vars)

    monkeypatch.setattr(agents.training._Run, "on_step", on_step_with_a_finalizer)
    dropped = []
    monkeypatch.setattr(sys, "unraisablehook", lambda unraisable: dropped.append(unraisable.exc_type))
    previous = signal.signal(signal.SIGINT, stop_run)
    try:
        with pytest.raises(KeyboardInterrupt):
            train(SMOKE, out_dir=tmp_path / "run", n_timesteps=4096, progress=False)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert dropped == [KeyboardInterrupt]  # the finalizer's interrupt went nowhere ...
    assert len(steps) == 20  # ... and the next step's callback stopped the run


# ---- scripts/train.py ------------------------------------------------------------------------
def test_train_help_describes_each_option(capsys):
    script = load_script("train", "train")
    with pytest.raises(SystemExit):
        script.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    docs = script.field_docs(script.Args)
    for name in ("config", "seed", "out", "resume", "n_timesteps", "no_progress"):
        flag = name if name == "config" else "--" + name.replace("_", "-")
        assert f" {flag} " in text and docs[name] in text, name


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_train_script_stops_on_sigterm_and_on_sigint_ignored_by_its_shell(signum, tmp_path):
    """A background run (``cmd &`` in a script inherits SIGINT ignored) still stops on
    ``kill -INT``, and ``kill -TERM`` stops it as Ctrl-C does: exit 130, the resume command
    printed, the folder resumable."""
    out = tmp_path / "run"
    cmd = [sys.executable, "scripts/train.py", str(SMOKE), "--out", str(out), "--no-progress",
           "--n-timesteps", "100000000"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        deadline = time.monotonic() + 180
        while not (out / "checkpoints" / "state.json").is_file():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run wrote no checkpoint in 180 s"
            time.sleep(0.2)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert f"--out {out} --resume" in err
    if signum == signal.SIGTERM:
        state = json.loads((out / "checkpoints" / "state.json").read_text())
        done = state["num_timesteps"]
        summary = train(SMOKE, out_dir=out, resume=True, n_timesteps=done + 512, progress=False)
        assert summary["timesteps"] == done + 512


def test_train_all_resumes_every_started_run(tmp_path, monkeypatch):
    script = load_script("train_all", "train_all")
    monkeypatch.setattr(script, "MODELS", tmp_path)
    assert "--resume" not in script.command("smoke", 0)
    (tmp_path / "smoke" / "seed0").mkdir(parents=True)
    assert "--resume" not in script.command("smoke", 0)  # empty: a plain start
    (tmp_path / "smoke" / "seed0" / "config.yaml").write_text("{}")
    assert script.command("smoke", 0)[-1] == "--resume"  # stopped before its first checkpoint
    (tmp_path / "smoke" / "seed0" / "summary.json").write_text("{}")
    assert script.command("smoke", 0) is None


def test_train_all_shares_the_cores_among_the_runs_numba_threads(monkeypatch):
    script = load_script("train_all", "train_all")
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    assert script.child_env(2, cores=2)["NUMBA_NUM_THREADS"] == "1"
    assert script.child_env(1, cores=2)["NUMBA_NUM_THREADS"] == "2"
    assert script.child_env(3, cores=2)["NUMBA_NUM_THREADS"] == "1"
    monkeypatch.setenv("NUMBA_NUM_THREADS", "4")
    assert script.child_env(2, cores=2)["NUMBA_NUM_THREADS"] == "4"  # the caller's choice stands


def test_train_all_v2_campaign_names_the_v2_configs(tmp_path, monkeypatch):
    script = load_script("train_all", "train_all")
    monkeypatch.setattr(script, "PATTERN", script.CAMPAIGNS["v2"][0])
    monkeypatch.setattr(script, "MODELS", tmp_path)
    assert script.parse_runs("paper:0-1") == [("paper", 0), ("paper", 1)]
    assert "configs/ppo/paper-v2.yaml" in script.command("paper", 0)
    with pytest.raises(ValueError, match="smoke-v2.yaml"):
        script.parse_runs("smoke:0")


def test_train_all_hybrid_campaign_names_the_hybrid_configs(tmp_path, monkeypatch):
    script = load_script("train_all", "train_all")
    monkeypatch.setattr(script, "PATTERN", script.CAMPAIGNS["hybrid"][0])
    monkeypatch.setattr(script, "MODELS", tmp_path)
    assert script.parse_runs("4x:0") == [("4x", 0)]
    assert "configs/ppo/hybrid-4x.yaml" in script.command("4x", 0)
    with pytest.raises(ValueError, match="hybrid-smoke.yaml"):
        script.parse_runs("smoke:0")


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


def test_committed_normalizers_are_vecnormalize_saves_that_normalize_as_before():
    """Every committed ``*vecnormalize.pkl`` loads with SB3's ``VecNormalize.load`` (they
    were converted from the older dict by scripts/convert_vecnormalize.py, which checked
    the statistics bit for bit and the agents' actions), and normalizes as our reader does."""
    from stable_baselines3.common.vec_env import VecNormalize

    files = sorted((ROOT / "models" / "ppo").glob("*/seed*/*vecnormalize.pkl"))
    assert len(files) >= 2 * 14
    venv = make_vec_env(load_config(ROOT / "configs" / "ppo" / "paper.yaml"), seed=0)
    obs = np.random.default_rng(0).uniform(-1, 1, (50, venv.observation_space.shape[0])).astype(np.float32)
    for path in files:
        loaded = VecNormalize.load(str(path), venv.venv)
        loaded.training = False
        assert loaded.norm_obs and loaded.obs_rms.count > 1000, path
        assert np.array_equal(loaded.normalize_obs(obs), load_normalizer(path)(obs)), path
    venv.close()


def test_best_seed_is_chosen_by_the_training_time_evaluation_only(tmp_path):
    """scripts/evaluate_ppo.py picks ``ppo:<set>`` from the runs' own held-out evaluation
    (success rate, then mean return), never from its test episodes."""
    module = load_script("evaluate_ppo", "evaluate_ppo")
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
    for _, d1, i1, i2 in lockstep(ours, ref, 25, lambda: rng.uniform(-1, 1, (n, 5)).astype(np.float32)):
        assert [i["is_success"] for i in i1] == [i["is_success"] for i in i2]
        ends += int(d1.sum())
    assert ends > 0
    stacked = [{"meso_gym.wrappers.FlatBoxAction": {}}, "gymnasium.wrappers.RecordEpisodeStatistics"]
    assert batched_vec_env(cfg.env_id, cfg.env_kwargs, stacked, 2) is None


# ---- fine-tuning from a run (init_from) and a separate evaluation env ------------------------
def test_init_from_starts_from_the_runs_weights_and_statistics(smoke_run, tmp_path):
    import torch
    from stable_baselines3 import PPO

    from agents.training import _start_from, make_vec_env, ppo_kwargs, read_normalizer

    src, _ = smoke_run
    raw = smoke_raw()
    raw["init_from"] = str(src)
    cfg = load_config(raw)
    assert cfg.init_from == str(src)
    venv = make_vec_env(cfg, 0)
    model = PPO("MlpPolicy", venv, seed=5, device="cpu", verbose=0, **ppo_kwargs(cfg))
    fresh = {k: v.clone() for k, v in model.policy.state_dict().items()}
    _start_from(model, venv, src)
    want = PPO.load(src / "best_model.zip", device="cpu").policy.state_dict()
    got = model.policy.state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)
    assert not all(torch.equal(fresh[k], want[k]) for k in want)  # the load changed something
    saved = read_normalizer(src / "best_vecnormalize.pkl")["obs_rms"]
    assert np.array_equal(venv.obs_rms.mean, saved.mean) and np.array_equal(venv.obs_rms.var, saved.var)
    venv.close()
    with pytest.raises(FileNotFoundError, match="init_from: no best_model.zip"):
        _start_from(model, venv, tmp_path)


def test_a_fine_tuning_run_records_where_it_started(smoke_run, tmp_path):
    src, _ = smoke_run
    raw = smoke_raw()
    raw["init_from"] = str(src.parent / "{seed}")
    (src.parent / "0").symlink_to(src)  # the run of seed 0, named by the seed
    summary = train(raw, out_dir=tmp_path / "tuned", n_timesteps=512, progress=False)
    assert summary["timesteps"] == 512
    assert yaml.safe_load((tmp_path / "tuned" / "config.yaml").read_text())["init_from"] == raw["init_from"]


@pytest.mark.parametrize("value, message", [
    (3, "must be a run folder's path"), ("", "must be a run folder's path"),
    ("runs/{sed}", "only {seed} may be filled in"),
])
def test_bad_init_from_is_a_clear_error(value, message):
    raw = smoke_raw()
    raw["init_from"] = value
    with pytest.raises(ValueError, match=message):
        load_config(raw)


def test_the_evaluation_env_takes_its_own_keywords(tmp_path):
    raw = smoke_raw()
    raw["evaluation"] = {**raw["evaluation"], "env_kwargs": {"init": "wide"}}
    cfg = load_config(raw)
    assert cfg.eval_env_kwargs == {**cfg.env_kwargs, "init": "wide"} and cfg.env_kwargs["init"] == "paper"
    raw["evaluation"]["env_kwargs"] = {"init": "nowhere"}
    with pytest.raises(ValueError, match="'evaluation.env_kwargs'.*refuses"):
        load_config(raw)
    raw["evaluation"]["env_kwargs"] = ["init"]
    with pytest.raises(ValueError, match="must be a mapping of env keywords"):
        load_config(raw)


def test_training_runs_the_push_step_on_the_configs_numba_threads(tmp_path, monkeypatch):
    """The batched push step runs serially by default (``numba_threads: 1``), and the
    process's own numba thread count is back after the run."""
    import numba

    import meso_gym.envs.batched as batched

    seen = []
    original = batched.use_threads

    def spy(n, *args, **kwargs):
        seen.append(numba.get_num_threads())
        return original(n, *args, **kwargs)

    monkeypatch.setattr(batched, "use_threads", spy)
    before = numba.get_num_threads()
    train(SMOKE, out_dir=tmp_path / "run", n_timesteps=512, progress=False)
    assert seen and set(seen) == {1}
    assert numba.get_num_threads() == before
    assert load_config(SMOKE).numba_threads == 1


def test_an_interrupt_wrapped_by_compiled_code_stops_training_as_a_ctrl_c():
    """numba hands an interrupt that lands in one of its calls on as a ``SystemError``
    with the ``KeyboardInterrupt`` behind it: ``_learn`` raises the interrupt itself (the
    clean stop), not the ``SystemError`` (a crash)."""
    import agents.training as tr

    class Model:
        num_timesteps = 0

        def learn(self, **_):
            try:
                raise KeyboardInterrupt("signal 2")
            except KeyboardInterrupt as exc:
                raise SystemError("returned a result with an exception set") from exc

    class Run:
        def close(self):
            pass

    cfg = type("Cfg", (), {"numba_threads": 1})()
    with pytest.raises(KeyboardInterrupt, match="signal 2"):
        tr._learn(Model(), Run(), cfg, 10, {"evaluations": []})
