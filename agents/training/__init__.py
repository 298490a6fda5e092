"""PPO training from RL Zoo-shaped configs: the run folder, resume, evaluation.

The config is :mod:`agents.config`'s (the YAML shape and its schema, every key
documented there): :func:`load_config` checks every key by type and range before
:func:`train` writes anything. :func:`train` writes a run folder (its files:
:mod:`agents.run_files`), and ``train(..., resume=True)`` continues a run from its last
checkpoint, or starts it afresh when it stopped before one.

Evaluation runs ``episodes`` single-env episodes on the fixed seeds
``seed_start + i`` with the deterministic policy and the normalizer frozen; those seeds
are far from the training seeds (``seed + i`` per sub-env) and from the benchmark's.

Beside the trainer, this package holds its learning curve (:mod:`agents.training.curves`)
and the training campaign on a Dask cluster (:mod:`agents.training.distributed`).
"""

from __future__ import annotations

import copy
import inspect
import json
import math
import os
import pickle
import shutil
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback

import meso_gym  # noqa: F401  (registers the env ids)
from agents.config import (  # noqa: F401  (the names scripts import from here)
    ENV_BLOCK_KEYS,
    PPO_KEYS,
    TOP_LEVEL_KEYS,
    TrainConfig,
    load_config,
    parse_schedule,
    policy_kwargs_from,
    ppo_arguments,
    read_yaml,
    wrapper_specs,
)
from agents.run_files import (  # noqa: F401  (the names scripts import from here)
    NORMALIZER_FIELDS,
    RUN_FILES,
    load_normalizer,
    make_env,
    read_normalizer,
)
from agents.signals import clear_stop, reraise_interrupt, signals_deferred, stop_requested
from agents.training.curves import plot_learning_curve
from meso_gym.task import angle_error_pi_rad

__all__ = [
    "batched_vec_env", "make_vec_env", "evaluate_policy_episodes",
    "convert_normalizer", "ppo_kwargs", "train", "ppo_signature_keys"
]


# ---- environments ---------------------------------------------------------------------------
def batched_vec_env(env_id: str, env_kwargs: Mapping | None, env_wrapper, n_envs: int):
    """The batched :class:`~meso_gym.envs.vector.PegInHoleVecEnv` (every sub-env's push in
    one compiled call per step) that steps exactly as ``DummyVecEnv`` of ``n_envs``
    :func:`make_env` envs, or None when there is none: the env must be the peg-in-hole
    env with no time limit, wrapped by one action codec (:class:`meso_gym.wrappers.CodecAction`:
    ``FlatBoxAction``, ``MultiDiscreteAction``, ``GoalFrameAction``) and nothing else."""
    from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker

    from meso_gym.envs.peg_in_hole import PegInHoleEnv
    from meso_gym.envs.vector import PegInHoleVecEnv
    from meso_gym.wrappers import CodecAction

    spec = gym.spec(env_id)
    if spec.entry_point != "meso_gym.envs.peg_in_hole:PegInHoleEnv" or spec.max_episode_steps:
        return None
    probe = make_env(env_id, env_kwargs, env_wrapper)
    if not isinstance(probe, CodecAction):
        return None
    inner = probe.env
    while isinstance(inner, OrderEnforcing | PassiveEnvChecker):  # what gym.make adds
        inner = inner.env
    if type(inner) is not PegInHoleEnv:
        return None
    return PegInHoleVecEnv(num_envs=n_envs, action_format=probe.codec,
                           **{**spec.kwargs, **dict(env_kwargs or {})})


