"""Compare the pymunk engine with the quasi-static model on the paper's primitives.

Usage::

    .venv/bin/python scripts/compare_pymunk.py [--out results/pymunk] [--record-um 5]

For each primitive of :func:`meso_gym.backends.pymunk.agreement_primitives` and each of the
paper's slow and fast speeds (7.4 and 140 µm/s) it runs
:func:`meso_gym.physics.simulator.simulate_push` (the reference, at a fine 0.5 µm step) and
:func:`meso_gym.backends.pymunk.simulate_push_pymunk` (its defaults) and measures the
final-pose and largest path deviations, the contact-mode agreement at the samples and
the wall time per push. It then checks the jams at the paper's minimum rotation
separation, how the agreement moves with the substep, the inertial time constant and
the solver iterations, and a few insertions into the slot. It writes
``agreement.json``, ``agreement.md`` (with the command that produced them) and
``agreement.png`` (x, y, θ and the deviation against probe travel, per primitive, both
engines, both speeds) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from meso_gym.backends import pymunk as pb
from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point
from meso_gym.physics.simulator import PushResult, simulate_push
from meso_gym.planning.primitives import rotation_separation
from meso_gym.uncertainty import load_uncertainty_set

SPEEDS_UM_S = (7.4, 140.0)
"""The paper's slow and fast probe speeds (µm/s)."""
TOL_XY_UM = 1.0
"""Stated agreement tolerance on position, final and along the path (µm): the same bound
the quasi-static stepper's own step-halving test uses."""
TOL_THETA_DEG = 0.05
"""Stated agreement tolerance on orientation, final and along the path (°)."""
SENSING_UM = CONTROL_UM = 5.0
"""The paper set's sensing and actuation errors (µm), for eq. (6)'s minimum separation."""


# ---- the compared cases -------------------------------------------------------------------
def agreement_primitives(params: ModelParams | None = None) -> dict[str, dict[str, Any]]:
    """The paper's primitives the two engines are compared on (here and in
    ``tests/test_pymunk.py``): keyword arguments of :func:`simulate_push` (less the
    speed and duration) and the probe travel ``travel_um`` (µm).

    * ``stp_stick``: one-point STP push that sticks throughout (eq. 1–4, Lemma 1), θ = π/2,
      ``d2`` = 250 µm, 600 µm.
    * ``stp_stick_slide``: one-point push that sticks and then slides, ``d2`` = 300 µm, 1000 µm.
    * ``stp_slide``: one-point push that starts sliding (``μ`` = 0.30, ``d2`` = 600 µm), 600 µm.
    * ``dtp_two_point``: two-point sticking translation (eq. 5, Lemma 2), edge parallel to
      the tips, 5 µm standoff, 800 µm.
    * ``dtp_t2``: the "to-two-contact" motion (eq. 8, Lemma 3) from the paper's start,
      tilted 6°, 40 µm standoff, 600 µm.
    * ``rotation``: DTP plus still STP at the jam-free separation
      :func:`meso_gym.planning.primitives.rotation_separation` of the ``paper`` set, 1900 µm.
    """
    p = ModelParams() if params is None else params
    upright = np.array([0.0, 0.0, 0.5 * math.pi])
    parallel = np.array([0.0, 0.0, 0.5 * math.pi + p.beta])
    tilted = np.array([2060.4, -9.2, 0.5 * math.pi - math.radians(6.0)])
    dv = rotation_separation(load_uncertainty_set("paper"))
    return {
        "stp_stick": dict(pose=upright, params=p, pusher_um=long_edge_point(upright, 250.0, p),
                          arrangement="stp", travel_um=600.0),
        "stp_stick_slide": dict(pose=upright, params=p, pusher_um=long_edge_point(upright, 300.0, p),
                                arrangement="stp", travel_um=1000.0),
        "stp_slide": dict(pose=upright, params=p.replace(mu=0.30),
                          pusher_um=long_edge_point(upright, 600.0, p), arrangement="stp",
                          travel_um=600.0),
        "dtp_two_point": dict(pose=parallel, params=p,
                              pusher_um=long_edge_point(parallel, 300.0, p, standoff_um=5.0),
                              arrangement="dtp", travel_um=800.0),
        "dtp_t2": dict(pose=tilted, params=p, pusher_um=long_edge_point(tilted, 250.0, p, standoff_um=40.0),
                       arrangement="dtp", travel_um=600.0),
        "rotation": dict(pose=upright, params=p,
                         pusher_um=dtp_top_from_bottom(np.array([0.5 * p.width, 0.5 * dv]), p),
                         arrangement="dtp+stp", stp_um=np.array([-0.5 * p.width, -0.5 * dv]),
                         travel_um=1900.0),
    }


