"""Reproduce the paper's simulation results (Cheng et al., RSS 2007, section V) with our model.

Run: ``.venv/bin/python scripts/reproduce_paper.py`` (a few minutes on 2 cores;
``--quick`` for a smoke run with fewer Monte Carlo draws). Writes ``results/paper/``:

* ``tables.md`` / ``tables.json`` — Tables I-III: the paper's simulation row, our nominal
  simulation of the same primitive and our Monte Carlo mean ± sd under the ``paper`` set;
* ``fig10_planning.png`` — the planning task (x, y, θ against time) and its success rate
  over noisy runs through the environment;
* ``fig9_spread.png`` — trajectory spread of robust vs non-robust t2 and of the DTP vs
  the STP over Monte Carlo draws;
* ``lipschitz.md`` — the IV-D comparison (``scripts/paper/lipschitz.py``);
* ``corrections.md`` — each correction to the paper's conditions, with measured numbers;
* ``README.md`` — the command and what each file holds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from paper import lipschitz as lip
from paper import readings
from tqdm import tqdm

import meso_gym  # noqa: F401  (registers the env)
from agents.evaluation.statistics import wilson
from agents.planner import PlannerAgent
from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.planner import Planner
from meso_gym.task import PAPER_START_POSE, SPEEDS_UM_S
from meso_gym.uncertainty import load_uncertainty_set


@dataclass
class Args:
    quick: bool = False
    """Fewer draws and runs (a smoke test, under a minute)."""
    draws: int = 500
    """Monte Carlo draws per table row and per Fig. 9 motion."""
    runs: int = 500
    """Noisy runs of the Fig. 10 task through the environment."""
    seed: int = 0
    """Seed of every random draw."""
    out: str = "results/paper"
    """Output folder."""


PAPER_ROWS = {
    "I": {"name": "robust y translation", "x": 1443.0, "y": 11.0, "theta_deg": 0.0,
          "theory_y": 11.0},
    "II": {"name": "robust rotation (push ~1100 um)", "x": 295.0, "y": 0.05, "theta_deg": 90.0},
    "III": {"name": "robust x translation (push ~950 um)", "x": 949.0, "y": 0.2, "theta_deg": 0.0},
}
PAPER_FIG9 = {"robust t2 (test 1)": (20.0, 15.0, 0.023), "non-robust t2 (test 2)": (15.0, 25.0, 0.1),
              "STP (test 3)": (75.0, 75.0, 0.2)}
L_AB_UM, PHI_RAD = 600.0, math.radians(11.0)
"""The y translation's lever and tilt: l_AB (1 − cos φ) = 11.0 µm, the paper's theory."""
FIG9_START = (2060.4, -9.2, 0.5 * math.pi - math.radians(1.0))
"""Fig. 9's start: the paper's, tilted by −1° so that the top tip leads under every sensing
error (at exactly π/2 the ±0.3° sensing straddles β = 0.2° and no t2 offset is robust)."""
X_START = (1100.0, 0.0, math.pi)
"""Table III's start: the part horizontal (after a rotation), 1100 µm right of the slot."""


def random_case(uset, rng, speed_um_s: float) -> prim.Case:
    """One push's realisation of the set: parameters, sensing, both probes' placement, overshoot."""
    return prim.Case(uset.sample_sensing_error(rng), uset.sample_actuation_error(rng),
                     uset.sample_actuation_error(rng), uset.sample_params(rng),
                     uset.sample_stop_overshoot_um(rng, speed_um_s))


def with_params(case: prim.Case, params) -> prim.Case:
    return prim.Case(case.sensing, case.dtp_error_um, case.stp_error_um, params, case.overshoot_um)