def make_vec_env(config: TrainConfig, seed: int):
    """``n_envs`` envs (seeded ``seed + i``): the batched VecEnv where one exists
    (:func:`batched_vec_env`: the same steps, faster), else a ``DummyVecEnv`` with
    ``VecMonitor``; ``VecNormalize`` on top when the config asks for it."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    hp = config.hyperparams

    def factory():
        return make_env(config.env_id, config.env_kwargs, hp.get("env_wrapper"))

    venv = batched_vec_env(config.env_id, config.env_kwargs, hp.get("env_wrapper"), config.n_envs)
    if venv is None:
        venv = VecMonitor(DummyVecEnv([factory] * config.n_envs), info_keywords=("is_success",))
    venv.seed(seed)
    normalize = hp.get("normalize", False)
    if normalize:
        kwargs = dict(normalize) if isinstance(normalize, Mapping) else {}
        kwargs.setdefault("gamma", hp.get("gamma", 0.99))
        venv = VecNormalize(venv, **kwargs)
    return venv


# ---- evaluation ------------------------------------------------------------------------------
def evaluate_policy_episodes(predict: Callable[[np.ndarray], np.ndarray], env: gym.Env, seeds) -> dict:
    """Run one episode per seed with ``predict(obs) -> action``; success, return, length,
    jams, field-of-view exits and final errors (µm, degrees)."""
    rows = []
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        ret, length, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(predict(obs))
            ret += float(reward)
            length += 1
            done = terminated or truncated
        pose = info["true_pose"]
        rows.append(
            {
                "seed": int(seed),
                "success": bool(info["is_success"]),
                "return": ret,
                "pushes": length,
                "jams": int(info["jams"]),
                "fov_exit": not info["in_view"],
                "position_error_um": float(math.hypot(pose[0], pose[1])),
                "angle_error_deg": math.degrees(angle_error_pi_rad(float(pose[2]))),
            }
        )
    n = len(rows)
    return {
        "episodes": n,
        "success_rate": sum(r["success"] for r in rows) / n,
        "mean_return": float(np.mean([r["return"] for r in rows])),
        "mean_length": float(np.mean([r["pushes"] for r in rows])),
        "jams_per_episode": float(np.mean([r["jams"] for r in rows])),
        "fov_exit_rate": sum(r["fov_exit"] for r in rows) / n,
        "median_position_error_um": float(np.median([r["position_error_um"] for r in rows])),
        "median_angle_error_deg": float(np.median([r["angle_error_deg"] for r in rows])),
        "rows": rows,
    }


def _policy_predict(model, obs_normalizer):
    def predict(obs):
        o = obs_normalizer(np.asarray(obs)[None]) if obs_normalizer is not None else np.asarray(obs)[None]
        action, _ = model.predict(o, deterministic=True)
        return action[0]

    return predict


# ---- the run ---------------------------------------------------------------------------------
def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _save_model(model, venv, model_path: Path, norm_path: Path) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    with signals_deferred():  # a Ctrl-C or SIGTERM lands after the pair is written
        tmp = model_path.with_name(model_path.stem + ".tmp.zip")
        model.save(tmp)
        os.replace(tmp, model_path)
        if isinstance(venv, VecNormalize):
            tmp = norm_path.with_name(norm_path.name + ".tmp")
            venv.save(tmp)
            os.replace(tmp, norm_path)


def convert_normalizer(path: str | os.PathLike, config) -> bool:
    """Rewrite an older run's normalizer dict at ``path`` as SB3's own ``VecNormalize``
    save (loadable by ``VecNormalize.load(path, venv)``), the statistics unchanged bit for
    bit; ``config`` is the run's (its ``config.yaml``), which gives the observation space.

    :returns: whether the file was rewritten (False: it already was a ``VecNormalize`` save).
    """
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    with open(path, "rb") as fh:
        if isinstance(pickle.load(fh), VecNormalize):
            return False
    state = read_normalizer(path)
    cfg = load_config(config)
    venv = make_vec_env(cfg, cfg.seed)
    if not isinstance(venv, VecNormalize):
        raise ValueError(f"{str(path)!r}: its run's config does not normalize (no 'normalize' key)")
    for key, value in state.items():
        setattr(venv, key, copy.deepcopy(value))
    tmp = path.with_name(path.name + ".tmp")
    venv.save(tmp)
    os.replace(tmp, path)
    venv.close()
    return True


class _RunCallback(BaseCallback):
    """Hooks :class:`_Run` into SB3's training loop."""

    def __init__(self, run: _Run):
        super().__init__()
        self.run = run

    def _on_training_start(self) -> None:
        self.run.on_start(self.model)

    def _on_rollout_start(self) -> None:
        self.run.on_update_done(self.model)

    def _on_training_end(self) -> None:
        self.logger.dump(self.model.num_timesteps)  # the last update's train/*

    def _on_step(self) -> bool:
        if stop_requested():  # a stop whose KeyboardInterrupt a finalizer swallowed
            raise KeyboardInterrupt
        self.run.on_step(self.locals)
        return True

    def _on_rollout_end(self) -> None:
        self.run.on_rollout_end(self.logger)


