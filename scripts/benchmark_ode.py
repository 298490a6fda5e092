"""The event-driven ODE push integrator against the fixed-step kernel: accuracy and speed.

Usage::

    .venv/bin/python scripts/benchmark_ode.py [--random 300] [--per-kind 40] [--repeats 5]
        [--out results/benchmark_ode.json]

For each push set (the paper's primitives, random pushes of every arrangement, and
contact-rich pushes between the DTP and a still STP) it runs
:func:`meso_gym.physics.event_driven.push_kernel_ode` at the default step (2 µm) and
:func:`meso_gym.physics.fixed_step.push_kernel` at the default step and at the fine step 0.25 µm
(the reference), and reports

* accuracy: the final pose and the largest deviation along the path (at the ODE
  kernel's sample times, the reference sampled every 0.25 µm and interpolated) from the
  fine reference, for both kernels at the default step; jams detected by each;
* where the ODE kernel is off the fine reference by more than 1 µm or 0.05°, or
  disagrees on a jam, the reference at 1/16 and 1/64 of its step, to show whether the
  fine reference itself is converged there;
* speed: steps per push and kernel µs per push (a compiled loop over the pushes, the
  best of ``--repeats`` interleaved runs, so Python's call overhead is not counted) for
  both kernels at the default step, with and without a kept record.

The figures go to stdout, to ``--out`` (JSON) and to a Markdown summary beside it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

from meso_gym.physics import contact, fixed_step
from meso_gym.physics.event_driven import STAT_NAMES, push_kernel_ode, push_kernel_ode_stats
from meso_gym.physics.model import ModelParams, dtp_tips, dtp_top_from_bottom, long_edge_point
from meso_gym.physics.simulator import probe_tips

DEFAULT_STEP_UM = 2.0
FINE_STEP_UM = 0.25
RECORD_UM = 25.0
TOL_UM = 1.0
TOL_DEG = 0.05


def kernel_args(pose, params: ModelParams, pusher_um, *, speed_um_s: float, duration_s: float,
                arrangement: str = "dtp", stp_um=None, direction=(-1.0, 0.0)) -> tuple:
    """The kernel's arguments (before ``step_um``) as :func:`meso_gym.physics.simulator.simulate_push`
    builds them: ``(q0, tips0, tip_present, tip_vel, duration_s)`` and ``(mu, inv_rho2,
    half_l, half_w)``."""
    tips, present, velocity = probe_tips(pusher_um, params, arrangement, stp_um, direction,
                                         speed_um_s)
    return ((np.array(pose, dtype=float), tips, present, velocity, float(duration_s)),
            (float(params.mu), params.e_x / params.e_theta_um2, 0.5 * params.length, 0.5 * params.width))


def call(kernel, push: dict, step_um: float, record_um: float = RECORD_UM,
         solver: int = contact.SOLVER_MODES, keep_records: bool = True):
    """Run ``kernel`` (either kernel, or :func:`push_kernel_ode_stats`) on ``push``."""
    (q0, tips, present, vel, duration), (mu, inv_rho2, half_l, half_w) = push["args"]
    return kernel(q0, tips, present, vel, duration, step_um, record_um, mu, inv_rho2, half_l, half_w,
                  solver, keep_records)


def _push(kind: str, pose, params, pusher, speed, travel_um, arrangement, stp=None) -> dict:
    return {"kind": kind, "speed": float(speed),
            "args": kernel_args(pose, params, pusher, speed_um_s=speed, duration_s=travel_um / speed,
                                arrangement=arrangement, stp_um=stp)}


def _gap(pose, params: ModelParams, point) -> float:
    return contact.tip_geometry(pose[0], pose[1], pose[2], point[0], point[1], 0.5 * params.length,
                            0.5 * params.width)[0]


def clear_along_x(pose, params: ModelParams, tips_um, standoff_um: float, side: float) -> float:
    """The x shift (µm, towards ``side`` = ±1) that leaves the nearest of ``tips_um``
    exactly ``standoff_um`` from the part (bisection; the tips move together)."""
    tips = np.atleast_2d(np.asarray(tips_um, dtype=float))

    def nearest(shift):
        return min(_gap(pose, params, tip + np.array([side * shift, 0.0])) for tip in tips)

    lo, hi = -3000.0, 3000.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if nearest(mid) < standoff_um else (lo, mid)
    return hi * side


def paper_primitives(per_kind: int, seed: int) -> list[dict]:
    """The paper's pushes from randomised starts, ``per_kind`` of each kind:

    * ``stp_stick``: one-point STP push at ``|d2| ≤ 400 µm`` near ``θ = π/2`` (sticks,
      turns the part, may turn to sliding);
    * ``stp_slide``: the same at ``480 ≤ |d2| ≤ 700 µm`` (slides);
    * ``tilt``: one-point STP push at ``|d2| = 300 ± 50 µm`` from a start tilted up to 20°
      (Lemma 1's sticking rotation and its end);
    * ``t2``: the DTP's to-two-contact push from a start tilted 2–12°, top tip at
      ``d2 ∈ [150, 450] µm`` 40 µm off the edge (one-point, then two-point sticking);
    * ``rotation``: the DTP and a still STP turning the part from ``π/2`` (eq. 6–7), tip
      separation 870–960 µm (the narrower ones jam part-way, as the paper's minimum does).
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(per_kind):
        p = ModelParams(mu=rng.uniform(0.30, 0.36))
        pose = np.array([2000.0 + rng.uniform(-50, 50), rng.uniform(-50, 50),
                         math.pi / 2 + math.radians(rng.uniform(-1.0, 1.0))])
        d2 = rng.choice([-1.0, 1.0]) * rng.uniform(50.0, 400.0)
        out.append(_push("stp_stick", pose, p, long_edge_point(pose, d2, p, rng.uniform(0.0, 20.0)),
                         rng.choice([140.0, 75.0]), rng.uniform(400.0, 1500.0), "stp"))
        d2 = rng.choice([-1.0, 1.0]) * rng.uniform(480.0, 700.0)
        out.append(_push("stp_slide", pose, p, long_edge_point(pose, d2, p, rng.uniform(0.0, 20.0)),
                         rng.choice([140.0, 75.0]), rng.uniform(400.0, 1500.0), "stp"))
        tilted = pose.copy()
        tilted[2] = math.pi / 2 + math.radians(rng.uniform(-20.0, 20.0))
        d2 = rng.choice([-1.0, 1.0]) * rng.uniform(250.0, 350.0)
        out.append(_push("tilt", tilted, p, long_edge_point(tilted, d2, p, 5.0), 140.0,
                         rng.uniform(300.0, 1200.0), "stp"))
        tilted = pose.copy()
        tilted[2] = math.pi / 2 + rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(2.0, 12.0))
        top = long_edge_point(tilted, rng.uniform(150.0, 450.0), p)
        top[0] += clear_along_x(tilted, p, dtp_tips(top, p), 40.0, 1.0)
        out.append(_push("t2", tilted, p, top, rng.choice([140.0, 75.0]), rng.uniform(300.0, 1000.0),
                         "dtp"))
        dv = rng.uniform(870.0, 960.0)
        start = np.array([0.0, 0.0, math.pi / 2])
        top = dtp_top_from_bottom(np.array([p.width / 2 + rng.uniform(0.0, 10.0), dv / 2]), p)
        stp = np.array([-p.width / 2 - rng.uniform(0.0, 10.0), -dv / 2])
        out.append(_push("rotation", start, p, top, 140.0, rng.uniform(1000.0, 2500.0), "dtp+stp", stp))
    return out


def random_pushes(n: int, seed: int) -> list[dict]:
    """``n`` pushes of every arrangement from random tilted poses, probes clear of the part,
    long enough that many end in jams: the generator of ``tests/test_batch.py``."""
    rng = np.random.default_rng(seed)
    out = []
    for j in range(n):
        pose = np.array([2000.0 + rng.uniform(-100, 100), rng.uniform(-50, 50),
                         math.pi / 2 + rng.uniform(-0.6, 0.6)])
        params = ModelParams(mu=rng.uniform(0.2, 0.5), beta=rng.uniform(-0.02, 0.02),
                             e_theta=rng.uniform(40.0, 80.0))
        pusher = [pose[0] + 920 + rng.uniform(0, 30), pose[1] + rng.uniform(-300, 700)]
        arrangement = ("dtp", "stp", "dtp+stp")[j % 3]
        stp = [pose[0] - 920 - rng.uniform(0, 30), pose[1] + rng.uniform(-400, 400)]
        speed = (7.4, 140.0)[j % 2]
        travel = rng.uniform(0.0, 2500.0)
        out.append(_push("random_" + arrangement, pose, params, pusher, speed, travel, arrangement,
                         stp if arrangement == "dtp+stp" else None))
    return out


def contact_rich_pushes(n: int, seed: int) -> list[dict]:
    """``n`` pushes of the DTP against a part held by the still STP on its far side (both
    0–20 µm clear of it, at random heights, from tilts up to ±15°): up to three contacts,
    turns, wedges and jams."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = ModelParams(mu=rng.uniform(0.2, 0.45), beta=rng.uniform(-0.01, 0.01))
        pose = np.array([0.0, 0.0, math.pi / 2 + math.radians(rng.uniform(-15.0, 15.0))])
        bottom = np.array([0.0, rng.uniform(-200.0, 700.0)])
        top = dtp_top_from_bottom(bottom, p)
        top[0] += clear_along_x(pose, p, dtp_tips(top, p), rng.uniform(0.0, 20.0), 1.0)
        stp = np.array([0.0, rng.uniform(-700.0, 200.0)])
        stp[0] += clear_along_x(pose, p, stp, rng.uniform(0.0, 20.0), -1.0)
        out.append(_push("contact_rich", pose, p, top, 140.0, rng.uniform(300.0, 2000.0), "dtp+stp", stp))
    return out


def _start_ok(push: dict) -> bool:
    out = call(fixed_step.push_kernel, push, DEFAULT_STEP_UM, keep_records=False)
    return out[8] != fixed_step.STATUS_BAD_START


def deviation(out, ref, speed_um_s: float) -> dict:
    """Final-pose and along-path deviation of kernel output ``out`` from the fine
    reference ``ref`` (kept every 0.25 µm of travel): µm and degrees; and the probe
    travel (µm) at which each ended."""
    fo, fr = out[2][-1], ref[2][-1]
    t_o, q_o = out[1], out[2]
    t_r, q_r = ref[1], ref[2]
    m = t_o <= t_r[-1] + 1e-12
    path_um = path_deg = 0.0
    if m.any():
        qi = np.stack([np.interp(t_o[m], t_r, q_r[:, c]) for c in range(3)], axis=1)
        path_um = float(np.max(np.hypot(qi[:, 0] - q_o[m, 0], qi[:, 1] - q_o[m, 1])))
        path_deg = float(np.degrees(np.max(np.abs(qi[:, 2] - q_o[m, 2]))))
    return {"final_um": float(np.hypot(fo[0] - fr[0], fo[1] - fr[1])),
            "final_deg": float(math.degrees(abs(fo[2] - fr[2]))),
            "path_um": path_um, "path_deg": path_deg,
            "jam": bool(out[8] == fixed_step.STATUS_JAMMED),
            "ref_jam": bool(ref[8] == fixed_step.STATUS_JAMMED),
            "end_um": float(t_o[-1] * speed_um_s), "ref_end_um": float(t_r[-1] * speed_um_s)}


def within(d: dict, tol_um: float = TOL_UM, tol_deg: float = TOL_DEG) -> bool:
    """Whether a :func:`deviation` is within the tolerances with the same jam outcome."""
    return (d["jam"] == d["ref_jam"] and d["final_um"] <= tol_um and d["final_deg"] <= tol_deg
            and d["path_um"] <= tol_um and d["path_deg"] <= tol_deg)


def finer_references(push: dict, ode_out) -> list[dict]:
    """The ODE kernel against the reference at 1/4, 1/16 and 1/64 of the fine step, for a
    push where it is off the fine reference (is the reference converged there?). The
    last row also holds ``fine_vs_finest``: the fine reference against the finest."""
    rows = []
    fine_ref = prev = call(fixed_step.push_kernel, push, FINE_STEP_UM, record_um=FINE_STEP_UM)
    for div in (4, 16, 64):
        step = FINE_STEP_UM / div
        ref = call(fixed_step.push_kernel, push, step, record_um=FINE_STEP_UM)
        d = deviation(ode_out, ref, push["speed"])
        d["ref_step_um"] = step
        d["ref_change_um"] = float(np.hypot(*(ref[2][-1][:2] - prev[2][-1][:2])))
        d["ref_change_deg"] = float(math.degrees(abs(ref[2][-1][2] - prev[2][-1][2])))
        rows.append(d)
        prev = ref
    rows[-1]["fine_vs_finest"] = deviation(fine_ref, prev, push["speed"])
    return rows


def explained_by_the_reference(finer: list[dict]) -> bool:
    """Whether a push off the fine reference is the reference's error: the ODE kernel is
    within tolerance of the finest reference (1/64 of the fine step) and the fine
    reference is not."""
    return within(finer[-1]) and not within(finer[-1]["fine_vs_finest"])


def accuracy(name: str, pushes: list[dict]) -> dict:
    """Deviations of both kernels at the default step from the fine reference."""
    worst = {k: {"final_um": 0.0, "final_deg": 0.0, "path_um": 0.0, "path_deg": 0.0}
             for k in ("ode", "fixed_step", "ode_within_tolerance")}
    jams = {"ode": 0, "fixed_step": 0, "reference": 0}
    jam_mismatch = {"ode": 0, "fixed_step": 0}
    outside = []
    for j, push in enumerate(pushes):
        ref = call(fixed_step.push_kernel, push, FINE_STEP_UM, record_um=FINE_STEP_UM)
        ode = call(push_kernel_ode, push, DEFAULT_STEP_UM)
        fixed = call(fixed_step.push_kernel, push, DEFAULT_STEP_UM)
        jams["reference"] += int(ref[8] == fixed_step.STATUS_JAMMED)
        for key, out in (("ode", ode), ("fixed_step", fixed)):
            d = deviation(out, ref, push["speed"])
            for m in worst[key]:
                worst[key][m] = max(worst[key][m], d[m])
            jams[key] += int(d["jam"])
            jam_mismatch[key] += int(d["jam"] != d["ref_jam"])
            if key == "ode" and within(d):
                for m in worst["ode_within_tolerance"]:
                    worst["ode_within_tolerance"][m] = max(worst["ode_within_tolerance"][m], d[m])
            if key == "ode" and not within(d):
                finer = finer_references(push, ode)
                outside.append({"set": name, "index": j, "kind": push["kind"],
                                "vs_fine_reference": d, "vs_finer_references": finer,
                                "explained_by_the_reference": explained_by_the_reference(finer)})
    return {"pushes": len(pushes), "worst": worst, "jams": jams, "jam_mismatches": jam_mismatch,
            "ode_outside_tolerance": outside}


def _stack(pushes: list[dict]):
    cols = list(zip(*[p["args"][0] + p["args"][1] for p in pushes], strict=True))
    return tuple(np.array(c) for c in cols)


@numba.njit
def _loop_fixed(q0, tips, present, vel, duration, mu, inv_rho2, half_l, half_w, step_um, record_um,
                keep):
    acc = 0.0
    steps = 0
    for j in range(q0.shape[0]):
        out = fixed_step.push_kernel(q0[j], tips[j], present[j], vel[j], duration[j], step_um, record_um,
                                  mu[j], inv_rho2[j], half_l[j], half_w[j], 0, keep)
        acc += out[2][out[0] - 1, 0]
        steps += out[9]
    return acc, steps


@numba.njit
def _loop_ode(q0, tips, present, vel, duration, mu, inv_rho2, half_l, half_w, step_um, record_um,
              keep):
    acc = 0.0
    steps = 0
    for j in range(q0.shape[0]):
        out = push_kernel_ode(q0[j], tips[j], present[j], vel[j], duration[j], step_um, record_um,
                              mu[j], inv_rho2[j], half_l[j], half_w[j], 0, keep)
        acc += out[2][out[0] - 1, 0]
        steps += out[9]
    return acc, steps


def speed(pushes: list[dict], repeats: int) -> dict:
    """Kernel µs per push and steps per push of both kernels at the default step."""
    arrays = _stack(pushes)
    row = {}
    for keep in (True, False):
        best = {"fixed_step": math.inf, "ode": math.inf}
        steps = {}
        for _ in range(repeats):  # interleaved, so that a busy machine slows both alike
            for key, loop in (("fixed_step", _loop_fixed), ("ode", _loop_ode)):
                t0 = time.perf_counter()
                _, n = loop(*arrays, DEFAULT_STEP_UM, RECORD_UM, keep)
                best[key] = min(best[key], time.perf_counter() - t0)
                steps[key] = n / len(pushes)
        tag = "records" if keep else "no_records"
        for key in best:
            row[f"{key}_us_per_push_{tag}"] = best[key] / len(pushes) * 1e6
        row[f"speedup_{tag}"] = best["fixed_step"] / best["ode"]
        row["fixed_step_steps_per_push"] = steps["fixed_step"]
        row["ode_steps_per_push"] = steps["ode"]
    row["steps_ratio"] = row["fixed_step_steps_per_push"] / row["ode_steps_per_push"]
    stats = np.mean([call(push_kernel_ode_stats, p, DEFAULT_STEP_UM, keep_records=False)[13]
                     for p in pushes], axis=0)
    row["ode_work_per_push"] = {name: float(v) for name, v in zip(STAT_NAMES, stats, strict=True)}
    return row


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--random", type=int, default=300, help="random pushes (default 300)")
    parser.add_argument("--per-kind", type=int, default=40, help="paper pushes of each kind (default 40)")
    parser.add_argument("--contact-rich", type=int, default=100, help="contact-rich pushes (default 100)")
    parser.add_argument("--repeats", type=int, default=5, help="timing repeats (default 5)")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--out", type=Path, default=Path("results/benchmark_ode.json"))
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    sets = {"paper_primitives": paper_primitives(args.per_kind, args.seed),
            "random": random_pushes(args.random, args.seed),
            "contact_rich": contact_rich_pushes(args.contact_rich, args.seed)}
    sets = {k: [p for p in v if _start_ok(p)] for k, v in sets.items()}
    for loop in (_loop_fixed, _loop_ode):  # compile (or load from the cache)
        loop(*_stack(sets["paper_primitives"][:2]), DEFAULT_STEP_UM, RECORD_UM, True)
    warmup_s = time.perf_counter() - t0
    report = {
        "command": " ".join([os.path.relpath(sys.executable), sys.argv[0],
                             *(argv if argv is not None else sys.argv[1:])]),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                   f"Python {platform.python_version()}, numba {numba.__version__}",
        "load_average_at_start": list(os.getloadavg()),
        "default_step_um": DEFAULT_STEP_UM, "fine_reference_step_um": FINE_STEP_UM,
        "record_um": RECORD_UM, "tolerance_um": TOL_UM, "tolerance_deg": TOL_DEG,
        "setup_and_compile_s": warmup_s, "sets": {}}
    for name, pushes in sets.items():
        row = {"accuracy": accuracy(name, pushes), "speed": speed(pushes, args.repeats)}
        report["sets"][name] = row
        a, s = row["accuracy"], row["speed"]
        print(f"{name}: {a['pushes']} pushes; ODE worst final {a['worst']['ode']['final_um']:.3g} µm "
              f"{a['worst']['ode']['final_deg']:.3g}°, path {a['worst']['ode']['path_um']:.3g} µm "
              f"{a['worst']['ode']['path_deg']:.3g}°; fixed step worst final "
              f"{a['worst']['fixed_step']['final_um']:.3g} µm {a['worst']['fixed_step']['final_deg']:.3g}°; "
              f"jams ode/fixed/ref {a['jams']['ode']}/{a['jams']['fixed_step']}/{a['jams']['reference']}; "
              f"{len(a['ode_outside_tolerance'])} outside tolerance", flush=True)
        print(f"    steps/push {s['fixed_step_steps_per_push']:.1f} -> {s['ode_steps_per_push']:.1f}; "
              f"µs/push (no records) {s['fixed_step_us_per_push_no_records']:.1f} -> "
              f"{s['ode_us_per_push_no_records']:.1f} (x{s['speedup_no_records']:.2f}); "
              f"(records) {s['fixed_step_us_per_push_records']:.1f} -> {s['ode_us_per_push_records']:.1f} "
              f"(x{s['speedup_records']:.2f})", flush=True)
    report["load_average_at_end"] = list(os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(markdown(report))
    return report


def markdown(report: dict) -> str:
    """The Markdown summary of a report (every number from the report)."""
    lines = [
        "# ODE push integrator benchmark", "",
        f"Produced by `{report['command']}` on {report['machine']} (load average "
        f"{report['load_average_at_start'][0]:.1f} at the start, "
        f"{report['load_average_at_end'][0]:.1f} at the end: a shared machine, so the µs are "
        "the best of interleaved repeats, and the ratio is the figure to read).", "",
        f"`push_kernel_ode` and `push_kernel` both at step {report['default_step_um']} µm, against "
        f"`push_kernel` at {report['fine_reference_step_um']} µm (the fine reference). Tolerance: "
        f"{report['tolerance_um']} µm and {report['tolerance_deg']}° on the final pose and along the "
        "path (at the ODE kernel's sample times).", "",
        "## Accuracy (worst case over each set)", "",
        "| set | pushes | ODE final µm | ODE final ° | ODE path µm | ODE path ° | fixed-step final µm | "
        "fixed-step final ° | jams ODE / fixed / ref | ODE jam mismatches | ODE outside tol. |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in report["sets"].items():
        a = row["accuracy"]
        o, f = a["worst"]["ode"], a["worst"]["fixed_step"]
        lines.append(f"| {name} | {a['pushes']} | {o['final_um']:.3g} | {o['final_deg']:.3g} | "
                     f"{o['path_um']:.3g} | {o['path_deg']:.3g} | {f['final_um']:.3g} | "
                     f"{f['final_deg']:.3g} | {a['jams']['ode']} / {a['jams']['fixed_step']} / "
                     f"{a['jams']['reference']} | {a['jam_mismatches']['ode']} | "
                     f"{len(a['ode_outside_tolerance'])} |")
    outside = [o for row in report["sets"].values() for o in row["accuracy"]["ode_outside_tolerance"]]
    lines += ["", "Worst case of the ODE kernel over the pushes within tolerance: " + "; ".join(
        f"{name} {row['accuracy']['worst']['ode_within_tolerance']['final_um']:.3g} µm, "
        f"{row['accuracy']['worst']['ode_within_tolerance']['final_deg']:.3g}° (final), "
        f"{row['accuracy']['worst']['ode_within_tolerance']['path_um']:.3g} µm, "
        f"{row['accuracy']['worst']['ode_within_tolerance']['path_deg']:.3g}° (path)"
        for name, row in report["sets"].items()) + "."]
    lines += ["", "## Pushes where the ODE kernel is outside tolerance of the fine reference", ""]
    if not outside:
        lines.append("None.")
    else:
        explained = sum(o["explained_by_the_reference"] for o in outside)
        lines += ["Each against the reference at finer steps (`ref change`: that reference's "
                  "final-pose change from the previous, coarser one). Where the ODE kernel is within "
                  "tolerance of the finest reference (1/64 of the fine step) and the fine reference is "
                  "not, the difference is the fine reference's error, not the ODE kernel's: "
                  f"{explained} of these {len(outside)}.", "",
                  "| set | push | kind | vs 0.25 µm: final µm, °, jam ODE/ref, end µm ODE/ref | "
                  "vs finer references (ref step: final µm, °, jam ref, ref change µm, °) |",
                  "|---|---|---|---|---|"]
        for o in outside:
            d = o["vs_fine_reference"]
            finer = "; ".join(f"{f['ref_step_um']:g}: {f['final_um']:.3g}, {f['final_deg']:.3g}, "
                              f"{int(f['ref_jam'])}, {f['ref_change_um']:.3g}, {f['ref_change_deg']:.3g}"
                              for f in o["vs_finer_references"])
            lines.append(f"| {o['set']} | {o['index']} | {o['kind']} | {d['final_um']:.3g}, "
                         f"{d['final_deg']:.3g}, {int(d['jam'])}/{int(d['ref_jam'])}, "
                         f"{d['end_um']:.5g}/{d['ref_end_um']:.5g} | {finer} |")
    lines += ["", "## Speed (kernel only, compiled loop over the set)", "",
              "| set | steps/push fixed | steps/push ODE | step ratio | µs/push fixed | µs/push ODE | "
              "speed-up | µs/push fixed (records) | µs/push ODE (records) | speed-up (records) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in report["sets"].items():
        s = row["speed"]
        lines.append(f"| {name} | {s['fixed_step_steps_per_push']:.1f} | {s['ode_steps_per_push']:.1f} | "
                     f"{s['steps_ratio']:.1f} | {s['fixed_step_us_per_push_no_records']:.1f} | "
                     f"{s['ode_us_per_push_no_records']:.1f} | {s['speedup_no_records']:.2f} | "
                     f"{s['fixed_step_us_per_push_records']:.1f} | {s['ode_us_per_push_records']:.1f} | "
                     f"{s['speedup_records']:.2f} |")
    lines += ["", "Steps: the fixed-step kernel's time steps; the ODE kernel's accepted ODE steps, "
              "short LCP steps and flights (`n_steps` of either kernel). Speed-up: the fixed-step "
              "kernel's time over the ODE kernel's on the same pushes."]
    lines += ["", "ODE kernel work per push (mean): " + "; ".join(
        f"{name}: " + ", ".join(f"{k} {v:.1f}" for k, v in row["speed"]["ode_work_per_push"].items())
        for name, row in report["sets"].items()), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