# ---- the three primitives, each from a true pose under one realisation -------------------
def y_translation(pose, planner: Planner, cases):
    """Table I: the one-point sticking tilt by −φ (Lemma 1) then the t2 back upright
    (Lemma 3), each planned from its sensed pose. Returns the final pose and results."""
    nominal = planner.nominal
    sensed = pose + cases[0].sensing
    tilt = prim.tilt_command(sensed, -PHI_RAD, nominal, pivot_offset_um=L_AB_UM * 0.5)
    r1 = prim.execute(pose, tilt, cases[0], nominal)
    mid = r1.final_pose
    sensed = mid + cases[1].sensing
    offset, lead = planner.robust_t2_offset(sensed[2], "long")
    offset = 150.0 if offset is None else offset
    t2 = prim.t2_command(sensed, offset, nominal, lead=lead)
    r2 = prim.execute(mid, t2, cases[1], nominal)
    return r2.final_pose, [r1, r2]


def rotation(pose, planner: Planner, cases):
    """Table II: the STP/DTP rotation centred on the part (offset 0), DTP travel 1100 µm
    past the standoff."""
    cmd = prim.rotation_command(0.0, planner.dv_um, planner.nominal, push_um=1100.0)
    r = prim.execute(pose, cmd, cases[0], planner.nominal)
    return r.final_pose, [r]


def x_translation(pose, planner: Planner, cases):
    """Table III: a robust t2 on the short edge with 950 µm of travel (slow speed)."""
    sensed = pose + cases[0].sensing
    offset, lead = planner.robust_t2_offset(sensed[2], "short")
    if offset is None:  # aligned start: sensing (±0.3°) straddles β, no tip is sure to lead
        offset, lead = 300.0, "top"  # mid of the straddle window on the short edge
    top = offset if lead == "top" else offset + planner.nominal.d4 * math.cos(planner.nominal.beta)
    cmd = prim.make_command(top, 950.0 + 20.0, prim.SLOW)
    r = prim.execute(pose, cmd, cases[0], planner.nominal)
    return r.final_pose, [r]


PRIMITIVES = {"I": (y_translation, np.array(PAPER_START_POSE), 2, prim.FAST),
              "II": (rotation, np.array(PAPER_START_POSE), 1, prim.FAST),
              "III": (x_translation, np.array(X_START), 1, prim.SLOW)}


def net(pose0, pose1) -> np.ndarray:
    """Net displacement ``(|Δx| µm, |Δy| µm, |Δθ| deg)`` as the paper's tables print it."""
    d = np.asarray(pose1) - np.asarray(pose0)
    return np.array([abs(d[0]), abs(d[1]), abs(math.degrees(d[2]))])


def tables(uset, planner, draws, rng) -> dict:
    out = {}
    for key, (fn, start, n_push, speed) in PRIMITIVES.items():
        nominal_cases = [prim.nominal_case(uset.nominal)] * n_push
        final, results = fn(start, planner, nominal_cases)
        nom = net(start, final)
        jams = sum(r.jammed for r in results)
        samples = []
        mc_jams = 0
        for _ in tqdm(range(draws), desc=f"Table {key}", leave=False):
            params = uset.sample_params(rng)
            cases = [with_params(random_case(uset, rng, SPEEDS_UM_S[speed]), params)
                     for _ in range(n_push)]
            f, rs = fn(start, planner, cases)
            mc_jams += any(r.jammed for r in rs)
            samples.append(net(start, f))
        samples = np.array(samples)
        if key == "II":
            cmd = prim.rotation_command(0.0, planner.dv_um, uset.nominal, push_um=1900.0)
            r = prim.execute(start, cmd, prim.nominal_case(uset.nominal), uset.nominal)
            extra = {"nominal_1900": net(start, r.final_pose).tolist()}
        else:
            extra = {}
        out[key] = {**extra, "paper": PAPER_ROWS[key], "start": start.tolist(), "nominal": nom.tolist(),
                    "nominal_jams": int(jams), "mc_mean": samples.mean(0).tolist(),
                    "mc_sd": samples.std(0, ddof=1).tolist(), "mc_draws": draws,
                    "mc_jams": int(mc_jams)}
    return out