class _Run:
    def __init__(self, config: TrainConfig, out: Path, total: int, on_eval, progress: bool, state: dict):
        self.config, self.out, self.total = config, out, total
        self.on_eval, self.progress = on_eval, progress
        self.state = state  # next_eval, next_checkpoint, best_success_rate, best_return, evaluations
        self.eval_env = make_env(config.env_id, config.eval_env_kwargs, config.hyperparams.get("env_wrapper"))
        ev = config.evaluation
        self.eval_seeds = [ev["seed_start"] + i for i in range(ev["episodes"])]
        self.bar = None
        self.jams = self.pushes = self.exits = self.episodes = 0

    def on_start(self, model) -> None:
        if self.progress:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total, initial=model.num_timesteps, unit="step", desc="PPO", dynamic_ncols=True
            )

    def on_step(self, loc: Mapping) -> None:
        infos = loc["infos"]
        for info, done in zip(infos, loc["dones"], strict=True):
            self.pushes += 1
            self.jams += int(bool(info.get("jammed", False)))
            if done:
                self.episodes += 1
                self.exits += int(not info.get("in_view", True))
        if self.bar is not None:
            self.bar.update(len(infos))

    def on_rollout_end(self, logger) -> None:
        if self.pushes:
            logger.record("rollout/jam_rate", self.jams / self.pushes)
        if self.episodes:
            logger.record("rollout/fov_exit_rate", self.exits / self.episodes)
        self.jams = self.pushes = self.exits = self.episodes = 0

    def on_update_done(self, model) -> None:
        """After each update (at the next rollout's start): write its ``train/*`` at this
        step, evaluate and checkpoint when due.

        SB3 records ``train/*`` after its per-rollout dump, so without this dump they would
        wait for the next rollout's (one update late) or an evaluation's (two updates at once).
        """
        t = model.num_timesteps
        metrics = None
        if t >= self.state["next_eval"]:
            metrics = self.evaluate(model, notify=False)  # dumps train/* with eval/*
            self.state["next_eval"] = t + self.config.evaluation["freq"]
        else:
            model.logger.dump(t)
        if t >= self.state["next_checkpoint"]:
            self.state["next_checkpoint"] = t + self.config.checkpoint["freq"]
            self.checkpoint(model)
        self._report()
        if metrics is not None:  # after the checkpoint, so a stop here loses nothing
            self.notify(t, metrics)

    def notify(self, t: int, metrics: dict) -> None:
        if self.on_eval is not None:
            self.on_eval(
                t,
                {
                    "success_rate": metrics["success_rate"],
                    "mean_return": metrics["mean_return"],
                    "mean_length": metrics["mean_length"],
                },
            )

    def evaluate(self, model, notify: bool = True) -> dict:
        from stable_baselines3.common.vec_env import VecNormalize

        venv = model.get_env()
        normalizer = None
        if isinstance(venv, VecNormalize) and venv.norm_obs:
            normalizer = venv.normalize_obs
        metrics = evaluate_policy_episodes(_policy_predict(model, normalizer), self.eval_env, self.eval_seeds)
        rows = metrics.pop("rows")
        t = int(model.num_timesteps)
        for key, value in metrics.items():
            model.logger.record(f"eval/{key}", value)
        model.logger.dump(t)
        entry = {"timesteps": t, "wall_s": self.state["wall_s"] + time.time() - self.state["t0"], **metrics}
        self.state["evaluations"].append(entry)
        with open(self.out / "evaluations.jsonl", "a") as fh:
            fh.write(json.dumps(entry) + "\n")
        key = (metrics["success_rate"], metrics["mean_return"])
        if key > (self.state["best_success_rate"], self.state["best_return"]):
            self.state["best_success_rate"], self.state["best_return"] = key
            self.state["best_timesteps"] = t
            _save_model(model, venv, self.out / "best_model.zip", self.out / "best_vecnormalize.pkl")
            (self.out / "best_episodes.json").write_text(json.dumps(rows))
        if notify:
            self.notify(t, metrics)
        return metrics

    def checkpoint(self, model) -> None:
        ck = self.out / "checkpoints"
        ck.mkdir(exist_ok=True)
        state = {
            **self.state,
            "num_timesteps": int(model.num_timesteps),
            "wall_s": self.state["wall_s"] + time.time() - self.state["t0"],
        }
        state.pop("t0")
        with signals_deferred():  # the model, its normalizer and the state of one moment
            _save_model(model, model.get_env(), ck / "model.zip", ck / "vecnormalize.pkl")
            _atomic_write(ck / "state.json", json.dumps(state).encode())

    def _report(self) -> None:
        if self.bar is not None and self.state["evaluations"]:
            last = self.state["evaluations"][-1]
            self.bar.set_postfix(
                success=f"{last['success_rate']:.2f}", best=f"{self.state['best_success_rate']:.2f}"
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.eval_env.close()


def ppo_kwargs(config: TrainConfig) -> dict:
    """PPO's keyword arguments from a config: its PPO keys, schedules parsed, the policy's
    arguments resolved (:func:`agents.config.policy_kwargs_from`)."""
    hp = config.hyperparams
    kwargs = ppo_arguments(hp)
    kwargs["policy_kwargs"] = policy_kwargs_from(hp.get("policy_kwargs"))
    return kwargs


def _start_from(model, venv, run_dir: Path) -> None:
    """Load ``run_dir``'s best model weights into ``model`` and its observation (and return)
    statistics into ``venv`` when it normalizes: the start of a fine-tuning run."""
    from stable_baselines3.common.vec_env import VecNormalize

    model_path, norm_path = run_dir / "best_model.zip", run_dir / "best_vecnormalize.pkl"
    if not model_path.is_file():
        raise FileNotFoundError(f"init_from: no {model_path.name} in {str(run_dir)!r}")
    try:
        model.set_parameters(str(model_path), exact_match=True, device="cpu")
    except Exception as exc:  # noqa: BLE001  (shapes or keys that do not match: the config's error)
        raise ValueError(f"init_from: {str(model_path)!r} does not fit this config's policy: {exc}") from exc
    if isinstance(venv, VecNormalize):
        if not norm_path.is_file():
            raise FileNotFoundError(f"init_from: no {norm_path.name} in {str(run_dir)!r}, and this "
                                    "config normalizes observations")
        saved = read_normalizer(norm_path)
        if saved["obs_rms"].mean.shape != venv.obs_rms.mean.shape:
            raise ValueError(f"init_from: {str(norm_path)!r} normalizes observations of shape "
                             f"{saved['obs_rms'].mean.shape}, this env's are {venv.obs_rms.mean.shape}")
        venv.obs_rms, venv.ret_rms = saved["obs_rms"], saved["ret_rms"]


def _checked_config(config, seed: int | None, n_timesteps: int | None) -> TrainConfig:
    """``config`` loaded, with the ``seed`` and ``n_timesteps`` overrides checked and applied."""
    cfg = load_config(config)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        cfg.hyperparams["seed"] = seed
    if n_timesteps is not None:
        if isinstance(n_timesteps, bool) or not isinstance(n_timesteps, int) or n_timesteps < 1:
            raise ValueError(f"n_timesteps must be a positive integer, got {n_timesteps!r}")
        cfg.hyperparams["n_timesteps"] = n_timesteps
    return cfg


def _resumed_config(cfg: TrainConfig, out: Path, resume: bool, n_timesteps: int | None) -> TrainConfig:
    """The config of a resumed run as it was started (its ``config.yaml``: its config and
    seed), to the same total unless ``n_timesteps`` overrides it; else ``cfg``."""
    if resume and (out / "config.yaml").is_file():
        saved = load_config(out / "config.yaml")
        if n_timesteps is not None:
            saved.hyperparams["n_timesteps"] = n_timesteps
        return saved
    return cfg


def _load_checkpoint(ck: Path, venv, seed: int):
    """``(model, state)`` of a run resumed from its ``checkpoints/`` folder ``ck``, the
    normalizer's statistics loaded into ``venv`` and the sub-envs seeded anew."""
    from stable_baselines3 import PPO

    state = json.loads((ck / "state.json").read_text())
    model = PPO.load(ck / "model.zip", env=venv, device="cpu")
    if (ck / "vecnormalize.pkl").is_file():
        saved_norm = read_normalizer(ck / "vecnormalize.pkl")
        venv.obs_rms, venv.ret_rms = saved_norm["obs_rms"], saved_norm["ret_rms"]
    # new episodes after the restart: seed the sub-envs apart from the first run's
    venv.seed(seed + 1_000_003 * (1 + state["num_timesteps"]))
    model.set_random_seed(seed + state["num_timesteps"])
    return model, state


def _new_model(cfg: TrainConfig, venv, seed: int):
    """``(model, state)`` of a run that starts afresh (from ``init_from``'s weights if set)."""
    from stable_baselines3 import PPO

    state = {"next_eval": 0, "next_checkpoint": cfg.checkpoint["freq"], "best_success_rate": -1.0,
             "best_return": -math.inf, "best_timesteps": 0, "evaluations": [], "wall_s": 0.0,
             "num_timesteps": 0}
    model = PPO(cfg.hyperparams.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu", verbose=0,
                **ppo_kwargs(cfg))
    if cfg.init_from is not None:
        _start_from(model, venv, Path(cfg.init_from.format(seed=seed)))
    return model, state


def _prepare_folder(out: Path, cfg: TrainConfig, stale: list[Path]) -> None:
    """Clear an unstarted run's ``stale`` files, create ``out`` and write its ``config.yaml``."""
    for path in stale:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(cfg.raw, sort_keys=False))