def path_deviation(reference: PushResult, other: PushResult) -> dict[str, float]:
    """Final-pose and largest path deviation of ``other`` from ``reference``, comparing
    poses at ``other``'s samples with ``reference`` interpolated linearly in time.

    :returns: ``final_xy_um``, ``final_theta_deg``, ``max_xy_um``, ``max_theta_deg`` (µm, °).
    """
    t_ref = reference.times_s
    ref_q = np.stack([np.interp(other.times_s, t_ref, reference.poses[:, k]) for k in range(3)], axis=1)
    d = other.poses - ref_q
    final = other.final_pose - reference.final_pose
    return {
        "final_xy_um": float(math.hypot(final[0], final[1])),
        "final_theta_deg": float(abs(math.degrees(final[2]))),
        "max_xy_um": float(np.max(np.hypot(d[:, 0], d[:, 1]))),
        "max_theta_deg": float(np.max(np.abs(np.degrees(d[:, 2])))),
    }



@dataclass
class Args:
    out: Path = Path("results/pymunk")
    """Folder for agreement.json, agreement.md and agreement.png."""
    record_um: float = 5.0
    """Probe travel between the pymunk engine's samples (µm)."""
    ref_step_um: float = 0.5
    """The quasi-static reference's step (µm)."""


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def mode_agreement(ref, other) -> float:
    """Fraction of ``other``'s samples after the first whose per-tip modes equal the
    reference's at the same time (the reference's step that contains it)."""
    idx = np.clip(np.searchsorted(ref.times_s, other.times_s[1:], side="left"), 0, len(ref.times_s) - 1)
    same = np.all(ref.modes[idx] == other.modes[1:], axis=1)
    return float(np.mean(same)) if same.size else 1.0


def compare_primitives(args: Args) -> tuple[dict, dict]:
    rows, traces = {}, {}
    for name, case in agreement_primitives().items():
        kw = dict(case)
        travel = kw.pop("travel_um")
        for speed in SPEEDS_UM_S:
            duration = travel / speed
            ref, ref_s = timed(simulate_push, **kw, speed_um_s=speed, duration_s=duration,
                               step_um=args.ref_step_um, record_um=1.0)
            pm, pm_s = timed(pb.simulate_push_pymunk, **kw, speed_um_s=speed, duration_s=duration,
                             record_um=args.record_um)
            dev = path_deviation(ref, pm)
            within = (dev["max_xy_um"] <= TOL_XY_UM and dev["max_theta_deg"] <= TOL_THETA_DEG
                      and dev["final_xy_um"] <= TOL_XY_UM and dev["final_theta_deg"] <= TOL_THETA_DEG)
            rows[f"{name}@{speed:g}"] = {
                "primitive": name, "speed_um_s": speed, "travel_um": travel, **dev,
                "within_tolerance": bool(within),
                "mode_agreement": mode_agreement(ref, pm),
                "modes_seen_reference": sorted(ref.modes_seen), "modes_seen_pymunk": sorted(pm.modes_seen),
                "jammed_reference": ref.jammed, "jammed_pymunk": pm.jammed,
                "max_penetration_um": pm.max_penetration_um,
                "substeps": pm.n_steps, "substep_travel_um": pm.step_um,
                "tau_over_duration": pb.TIME_CONSTANT_S / duration,
                "wall_s_pymunk": pm_s, "us_per_substep": 1e6 * pm_s / max(pm.n_steps, 1),
                "wall_ms_reference": 1e3 * ref_s,
            }
            traces[(name, speed)] = (ref, pm)
    return rows, traces


def compare_jams() -> list[dict]:
    """The rotation at eq. (6)'s minimum separation d_w + 2s + 2c, which jams in the
    quasi-static model part-way through the turn, and at 1.04 d_w, just under the jam-free
    bound d_w √(1 + μ²) for μ = 0.30 (a late, borderline wedge)."""
    out = []
    for mu, dv_factor in ((0.30, None), (0.33, None), (0.36, None), (0.30, 1.04)):
        p = ModelParams(mu=mu)
        dv = p.width + 2 * SENSING_UM + 2 * CONTROL_UM if dv_factor is None else dv_factor * p.width
        pose = np.array([0.0, 0.0, 0.5 * math.pi])
        kw = dict(arrangement="dtp+stp", stp_um=np.array([-0.5 * p.width, -0.5 * dv]))
        top = dtp_top_from_bottom(np.array([0.5 * p.width, 0.5 * dv]), p)
        for speed in SPEEDS_UM_S:
            ref = simulate_push(pose, p, top, speed_um_s=speed, duration_s=2000.0 / speed, **kw)
            pm = pb.simulate_push_pymunk(pose, p, top, speed_um_s=speed, duration_s=2000.0 / speed, **kw)
            ref_at = ref.jam.time_s * speed if ref.jammed else None
            pm_at = pm.jam.time_s * speed if pm.jammed else None
            out.append({"mu": mu, "dv_um": dv, "speed_um_s": speed,
                        "reference_jam_travel_um": ref_at, "pymunk_jam_travel_um": pm_at,
                        "difference_um": None if ref_at is None or pm_at is None else pm_at - ref_at,
                        "pymunk_final_pose": pm.final_pose.tolist(),
                        "pymunk_max_penetration_um": pm.max_penetration_um})
    return out