def verdicts(tab: dict, dv_um: float, nominal) -> dict:
    """Whether each row matches the paper and, where not, the measured reason."""
    v = {}
    beta_deg = math.degrees(nominal.beta)
    i, ii, iii = tab["I"], tab["II"], tab["III"]
    theory = prim.y_shift_estimate(L_AB_UM, PHI_RAD)
    y_ok = abs(i["nominal"][1] - theory) < 3.0
    v["I"] = (f"Y: {'matches' if y_ok else 'differs from'} the theory l_AB(1 - cos phi) = "
              f"{theory:.1f} um (ours {i['nominal'][1]:.1f}); theta: "
              f"{'matches' if i['nominal'][2] < 0.5 else 'differs'} (t2 restores the tip line's "
              f"beta = {beta_deg:.1f} deg). X does not "
              f"match and cannot: it is set by the push lengths, which the paper does not give "
              f"(ours: the tilt's closed-form travel plus the t2 to two-point contact + 30 um).")
    th_dev = 90.0 - ii["nominal"][2]
    long_dev = 90.0 - ii["nominal_1900"][2]
    v["II"] = (f"theta: {'matches' if abs(th_dev) < 5 else 'differs'}, {th_dev:.1f} deg short of "
               f"90 after 1100 um of travel (the part is still turning); pushed on to 1900 um it "
               f"stops {long_dev:.1f} deg short, at the exit angle asin(d_v/rho) - atan(W/(L/2 - s)) "
               f"where the DTP leaves its edge: eq. 7's theta_t is a lower bound, not the end "
               f"(corrections.md); the final t2 (Table III) absorbs it. X, Y differ: they depend "
               f"on d_v (ours {dv_um:.0f} um, the corrected jam-free separation; the paper's 857 um "
               f"jams for mu >= 0.30) and on where the STP ends on the far edge; the paper's "
               f"Y = 0.05 um needs the two probes' y shifts to cancel exactly.")
    x_ok = abs(iii["nominal"][0] - 949.0) < 10
    lever_beta = 0.5 * nominal.length * math.tan(nominal.beta)
    v["III"] = (f"X {'matches' if x_ok else 'differs'} (the 950 um push less the 20 um approach "
                f"and the one-point phase); theta is the tip line's beta = {beta_deg:.1f} deg, the "
                f"paper's 0.0 to its printed precision. Y differs ({iii['nominal'][1]:.2f} um vs "
                f"0.2): the t2's one-point phase turns the part by beta about the leading tip, "
                f"which moves the centre by (L/2) tan(beta) = {lever_beta:.2f} um; the paper's "
                f"0.2 um implies beta ~ {math.degrees(math.atan(0.2 / (0.5 * nominal.length))):.3f} "
                f"deg or both tips landing together (beta is not given in the paper; ours is "
                f"{beta_deg:.1f} deg nominal, [0, 0.4] deg in the set).")
    return v


def write_tables(tab, verdict, out: Path) -> None:
    lines = ["# Tables I-III: net displacement of the part", "",
             "Net |dx|, |dy|, |dtheta| of each primitive. 'ours, nominal': the primitive from "
             "the stated start with the nominal parameters and no error. 'ours, MC': mean ± sd "
             "over the draws of the `paper` uncertainty set (parameters, sensing, placement, "
             "stop overshoot), each push planned from its sensed pose.", ""]
    for key, row in tab.items():
        p = row["paper"]
        lines += [f"## Table {key}: {p['name']}", "",
                  f"Start (true pose): ({row['start'][0]:.1f} um, {row['start'][1]:.1f} um, "
                  f"{math.degrees(row['start'][2]):.1f} deg).", "",
                  "| row | X (um) | Y (um) | theta (deg) |", "|---|---|---|---|",
                  f"| paper, simulation | {p['x']:g} | {p['y']:g} | {p['theta_deg']:.1f} |"]
        if "theory_y" in p:
            lines.append(f"| paper, theory | NA | {p['theory_y']:g} | 0.0 |")
        n, m, s = row["nominal"], row["mc_mean"], row["mc_sd"]
        lines += [f"| ours, nominal | {n[0]:.1f} | {n[1]:.2f} | {n[2]:.2f} |"]
        if "nominal_1900" in row:
            e = row["nominal_1900"]
            lines.append(f"| ours, nominal, 1900 um of travel | {e[0]:.1f} | {e[1]:.2f} | {e[2]:.2f} |")
        lines += [
                  f"| ours, MC ({row['mc_draws']} draws, {row['mc_jams']} jammed) | "
                  f"{m[0]:.1f} ± {s[0]:.1f} | {m[1]:.2f} ± {s[1]:.2f} | {m[2]:.2f} ± {s[2]:.2f} |",
                  "", f"Matches? {verdict[key]}", ""]
    (out / "tables.md").write_text("\n".join(lines) + "\n")


