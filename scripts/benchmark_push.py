"""Time a typical 1000 µm push and show where the time goes.

Usage::

    .venv/bin/python scripts/benchmark_push.py [--pushes 2000] [--out results/benchmark_push.json]

For each of three typical pushes (one-point sticking that turns to sliding, a
to-two-contact push, the STP+DTP rotation) from randomised starts, it times
:func:`meso_gym.physics.simulator.simulate_push` at the default step, with both solvers, and
measures the accuracy of that step (final-pose change when the step is halved). It then
splits one push's time into input checks, the compiled kernel and building the result,
and prints a cProfile of the Python side. Figures go to stdout and to ``--out``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import platform
import pstats
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from meso_gym.physics import contact, fixed_step
from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point
from meso_gym.physics.simulator import DEFAULT_STEP_UM, simulate_push

TARGET_MS = 2.0
PUSH_UM = 1000.0
SPEED_UM_S = 140.0


@dataclass
class Args:
    pushes: int = 2000
    """Pushes timed per scenario and solver (the Lemke reference gets a tenth)."""
    out: Path = Path("results/benchmark_push.json")
    """Where to write the figures (JSON; a Markdown summary goes beside it)."""
    seed: int = 0
    """Seed of the randomised starts."""


def scenario(name: str, rng: np.random.Generator, p: ModelParams) -> dict:
    """Keyword arguments of one randomised push of the named kind."""
    jitter = rng.uniform(-5.0, 5.0, size=3) * np.array([1.0, 1.0, math.radians(0.3) / 5.0])
    if name == "one_point":
        pose = np.array([2060.4, -9.2, math.pi / 2]) + jitter
        return dict(pose=pose, params=p, arrangement="stp",
                    pusher_um=long_edge_point(pose, rng.uniform(150.0, 400.0), p))
    if name == "t2":
        pose = np.array([2060.4, -9.2, math.pi / 2 - math.radians(6.0)]) + jitter
        return dict(pose=pose, params=p, arrangement="dtp",
                    pusher_um=long_edge_point(pose, rng.uniform(200.0, 300.0), p, standoff_um=40.0))
    if name == "rotation":
        pose = np.array([0.0, 0.0, math.pi / 2]) + jitter
        dv = rng.uniform(900.0, 950.0)
        return dict(pose=pose, params=p, arrangement="dtp+stp",
                    pusher_um=dtp_top_from_bottom(np.array([p.width / 2 + 8.0, dv / 2]), p),
                    stp_um=np.array([-p.width / 2 - 8.0, -dv / 2]))
    raise ValueError(name)


def time_pushes(name: str, n: int, solver: str, rng: np.random.Generator, p: ModelParams):
    times, sizes, steps = [], [], []
    for _ in tqdm(range(n), desc=f"{name:>9} {solver:>5}", leave=False):
        kw = scenario(name, rng, p)
        t0 = time.perf_counter()
        r = simulate_push(**kw, speed_um_s=SPEED_UM_S, duration_s=PUSH_UM / SPEED_UM_S, solver=solver)
        times.append(time.perf_counter() - t0)
        sizes.append(r.nbytes)
        steps.append(r.n_steps)
    ms = np.array(times) * 1e3
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
            "mean_us_per_step": float(np.mean(ms) * 1e3 / np.mean(steps)),
            "median_result_bytes": int(np.median(sizes)), "pushes": n}


def accuracy(name: str, rng: np.random.Generator, p: ModelParams, n: int = 50):
    """Largest final-pose change over ``n`` pushes when the default step is halved."""
    worst_um, worst_deg = 0.0, 0.0
    for _ in range(n):
        kw = scenario(name, rng, p)
        a = simulate_push(**kw, speed_um_s=SPEED_UM_S, duration_s=PUSH_UM / SPEED_UM_S)
        b = simulate_push(**kw, speed_um_s=SPEED_UM_S, duration_s=PUSH_UM / SPEED_UM_S,
                          step_um=DEFAULT_STEP_UM / 2)
        worst_um = max(worst_um, float(np.linalg.norm(a.final_pose[:2] - b.final_pose[:2])))
        worst_deg = max(worst_deg, math.degrees(abs(a.final_pose[2] - b.final_pose[2])))
    return {"halving_step_max_change_um": worst_um, "halving_step_max_change_deg": worst_deg}


def breakdown(p: ModelParams, rng: np.random.Generator, n: int = 2000):
    """Split one push into the compiled kernel and the Python around it."""
    kw = scenario("one_point", rng, p)
    tips0 = np.zeros((3, 2))
    tips0[0] = kw["pusher_um"]
    present = np.array([True, False, False])
    vel = np.zeros((3, 2))
    vel[0] = (-SPEED_UM_S, 0.0)
    args = (np.asarray(kw["pose"]), tips0, present, vel, PUSH_UM / SPEED_UM_S, DEFAULT_STEP_UM, 25.0,
            p.mu, p.e_x / p.e_theta_um2, p.length / 2, p.width / 2, contact.SOLVER_MODES)
    t0 = time.perf_counter()
    for _ in range(n):
        fixed_step.push_kernel(*args)
    kernel_ms = (time.perf_counter() - t0) / n * 1e3
    t0 = time.perf_counter()
    for _ in range(n):
        simulate_push(**kw, speed_um_s=SPEED_UM_S, duration_s=PUSH_UM / SPEED_UM_S)
    total_ms = (time.perf_counter() - t0) / n * 1e3
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(500):
        simulate_push(**kw, speed_um_s=SPEED_UM_S, duration_s=PUSH_UM / SPEED_UM_S)
    prof.disable()
    stream = io.StringIO()
    pstats.Stats(prof, stream=stream).sort_stats("tottime").print_stats(8)
    return {"kernel_ms": kernel_ms, "python_overhead_ms": total_ms - kernel_ms, "total_ms": total_ms,
            "kernel_fraction": kernel_ms / total_ms}, stream.getvalue()


def main(args: Args) -> dict:
    p = ModelParams()
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    simulate_push(**scenario("one_point", rng, p), speed_um_s=SPEED_UM_S, duration_s=1.0)
    simulate_push(**scenario("rotation", rng, p), speed_um_s=SPEED_UM_S, duration_s=1.0, solver="lemke")
    warmup_s = time.perf_counter() - t0
    report = {"command": " ".join([Path(sys.executable).name, *sys.argv]),
              "machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
              "push_um": PUSH_UM, "speed_um_s": SPEED_UM_S, "step_um": DEFAULT_STEP_UM,
              "target_median_ms": TARGET_MS, "first_call_s (compile or cache load)": warmup_s,
              "scenarios": {}}
    for name in ("one_point", "t2", "rotation"):
        row = {"modes": time_pushes(name, args.pushes, "modes", rng, p),
               "lemke": time_pushes(name, max(args.pushes // 10, 20), "lemke", rng, p)}
        row.update(accuracy(name, rng, p))
        report["scenarios"][name] = row
    report["breakdown_one_point"], profile_text = breakdown(p, rng)
    worst = max(s["modes"]["median_ms"] for s in report["scenarios"].values())
    report["worst_median_ms"] = worst
    report["meets_target"] = worst <= TARGET_MS

    lines = [f"# Push benchmark\n\n`{report['command']}` on {report['machine']}\n",
             f"A {PUSH_UM:.0f} µm push at {SPEED_UM_S} µm/s, step {DEFAULT_STEP_UM} µm. Target: median "
             f"≤ {TARGET_MS} ms.\n",
             "| push | median ms (modes) | p90 ms | µs/step | median ms (Lemke) | result bytes "
             "| Δpose on halving the step (µm, °) |",
             "|---|---|---|---|---|---|---|"]
    for name, s in report["scenarios"].items():
        m, lk = s["modes"], s["lemke"]
        lines.append(f"| {name} | {m['median_ms']:.3f} | {m['p90_ms']:.3f} | {m['mean_us_per_step']:.2f} | "
                     f"{lk['median_ms']:.3f} | {m['median_result_bytes']} | "
                     f"{s['halving_step_max_change_um']:.3f}, {s['halving_step_max_change_deg']:.4f} |")
    b = report["breakdown_one_point"]
    lines += ["", f"Where the time goes (one-point push): kernel {b['kernel_ms']:.3f} ms, Python around it "
              f"{b['python_overhead_ms']:.3f} ms ({100 * b['kernel_fraction']:.0f}% in the kernel).", "",
              "```", profile_text.strip(), "```", ""]
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(text)
    return report


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pushes", type=int, default=Args.pushes)
    parser.add_argument("--out", type=Path, default=Args.out)
    parser.add_argument("--seed", type=int, default=Args.seed)
    ns = parser.parse_args()
    if ns.pushes < 1:
        parser.error("--pushes must be >= 1")
    main(Args(pushes=ns.pushes, out=ns.out, seed=ns.seed))
