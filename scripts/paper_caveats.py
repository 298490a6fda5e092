"""Where the paper's plan and figures do not carry over to the model, measured.

1. The literal Fig. 10 plan (align, the centred rotation of eq. 6–7, the x translation,
   no y step) from the paper's start, at the printed separation ``d_w + 2s + 2c`` and at
   the corrected jam-free one, against our planner's offset rotation: how far the final
   y misses, and which push contributes how much.
2. Table I's y translation: the tabulated tilt (−φ, clockwise) and the opposite one from
   the paper's start, signed: which way each moves y relative to the slot (y = 0).
3. Fig. 9: the spread of the robust and the non-robust t2 in the model, and why they
   come out close.
4. Lemma 1's bound (2): every plausible reading, by ``scripts/lemma1_readings.py``.
5. Step 3, the y correction on the short edge: a one-point tilt of the short edge then
   the x translation, from an aligned part and from the tilted ones a ``4x`` rotation
   leaves, nominal: how far y moves, what it costs in x, and what the planner's
   look-ahead (:meth:`~meso_gym.planning.planner.Planner.y_correction_plans`) predicts
   for it under ``4x`` against the x translation made at once.

Run: ``.venv/bin/python scripts/paper_caveats.py``; writes
``results/paper/caveats.{json,md}`` (reads ``results/paper/tables.json`` and
``results/paper/lemma1_readings.json`` for items 3 and 4, written by
``scripts/reproduce_paper.py`` and ``scripts/lemma1_readings.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import meso_gym  # noqa: F401  (registers the env)
from agents.ablations import PaperPlanPlanner
from meso_gym.envs import ENV_ID
from meso_gym.planning import primitives as prim
from meso_gym.planning.planner import Planner
from meso_gym.task import PAPER_START_POSE, is_success
from meso_gym.uncertainty import load_uncertainty_set

PHI_RAD, PIVOT_UM = math.radians(11.0), 300.0
"""Table I's tilt and our tilt's contact offset (l_AB = 600 µm, as in reproduce_paper.py)."""


def run_plan(planner: Planner, max_pushes: int = 10) -> dict:
    """The planner, closed loop, in the noise-free env from the paper's start."""
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": PAPER_START_POSE})
    pushes = []
    for _ in range(max_pushes):
        before = env.unwrapped.state.true_pose.copy()
        decision = planner.decide(env.unwrapped.state.sensed_pose)
        _, _, term, trunc, info = env.step(decision.command.as_action())
        after = info["true_pose"]
        pushes.append({"step": decision.step, "dy_um": float(after[1] - before[1]),
                       "end": [float(after[0]), float(after[1]), math.degrees(after[2])],
                       "jammed": bool(info["jammed"])})
        if term or trunc:
            break
    return {"success": bool(info["is_success"]), "final_pose": pushes[-1]["end"],
            "final_y_um": pushes[-1]["end"][1], "pushes": pushes}


def y_translation(phi_rad: float) -> dict:
    """The tilt by ``phi_rad`` then the aligning t2, nominal, from the paper's start."""
    nominal = load_uncertainty_set("nominal").nominal
    planner = Planner(load_uncertainty_set("paper"))
    start = np.array(PAPER_START_POSE)
    tilt = prim.tilt_command(start, phi_rad, nominal, pivot_offset_um=PIVOT_UM)
    mid = prim.predict(start, tilt, nominal).final_pose.copy()
    align = planner._align(mid)
    end = prim.predict(mid, align.command, nominal).final_pose.copy()
    return {"phi_deg": math.degrees(phi_rad), "y0_um": float(start[1]), "y1_um": float(end[1]),
            "dy_um": float(end[1] - start[1]), "towards_slot": bool(abs(end[1]) < abs(start[1]))}


STEP3_STARTS = ((1500.0, 0.0, 180.0), (1500.0, 60.0, 180.0), (1300.0, -70.0, 175.0),
                (1141.0, -87.0, 11.2))