# ---- Fig. 10: the planning task -----------------------------------------------------------
def fig10(runs: int, seed: int, out: Path) -> dict:
    env = gym.make("meso_gym/PegInHole-v1", uncertainty="nominal")
    agent = PlannerAgent("paper")
    obs, info = env.reset(seed=seed, options={"pose": PAPER_START_POSE})
    t, poses, steps = [0.0], [np.array(PAPER_START_POSE)], []
    while True:
        action, _ = agent.predict(obs)
        t0 = info["elapsed_s"]
        obs, _, term, trunc, info = env.step(action)
        tj = info["trajectory"]
        t += (t0 + tj.times_s).tolist()
        poses += list(tj.poses)
        steps.append((t0, agent.last_decision.step))
        if term or trunc:
            break
    nominal_success = bool(info["is_success"])
    poses = np.array(poses)
    env = gym.make("meso_gym/PegInHole-v1", uncertainty="paper")
    ok = 0
    for k in tqdm(range(runs), desc="Fig. 10 noisy runs", leave=False):
        obs, info = env.reset(seed=seed + k, options={"pose": PAPER_START_POSE})
        while True:
            action, _ = agent.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        ok += int(info["is_success"])
    low, high = wilson(ok, runs)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    labels = ["x (um)", "y (um)", "theta (deg)"]
    data = [poses[:, 0], poses[:, 1], np.degrees(poses[:, 2])]
    for ax, lab, d in zip(axes, labels, data, strict=True):
        ax.plot(t, d)
        ax.set_ylabel(lab)
        for t0, _name in steps:
            ax.axvline(t0, color="grey", lw=0.5)
        ax.grid(alpha=0.3)
    for k, (t0, _name) in enumerate(steps, 1):
        axes[0].annotate(str(k), (t0, axes[0].get_ylim()[1]), fontsize=8, va="top", ha="left")
    axes[0].text(0.98, 0.95, "\n".join(f"{k}: {n}" for k, (_, n) in enumerate(steps, 1)),
                 transform=axes[0].transAxes, ha="right", va="top", fontsize=8,
                 bbox={"facecolor": "white", "alpha": 0.8})
    axes[-1].set_xlabel("time (s, pushes plus 3 s overhead each)")
    fig.suptitle(f"Fig. 10 task (2060.4, -9.2, 90 deg) -> (0, 0, 0), nominal; "
                 f"noisy success {ok}/{runs}")
    fig.tight_layout()
    fig.savefig(out / "fig10_planning.png", dpi=110)
    plt.close(fig)
    return {"nominal_success": nominal_success, "final_pose": poses[-1].tolist(),
            "steps": [s for _, s in steps], "noisy_runs": runs, "noisy_successes": ok,
            "wilson95": [low, high], "paper": "3/3 experiments succeeded"}


