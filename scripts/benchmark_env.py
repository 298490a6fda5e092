"""Environment steps per second: the single env, the vector envs, batched pushes, PPO.

Writes ``results/benchmark_env.json`` and ``results/benchmark_env.md`` (with the command
that produced them). Targets: one env step costs no more than stable-baselines3's PPO
update costs per sample; batched pushes (:func:`meso_gym.physics.batch_simulator.simulate_pushes`)
reach 30,000/s with random actions and 10,000/s contact-rich at N = 256; the env takes
under 10 % of PPO's training wall time over the batched ``PegInHoleVecEnv``.

    .venv/bin/python scripts/benchmark_env.py                  # the committed results
    .venv/bin/python scripts/benchmark_env.py --smoke     # seconds after the compile, into /tmp

Every field of ``Args`` below is an option (``--num-envs 8``; tuples take several values:
``--batch-sizes 1 8``). The PPO timings over the vector envs take the longest (by default
rollouts of 2,048 samples over 7 vector-env kinds, each with two PPO settings, plus the
project's whole training run); these options make them small:

* ``--ppo-rollout N``: samples per PPO rollout in those timings (each kind's ``n_steps``
  is ``N // sub-envs``, at least 2); default 2048, SB3's ``n_steps``;
* ``--ppo-kinds K [K ...]``: which vector-env kinds are timed, of ``batched``,
  ``batched-ode``, ``batched-big``, ``batched-ode-big`` (``--ppo-big-envs`` sub-envs),
  ``goal-frame`` (the training set-up), ``dummy`` (``DummyVecEnv``), ``subproc``
  (``SubprocVecEnv``); default all of them;
* ``--train-steps 0``: no training run;
* ``--torch-threads 1``: one torch thread where the machine's would be used (on a busy
  machine, torch's threads wait on each other: 100 times slower updates);
* ``--smoke``: every size at its smallest (``SMOKE``: 16 steps, 2 sub-envs, one round,
  batch sizes 1 and 2, 64-sample rollouts over ``batched``, ``goal-frame`` and
  ``subproc``, no training run, one torch thread, the results in the temporary folder),
  for a first run that checks the script works; options given beside it win. Its figures
  are not benchmarks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper, VecMonitor
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.planner import PlannerAgent
from meso_gym.action_frames import GoalFrameCodec
from meso_gym.envs import ENV_ID
from meso_gym.envs.core import place_probes
from meso_gym.envs.vector import PegInHoleVecEnv
from meso_gym.physics.batch_simulator import modes_from_mask, simulate_pushes
from meso_gym.physics.simulator import simulate_push
from meso_gym.task import parse_action
from meso_gym.wrappers import FlatBoxAction

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Args:
    steps: int = 5000
    """env steps timed for each env kind"""
    num_envs: int = 8
    """sub-envs of the vector envs"""
    uncertainty: str = "paper"
    """uncertainty set"""
    ppo_n_steps: int = 2048
    """PPO rollout length (samples per update), SB3's default"""
    seed: int = 0
    """seed of the envs and actions"""
    rounds: int = 5
    """alternating rounds of the single-env and PPO-update timings (medians are reported:
    the two share a 2-core machine, and one round alone varies by ±15 %)"""
    batch_sizes: tuple[int, ...] = (1, 8, 64, 256, 1024)
    """batch sizes of the batched-push timing"""
    ppo_rounds: int = 6
    """PPO rollouts (of ``ppo_rollout`` samples each) timed per vector env kind and PPO
    setting (with 3, two runs of the training set-up's project row at 12c939e read 19 % and
    21 %)"""
    ppo_rollout: int = 2048
    """samples per PPO rollout over the vector envs (``n_steps`` = this // sub-envs), SB3's
    default ``n_steps``"""
    ppo_big_envs: int = 64
    """sub-envs of the larger batched VecEnv in the PPO timing"""
    train_steps: int = -1
    """timesteps of the project's own training run that is timed (``agents.training.train``
    with ``configs/ppo/paper.yaml``, as ``scripts/train.py`` runs it: VecNormalize,
    evaluations and checkpoints every 50,000 steps); -1: the config's ``n_timesteps``,
    0: skip"""
    pusht_python: str = ""
    """a Python with gym-pusht installed, to time its env.step in the same run ("": skip)"""
    out: str = "results/benchmark_env.json"
    """where the results go"""
    ppo_kinds: tuple[str, ...] = ("batched", "batched-ode", "batched-big", "batched-ode-big",
                                  "goal-frame", "dummy", "subproc")
    """vector-env kinds of the PPO timing (:func:`ppo_vecenv_kinds`)"""
    torch_threads: int = 0
    """torch threads of the PPO update timing and of SB3's default PPO over the vector envs
    (0: the machine's CPUs; the project's PPO takes its config's)"""
    smoke: bool = False
    """every size at its smallest (``SMOKE``), for a quick first run; given options win"""


