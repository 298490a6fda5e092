"""Training speed as users feel it: time to a solved task, and PPO's frames/s against its limit.

    python scripts/training_speed.py                         # both parts, 5 seeds
    python scripts/training_speed.py --part limit            # frames/s only (a few minutes)
    python scripts/training_speed.py --part solve --seeds 0-1

Two figures, written to ``results/training_speed/`` (``summary.json``, ``README.md``):

* **limit**: PPO's training frames/s, with one numba thread and with the machine's, on the
  env of each of ``--limit-configs``
  (``configs/ppo/paper.yaml``, v1, and ``paper-v2.yaml``, v2 with its event-driven
  integrator: each config's vector env, VecNormalize and hyperparameters, one torch thread) against
  the same PPO on :class:`NullVecEnv`, an env with the same spaces that costs nothing (a
  fixed observation, zero reward, episodes of the real env's mean length). The ratio is the
  share of PPO's own limit the project reaches: 1.0 would be an env of zero cost.
* **solve**: wall-clock seconds from calling :func:`agents.training.train` on ``--config``
  (``configs/ppo/paper.yaml``: PPO from scratch on v1; on v2, where a jam fails, PPO from
  scratch does not learn, see ``docs/ppo.md``) to the first training-time evaluation (the
  config's held-out episodes, every ``evaluation.freq`` steps) with success ≥ ``--target``
  (95 %), for each seed of ``--seeds``; the median over seeds. The evaluations' own time
  is included, as a user waits for it too. Each seed's result is stored as it finishes
  (``results/training_speed/solve/seed<k>.json``), so an interrupted run resumes; a seed
  that has not reached the target within the config's steps is reported as not solved.

Timings depend on the machine and on what else runs on it: the report names both.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "training_speed"


class _Solved(Exception):
    """Raised from the evaluation callback to stop a run at its first solved evaluation."""


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` → ``[0, 1, 2, 3, 4]``; ``"0,3"`` → ``[0, 3]``."""
    seeds: list[int] = []
    for part in filter(None, text.split(",")):
        first, _, last = part.partition("-")
        if not first.isdigit() or (last and not last.isdigit()):
            raise ValueError(f"bad seeds {text!r}: expected e.g. 0-4 or 0,3")
        seeds += range(int(first), int(last or first) + 1)
    return seeds


# ---- the limit: the same PPO on an env that costs nothing -------------------------------------
def null_vec_env(like, episode_length: int):
    """A VecEnv with ``like``'s spaces and number of envs that does no work: the same
    observation every step, reward 0, each episode ``episode_length`` steps."""
    from stable_baselines3.common.vec_env import VecEnv

    class NullVecEnv(VecEnv):
        def __init__(self):
            super().__init__(like.num_envs, like.observation_space, like.action_space)
            self._obs = np.zeros((like.num_envs, *like.observation_space.shape),
                                 dtype=like.observation_space.dtype)
            self._t = np.zeros(like.num_envs, dtype=np.int64)
            self._zero = np.zeros(like.num_envs, dtype=np.float32)

        def reset(self):
            self._t[:] = 0
            return self._obs.copy()

        def step_async(self, actions):
            pass

        def step_wait(self):
            self._t += 1
            dones = self._t >= episode_length
            infos = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(dones):
                infos[i] = {"terminal_observation": self._obs[i].copy(),
                            "episode": {"r": 0.0, "l": int(self._t[i]), "t": 0.0}}
            self._t[dones] = 0
            return self._obs.copy(), self._zero.copy(), dones, infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [None] * self.num_envs

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

        def seed(self, seed=None):
            return [seed] * self.num_envs

    return NullVecEnv()


def _frames_per_s(venv, cfg, frames: int, seed: int) -> float:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.training import ppo_kwargs

    normalize = cfg.hyperparams.get("normalize", False)
    if normalize and not isinstance(venv, VecNormalize):
        kwargs = dict(normalize) if isinstance(normalize, dict) else {}
        kwargs.setdefault("gamma", cfg.hyperparams.get("gamma", 0.99))
        venv = VecNormalize(venv, **kwargs)
    model = PPO(cfg.hyperparams.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu", verbose=0,
                **ppo_kwargs(cfg))
    model.learn(total_timesteps=model.n_steps * venv.num_envs)  # warm-up: one rollout and update
    start = time.perf_counter()
    model.learn(total_timesteps=frames, reset_num_timesteps=False)
    return frames / (time.perf_counter() - start)