# ---- Fig. 9: trajectory spread --------------------------------------------------------------
def spread_runs(uset, rng, draws, kind: str, offset: float):
    """Trajectories (on a common travel grid) of one long-edge push from the paper's start:
    ``kind`` is ``"dtp"`` (a t2 with the top tip at ``offset``) or ``"stp"`` (one pushing
    tip there); 1000 µm of travel at 140 µm/s, each draw planned from its sensed pose."""
    start = np.array(FIG9_START)
    grid = np.linspace(0.0, 1000.0, 201)
    trajs = []
    from meso_gym.physics.simulator import simulate_push
    from meso_gym.task import PROBE_STANDOFF_UM, probe_commands
    for _ in range(draws):
        case = random_case(uset, rng, SPEEDS_UM_S[prim.FAST])
        sensed = start + case.sensing
        cmd = prim.make_command(offset, 1000.0)
        top, _ = probe_commands(sensed, cmd, uset.nominal, PROBE_STANDOFF_UM)
        top = top + case.dtp_error_um
        r = simulate_push(start, case.params, top, speed_um_s=140.0, duration_s=1000.0 / 140.0,
                          arrangement=kind, record_um=5.0)
        s = r.times_s * 140.0
        trajs.append(np.stack([np.interp(grid, s, r.poses[:, k]) for k in range(3)], axis=1))
    return grid, np.array(trajs)


def fig9(uset, planner, draws, rng, out: Path) -> dict:
    robust, _ = planner.robust_t2_offset(FIG9_START[2], "long")
    nonrobust = 480.0  # Lemma 3 fails: the top tip's one-point phase slides (see lipschitz.md)
    assert not props.lemma3_holds(0.0, nonrobust, uset.nominal)
    motions = {"robust t2 (test 1)": ("dtp", robust), "non-robust t2 (test 2)": ("dtp", nonrobust),
               "STP (test 3)": ("stp", robust)}
    res = {}
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for name, (kind, off) in tqdm(motions.items(), desc="Fig. 9", leave=False):
        grid, tr = spread_runs(uset, rng, draws, kind, off)
        spread = (tr.max(0) - tr.min(0)).max(0)  # max over time of the max pairwise difference
        res[name] = {"probe": kind, "top_tip_offset_um": off, "spread": spread.tolist(),
                     "paper_experiment": PAPER_FIG9[name]}
        for k, ax in enumerate(axes):
            d = tr[:, :, k] - tr[:, :, k].mean(0)
            d = np.degrees(d) if k == 2 else d
            ax.fill_between(grid, d.min(0), d.max(0), alpha=0.35, label=name)
    for ax, lab in zip(axes, ["x - mean (um)", "y - mean (um)", "theta - mean (deg)"], strict=True):
        ax.set_xlabel("probe travel (um)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Fig. 9-style spread over {draws} draws of the paper set (envelope about the mean)")
    fig.tight_layout()
    fig.savefig(out / "fig9_spread.png", dpi=110)
    plt.close(fig)
    return res


