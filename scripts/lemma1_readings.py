"""Lemma 1's printed bound (2) under every plausible reading of the garbled formula.

The extracted text gives the bound on the orientation up to which one-point contact
sticks as ``max{atan(d1/d2), atan(d1 d2 e_x/(e_θ + d1² e_x))}``. Each reading below is
compared with the sticking-loss angle ``θ*`` of the corrected Lemma 1
(:func:`meso_gym.planning.properties.sticking_loss_angle`, checked against the simulator
in ``tests/test_planning_properties.py``) and with the slip angle the simulator itself
finds: a reading whose bound is above ``θ*`` **over-claims** (it promises sticking where
the contact slides), one below **under-claims** (sufficient, conservative), one below
the start ``θ = π/2`` says nothing about a push that starts there.

Run: ``.venv/bin/python scripts/lemma1_readings.py``; writes
``results/paper/lemma1_readings.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from meso_gym.physics.model import long_edge_point
from meso_gym.physics.simulator import simulate_push
from meso_gym.planning import properties as props
from meso_gym.uncertainty import load_uncertainty_set

D2_UM = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0)


def readings(d2: float, params) -> dict[str, float]:
    """Each reading's bound (rad) for a contact at ``d2`` (µm) on the long edge."""
    h, g = params.d1, params.e_theta_um2 / params.e_x
    a1 = math.atan2(h, d2)                      # atan(d1/d2)
    a2 = math.atan2(h * d2, g + h * h)          # atan(d1 d2 e_x/(e_θ + d1² e_x)), as printed
    a3 = math.atan2(h * d2, g + d2 * d2)        # the same with d2² (the pole's A of eq. 1)
    return {
        "max{a1, a2} (as printed)": max(a1, a2),
        "pi - max{a1, a2}": math.pi - max(a1, a2),
        "pi - min{a1, a2}": math.pi - min(a1, a2),
        "pi - max{a1, a3} (d2^2 in the denominator)": math.pi - max(a1, a3),
        "pi - a3 (the pole of eq. 1)": math.pi - a3,
    }


def simulated_slip(d2: float, params, travel_um: float = 2500.0) -> float:
    """The orientation (rad) at which the simulated one-point push from ``θ = π/2``
    first slides (``nan`` if it never does), with the STP's tip alone at ``d2``."""
    pose = np.array([2000.0, 0.0, 0.5 * math.pi])
    tip = long_edge_point(pose, d2, params, 0.0)
    res = simulate_push(pose, params, tip, speed_um_s=140.0, duration_s=travel_um / 140.0,
                        arrangement="stp", record_um=2.0)
    slid = np.flatnonzero(res.modes[:, 0] == props.MODE_SLIDE)
    return float(res.poses[slid[0], 2]) if slid.size else math.nan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/paper")
    args = ap.parse_args(argv)
    params = load_uncertainty_set("paper").nominal
    rows = []
    for d2 in D2_UM:
        low, star = props.sticking_interval(d2, params)
        rows.append({"d2_um": d2, "theta_star_deg": math.degrees(star),
                     "start_sticks": bool(low < 0.5 * math.pi < star),
                     "simulated_slip_deg": math.degrees(simulated_slip(d2, params)),
                     "readings_deg": {k: math.degrees(v) for k, v in readings(d2, params).items()}})
    names = list(rows[0]["readings_deg"])
    verdicts = {}
    sticking = [r for r in rows if r["start_sticks"]]  # where Lemma 1's premise holds
    for name in names:
        diffs = [r["readings_deg"][name] - r["theta_star_deg"] for r in sticking]
        below_start = [r["readings_deg"][name] <= 90.0 for r in sticking]
        if all(below_start):
            verdicts[name] = "below the start π/2 at every d2: says nothing about a push from π/2"
        elif all(d > 0 for d in diffs):
            verdicts[name] = f"over-claims at every d2 (by {min(diffs):.1f}° to {max(diffs):.1f}°)"
        elif all(d < 0 for d in diffs):
            verdicts[name] = f"under-claims at every d2 (by {-max(diffs):.1f}° to {-min(diffs):.1f}°)"
        else:
            over = [r["d2_um"] for r, d in zip(sticking, diffs, strict=True) if d > 0]
            verdicts[name] = (f"mixed: over-claims at d2 = {', '.join(f'{v:.0f}' for v in over)} µm, "
                              "under-claims elsewhere")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = " ".join(["python", *sys.argv])
    (out / "lemma1_readings.json").write_text(json.dumps(
        {"command": command, "params": "paper nominal", "rows": rows, "verdicts": verdicts},
        indent=2) + "\n")
    lines = ["# Lemma 1's bound (2): every plausible reading against the model", "",
             f"Command: `{command}`. Nominal parameters (μ = {params.mu}); a one-point push "
             "from θ = 90° at contact offset d2 on the long edge. θ* is the corrected Lemma 1's "
             "sticking-loss angle; 'simulated' is where the simulator's contact first slides; "
             "'start sticks': whether θ = 90° lies inside the sticking interval (Lemma 1's "
             "premise; where it does not, the contact slides from the start and no bound "
             "applies, and the verdicts leave the row out).", "",
             "| d2 (µm) | start sticks | θ* (°) | simulated (°) | " + " | ".join(names) + " |",
             "|---" * (4 + len(names)) + "|"]
    for r in rows:
        lines.append(f"| {r['d2_um']:.0f} | {'yes' if r['start_sticks'] else 'no'} | "
                     f"{r['theta_star_deg']:.2f} | {r['simulated_slip_deg']:.2f} | "
                     + " | ".join(f"{r['readings_deg'][n]:.2f}" for n in names) + " |")
    lines += ["", "Verdicts (against θ*):", ""]
    lines += [f"* `{n}`: {v}" for n, v in verdicts.items()]
    (out / "lemma1_readings.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