"""Step 3's starts (µm, µm, degrees): aligned, aligned with y off, and two tilted poses
that ``4x`` rotations left in failed episodes (tuning seeds)."""
STEP3_TILTS_DEG = (4.0, -4.0, 8.0, -8.0, 12.0, -12.0)


def short_edge_y_correction(start_deg, phi_deg: float) -> dict:
    """Step 3 from ``start_deg`` (x µm, y µm, θ°), nominal: the short-edge tilt by
    ``phi_deg`` then the planner's x translation (planned under ``paper``); and under
    ``4x`` the fraction of the set's cases in which the plan reaches the goal, next to
    the x translation made at once (:meth:`Planner.simulated_x_offsets`)."""
    nominal = load_uncertainty_set("nominal").nominal
    planner = Planner(load_uncertainty_set("paper"))
    start = np.array([start_deg[0], start_deg[1], math.radians(start_deg[2])])
    tilt = prim.tilt_command(start, math.radians(phi_deg), planner._short_edge_frame)
    mid = prim.predict(start, tilt, nominal).final_pose.copy()
    x_cmd = planner._x_translation(mid, simulate_fallback=False).command
    end = prim.predict(mid, x_cmd, nominal).final_pose.copy()
    direct = prim.predict(start, planner._x_translation(start, simulate_fallback=False).command,
                          nominal).final_pose
    wide = Planner(load_uncertainty_set("4x"))
    frac = next(fw[0] for fw, d in wide.y_correction_plans(start)
                if d.note.startswith(f"phi {phi_deg:.1f} deg"))
    t = math.fmod(end[2], math.pi) % math.pi
    return {"start": list(start_deg), "phi_deg": phi_deg, "tilt_push_um": tilt.push_um,
            "x_after_tilt_um": float(mid[0]), "x_spent_by_tilt_um": float(start[0] - mid[0]),
            "final_pose": [float(end[0]), float(end[1]), math.degrees(float(end[2]))],
            "dy_vs_direct_um": float(end[1] - direct[1]), "direct_final_y_um": float(direct[1]),
            "final_tilt_deg": math.degrees(min(t, math.pi - t)),
            "success": bool(is_success(end)),
            "fraction_4x": frac,
            "fraction_4x_direct": wide.simulated_x_offsets(start)[0][0][0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/paper")
    args = ap.parse_args(argv)
    out = Path(args.out)
    paper = load_uncertainty_set("paper")
    plans = {
        "literal, printed d_v": PaperPlanPlanner(paper),
        "literal, corrected d_v": PaperPlanPlanner(paper, corrected_dv=True),
        "ours (offset rotation)": Planner(paper),
    }
    fig10 = {}
    for name, planner in plans.items():
        fig10[name] = {"dv_um": planner.dv_um, **run_plan(planner)}
    ymoves = [y_translation(-PHI_RAD), y_translation(PHI_RAD)]
    tables = json.loads((out / "tables.json").read_text()) if (out / "tables.json").exists() else {}
    fig9 = tables.get("fig9", {})
    readings = (json.loads((out / "lemma1_readings.json").read_text())
                if (out / "lemma1_readings.json").exists() else {})
    step3 = [short_edge_y_correction(start, phi) for start in STEP3_STARTS for phi in STEP3_TILTS_DEG]
    command = " ".join(["python", *sys.argv])
    (out / "caveats.json").write_text(json.dumps(
        {"command": command, "fig10": fig10, "table1_y_moves": ymoves, "fig9": fig9,
         "lemma1_verdicts": readings.get("verdicts", {}), "step3_short_edge": step3},
        indent=2) + "\n")

    lines = ["# Caveats: where the paper's plan and figures do not carry over", "",
             f"Command: `{command}`. Noise-free env (`nominal` set), the paper's start "
             f"({PAPER_START_POSE[0]} µm, {PAPER_START_POSE[1]} µm, 90°); goal: within 76 µm and 5°.",
             "", "## 1. The literal Fig. 10 plan", "",
             "| plan | d_v (µm) | pushes | final pose (µm, µm, °) | y miss (µm) | success |",
             "|---|---|---|---|---|---|"]
    for name, r in fig10.items():
        steps = " → ".join(f"{p['step']}{' (jammed)' if p['jammed'] else ''} (Δy {p['dy_um']:+.1f})"
                           for p in r["pushes"])
        e = r["final_pose"]
        lines.append(f"| {name} | {r['dv_um']:.1f} | {steps} | ({e[0]:.1f}, {e[1]:.1f}, {e[2]:.2f}) | "
                     f"{abs(r['final_y_um']):.1f} | {'yes' if r['success'] else 'no'} |")
    lit = fig10["literal, corrected d_v"]
    lines += ["", "Why: the centred rotation does not leave y where it found it (Table II: it "
              "shifts y by tens of µm and stops short of horizontal), and the x translation "
              "that removes the remaining tilt shifts y again, by about the short edge's "
              "half-length times the sine of that tilt. The paper's Y = 0.05 µm needs those "
              "shifts to cancel; in the model they add up "
              f"(literal plan at the corrected d_v: final y {lit['final_y_um']:+.1f} µm). The "
              "printed d_v also violates the corrected existence bound for μ ≥ 0.30 "
              "(corrections.md), so the rotation can jam. Our planner keeps the paper's "
              "primitives but makes the rotation set-up's common vertical offset a control: "
              "it chooses it on the nominal model so that the rotation's y shift and the x "
              "translation's cancel, which replaces the paper's y steps within its reach.",
              "", "## 2. Table I's y translation: which way it moves", "",
              "| tilt φ | y before (µm) | y after tilt + aligning t2 (µm) | Δy (µm) | towards the slot |",
              "|---|---|---|---|---|"]
    for m in ymoves:
        lines.append(f"| {m['phi_deg']:+.1f}° | {m['y0_um']:.1f} | {m['y1_um']:.1f} | {m['dy_um']:+.2f} | "
                     f"{'yes' if m['towards_slot'] else 'no'} |")
    lines += ["", "Table I tabulates |ΔY| = 11 µm for the clockwise tilt (−φ); from the paper's "
              "start (y = −9.2 µm) that move runs towards −y, away from the slot. The plan "
              "needs the +y move, the counter-clockwise tilt, which the planner uses "
              "(`tests/test_planning_robustness.py::test_the_y_move_goes_towards_y_zero_in_the_env`)."]
    lines += ["", "## 3. Fig. 9: robust and non-robust t2 spread almost equally", ""]
    if fig9:
        lines += ["| motion | model spread (x µm, y µm, θ rad) | paper experiment |", "|---|---|---|"]
        for name, r in fig9.items():
            s = r["spread"]
            lines.append(f"| {name} | {s[0]:.1f}, {s[1]:.1f}, {s[2]:.4f} | "
                         + ", ".join(str(v) for v in r["paper_experiment"]) + " |")
        lines += ["", "The model's two t2 pushes differ only in their one-point phase (the "
                  "non-robust offset's contact slides, the robust one's sticks); both then reach "
                  "two-point contact, and two-point sticking (Lemma 2) puts the part on the tip "
                  "line whatever happened before, so most of what is left at the end is the "
                  "sensing and placement error that both pushes share. Lemma 3's robustness buys "
                  "the guarantee that the t2 completes, which in the model the non-robust push "
                  "also does from this start. "
                  "The paper's non-robust spread (0.1 rad) is experimental: on the real plate a "
                  "sliding contact adds errors the quasi-static model has no term for."]
    else:
        lines.append("`results/paper/tables.json` missing: run `scripts/reproduce_paper.py` first.")
    lines += ["", "## 4. Lemma 1's bound (2)", ""]
    if readings:
        lines += [f"* `{k}`: {v}" for k, v in readings["verdicts"].items()]
        lines += ["", "Details: `lemma1_readings.md` (written by `scripts/lemma1_readings.py`)."]
    else:
        lines.append("`results/paper/lemma1_readings.json` missing: run `scripts/lemma1_readings.py`.")
    lines += ["", "## 5. Step 3: the y correction on the short edge", "",
              "A one-point sticking tilt of the short edge (the tip 300 µm from the centre, "
              "Lemma 1 in the short edge's frame: lever L/2 = 808 µm) then the planner's x "
              "translation, nominal; Δy against the x translation made at once from the same "
              "start. The last two columns: the fraction of the `4x` set's cases (parameter "
              "and sensing corners) in which each plan reaches the goal, as the planner's "
              "look-ahead predicts it.", "",
              "| start (µm, µm, °) | tilt φ | tilt push (µm) | x spent by the tilt (µm) | "
              "final pose (µm, µm, °) | Δy vs x translation now (µm) | success | 4x: plan / "
              "x translation now |", "|---|---|---|---|---|---|---|---|"]
    for r in step3:
        st, e = r["start"], r["final_pose"]
        lines.append(f"| ({st[0]:.0f}, {st[1]:.0f}, {st[2]:.1f}) | {r['phi_deg']:+.0f}° | "
                     f"{r['tilt_push_um']:.0f} | {r['x_spent_by_tilt_um']:.0f} | "
                     f"({e[0]:.1f}, {e[1]:.1f}, {e[2]:.2f}) | {r['dy_vs_direct_um']:+.1f} | "
                     f"{'yes' if r['success'] else 'no'} | {r['fraction_4x']:.2f} / "
                     f"{r['fraction_4x_direct']:.2f} |")
    aligned = [r for r in step3 if r["start"][2] == 180.0 and r["success"]]
    lost = [r for r in step3 if r["start"][2] == 180.0 and not r["success"]]
    tilted = [r for r in step3 if r["start"][2] != 180.0]
    lines += ["", "From an aligned part the tilt and the x translation's return turn about "
              "nearly the same point: where the pair ends in the goal, y moves by "
              f"{min(abs(r['dy_vs_direct_um']) for r in aligned):.1f} to "
              f"{max(abs(r['dy_vs_direct_um']) for r in aligned):.1f} µm for "
              f"{min(r['x_spent_by_tilt_um'] for r in aligned):.0f} to "
              f"{max(r['x_spent_by_tilt_um'] for r in aligned):.0f} µm of x spent by the tilt "
              "(Table I's long-edge y translation: 11 µm of y for 1443 µm of x); past that "
              f"(φ = ±{max(abs(r['phi_deg']) for r in lost):.0f}°) the x translation no longer "
              f"turns the part back (it ends {min(r['final_tilt_deg'] for r in lost):.0f}° or "
              "more off). From the tilted parts a `4x` rotation leaves, "
              f"{sum(r['success'] for r in tilted)} of {len(tilted)} plans end in the goal "
              "nominally, and under `4x` the best reaches it in "
              f"{max(r['fraction_4x'] for r in tilted):.2f} of the cases, against "
              f"{max(r['fraction_4x_direct'] for r in tilted):.2f} for the x translation now "
              "from the same start. Step 3 exists in the model but moves y by a few µm per "
              "push: it cannot remove a y miss of tens of µm beyond the goal's 76 µm, the "
              "commonest failure of `planner:4x` (`results/planner_eval.md`). The planner "
              "weighs it (`Planner.y_correction_plans`), with a DTP push at a searched height "
              "and length (`Planner.y_push_plans`, the tilted long edge's end as a ramp) and "
              "an STP pivot push (`Planner.y_pivot_plans`, the part turned about the still "
              "STP, which straightens it and moves y by tens of µm), against the x "
              "translation whenever the latter is not robust, and takes one only when its "
              "plan reaches the goal in at least 10 % more of the set's cases; "
              "`results/planner_eval.json` (`primitive_counts`) counts how often each is taken."]
    (out / "caveats.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