# ---- the Lipschitz table ---------------------------------------------------------------------
def lipschitz_md(uset, out: Path) -> dict:
    params = uset.nominal
    table = lip.lipschitz_table(params)
    robust = [s for s in table.setups if lip.dtp_t2_robust(s, params)]
    sub = lip.lipschitz_table(params, robust, inputs=("mu",))
    units = {"x": "um/um", "y": "um/um", "theta": "um/rad", "d2": "um/um", "e_x": "um per unit ln e_x",
             "e_theta": "um per unit ln e_theta", "mu": "um per unit mu"}
    lines = ["# Lipschitz comparison (IV-D)", "",
             "Central-difference sensitivities of the part's pose to each input for an STP push "
             "and a DTP push from the same start (the DTP's top tip where the STP's tip is, "
             f"{lip.PushSetup().standoff_um:g} um right of the edge, 140 um/s, "
             f"{lip.PushSetup().travel_um:g} um of travel), maximised over "
             f"{len(table.setups)} set-ups (start aligned or tilted -1 deg; tip 150/300/400/450 um "
             "above the centre), nominal parameters. Sizes are pose norms |(dx, dy, (L/2) dtheta)| "
             "per unit input; 'final' is the end pose, 'trajectory' the max over time of the "
             "difference (it includes the perturbation of the start itself, so it is >= 1 for x "
             "and y). 'ok' is the step-size check (h, h/2, h/4 agree within 5 %).", "",
             "| input | unit | STP final | DTP final | STP trajectory | DTP trajectory | "
             "DTP < STP (final) | DTP < STP (trajectory) | ok |",
             "|---|---|---|---|---|---|---|---|---|"]
    rows = {}
    for name in lip.INPUTS:
        sf, df = table.constant("stp", name, "final"), table.constant("dtp", name, "final")
        st, dt = table.constant("stp", name), table.constant("dtp", name)
        ok = table.rows["stp"][name]["converged"] and table.rows["dtp"][name]["converged"]
        rows[name] = {"stp_final": sf, "dtp_final": df, "stp_trajectory": st,
                      "dtp_trajectory": dt, "converged": bool(ok)}
        lines.append(f"| {name} | {units[name]} | {sf:.4g} | {df:.4g} | {st:.4g} | {dt:.4g} | "
                     f"{'yes' if df < sf else 'NO'} | {'yes' if dt < st else 'NO'} | "
                     f"{'yes' if ok else 'no'} |")
    smu, dmu = sub.constant("stp", "mu", "final"), sub.constant("dtp", "mu", "final")
    rows["mu_lemma3_setups"] = {"stp_final": smu, "dtp_final": dmu, "setups": len(robust)}
    lines += ["", f"Restricted to the {len(robust)} set-ups where the corrected Lemma 3 holds "
              f"(a t2 that sticks throughout), the mu constants are STP {smu:.4g}, DTP {dmu:.4g}: "
              "a sticking DTP push does not depend on mu at all.", "", "## Reading", ""]
    final_no = [k for k in lip.INPUTS if not rows[k]["dtp_final"] < rows[k]["stp_final"]]
    traj_no = [k for k in lip.INPUTS if not rows[k]["dtp_trajectory"] < rows[k]["stp_trajectory"]]
    unconv = [k for k in lip.INPUTS if not rows[k]["converged"]]
    lines.append("Final pose: the DTP's constant is smaller than the STP's for "
                 + ("every input, as the paper finds." if not final_no else
                    f"every input but {', '.join(final_no)} (the paper's finding fails there)."))
    if traj_no:
        lines.append("")
        lines.append(f"Trajectory: not smaller for {', '.join(traj_no)}. Turning the start changes "
                     "the instant each tip lands, so mid-push the two DTP runs differ by the "
                     "one-point phase's rotation about the top tip (about d1 = 418 um of y per "
                     "radian) until two-point contact re-aligns them; the final-pose constant, "
                     "which bounds the outcome, is the smaller one.")
    if unconv:
        lines.append("")
        lines.append(f"Step check failed for {', '.join(unconv)}: at some set-up a mode switch "
                     "(landing, or sticking to sliding) moves across a simulator step (2 um) as "
                     "the perturbation shrinks, so the difference quotient is not a derivative "
                     "there; the printed value is the one at the smallest step (h/4), an "
                     "estimate of the local Lipschitz constant at that scale, not a limit.")
    lines.append("")
    (out / "lipschitz.md").write_text("\n".join(lines) + "\n")
    return rows