def measure_limit(config: Path, frames: int, seed: int = 0, rounds: int = 3,
                  numba_threads: int | None = None) -> dict:
    """PPO's frames/s on the config's env and on the null env, ``rounds`` alternating
    measurements of ``frames`` each; the medians and their ratio. ``numba_threads``: the
    threads of the batched push step (default: numba's, the machine's cores)."""
    import numba

    from agents.training import load_config, make_vec_env

    threads = numba.config.NUMBA_NUM_THREADS if numba_threads is None else numba_threads
    numba.set_num_threads(threads)

    cfg = load_config(config)
    probe = make_vec_env(cfg, seed)
    lengths = []
    probe.reset()
    probe.action_space.seed(seed)
    while len(lengths) < 200:  # the real env's mean episode length under random actions
        actions = np.stack([probe.action_space.sample() for _ in range(probe.num_envs)])
        _, _, dones, infos = probe.step(actions)
        lengths += [info["episode"]["l"] for info, d in zip(infos, dones, strict=True)
                    if d and "episode" in info]
    episode_length = max(1, round(float(np.mean(lengths))))
    real, null = [], []
    for _ in range(rounds):
        real.append(_frames_per_s(make_vec_env(cfg, seed), cfg, frames, seed))
        null.append(_frames_per_s(null_vec_env(probe, episode_length), cfg, frames, seed))
    probe.close()
    real_fps, null_fps = float(np.median(real)), float(np.median(null))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return {"config": str(config.relative_to(ROOT) if config.is_relative_to(ROOT) else config),
            "numba_threads": threads, "frames_per_round": frames, "rounds": rounds,
            "null_episode_length": episode_length,
            "env_frames_per_s": real, "null_frames_per_s": null,
            "env_frames_per_s_median": real_fps, "null_frames_per_s_median": null_fps,
            "share_of_limit": real_fps / null_fps}


# ---- time to a solved task ---------------------------------------------------------------------
def time_to_solve(config: Path, seed: int, target: float) -> dict:
    """One fresh run of ``config`` with ``seed``, stopped at its first evaluation with success
    ≥ ``target``: the wall seconds and steps to it (None when never reached)."""
    from agents.training import load_config, train

    cfg = load_config(config)
    evals: list[tuple[int, float, float]] = []
    start = time.perf_counter()

    def on_eval(t: int, metrics: dict) -> None:
        evals.append((t, metrics["success_rate"], time.perf_counter() - start))
        if metrics["success_rate"] >= target:
            raise _Solved

    with tempfile.TemporaryDirectory() as tmp:
        solved = False
        try:
            train(cfg, out_dir=Path(tmp) / "run", seed=seed, on_eval=on_eval, progress=False)
        except _Solved:
            solved = True
    t, rate, wall = evals[-1] if evals else (None, None, None)
    return {"seed": seed, "solved": solved, "target": target,
            "steps": t if solved else None, "wall_s": wall if solved else None,
            "evaluations": [{"timesteps": a, "success_rate": b, "wall_s": c} for a, b, c in evals],
            "budget_steps": cfg.n_timesteps, "eval_episodes": cfg.evaluation["episodes"],
            "eval_freq": cfg.evaluation["freq"]}


def _machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(),
            "load_average_at_start": list(os.getloadavg())}


def _run_line(run: dict | None, part: str) -> str:
    if not run or not run.get("machine"):
        return (f"Measured by `python scripts/training_speed.py {part}`; the machine's load then "
                "was not recorded.")
    m = run["machine"]
    load = ", ".join(f"{x:.2f}" for x in m["load_average_at_start"])
    return (f"Measured by `{run['command']}` on {m['platform']} ({m['cpus']} CPUs; load average at "
            f"start {load}).")


