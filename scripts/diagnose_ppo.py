"""Why PPO fails on the raw action space, and what the goal-frame codec changes: evidence.

    python scripts/diagnose_ppo.py --naive runs/diag/naive --goal-frame models/ppo/paper/seed0

writes ``results/ppo/diagnosis.{md,json}`` and ``results/ppo/diagnosis_*.png``:

1. **Random exploration**: episodes of uniformly random actions under three
   parametrizations (the native ``Dict``, ``FlatBoxAction``, ``GoalFrameAction``): how often
   any reaches the goal, leaves the view, jams, and how near it gets.
2. **How narrow the target is**: from the states the planner reaches after its rotation,
   the final push's length is swept; the width of the push window that succeeds, against
   the range a flat action spans (what a Gaussian policy must hit).
3. **What a trained policy does**: for each run folder given, deterministic episodes on
   held-out seeds: its pushes (speed, heights, STP use, push length), where the part ends
   (position and angle errors), jams and view exits, and its learning curves from the
   tensorboard events.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import meso_gym  # noqa: F401
from agents.planner import PlannerAgent
from agents.ppo_agent import PPOAgent
from agents.training.curves import read_scalars
from meso_gym.action_frames import GoalFrameAction
from meso_gym.envs import ENV_ID
from meso_gym.task import PUSH_RANGE_UM, angle_error_pi_rad
from meso_gym.wrappers import FlatBoxAction

OUT = Path("results/ppo")
EVAL_SEED_START = 700_000_000
"""Seeds of this script's episodes, apart from training (0...) and the training evaluation (9e8)."""


def final_errors(info) -> tuple[float, float]:
    x, y, theta = info["true_pose"]
    return math.hypot(x, y), math.degrees(angle_error_pi_rad(float(theta)))


def random_exploration(episodes: int) -> dict:
    """Uniformly random actions in each parametrization, ``init="paper"``, ``paper`` set."""
    out = {}
    makers = {"native Dict": lambda e: e, "FlatBoxAction": FlatBoxAction, "GoalFrameAction": GoalFrameAction}
    for name, wrap in makers.items():
        env = wrap(gym.make(ENV_ID, uncertainty="paper", init="paper", record_trajectory=False))
        env.action_space.seed(0)
        succ = exits = jams = pushes = 0
        nearest, angle_at_nearest, pos_ok, ang_ok = [], [], 0, 0
        for i in tqdm(range(episodes), desc=f"random {name}", leave=False):
            env.reset(seed=EVAL_SEED_START + i)
            done, best, best_angle, got_pos, got_ang = False, math.inf, 90.0, False, False
            while not done:
                _, _, terminated, truncated, info = env.step(env.action_space.sample())
                pushes += 1
                jams += int(info["jammed"])
                d, a = final_errors(info)
                got_pos |= d <= 76.0
                got_ang |= a <= 5.0
                if d < best:
                    best, best_angle = d, a
                done = terminated or truncated
            succ += int(info["is_success"])
            exits += int(not info["in_view"])
            pos_ok += got_pos
            ang_ok += got_ang
            nearest.append(best)
            angle_at_nearest.append(best_angle)
        out[name] = {
            "episodes": episodes,
            "successes": succ,
            "fov_exits": exits,
            "jams_per_push": jams / pushes,
            "pushes": pushes,
            "episodes_ever_within_76um": pos_ok,
            "episodes_ever_within_5deg": ang_ok,
            "median_nearest_um": float(np.median(nearest)),
            "median_angle_at_nearest_deg": float(np.median(angle_at_nearest)),
        }
    return out


