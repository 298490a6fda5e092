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
from meso_gym.task import PAPER_START_POSE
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
    command = " ".join(["python", *sys.argv])
    (out / "caveats.json").write_text(json.dumps(
        {"command": command, "fig10": fig10, "table1_y_moves": ymoves, "fig9": fig9,
         "lemma1_verdicts": readings.get("verdicts", {})}, indent=2) + "\n")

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
    (out / "caveats.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