def _learn(model, run: _Run, cfg: TrainConfig, total: int, state: dict) -> None:
    """Train ``model`` to ``total`` steps with the config's numba threads (for this run
    only), then evaluate (unless the last evaluation is at the last step) and checkpoint."""
    numba_threads = numba.get_num_threads()  # the push step's, for this run only
    numba.set_num_threads(min(cfg.numba_threads, numba.config.NUMBA_NUM_THREADS))
    try:
        remaining = total - model.num_timesteps
        if remaining > 0:
            try:
                model.learn(total_timesteps=remaining, callback=_RunCallback(run),
                            reset_num_timesteps=False, progress_bar=False)
            except Exception as exc:  # an interrupt inside compiled code surfaces wrapped
                reraise_interrupt(exc)
                raise
        if not state["evaluations"] or state["evaluations"][-1]["timesteps"] != model.num_timesteps:
            run.evaluate(model)
        run.checkpoint(model)
    finally:
        numba.set_num_threads(numba_threads)
        run.close()


def _summary(cfg: TrainConfig, seed: int, model, total: int, state: dict, out: Path) -> dict:
    """What ``summary.json`` says of a finished run: its final and best evaluations."""
    final = state["evaluations"][-1]
    return {
        "config": cfg.raw,
        "seed": seed,
        "timesteps": int(model.num_timesteps),
        "n_timesteps": total,
        "wall_s": state["wall_s"] + time.time() - state["t0"],
        "success_rate": final["success_rate"],
        "mean_return": final["mean_return"],
        "final": final,
        "best_success_rate": state["best_success_rate"],
        "best_mean_return": state["best_return"],
        "best_timesteps": state["best_timesteps"],
        "evaluation": cfg.evaluation,
        "out_dir": str(out),
    }