def success_window(starts: int) -> dict:
    """Sweep the planner's final push length from its post-rotation states."""
    widths, centres = [], []
    env = gym.make(ENV_ID, uncertainty="paper", init="paper", record_trajectory=False)
    probe = gym.make(ENV_ID, uncertainty="paper", init="paper", record_trajectory=False)
    agent = PlannerAgent("paper")
    offsets = np.arange(-300.0, 300.1, 5.0)
    for i in tqdm(range(starts), desc="success window", leave=False):
        seed = EVAL_SEED_START + 10_000 + i
        obs, _ = env.reset(seed=seed)
        first, _ = agent.predict(obs)
        obs, _, terminated, _, _ = env.step(first)
        if terminated:
            continue
        final, _ = agent.predict(obs)
        ok = []
        for off in offsets:  # replay the episode's first push, then the varied last one
            probe.reset(seed=seed)
            probe.step(first)
            a = dict(final)
            a["push_um"] = np.float32(np.clip(float(final["push_um"]) + off, *PUSH_RANGE_UM))
            _, _, _, _, info = probe.step(a)
            ok.append(info["is_success"])
        ok = np.array(ok)
        if ok.any():
            widths.append(float(ok.sum() * 5.0))
            centres.append(float(offsets[ok].mean()))
    push_span = PUSH_RANGE_UM[1] - PUSH_RANGE_UM[0]
    width = float(np.median(widths)) if widths else 0.0
    return {
        "starts": starts,
        "with_a_window": len(widths),
        "median_window_um": width,
        "min_window_um": float(min(widths)) if widths else 0.0,
        "window_fraction_of_flat_push_range": width / push_span,
        "window_in_goal_frame_units": width / 1000.0,
        "flat_box_units_per_um": 2.0 / push_span,
    }


def policy_behaviour(run_dir: Path, episodes: int) -> dict:
    """Deterministic episodes of a trained run: its pushes and where the part ends."""
    agent = PPOAgent(run_dir)
    env = gym.make(ENV_ID, **agent.config.env_kwargs)
    rows, pushes = [], []
    for i in tqdm(range(episodes), desc=f"policy {run_dir.name}", leave=False):
        obs, info = env.reset(seed=EVAL_SEED_START + 20_000 + i)
        done, k, jams = False, 0, 0
        while not done:
            action, _ = agent.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            pushes.append(
                {
                    "push_index": k,
                    "speed": int(action["speed"]),
                    "stp": int(action["stp"]),
                    "dtp_height_um": float(action["dtp_height_um"]),
                    "stp_height_um": float(action["stp_height_um"]),
                    "push_um": float(action["push_um"]),
                    "jammed": bool(info["jammed"]),
                }
            )
            k += 1
            jams += int(info["jammed"])
            done = terminated or truncated
        d, a = final_errors(info)
        rows.append(
            {
                "success": bool(info["is_success"]),
                "pushes": k,
                "jams": jams,
                "fov_exit": not info["in_view"],
                "position_error_um": d,
                "angle_error_deg": a,
                "final_pose": [float(v) for v in info["true_pose"]],
            }
        )
    first = [p for p in pushes if p["push_index"] == 0]
    later = [p for p in pushes if p["push_index"] > 0]

    def describe(ps):
        if not ps:
            return {}
        return {
            "n": len(ps),
            "stp_used": float(np.mean([p["stp"] for p in ps])),
            "speed_counts": np.bincount([p["speed"] for p in ps], minlength=3).tolist(),
            "median_dtp_height_um": float(np.median([p["dtp_height_um"] for p in ps])),
            "median_stp_height_um": float(np.median([p["stp_height_um"] for p in ps])),
            "median_push_um": float(np.median([p["push_um"] for p in ps])),
            "jam_rate": float(np.mean([p["jammed"] for p in ps])),
        }

    scalars = read_scalars(run_dir / "tb")
    return {
        "run_dir": str(run_dir),
        "episodes": episodes,
        "successes": sum(r["success"] for r in rows),
        "fov_exits": sum(r["fov_exit"] for r in rows),
        "jams": sum(r["jams"] for r in rows),
        "mean_pushes": float(np.mean([r["pushes"] for r in rows])),
        "median_position_error_um": float(np.median([r["position_error_um"] for r in rows])),
        "median_angle_error_deg": float(np.median([r["angle_error_deg"] for r in rows])),
        "first_push": describe(first),
        "later_pushes": describe(later),
        "curves": {
            k: scalars[k]
            for k in (
                "eval/success_rate",
                "eval/mean_return",
                "rollout/ep_rew_mean",
                "eval/median_position_error_um",
                "eval/median_angle_error_deg",
            )
            if k in scalars
        },
        "rows": rows,
    }