def sensitivity(args: Args) -> list[dict]:
    """How the largest path deviation moves with the substep, τ_i and the iterations."""
    tau0 = pb.TIME_CONSTANT_S
    cases = agreement_primitives()
    out = []
    for name in ("stp_stick_slide", "rotation"):
        kw = dict(cases[name])
        travel = kw.pop("travel_um")
        for speed in SPEEDS_UM_S:
            variants = [("default", {}),
                        *((f"substep travel {um:g} µm", dict(substep_s=um / speed))
                          for um in (0.1, 0.5, 1.0)),
                        *((f"τ_i {k * tau0 * 1e3:g} ms, default substep",
                           dict(time_constant_s=k * tau0, substep_s=0.5 * tau0)) for k in (10, 100)),
                        ("10 iterations", dict(iterations=10))]
            ref = simulate_push(**kw, speed_um_s=speed, duration_s=travel / speed,
                                step_um=args.ref_step_um, record_um=1.0)
            for label, extra in variants:
                pm, wall = timed(pb.simulate_push_pymunk, **kw, speed_um_s=speed,
                                 duration_s=travel / speed, record_um=args.record_um, **extra)
                tau = extra.get("time_constant_s", tau0)
                out.append({"primitive": name, "speed_um_s": speed, "variant": label,
                            "tau_over_duration": tau / (travel / speed),
                            "substep_travel_um": pm.step_um, "substeps": pm.n_steps, "wall_s": wall,
                            "jammed": pm.jammed, **path_deviation(ref, pm)})
    return out


def insertions() -> list[dict]:
    p = ModelParams()
    poses = [(950.0, 0.0, 0.0), (950.0, 15.0, 0.0), (1700.0, 0.0, math.radians(1.0)),
             (1700.0, 0.0, math.radians(3.0)), (1700.0, 0.0, math.pi + math.radians(0.5)),
             (1700.0, 30.0, 0.0), (1700.0, -60.0, math.radians(2.0))]
    out = []
    for pose in poses:
        check, wall = timed(pb.insertion_check, pose, p)
        out.append({"start_pose": [pose[0], pose[1], math.degrees(pose[2])],
                    "final_pose": [*check.final_pose[:2].tolist(), math.degrees(check.final_pose[2])],
                    "inserted": check.inserted, "goal_tolerance_met": check.success,
                    "jammed": check.push.jammed, "wall_contacts": check.wall_contacts,
                    "max_wall_force_uN": check.max_wall_force_uN, "wall_s": wall})
    return out