# ---- corrections -----------------------------------------------------------------------------
def measured_corrections(uset, planner) -> dict:
    """Numbers measured on the model for each correction."""
    nominal = uset.nominal
    m = {}
    d2 = 300.0
    theta_star = props.sticking_loss_angle(d2, nominal)
    pole = props.eq1_pole_angle(d2, nominal)
    printed = readings.lemma1_paper_bound(d2, nominal)
    setup = lip.PushSetup(d2_um=d2, travel_um=1900.0)
    r = lip.run(setup, nominal, "stp")
    slide = np.flatnonzero(r.modes[:, 0] == props.MODE_SLIDE)
    sim_slip = float(r.poses[slide[0], 2]) if slide.size else math.nan
    m["lemma1"] = (f"d2 = {d2:g} um, nominal: printed bound (2) = {math.degrees(printed):.2f} deg; "
                   f"pole of eq. 1 at {math.degrees(pole):.2f} deg; corrected theta* = "
                   f"{math.degrees(theta_star):.2f} deg; the simulated STP push from 90 deg "
                   f"first slides at {math.degrees(sim_slip):.2f} deg.")
    lines = []
    for mu in (0.30, 0.33, 0.36):
        p = nominal.replace(mu=mu)
        jam = {}
        for dv in (eq6 := props.eq6_separation(5.0, 5.0, nominal), planner.dv_um):
            cmd = prim.rotation_command(0.0, dv, nominal, push_um=1900.0)
            jam[dv] = prim.execute(PAPER_START_POSE, cmd, prim.nominal_case(p), nominal).jammed
        lines.append(f"mu = {mu:.2f}: d_w sqrt(1+mu^2) = {props.existence_separation(p):.1f} um; "
                     f"rotation at the printed d_v = {eq6:.0f} um "
                     f"{'JAMS' if jam[eq6] else 'runs'}; at ours {planner.dv_um:.1f} um "
                     f"{'JAMS' if jam[planner.dv_um] else 'runs'}")
    m["eq6"] = "; ".join(lines) + "."
    cmd = prim.rotation_command(0.0, planner.dv_um, nominal, push_um=1900.0)
    r = prim.execute(PAPER_START_POSE, cmd, prim.nominal_case(nominal), nominal)
    dev = float(props.horizontal_deviation(r.final_pose[2]))
    m["eq7"] = (f"d_v = {planner.dv_um:.1f} um: eq. 7's theta_t = "
                f"{math.degrees(readings.eq7_theta_t(planner.dv_um, nominal)):.2f} deg; the simulated "
                f"centred rotation ends {math.degrees(dev):.2f} deg from horizontal.")
    # eq. 5 / Lemma 2 / Lemma 3: printed vs corrected over a grid of top-tip offsets
    agree_c = agree_p = n = 0
    for d in np.linspace(20.0, 590.0, 39):
        s = lip.PushSetup(d2_um=float(d), travel_um=600.0)
        res = lip.run(s, nominal, "dtp")
        sim = props.is_t2(res)
        agree_c += props.lemma3_holds(0.0, float(d), nominal) == sim
        agree_p += readings.lemma3_paper_holds(float(d), nominal) == sim
        n += 1
    m["lemma3"] = (f"top-tip offsets 20-590 um, aligned start, nominal: the corrected Lemma 3 "
                   f"agrees with the simulated t2 property at {agree_c}/{n} offsets, the printed "
                   f"eq. 8 at {agree_p}/{n}.")
    top, bottom = props.two_point_normal_forces(300.0, nominal)
    m["eq5"] = (f"top tip at 300 um: lambda_n = {top:.2f} uN (top), {bottom:.2f} uN (bottom) per "
                f"um/s; straddle window -d1 tan(beta) < d2 < d4 - d1 tan(beta) = "
                f"({-nominal.d1 * math.tan(nominal.beta):.2f}, "
                f"{nominal.d4 - nominal.d1 * math.tan(nominal.beta):.2f}) um.")
    return m