def write_report(doc: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# Training speed", "", "Written by `scripts/training_speed.py`; each part names the command "
             "that measured it and the machine's load when it started (timings depend on both).", ""]
    limits = doc.get("limit") or []
    if limits:
        lines += ["## PPO's frames/s against an env that costs nothing", "",
                  _run_line(doc.get("limit_run"), "--part limit"), ""]
    for lim in limits:
        lines += [f"`{lim['config']}`'s PPO (one torch thread, {lim.get('numba_threads', '?')} numba "
                  f"thread(s) in the batched push step) for {lim['frames_per_round']:,} frames, "
                  f"{lim['rounds']} alternating round(s) (medians), on the config's env and on a null env "
                  f"with the same spaces (fixed observation, zero reward, {lim['null_episode_length']}-step "
                  "episodes).", "",
                  "| env | frames/s (median) | rounds |", "|---|---|---|",
                  f"| the config's env | {lim['env_frames_per_s_median']:,.0f} | "
                  + ", ".join(f"{x:,.0f}" for x in lim["env_frames_per_s"]) + " |",
                  f"| null env (PPO's limit) | {lim['null_frames_per_s_median']:,.0f} | "
                  + ", ".join(f"{x:,.0f}" for x in lim["null_frames_per_s"]) + " |", "",
                  f"**Share of the limit: {lim['share_of_limit']:.2f}** (target ≥ 0.9).", ""]
    if limits:
        lines += ["The rest of the limit is the env's own cost per frame (the push integration "
                  "and its observation); `results/benchmark_env.md` breaks it down.", ""]
    sol = doc.get("solve")
    if sol:
        runs = sol["runs"]
        done = [r["wall_s"] for r in runs if r["solved"]]
        run = sol.get("run") or {"command": doc.get("command"), "machine": doc.get("machine")}
        lines += [f"## From scratch to ≥ {100 * sol['target']:.0f} % held-out success", "",
                  _run_line(run, "--part solve"), "",
                  f"`{sol['config']}`, a fresh run per seed, stopped at the first training-time "
                  f"evaluation ({runs[0]['eval_episodes']} held-out episodes every "
                  f"{runs[0]['eval_freq']:,} steps) at or above the target; the wall time includes "
                  "the evaluations.", "",
                  "| seed | solved | steps | wall s |", "|---|---|---|---|"]
        for r in runs:
            steps = "-" if r["steps"] is None else f"{r['steps']:,}"
            wall = "-" if r["wall_s"] is None else f"{r['wall_s']:.0f}"
            lines.append(f"| {r['seed']} | {'yes' if r['solved'] else 'no'} | {steps} | {wall} |")
        median = sol["median_wall_s"]
        lines += ["", f"**Median over {len(runs)} seeds: "
                  + ("not solved by most seeds" if median is None else f"{median:.0f} s")
                  + f"** (target ≤ 120 s); solved by {len(done)} of {len(runs)}.", ""]
    (out / "README.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--part", choices=("both", "limit", "solve", "report"), default="both",
                    help="report: write README.md again from the stored summary.json")
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "ppo" / "paper.yaml",
                    help="the solve part's config (default configs/ppo/paper.yaml)")
    ap.add_argument("--limit-configs", default="configs/ppo/paper.yaml,configs/ppo/paper-v2.yaml",
                    help="the limit part's configs, comma-separated")
    ap.add_argument("--seeds", default="0-4", help="seeds of the solve part (default 0-4)")
    ap.add_argument("--target", type=float, default=0.95, help="held-out success to reach (default 0.95)")
    ap.add_argument("--frames", type=int, default=40_960, help="frames per limit round (default 40,960)")
    ap.add_argument("--rounds", type=int, default=3, help="limit rounds (default 3)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, _sigterm)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        ap.error(str(exc))
    limit_configs = [Path(c) if Path(c).is_absolute() else ROOT / c
                     for c in args.limit_configs.split(",") if c]
    for config in (args.config, *limit_configs):
        if not config.is_file():
            ap.error(f"no config {config}")
    if not 0.0 < args.target <= 1.0:
        ap.error(f"--target must be in (0, 1], got {args.target}")
    import torch

    torch.set_num_threads(1)
    previous = {}
    if (args.out / "summary.json").is_file():
        previous = json.loads((args.out / "summary.json").read_text())
    elif args.part == "report":
        ap.error(f"--part report: no {args.out / 'summary.json'} to write the report from")
    command = "python scripts/training_speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
    doc = {**previous, "limit": previous.get("limit"), "solve": previous.get("solve")}
    run = {"command": command.strip(), "machine": _machine()}
    try:
        if args.part in ("both", "limit"):
            print("timing PPO on the env and on the null env ...", flush=True)
            doc["limit"], doc["limit_run"] = [], run
            import numba

            for config in limit_configs:
                for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
                    doc["limit"].append(measure_limit(config, args.frames, rounds=args.rounds,
                                                      numba_threads=threads))
                    print(f"{config.name}, {threads} numba thread(s): share of the limit "
                          f"{doc['limit'][-1]['share_of_limit']:.2f}", flush=True)
        if args.part in ("both", "solve"):
            from tqdm import tqdm

            store = args.out / "solve"
            store.mkdir(parents=True, exist_ok=True)
            runs = []
            for seed in tqdm(seeds, desc="time to solve", unit="seed"):
                path = store / f"seed{seed}.json"
                if path.is_file():
                    run = json.loads(path.read_text())
                    if run["target"] == args.target and run.get("config") == str(args.config.name):
                        runs.append(run)
                        continue
                run = {**time_to_solve(args.config, seed, args.target), "config": args.config.name}
                path.write_text(json.dumps(run, indent=1) + "\n")
                runs.append(run)
            walls = sorted(r["wall_s"] if r["solved"] else float("inf") for r in runs)
            median = float(np.median(walls))
            doc["solve"] = {"config": str(args.config.relative_to(ROOT) if args.config.is_relative_to(ROOT)
                                          else args.config),
                            "target": args.target, "runs": runs, "run": run,
                            "median_wall_s": None if not np.isfinite(median) else median}
    except KeyboardInterrupt:
        print("\ninterrupted; rerun the same command to continue (finished seeds are kept)", file=sys.stderr)
        return 130
    write_report(doc, args.out)
    print((args.out / "README.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