SMOKE = {"steps": 16, "num_envs": 2, "rounds": 1, "batch_sizes": (1, 2), "ppo_n_steps": 64,
         "ppo_rounds": 1, "ppo_rollout": 64, "ppo_big_envs": 2, "train_steps": 0, "torch_threads": 1,
         "ppo_kinds": ("batched", "goal-frame", "subproc"),
         "out": str(Path(tempfile.gettempdir()) / "benchmark_env_smoke.json")}
"""What ``--smoke`` sets: seconds after the compile (a test runs it on an empty numba cache);
its results go to the temporary folder, not over the committed ones, unless ``--out`` says."""


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in fields(Args):
        flag = f"--{f.name.replace('_', '-')}"
        if isinstance(f.default, bool):
            parser.add_argument(flag, action="store_true")
        elif isinstance(f.default, tuple):
            parser.add_argument(flag, type=type(f.default[0]), nargs="+", default=f.default)
        else:
            parser.add_argument(flag, type=type(f.default), default=f.default)
    if parser.parse_args(argv).smoke:
        parser.set_defaults(**SMOKE)
    ns = vars(parser.parse_args(argv))
    unknown = sorted(set(ns["ppo_kinds"]) - set(Args.ppo_kinds))
    if unknown:
        parser.error(f"unknown --ppo-kinds {unknown}; choose from {list(Args.ppo_kinds)}")
    return Args(**{k: tuple(v) if isinstance(v, list) else v for k, v in ns.items()})


def time_single(args: Args, record_trajectory: bool = True) -> float:
    """Steps/s of ``gym.make`` (with its default wrappers) under random native actions;
    by default it keeps each push's trajectory (``info["trajectory"]``), without it the
    env steps on its own one-row arrays (:mod:`meso_gym.envs.batched`)."""
    env = gym.make(ENV_ID, uncertainty=args.uncertainty, record_trajectory=record_trajectory)
    env.action_space.seed(args.seed)
    actions = [env.action_space.sample() for _ in range(args.steps)]
    env.reset(seed=args.seed)
    start = time.perf_counter()
    for action in tqdm(actions, desc="single env", leave=False):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return args.steps / (time.perf_counter() - start)