def train(
    config,
    *,
    out_dir: str | os.PathLike,
    seed: int | None = None,
    resume: bool = False,
    n_timesteps: int | None = None,
    on_eval: Callable[[int, dict], None] | None = None,
    progress: bool = True,
) -> dict:
    """Train PPO from a config into ``out_dir`` (see the module docstring).

    :param config: a YAML path, mapping or :class:`TrainConfig`.
    :param out_dir: the run folder (created; must be empty unless ``resume``).
    :param seed: the training seed (default: the config's ``seed``).
    :param resume: continue the run in ``out_dir`` as it was started (its ``config.yaml``)
        to the same total steps: from ``checkpoints/``, or afresh when it stopped before
        its first checkpoint (its files are cleared; a folder holding anything else is refused).
    :param n_timesteps: override the config's ``n_timesteps`` (sweeps' budgets).
    :param on_eval: called as ``on_eval(timesteps, metrics)`` after each evaluation; an
        exception it raises stops training and propagates.
    :param progress: show a tqdm bar.
    :returns: the summary written to ``summary.json``.
    """
    import torch
    from stable_baselines3.common.logger import configure

    clear_stop()  # a stop asked of an earlier run in this process is not this one's
    cfg = _checked_config(config, seed, n_timesteps)
    out = Path(out_dir)
    ck = out / "checkpoints"
    from_checkpoint = resume and (ck / "state.json").is_file()
    cfg = _resumed_config(cfg, out, resume, n_timesteps)
    stale = [] if from_checkpoint else _unstarted_run_files(out, resume)
    seed = cfg.seed
    torch.set_num_threads(cfg.torch_threads)

    venv = make_vec_env(cfg, seed)
    model, state = _load_checkpoint(ck, venv, seed) if from_checkpoint else _new_model(cfg, venv, seed)
    # the folder is written only once the model stands, so a config PPO refuses leaves none
    _prepare_folder(out, cfg, stale)
    total = cfg.n_timesteps
    state["t0"] = time.time()
    model.set_logger(configure(str(out / "tb"), ["tensorboard"]))
    run = _Run(cfg, out, total, on_eval, progress, state)
    _learn(model, run, cfg, total, state)
    _save_model(model, venv, out / "model.zip", out / "vecnormalize.pkl")
    venv.close()
    summary = _summary(cfg, seed, model, total, state, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_learning_curve(out)
    return summary


def _unstarted_run_files(out: Path, resume: bool) -> list[Path]:
    """The files of a run folder that has no checkpoint, to clear before the run starts
    (afresh) in it: none for a missing or empty folder; ``FileExistsError`` for a folder
    holding files without ``resume``, or files a run does not write."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"run folder {str(out)!r} is a file")
    present = sorted(out.iterdir()) if out.exists() else []
    if present and not resume:
        raise FileExistsError(
            f"run folder {str(out)!r} is not empty; pass resume=True (--resume) to "
            "continue it, or choose another folder"
        )
    foreign = [p.name for p in present if p.name not in RUN_FILES]
    if foreign:
        raise FileExistsError(
            f"run folder {str(out)!r} has no checkpoint to resume from (checkpoints/state.json), "
            f"and it holds {foreign}, which a training run does not write; choose another folder"
        )
    return present


def ppo_signature_keys() -> set[str]:
    """PPO's constructor keywords (used by the tests to check :data:`PPO_KEYS`)."""
    from stable_baselines3 import PPO

    return set(inspect.signature(PPO.__init__).parameters)