def plot(behaviours: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for name, b in behaviours.items():
        c = b["curves"]
        for ax, tag in zip(axes[:2], ("eval/success_rate", "eval/median_position_error_um"), strict=True):
            if tag in c:
                steps, values = zip(*c[tag], strict=True)
                ax.plot(steps, values, marker="o", markersize=3, label=name)
        pos = [r["position_error_um"] for r in b["rows"]]
        ang = [r["angle_error_deg"] for r in b["rows"]]
        axes[2].scatter(pos, ang, s=8, alpha=0.6, label=name)
    axes[0].set_title("held-out success rate during training")
    axes[1].set_title("median final position error (µm)")
    axes[1].set_yscale("log")
    axes[2].set_title("final errors of the trained policy")
    axes[2].set_xscale("log")
    axes[2].set_xlabel("position error (µm)")
    axes[2].set_ylabel("angle error (°)")
    axes[2].axvline(76.0, color="k", lw=0.8, ls="--")
    axes[2].axhline(5.0, color="k", lw=0.8, ls="--")
    for ax in axes[:2]:
        ax.set_xlabel("timesteps")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_markdown(result: dict, path: Path, command: str) -> None:
    lines = [
        "# Why PPO fails on the raw action space, and what changes it",
        "",
        f"Written by `{command}`; the numbers are in `diagnosis.json`.",
        "",
        '## 1. Random exploration (`paper` set, `init="paper"`, 10 pushes)',
        "",
        "| actions | episodes | successes | ever within 76 µm | ever within 5° | view exits | "
        "jams per push | median nearest (µm) | angle there (°) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in result["random"].items():
        lines.append(
            f"| {name} | {r['episodes']} | {r['successes']} | {r['episodes_ever_within_76um']} | "
            f"{r['episodes_ever_within_5deg']} | {r['fov_exits']} | {r['jams_per_push']:.3f} | "
            f"{r['median_nearest_um']:.0f} | {r['median_angle_at_nearest_deg']:.1f} |"
        )
    w = result["window"]
    total_succ = sum(r["successes"] for r in result["random"].values())
    total_eps = sum(r["episodes"] for r in result["random"].values())
    lines += [
        "",
        f"Random exploration reaches the goal in {total_succ} of {total_eps} episodes. Success needs a "
        "rotation set-up (STP on, the DTP high and the STP low, or the mirror) followed by an x push "
        "of the right length; random pushes come within 76 µm or within 5° now and then, but almost "
        "never both at once.",
        "",
        "## 2. How narrow the final push is",
        "",
        f"From {w['with_a_window']} of {w['starts']} post-rotation states of the planner, the final "
        f"push's length was swept in 5 µm steps: the window that succeeds is **{w['median_window_um']:.0f} "
        f"µm** wide (median; narrowest {w['min_window_um']:.0f} µm). Under `FlatBoxAction` that is "
        f"{100 * w['window_fraction_of_flat_push_range']:.1f}% of the push range, and its centre moves "
        "with the sensed x, so the policy must learn the travel as a precise function of the "
        "observation. Under `GoalFrameAction` the same window is "
        f"{w['window_in_goal_frame_units']:.3f} of the action's unit around a constant (`a[2] ≈ 0`).",
        "",
    ]
    lines += ["## 3. What trained policies do", ""]
    for name, b in result["policies"].items():
        lines += [
            f"### {name} (`{b['run_dir']}`)",
            "",
            f"{b['successes']} of {b['episodes']} held-out episodes succeed; {b['fov_exits']} leave the "
            f"view; {b['jams']} jammed pushes; {b['mean_pushes']:.1f} pushes per episode. Median final "
            f"error {b['median_position_error_um']:.0f} µm and {b['median_angle_error_deg']:.1f}°.",
            "",
            "| pushes | n | STP used | speeds (140/75/7.4) | DTP height (µm) | STP height (µm) | "
            "push (µm) | jam rate |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for label, key in (("first", "first_push"), ("later", "later_pushes")):
            d = b[key]
            if d:
                lines.append(
                    f"| {label} | {d['n']} | {d['stp_used']:.2f} | {d['speed_counts']} | "
                    f"{d['median_dtp_height_um']:.0f} | {d['median_stp_height_um']:.0f} | "
                    f"{d['median_push_um']:.0f} | {d['jam_rate']:.3f} |"
                )
        c = b["curves"].get("eval/success_rate")
        if c:
            lines += [
                "",
                "held-out success during training: " + ", ".join(f"{s // 1000}k: {v:.2f}" for s, v in c),
            ]
        lines.append("")
    naive = next((b for name, b in result["policies"].items() if name.startswith("naive")), None)
    if naive is not None:
        f, later = naive["first_push"], naive["later_pushes"]
        lines += [
            "## Reading",
            "",
            f"The naive policy's first push jams in {100 * f['jam_rate']:.0f}% of episodes and its later "
            f"pushes are short (median {later.get('median_push_um', float('nan')):.0f} µm): it collects the "
            "shaping reward of turning the part part-way but leaves it "
            f"{naive['median_position_error_um']:.0f} µm from the slot (median), at "
            f"{naive['median_angle_error_deg']:.0f}°. The reward for success is never seen (random "
            f"exploration: {total_succ} in {total_eps}), and the last push must fall in a "
            f"{w['median_window_um']:.0f} µm window whose place moves with the sensed x, so PPO has no "
            "gradient towards it. Expressing the push as a target x in the goal's frame "
            "(`GoalFrameAction`, docs/ppo.md) makes that window a constant region of the action space; "
            "the rest of the task (when and how to rotate) PPO then learns by itself.",
            "",
        ]
    lines += ["![curves and final errors](diagnosis_curves.png)", ""]
    path.write_text("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--naive", type=Path, help="run folder of configs/ppo/naive.yaml")
    parser.add_argument(
        "--goal-frame",
        type=Path,
        action="append",
        default=[],
        help="run folder(s) of a goal-frame config (repeatable)",
    )
    parser.add_argument("--random-episodes", type=int, default=2000)
    parser.add_argument("--window-starts", type=int, default=20)
    parser.add_argument("--policy-episodes", type=int, default=200)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    runs = {}
    if args.naive:
        runs["naive (FlatBoxAction, SB3 defaults)"] = args.naive
    for path in args.goal_frame:
        runs[f"goal frame ({path})"] = path
    for path in runs.values():
        if not (path / "best_model.zip").is_file():
            print(f"error: {path} is not a finished training run (no best_model.zip)", file=sys.stderr)
            return 2
    args.out.mkdir(parents=True, exist_ok=True)
    result = {
        "random": random_exploration(args.random_episodes),
        "window": success_window(args.window_starts),
        "policies": {name: policy_behaviour(path, args.policy_episodes) for name, path in runs.items()},
    }
    command = "python scripts/diagnose_ppo.py " + " ".join(argv if argv is not None else sys.argv[1:])
    result["command"] = command
    (args.out / "diagnosis.json").write_text(json.dumps(result, indent=1))
    plot(result["policies"], args.out / "diagnosis_curves.png")
    write_markdown(result, args.out / "diagnosis.md", command)
    print((args.out / "diagnosis.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