def time_vector(args: Args) -> float:
    """Env steps/s (sub-env steps) of ``gym.make_vec``."""
    envs = gym.make_vec(ENV_ID, num_envs=args.num_envs, uncertainty=args.uncertainty)
    envs.action_space.seed(args.seed)
    n = max(args.steps // args.num_envs, 1)
    actions = [envs.action_space.sample() for _ in range(n)]
    envs.reset(seed=args.seed)
    start = time.perf_counter()
    for action in tqdm(actions, desc="gymnasium vector env", leave=False):
        envs.step(action)
    return n * args.num_envs / (time.perf_counter() - start)


def time_sb3_vecenv(args: Args) -> float:
    """Env steps/s of the stable-baselines3 ``VecEnv`` (flat Box actions)."""
    envs = PegInHoleVecEnv(num_envs=args.num_envs, uncertainty=args.uncertainty)
    envs.action_space.seed(args.seed)
    n = max(args.steps // args.num_envs, 1)
    actions = [np.stack([envs.action_space.sample() for _ in range(args.num_envs)]) for _ in range(n)]
    envs.seed(args.seed)
    envs.reset()
    start = time.perf_counter()
    for action in tqdm(actions, desc="SB3 VecEnv", leave=False):
        envs.step(action)
    return n * args.num_envs / (time.perf_counter() - start)


def push_workload(kind: str, n: int, args: Args) -> dict:
    """``n`` pushes as the env makes them (:func:`place_probes` from episode states:
    sensing, placement and back-off included), as :func:`simulate_pushes` arguments.

    ``"random"``: random native actions from random starts (many pushes miss the part or
    touch it briefly). ``"contact-rich"``: the paper planner's decisions along its own
    episodes (rotations, two-point pushes, tilts: every push touches the part)."""
    env = gym.make(ENV_ID, uncertainty=args.uncertainty, init="wide", record_trajectory=False).unwrapped
    env.action_space.seed(args.seed)
    planner = PlannerAgent(args.uncertainty) if kind == "contact-rich" else None
    states, setups = [], []
    obs, _ = env.reset(seed=args.seed)
    with tqdm(total=n, desc=f"{kind} pushes", leave=False) as bar:
        while len(setups) < n:
            if planner is None:
                command = parse_action(env.action_space.sample())
            else:
                command = planner.decide(obs).command
            state = env.state
            setups.append(place_probes(env.config, state, command, env.np_random))
            states.append(state)
            bar.update()
            obs, _, term, trunc, _ = env._step_command(command)
            if term or trunc:
                obs, _ = env.reset()
    speeds = np.array([u.command.speed_um_s for u in setups])
    return {"poses": [s.true_pose for s in states], "params": [s.params for s in states],
            "pushers_um": [u.dtp_top_um for u in setups], "speed_um_s": speeds,
            "duration_s": np.array([u.travel_um for u in setups]) / speeds,
            "arrangement": [u.arrangement for u in setups],
            "stp_um": [u.stp_um if u.stp_um is not None else (np.nan, np.nan) for u in setups]}


def _take(work: dict, n: int) -> dict:
    return {k: v[:n] for k, v in work.items()}


def time_pushes(args: Args) -> dict:
    """Pushes/s of :func:`simulate_pushes` for each batch size and workload, against one
    :func:`simulate_push` call per push (median of ``rounds``)."""
    out = {}
    biggest = max(args.batch_sizes)
    for kind in ("random", "contact-rich"):
        work = push_workload(kind, biggest, args)
        rows = {}
        for integrator in ("fixed", "ode"):
            simulate_pushes(**_take(work, 2), integrator=integrator)  # compile outside the timing
            simulate_pushes(**_take(work, 32), integrator=integrator)
            per = {}
            for n in tqdm(args.batch_sizes, desc=f"batched pushes ({kind}, {integrator})", leave=False):
                part = _take(work, n)
                reps = max(1, biggest // n)
                times = []
                for _ in range(args.rounds):
                    start = time.perf_counter()
                    for _ in range(reps):
                        simulate_pushes(**part, integrator=integrator)
                    times.append((time.perf_counter() - start) / (reps * n))
                per[str(n)] = 1.0 / float(np.median(times))
            rows[integrator] = per
        start = time.perf_counter()
        for j in range(biggest):
            simulate_push(work["poses"][j], work["params"][j], work["pushers_um"][j],
                          speed_um_s=float(work["speed_um_s"][j]),
                          duration_s=float(work["duration_s"][j]),
                          arrangement=work["arrangement"][j],
                          stp_um=None if work["arrangement"][j] != "dtp+stp" else work["stp_um"][j])
        serial = biggest / (time.perf_counter() - start)
        touched = sum(1 for m in simulate_pushes(**work).modes_seen_mask
                      if modes_from_mask(int(m)) - {"none"})
        out[kind] = {"batched_pushes_per_s": rows["fixed"], "batched_ode_pushes_per_s": rows["ode"],
                     "one_call_per_push_per_s": serial,
                     "touching_fraction": touched / biggest}
    return out


_PUSHT_SNIPPET = """
import importlib.metadata, json, sys, time
import gymnasium as gym
import gym_pusht  # noqa: F401
env = gym.make("gym_pusht/PushT-v0", obs_type="state")
env.reset(seed=0)
env.action_space.seed(0)
steps = int(sys.argv[1])
actions = [env.action_space.sample() for _ in range(steps)]
start = time.perf_counter()
for a in actions:
    _, _, term, trunc, _ = env.step(a)
    if term or trunc:
        env.reset()
print(json.dumps({"steps_per_s": steps / (time.perf_counter() - start),
                  "gym_pusht": importlib.metadata.version("gym-pusht")}))
"""


def time_pusht(args: Args) -> dict | None:
    """gym-pusht's ``env.step`` (state observations, random actions) in the interpreter
    ``args.pusht_python``: gym-pusht pins pymunk < 7, so it lives in its own venv
    (``python3.11 -m venv .venv-bench && .venv-bench/bin/pip install gym-pusht``)."""
    if not args.pusht_python:
        return None
    out = subprocess.run([args.pusht_python, "-c", _PUSHT_SNIPPET, str(args.steps)],
                         capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        raise RuntimeError(f"gym-pusht timing failed in {args.pusht_python}: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


class _TimedVecEnv(VecEnvWrapper):
    """Counts the seconds spent inside the wrapped VecEnv (steps and resets), and keeps
    the actions and rewards of every step (for :func:`_replay`)."""

    def __init__(self, venv):
        super().__init__(venv)
        self.env_s = 0.0
        self.actions: list[np.ndarray] = []
        self.rewards: list[np.ndarray] = []

    def reset(self):
        start = time.perf_counter()
        obs = self.venv.reset()
        self.env_s += time.perf_counter() - start
        return obs

    def step_async(self, actions):
        self.actions.append(np.array(actions))
        start = time.perf_counter()
        self.venv.step_async(actions)
        self.env_s += time.perf_counter() - start

    def step_wait(self):
        start = time.perf_counter()
        out = self.venv.step_wait()
        self.env_s += time.perf_counter() - start
        self.rewards.append(np.array(out[1]))
        return out


def _warm_up(venv, n_envs: int, seed: int) -> None:
    """Seed, reset and step ``venv`` 20 times with sampled actions (loads the compiled
    kernels before anything is timed)."""
    venv.seed(seed)
    venv.reset()
    for _ in range(20):
        venv.step(np.stack([venv.action_space.sample() for _ in range(n_envs)]))


def _replay(make, n_envs: int, seed: int, timed: _TimedVecEnv) -> dict:
    """The steps of a PPO run again, alone: a fresh env seeded and reset as PPO's was,
    stepped back to back with the actions PPO sent (best of 3). Its rewards are checked
    equal to PPO's, so these are the same pushes; what differs is only that no policy
    pass or update runs between the steps."""
    best = np.inf
    for _ in range(3):
        venv = make()
        _warm_up(venv, n_envs, seed)
        venv.seed(seed)  # what PPO's constructor and learn() do
        venv.reset()
        env_s, rewards = 0.0, []
        for actions in timed.actions:
            start = time.perf_counter()
            out = venv.step(actions)
            env_s += time.perf_counter() - start
            rewards.append(np.array(out[1]))
        venv.close()
        same = len(rewards) == len(timed.rewards) and all(
            np.array_equal(a, b) for a, b in zip(rewards, timed.rewards, strict=True))
        if not same:
            raise RuntimeError("the replayed steps' rewards differ from PPO's: not the same pushes")
        best = min(best, env_s)
    return {"env_alone_us_per_frame": 1e6 * best / (len(timed.actions) * n_envs)}


def _single(uncertainty: str):
    return FlatBoxAction(gym.make(ENV_ID, uncertainty=uncertainty, record_trajectory=False))


def _ppo_settings(name: str, n_envs: int, rollout: int = 2048) -> dict:
    """PPO's keywords for a timing: ``"sb3-default"`` (SB3's defaults: minibatch 64, 64×64
    net) or ``"project"`` (``configs/ppo/paper.yaml``: minibatch 256, 128×128 net), each
    with rollouts of ``rollout`` samples over ``n_envs`` sub-envs."""
    if name == "sb3-default":
        return {"n_steps": max(rollout // n_envs, 2)}
    from agents.training import load_config, ppo_kwargs

    kwargs = ppo_kwargs(load_config(ROOT / "configs" / "ppo" / "paper.yaml"))
    kwargs["n_steps"] = max(rollout // n_envs, 2)
    kwargs["batch_size"] = min(kwargs.get("batch_size", 64), kwargs["n_steps"] * n_envs)
    return kwargs


class _TimedEnv:
    """A single env whose ``reset`` and ``step`` seconds and steps are counted (the
    training run's evaluation env)."""

    def __init__(self, env, watch: dict):
        self.env, self.watch = env, watch

    def reset(self, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.watch["eval_env_s"] += time.perf_counter() - start
        return out

    def step(self, action):
        start = time.perf_counter()
        out = self.env.step(action)
        self.watch["eval_env_s"] += time.perf_counter() - start
        self.watch["eval_frames"] += 1
        return out


@contextlib.contextmanager
def _patched(owner, name: str, make):
    """``owner.name`` replaced by ``make(original)`` inside the block, restored after."""
    original = getattr(owner, name)
    setattr(owner, name, make(original))
    try:
        yield
    finally:
        setattr(owner, name, original)


def time_training(args: Args) -> dict | None:
    """The env's share of the project's own training run (``agents.training.train`` with
    ``configs/ppo/paper.yaml``, into a temporary folder): the seconds inside the training
    VecEnv's steps and resets, and inside the evaluation env's, against the run's wall
    time. ``VecNormalize``, the policy, the updates, the evaluations' policy passes and the
    checkpoints are the rest. None when ``train_steps`` is 0."""
    if args.train_steps == 0:
        return None
    from stable_baselines3.common.vec_env import VecNormalize

    from agents import training

    config_path = ROOT / "configs" / "ppo" / "paper.yaml"
    config = training.load_config(config_path)
    steps = config.n_timesteps if args.train_steps < 0 else args.train_steps
    watch = {"train_env_s": 0.0, "train_step_s": 0.0, "train_frames": 0, "eval_env_s": 0.0,
             "eval_frames": 0, "normalize_s": 0.0}

    def timed(*keys: str, frames: bool = False):
        """A method wrapper adding its seconds to each of ``watch[keys]`` (and, with
        ``frames``, the VecEnv's sub-envs to the training frames)."""
        def wrap(original):
            def method(self):
                start = time.perf_counter()
                out = original(self)
                seconds = time.perf_counter() - start
                for key in keys:
                    watch[key] += seconds
                if frames:
                    watch["train_frames"] += self.num_envs
                return out
            return method
        return wrap

    def timed_evaluation(original):
        def evaluate(predict, env, seeds):
            return original(predict, _TimedEnv(env, watch), seeds)
        return evaluate

    threads = torch.get_num_threads()
    with (tempfile.TemporaryDirectory() as tmp,
          _patched(PegInHoleVecEnv, "step_wait", timed("train_env_s", "train_step_s", frames=True)),
          _patched(PegInHoleVecEnv, "reset", timed("train_env_s")),
          _patched(VecNormalize, "step_wait", timed("normalize_s")),  # the env's step included
          _patched(training, "evaluate_policy_episodes", timed_evaluation)):
        start = time.perf_counter()
        summary = training.train(config_path, out_dir=Path(tmp) / "run", n_timesteps=steps, progress=True)
        wall = time.perf_counter() - start
    torch.set_num_threads(threads)
    frames = summary["timesteps"]
    if watch["train_frames"] != frames:
        raise RuntimeError(f"the training stepped {frames} frames, {watch['train_frames']} of them "
                           "through PegInHoleVecEnv: it did not train over the batched VecEnv")
    env_s = watch["train_env_s"] + watch["eval_env_s"]
    return {"config": str(config_path.relative_to(ROOT)), "timesteps": frames,
            "n_envs": config.n_envs, "torch_threads": config.torch_threads, "wall_s": wall,
            "frames_per_s": frames / wall, "train_env_s": watch["train_env_s"],
            "eval_env_s": watch["eval_env_s"], "eval_frames": watch["eval_frames"],
            "normalize_s": watch["normalize_s"] - watch["train_step_s"],
            "env_share_of_wall": watch["train_env_s"] / wall,
            "env_share_with_evaluation": env_s / wall,
            "env_us_per_frame": 1e6 * watch["train_env_s"] / frames,
            "env_with_evaluation_us_per_frame": 1e6 * env_s / frames,
            "eval_env_us_per_eval_frame": 1e6 * watch["eval_env_s"] / max(watch["eval_frames"], 1),
            "other_us_per_frame": 1e6 * (wall - env_s) / frames,
            "env_budget_us_per_frame": 1e6 * (wall - env_s) / frames / 9.0,
            "final_success_rate": summary["success_rate"]}


def ppo_vecenv_kinds(args: Args) -> dict[str, tuple[int, object]]:
    """The vector envs of ``args.ppo_kinds`` (in ``Args.ppo_kinds``' order), by the name
    the results give them: ``(sub-envs, a function that makes one)``. Two kinds of the same
    name (``batched`` and ``batched-big`` when ``ppo_big_envs == num_envs``) are one."""
    n, big = args.num_envs, args.ppo_big_envs

    def single():
        return _single(args.uncertainty)

    def batched(num_envs: int, **kwargs):
        return lambda: PegInHoleVecEnv(num_envs=num_envs, uncertainty=args.uncertainty,
                                       record_trajectory=False, **kwargs)

    every = {
        "batched": (f"PegInHoleVecEnv (batched), {n} envs", n, batched(n)),
        "batched-ode": (f"PegInHoleVecEnv (batched, ODE), {n} envs", n, batched(n, integrator="ode")),
        "batched-big": (f"PegInHoleVecEnv (batched), {big} envs", big, batched(big)),
        "batched-ode-big": (f"PegInHoleVecEnv (batched, ODE), {big} envs", big,
                            batched(big, integrator="ode")),
        "goal-frame": (f"PegInHoleVecEnv (batched, goal-frame codec: the training set-up), {n} envs", n,
                       batched(n, action_format=GoalFrameCodec())),
        "dummy": (f"DummyVecEnv, {n} envs", n, lambda: VecMonitor(DummyVecEnv([single] * n))),
        "subproc": (f"SubprocVecEnv, {n} envs", n, lambda: VecMonitor(SubprocVecEnv([single] * n))),
    }
    return {name: (n_envs, make) for kind, (name, n_envs, make) in every.items() if kind in args.ppo_kinds}


def time_ppo_vecenvs(args: Args) -> dict:
    """PPO's training frames/s (``learn`` of ``ppo_rounds`` rollouts of ``ppo_rollout``
    samples) over each kind of vector env of ``ppo_kinds``, with SB3's default PPO and with
    the project's, and the share of that wall time spent inside the env (after a warm-up,
    so that loading compiled kernels is not counted)."""
    kinds = ppo_vecenv_kinds(args)
    out = {}
    jobs = [(name, ppo) for name in kinds for ppo in ("sb3-default", "project")]
    default_threads = torch.get_num_threads()
    # not torch's count of now alone: the batched pushes' numba threads may have reset it
    machine_threads = args.torch_threads or default_threads
    for name, ppo in tqdm(jobs, desc="PPO over vector envs", leave=False):
        n_envs, make = kinds[name]
        threads = _torch_threads(ppo, machine_threads)
        torch.set_num_threads(threads)
        venv = make()
        _warm_up(venv, n_envs, args.seed)
        env = _TimedVecEnv(venv)
        env.seed(args.seed)
        model = PPO("MlpPolicy", env, seed=args.seed, device="cpu",
                    **_ppo_settings(ppo, n_envs, args.ppo_rollout))
        total = args.ppo_rounds * model.n_steps * n_envs
        start = time.perf_counter()
        model.learn(total_timesteps=total)
        wall = time.perf_counter() - start
        other_us = 1e6 * (wall - env.env_s) / total
        row = {"vector_env": name, "num_envs": n_envs, "ppo": ppo, "torch_threads": threads,
               "frames_per_s": total / wall, "env_share_of_wall": env.env_s / wall,
               "env_us_per_frame": 1e6 * env.env_s / total, "frames": total,
               "other_us_per_frame": other_us, "env_budget_us_per_frame": other_us / 9.0}
        env.close()
        if name.startswith("PegInHoleVecEnv"):
            row.update(_replay(make, n_envs, args.seed, env))
        out[f"{name}, {ppo} PPO"] = row
    torch.set_num_threads(default_threads)
    return out


def _torch_threads(ppo: str, default: int) -> int:
    """torch's threads in a PPO timing: the machine's for SB3's defaults, the training
    config's ``torch_threads`` (what ``scripts/train.py`` sets) for the project's."""
    if ppo == "sb3-default":
        return default
    from agents.training import load_config

    return load_config(ROOT / "configs" / "ppo" / "paper.yaml").torch_threads


def make_ppo(args: Args):
    """A PPO model (SB3 defaults: 10 epochs, minibatch 64, MlpPolicy, CPU) after one
    collection + update, and the seconds per sample of the collection."""
    env = DummyVecEnv([lambda: FlatBoxAction(gym.make(ENV_ID, uncertainty=args.uncertainty))])
    model = PPO("MlpPolicy", env, n_steps=args.ppo_n_steps, seed=args.seed, device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=args.ppo_n_steps)
    learn_s = time.perf_counter() - start
    return model, (learn_s - time_ppo_update(model, args)) / args.ppo_n_steps


def time_ppo_update(model, args: Args) -> float:
    """Seconds of one PPO update on the model's rollout buffer (``ppo_n_steps`` samples)."""
    start = time.perf_counter()
    model.train()
    return time.perf_counter() - start


def main() -> None:
    args = parse_args()
    torch.set_num_threads(args.torch_threads or max(os.cpu_count() or 1, 1))
    model, collect_s = make_ppo(args)
    singles, lean_singles, updates, pushts = [], [], [], []
    for _ in tqdm(range(args.rounds), desc="rounds (single env, gym-pusht, PPO update)", leave=False):
        singles.append(time_single(args))
        lean_singles.append(time_single(args, record_trajectory=False))
        pusht = time_pusht(args)
        if pusht is not None:
            pushts.append(pusht)
        updates.append(time_ppo_update(model, args) / args.ppo_n_steps)
    single = float(np.median(singles))
    ppo = {"update_s_per_sample": float(np.median(updates)), "collect_s_per_sample": collect_s}
    vector = time_vector(args)
    sb3_vec = time_sb3_vecenv(args)
    pushes = time_pushes(args)
    ppo_vec = time_ppo_vecenvs(args)
    run = time_training(args)
    targets = {}
    for integ, key in (("fixed", "batched_pushes_per_s"), ("ode", "batched_ode_pushes_per_s")):
        targets[f"{integ}: random pushes/s at N=256 >= 30000"] = \
            pushes["random"][key].get("256", 0.0) >= 30_000
        targets[f"{integ}: contact-rich pushes/s at N=256 >= 10000"] = \
            pushes["contact-rich"][key].get("256", 0.0) >= 10_000
    for name, row in ppo_vec.items():
        if name.startswith("PegInHoleVecEnv"):
            targets[f"env share of PPO wall time < 10%: {name}"] = row["env_share_of_wall"] < 0.10
    if run is not None:
        name = "env share of the project's training run's wall time < 10% (its evaluations' env included)"
        targets[name] = run["env_share_with_evaluation"] < 0.10
    results = {
        "command": "python " + shlex.join(sys.argv),
        "args": asdict(args),
        "single_env_steps_per_s": single,
        "single_env_steps_per_s_rounds": singles,
        "single_env_no_trajectory_steps_per_s": float(np.median(lean_singles)),
        "single_env_no_trajectory_steps_per_s_rounds": lean_singles,
        "ppo_update_s_per_sample_rounds": updates,
        "gymnasium_vector_env_steps_per_s": vector,
        "sb3_vecenv_steps_per_s": sb3_vec,
        "single_env_s_per_step": 1.0 / single,
        "ppo_update_s_per_sample": ppo["update_s_per_sample"],
        "ppo_update_samples_per_s": 1.0 / ppo["update_s_per_sample"],
        "ppo_collect_s_per_sample": ppo["collect_s_per_sample"],
        "env_step_over_ppo_update_per_sample": (1.0 / single) / ppo["update_s_per_sample"],
        "target_met": (1.0 / single) <= ppo["update_s_per_sample"],
        "gym_pusht_steps_per_s": (float(np.median([p["steps_per_s"] for p in pushts]))
                                  if pushts else None),
        "gym_pusht_steps_per_s_rounds": [p["steps_per_s"] for p in pushts],
        "gym_pusht_version": pushts[0]["gym_pusht"] if pushts else None,
        "batched_pushes": pushes,
        "ppo_over_vector_envs": ppo_vec,
        "training_run": run,
        "batched_targets_met": targets,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "numpy": np.__version__, "gymnasium": gym.__version__,
                    "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"single env            {single:9.0f} steps/s  ({1e3 / single:.3f} ms/step)")
    lean = results["single_env_no_trajectory_steps_per_s"]
    print(f"single env, no trajectory {lean:5.0f} steps/s  ({1e3 / lean:.3f} ms/step)")
    if results["gym_pusht_steps_per_s"]:
        print(f"gym-pusht env.step    {results['gym_pusht_steps_per_s']:9.0f} steps/s")
    print(f"gymnasium vector env  {vector:9.0f} steps/s  ({args.num_envs} envs)")
    print(f"SB3 VecEnv            {sb3_vec:9.0f} steps/s  ({args.num_envs} envs)")
    print(f"PPO update            {1.0 / ppo['update_s_per_sample']:9.0f} samples/s "
          f"({1e3 * ppo['update_s_per_sample']:.3f} ms/sample)")
    print(f"env step / PPO update per sample = {results['env_step_over_ppo_update_per_sample']:.2f} "
          f"(target <= 1: {'met' if results['target_met'] else 'NOT met'})")
    for kind, row in pushes.items():
        for key in ("batched_pushes_per_s", "batched_ode_pushes_per_s"):
            per = ", ".join(f"N={k}: {v:,.0f}" for k, v in row[key].items())
            print(f"{key} ({kind}): {per}; one call per push {row['one_call_per_push_per_s']:,.0f}")
    for kind, row in ppo_vec.items():
        alone = (f", {row['env_alone_us_per_frame']:.0f} alone"
                 if "env_alone_us_per_frame" in row else "")
        print(f"PPO over {kind:60s} {row['frames_per_s']:7.0f} frames/s, env "
              f"{100 * row['env_share_of_wall']:.0f}% of the wall time, "
              f"{row['env_us_per_frame']:.0f} µs per frame{alone} "
              f"(10% budget {row['env_budget_us_per_frame']:.0f})")
    if run is not None:
        print(f"the project's training run ({run['config']}, {run['timesteps']:,} steps): "
              f"{run['frames_per_s']:.0f} frames/s, the training env {100 * run['env_share_of_wall']:.1f}% "
              f"of the wall time, {100 * run['env_share_with_evaluation']:.1f}% with the evaluation env "
              f"({run['env_with_evaluation_us_per_frame']:.0f} µs per frame, 10% budget "
              f"{run['env_budget_us_per_frame']:.0f})")
    for name, ok in targets.items():
        print(f"target {name}: {'met' if ok else 'NOT met'}")
    markdown = _markdown(results)
    out.with_suffix(".md").write_text(markdown, encoding="utf-8")
    print(f"wrote {out} and {out.with_suffix('.md')}")


def _markdown(r: dict) -> str:
    """The figures of ``results/benchmark_env.json`` as a markdown report."""
    lines = ["# Environment and batched-simulator benchmark", "",
             f"`{r['command']}` on {r['machine']['cpus']} CPUs ({r['machine']['platform']}).", "",
             "## Batched pushes (`simulate_pushes`), pushes/s", "",
             "| workload | " + " | ".join(f"N={n}" for n in r["args"]["batch_sizes"])
             + " | one call per push |",
             "|---|" + "---|" * (len(r["args"]["batch_sizes"]) + 1)]
    for kind, row in r["batched_pushes"].items():
        for key, integ in (("batched_pushes_per_s", "fixed steps"), ("batched_ode_pushes_per_s", "ODE")):
            cells = " | ".join(f"{row[key][str(n)]:,.0f}" for n in r["args"]["batch_sizes"])
            lines.append(f"| {kind}, {integ} ({100 * row['touching_fraction']:.0f}% touch the part) | "
                         f"{cells} | {row['one_call_per_push_per_s']:,.0f} |")
    lines += ["", "## PPO over vector envs", "",
              f"Rollouts of {r['args'].get('ppo_rollout', 2048)} samples; `sb3-default`: SB3's PPO "
              "defaults (minibatch 64, 64×64 "
              "net); `project`: the hyperparameters of `configs/ppo/paper.yaml` (minibatch 256, "
              "128×128 net), a lighter update per sample, so the env's share is larger.", "",
              "`torch threads`: the machine's for SB3's defaults, the training config's "
              "`torch_threads` (what `scripts/train.py` sets) for the project's. `10% budget`: "
              "the rest of PPO's wall time per frame / 9, what the env may take for a share "
              "under 10%. `env alone`: the same steps replayed back to back with PPO's actions "
              "(rewards checked equal), with no policy pass or update between them (best of 3).",
              "",
              "| vector env | PPO | torch threads | frames/s | env share of wall time | "
              "env µs per frame | 10% budget µs per frame | env alone µs per frame |",
              "|---|---|---|---|---|---|---|---|"]
    for row in r["ppo_over_vector_envs"].values():
        alone = f"{row['env_alone_us_per_frame']:.0f}" if "env_alone_us_per_frame" in row else "—"
        lines.append(f"| {row['vector_env']} | {row['ppo']} | {row['torch_threads']} | "
                     f"{row['frames_per_s']:,.0f} | {100 * row['env_share_of_wall']:.0f}% | "
                     f"{row['env_us_per_frame']:.0f} | {row['env_budget_us_per_frame']:.0f} | {alone} |")
    run = r.get("training_run")
    if run is not None:
        lines += ["", "## The project's training run", "",
                  f"`agents.training.train` with `{run['config']}` ({run['timesteps']:,} steps, "
                  f"{run['n_envs']} sub-envs, {run['torch_threads']} torch thread(s)), what "
                  "`scripts/train.py` runs: the batched VecEnv under `VecNormalize`, held-out "
                  "evaluations (100 episodes on one env) and checkpoints every 50,000 steps. The "
                  "env's seconds are those inside the training VecEnv's steps and resets; the "
                  "evaluation env's are counted apart.", "",
                  f"- {run['frames_per_s']:,.0f} frames/s ({run['wall_s']:.0f} s)",
                  f"- the training env: {100 * run['env_share_of_wall']:.1f}% of the wall time, "
                  f"{run['env_us_per_frame']:.1f} µs per frame",
                  f"- with the evaluation env ({run['eval_frames']:,} steps, "
                  f"{run['eval_env_us_per_eval_frame']:.0f} µs each): "
                  f"{100 * run['env_share_with_evaluation']:.1f}%, "
                  f"{run['env_with_evaluation_us_per_frame']:.1f} µs per training frame; the 10% "
                  f"budget (the rest / 9) is {run['env_budget_us_per_frame']:.1f}",
                  f"- `VecNormalize` on top of the env: {run['normalize_s']:.1f} s",
                  f"- the final held-out success rate: {100 * run['final_success_rate']:.0f}%"]
    pusht = (f"{r['gym_pusht_steps_per_s']:,.0f} steps/s (gym-pusht {r['gym_pusht_version']}, "
             "state observations, random actions, the same rounds)"
             if r["gym_pusht_steps_per_s"] else "not measured (pass --pusht-python)")
    lines += ["", "## Single env", "",
              f"- `gym.make` env: {r['single_env_steps_per_s']:,.0f} steps/s",
              f"- `gym.make` env with `record_trajectory=False` (on its own one-row arrays): "
              f"{r['single_env_no_trajectory_steps_per_s']:,.0f} steps/s",
              f"- gym-pusht's `env.step`: {pusht}",
              f"- gymnasium vector env: {r['gymnasium_vector_env_steps_per_s']:,.0f} steps/s",
              f"- SB3 VecEnv: {r['sb3_vecenv_steps_per_s']:,.0f} steps/s", "", "## Targets", ""]
    lines += [f"- {name}: {'met' if ok else '**not met**'}" for name, ok in r["batched_targets_met"].items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