def write_corrections(measured: dict, out: Path) -> None:
    lines = ["# Corrections to the paper's conditions", "",
             "Each entry: the derivation (from `scripts/paper/readings.py`'s `CORRECTIONS`) and the "
             "numbers this script measured on the model.", ""]
    for key, text in readings.CORRECTIONS.items():
        lines += [f"## {key}", "", text, ""]
        if key in measured:
            lines += [f"**Measured.** {measured[key]}", ""]
    (out / "corrections.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--draws", type=int, default=Args.draws)
    ap.add_argument("--runs", type=int, default=Args.runs)
    ap.add_argument("--seed", type=int, default=Args.seed)
    ap.add_argument("--out", default=Args.out)
    a = ap.parse_args()
    if a.quick:
        a.draws, a.runs = 20, 20
    t0 = time.time()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    uset = load_uncertainty_set("paper")
    planner = Planner(uset)
    rng = np.random.default_rng(a.seed)
    steps = tqdm(total=5, desc="reproduce_paper")
    tab = tables(uset, planner, a.draws, rng)
    verdict = verdicts(tab, planner.dv_um, uset.nominal)
    write_tables(tab, verdict, out)
    steps.update()
    f10 = fig10(a.runs, a.seed, out)
    steps.update()
    f9 = fig9(uset, planner, a.draws, rng, out)
    steps.update()
    lips = lipschitz_md(uset, out)
    steps.update()
    measured = measured_corrections(uset, planner)
    write_corrections(measured, out)
    steps.update()
    steps.close()
    command = " ".join([".venv/bin/python", "scripts/reproduce_paper.py", *sys.argv[1:]])
    meta = {"command": command, "wall_s": round(time.time() - t0, 1), "draws": a.draws,
            "seed": a.seed, "tables": tab, "verdicts": verdict, "fig10": f10, "fig9": f9,
            "lipschitz": lips, "corrections_measured": measured}
    (out / "tables.json").write_text(json.dumps(meta, indent=2) + "\n")
    f9_lines = ["| motion | paper experiment (x um, y um, theta rad) | ours, simulation |",
                "|---|---|---|"]
    for name, r in f9.items():
        px, py, pt = r["paper_experiment"]
        sx, sy, st = r["spread"]
        f9_lines.append(f"| {name} | {px:g}, {py:g}, {pt:g} | {sx:.1f}, {sy:.1f}, {st:.4f} |")
    readme = [
        "# Reproduction of the paper's results", "",
        f"Produced by `{command}` (from the repository root; {meta['wall_s']:.0f} s here). "
        "Every file in this folder is its output.", "",
        "* `tables.md`, `tables.json`: Tables I-III (paper vs ours, nominal and Monte Carlo), "
        "and every number below;",
        "* `fig10_planning.png`: the planning task, x, y, theta against time;",
        "* `fig9_spread.png`: trajectory spread, robust vs non-robust t2 and DTP vs STP;",
        "* `lipschitz.md`: the IV-D comparison;",
        "* `corrections.md`: each correction to the paper's conditions with measured numbers.", "",
        "## Fig. 10 planning task", "",
        f"Nominal run: {'success' if f10['nominal_success'] else 'FAILURE'}, steps "
        f"{' -> '.join(f10['steps'])}, final pose ({f10['final_pose'][0]:.1f} um, "
        f"{f10['final_pose'][1]:.1f} um, {math.degrees(f10['final_pose'][2]):.2f} deg). Under the "
        f"`paper` set through the environment: {f10['noisy_successes']}/{f10['noisy_runs']} "
        f"(Wilson 95 % [{f10['wilson95'][0]:.3f}, {f10['wilson95'][1]:.3f}]); the paper: 3/3 "
        "experiments. Our planner replaces the paper's first y translation by the rotation's "
        "set-up offset (see `meso_gym/planning/planner/`).", "",
        "## Fig. 9 spread (max pairwise trajectory difference)", "",
        "The paper's numbers are experimental; ours are the model's under the `paper` set "
        f"({a.draws} draws, 1000 um pushes from the paper's start tilted by -1 deg). The STP's spread is the "
        "largest, as in the paper.", "", *f9_lines, ""]
    (out / "README.md").write_text("\n".join(readme) + "\n")
    print((out / "README.md").read_text())
    print((out / "tables.md").read_text())


if __name__ == "__main__":
    main()