def plot(traces: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(name for name, _ in traces))
    fig, axes = plt.subplots(len(names), 4, figsize=(16, 2.6 * len(names)), squeeze=False)
    styles = {7.4: dict(color="tab:blue", ls="--"), 140.0: dict(color="tab:red", ls=":")}
    for row, name in enumerate(names):
        for speed in SPEEDS_UM_S:
            ref, pm = traces[(name, speed)]
            s_ref, s_pm = ref.times_s * speed, pm.times_s * speed
            if speed == SPEEDS_UM_S[0]:  # the quasi-static path does not depend on speed
                for col, (k, scale) in enumerate(((0, 1.0), (1, 1.0), (2, 180.0 / math.pi))):
                    axes[row, col].plot(s_ref, ref.poses[:, k] * scale, color="k", lw=2.5, alpha=0.35,
                                        label="quasi-static")
            for col, (k, scale) in enumerate(((0, 1.0), (1, 1.0), (2, 180.0 / math.pi))):
                axes[row, col].plot(s_pm, pm.poses[:, k] * scale, lw=1.2, **styles[speed],
                                    label=f"pymunk {speed:g} µm/s")
            ref_q = np.stack([np.interp(pm.times_s, ref.times_s, ref.poses[:, k]) for k in range(2)], axis=1)
            dev = np.hypot(*(pm.poses[:, :2] - ref_q).T)
            axes[row, 3].semilogy(s_pm, np.maximum(dev, 1e-4), lw=1.2, **styles[speed],
                                  label=f"{speed:g} µm/s")
        for col, (label, min_span) in enumerate((("x (µm)", 2.0), ("y (µm)", 2.0), ("θ (°)", 0.2),
                                                 ("|Δxy| pymunk − QS (µm)", None))):
            ax = axes[row, col]
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if min_span is not None:  # a still coordinate: show it flat, not its rounding noise
                ax.ticklabel_format(axis="y", useOffset=False)
                lo, hi = ax.get_ylim()
                if hi - lo < min_span:
                    mid = 0.5 * (lo + hi)
                    ax.set_ylim(mid - 0.5 * min_span, mid + 0.5 * min_span)
        axes[row, 3].axhline(TOL_XY_UM, color="gray", lw=0.8, label="tolerance")
        axes[row, 0].set_title(name, loc="left", fontsize=10)
    for col in range(4):
        axes[-1, col].set_xlabel("probe travel (µm)")
    axes[0, 0].legend(fontsize=7)
    axes[0, 3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_markdown(report: dict, path: Path) -> None:
    tol = report["tolerance"]
    lines = [
        "# pymunk engine against the quasi-static model",
        "",
        f"Produced by `{report['command']}` on {report['machine']}, pymunk {report['pymunk']}.",
        "",
        f"pymunk: τ_i = m/e_x = I/e_θ = {report['settings']['time_constant_s'] * 1e3:g} ms, substep "
        f"{report['settings']['substep_s'] * 1e3:g} ms, {report['settings']['iterations']} iterations; "
        f"the quasi-static reference at a {report['settings']['reference_step_um']} µm step. Stated "
        f"tolerance: {tol['xy_um']} µm and {tol['theta_deg']}° on the final pose and along the path "
        f"(largest deviation at the pymunk samples, every {report['settings']['record_um']:g} µm of travel).",
        "",
        "## The paper's primitives",
        "",
        "| primitive | speed µm/s | final Δxy µm | final Δθ ° | max Δxy µm | max Δθ ° | within | modes agree "
        "| τ_i / push | substeps | wall s (pymunk) | wall ms (QS) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["primitives"].values():
        lines.append(
            f"| {r['primitive']} | {r['speed_um_s']:g} | {r['final_xy_um']:.3f} | {r['final_theta_deg']:.4f} "
            f"| {r['max_xy_um']:.3f} | {r['max_theta_deg']:.4f} | {'yes' if r['within_tolerance'] else 'NO'} "
            f"| {100 * r['mode_agreement']:.1f} % | {r['tau_over_duration']:.1e} | {r['substeps']} "
            f"| {r['wall_s_pymunk']:.2f} | {r['wall_ms_reference']:.1f} |")
    summary = report["summary"]
    lines += ["", "Worst over the primitives:", ""]
    for speed, s in summary.items():
        lines.append(f"- {speed} µm/s: final {s['final_xy_um']:.3f} µm / {s['final_theta_deg']:.4f}°, "
                     f"path {s['max_xy_um']:.3f} µm / {s['max_theta_deg']:.4f}°, all within tolerance: "
                     f"{'yes' if s['all_within'] else 'NO'}; mean wall time {s['mean_wall_s']:.2f} s "
                     f"per push ({s['mean_us_per_substep']:.2f} µs per substep)")
    lines += ["", "## Jams at eq. (6)'s minimum separation d_w + 2s + 2c (and a borderline 1.04 d_w)", "",
              "| μ | d_v µm | speed µm/s | QS jam at µm | pymunk jam at µm | difference µm |",
              "|---|---|---|---|---|---|"]
    fmt = lambda v: "—" if v is None else f"{v:.1f}"  # noqa: E731
    for j in report["jams"]:
        lines.append(f"| {j['mu']:.2f} | {j['dv_um']:.1f} | {j['speed_um_s']:g} "
                     f"| {fmt(j['reference_jam_travel_um'])} | {fmt(j['pymunk_jam_travel_um'])} "
                     f"| {fmt(j['difference_um'])} |")
    lines += ["", "— : no jam (pymunk squeezed the part through the wedge without reaching the force limit).",
              "", "## Sensitivity (largest path deviation)", "",
              "| primitive | speed µm/s | variant | τ_i / push | travel per substep µm | max Δxy µm "
              "| max Δθ ° | jammed | wall s |",
              "|---|---|---|---|---|---|---|---|---|"]
    for s in report["sensitivity"]:
        lines.append(f"| {s['primitive']} | {s['speed_um_s']:g} | {s['variant']} "
                     f"| {s['tau_over_duration']:.1e} | {s['substep_travel_um']:.3g} | {s['max_xy_um']:.3f} "
                     f"| {s['max_theta_deg']:.4f} | {s['jammed']} | {s['wall_s']:.2f} |")
    clearance = report["settings"]["slot_clearance_um"]
    lines += ["", f"## Insertion into the slot (clearance {clearance:g} µm per side, DTP centred, 7.4 µm/s)",
              "",
              "| start (x µm, y µm, θ °) | final (x µm, y µm, θ °) | inserted | goal tolerance met | jammed "
              "| wall contacts | max wall force µN |",
              "|---|---|---|---|---|---|---|"]
    for c in report["insertions"]:
        st, fi = c["start_pose"], c["final_pose"]
        lines.append(f"| ({st[0]:.0f}, {st[1]:.0f}, {st[2]:.1f}) | ({fi[0]:.1f}, {fi[1]:.1f}, {fi[2]:.2f}) "
                     f"| {c['inserted']} | {c['goal_tolerance_met']} | {c['jammed']} | {c['wall_contacts']} "
                     f"| {c['max_wall_force_uN']:.0f} |")
    lines += ["", "![trajectories](agreement.png)", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def main(args: Args) -> dict:
    args.out.mkdir(parents=True, exist_ok=True)
    warm = agreement_primitives()["stp_stick"]
    simulate_push(warm["pose"], warm["params"], warm["pusher_um"], speed_um_s=140.0, duration_s=0.1,
                  arrangement="stp")  # compile or load the reference's kernel before timing
    t0 = time.perf_counter()
    rows, traces = compare_primitives(args)
    summary = {}
    for speed in SPEEDS_UM_S:
        sel = [r for r in rows.values() if r["speed_um_s"] == speed]
        summary[f"{speed:g}"] = {
            "final_xy_um": max(r["final_xy_um"] for r in sel),
            "final_theta_deg": max(r["final_theta_deg"] for r in sel),
            "max_xy_um": max(r["max_xy_um"] for r in sel),
            "max_theta_deg": max(r["max_theta_deg"] for r in sel),
            "all_within": all(r["within_tolerance"] for r in sel),
            "mean_wall_s": float(np.mean([r["wall_s_pymunk"] for r in sel])),
            "mean_us_per_substep": float(np.mean([r["us_per_substep"] for r in sel])),
        }
    report = {
        "command": " ".join([".venv/bin/python", *sys.argv]),
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}",
        "pymunk": f"{pb.pymunk.version} (chipmunk_version {pb.pymunk.chipmunk_version})",
        "settings": {"time_constant_s": pb.TIME_CONSTANT_S, "substep_s": pb.DEFAULT_SUBSTEP_S,
                     "iterations": pb.ITERATIONS, "record_um": args.record_um,
                     "reference_step_um": args.ref_step_um, "slip_tolerance": pb.SLIP_TOLERANCE,
                     "jam_force_ratio": pb.JAM_FORCE_RATIO, "jam_penetration_um": pb.JAM_PENETRATION_UM,
                     "slot_clearance_um": pb.SLOT_CLEARANCE_UM},
        "tolerance": {"xy_um": TOL_XY_UM, "theta_deg": TOL_THETA_DEG},
        "primitives": rows,
        "summary": summary,
        "jams": compare_jams(),
        "sensitivity": sensitivity(args),
        "insertions": insertions(),
    }
    report["total_wall_s"] = time.perf_counter() - t0
    (args.out / "agreement.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    write_markdown(report, args.out / "agreement.md")
    plot(traces, args.out / "agreement.png")
    for speed, s in summary.items():
        print(f"{speed} µm/s: final {s['final_xy_um']:.3f} µm {s['final_theta_deg']:.4f}°, path "
              f"{s['max_xy_um']:.3f} µm {s['max_theta_deg']:.4f}°, within: {s['all_within']}, "
              f"{s['mean_wall_s']:.2f} s per push")
    print(f"wrote {args.out}/agreement.json, agreement.md, agreement.png in {report['total_wall_s']:.0f} s")
    return report


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Args.out)
    parser.add_argument("--record-um", type=float, default=Args.record_um)
    parser.add_argument("--ref-step-um", type=float, default=Args.ref_step_um)
    ns = parser.parse_args()
    if not (ns.record_um > 0.0 and ns.ref_step_um > 0.0):
        parser.error("--record-um and --ref-step-um must be > 0")
    main(Args(out=ns.out, record_um=ns.record_um, ref_step_um=ns.ref_step_um))
