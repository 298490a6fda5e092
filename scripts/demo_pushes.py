"""Simulate the paper's kinds of pushes and plot them.

Usage::

    .venv/bin/python scripts/demo_pushes.py [--out results/demo]

Four pushes of the paper's sections IV-B and IV-E, each from a hand-set input (the
robust inputs come from the planner): a one-point sticking push on the long edge
(eq. 1, turning to sliding past θ*), a to-two-contact (t2) push with the DTP, the
STP+DTP rotation towards θ = π (eq. 6–7, at a separation that does not jam), and a
two-point x translation on the short edge. Writes ``pushes.png`` (the part every
100 µm of probe travel, the tips' paths), ``pose_vs_time.png`` and ``pushes.json``
(final poses, modes seen, jams) under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from meso_gym.physics.model import ModelParams, dtp_top_from_bottom, long_edge_point, part_corners  # noqa: E402
from meso_gym.physics.simulator import TIP_NAMES, PushResult, simulate_push  # noqa: E402

SPEED_UM_S = 140.0


def paper_pushes(p: ModelParams) -> dict[str, PushResult]:
    """The four demonstration pushes, keyed by a title."""
    start = np.array([2060.4, -9.2, math.pi / 2])
    tilted = start - np.array([0.0, 0.0, math.radians(8.0)])
    horizontal = np.array([1000.0, 0.0, math.pi])
    rot_start = np.array([1000.0, 0.0, math.pi / 2])
    dv = 920.0
    return {
        "one-point push, d2 = 300 µm (eq. 1)": simulate_push(
            start, p, long_edge_point(start, 300.0, p), speed_um_s=SPEED_UM_S,
            duration_s=1000.0 / SPEED_UM_S, arrangement="stp"),
        "t2: top tip first, then two-point": simulate_push(
            tilted, p, long_edge_point(tilted, 250.0, p, standoff_um=20.0), speed_um_s=SPEED_UM_S,
            duration_s=900.0 / SPEED_UM_S),
        f"rotation, STP still, d_v = {dv:.0f} µm": simulate_push(
            rot_start, p, dtp_top_from_bottom(rot_start[:2] + [p.width / 2 + 2.0, dv / 2], p),
            speed_um_s=SPEED_UM_S, duration_s=1500.0 / SPEED_UM_S, arrangement="dtp+stp",
            stp_um=rot_start[:2] + [-p.width / 2 - 2.0, -dv / 2]),
        "x translation, two-point on the short edge": simulate_push(
            horizontal, p, horizontal[:2] + [p.length / 2 + 10.0, 300.0], speed_um_s=SPEED_UM_S,
            duration_s=950.0 / SPEED_UM_S),
    }


def plot_pushes(results: dict[str, PushResult], path: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    for ax, (title, r) in zip(axes.flat, results.items(), strict=True):
        travel = r.times_s * SPEED_UM_S
        marks = [int(np.argmin(np.abs(travel - s))) for s in np.arange(0, travel[-1] + 1, 100.0)]
        for k, j in enumerate(marks):
            shade = 0.25 + 0.75 * k / max(len(marks) - 1, 1)
            ax.add_patch(Polygon(part_corners(r.poses[j], r.params), closed=True, fill=False,
                                 color=plt.cm.viridis(shade), lw=1.0))
        tips = r.tip_positions_um
        for slot in range(3):
            if np.isnan(tips[0, slot, 0]):
                continue
            ax.plot(tips[:, slot, 0], tips[:, slot, 1], "--", lw=1, label=TIP_NAMES[slot])
            ax.plot(*tips[-1, slot], "o", ms=4)
        ax.plot(r.poses[:, 0], r.poses[:, 1], "k-", lw=1, label="part centre")
        ax.set_title(title + (" — JAMMED" if r.jammed else ""), fontsize=10)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_xlabel("x (µm)")
        ax.set_ylabel("y (µm)")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("Quasi-static pushes (part drawn every 100 µm of probe travel, light = late)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_pose_vs_time(results: dict[str, PushResult], path: Path) -> None:
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for title, r in results.items():
        delta = r.poses - r.poses[0]
        axes[0].plot(r.times_s, delta[:, 0], label=title)
        axes[1].plot(r.times_s, delta[:, 1])
        axes[2].plot(r.times_s, np.degrees(delta[:, 2]))
    for ax, name in zip(axes, ("Δx (µm)", "Δy (µm)", "Δθ (°)"), strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(f"time (s) at {SPEED_UM_S} µm/s")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    results = paper_pushes(ModelParams())
    plot_pushes(results, out / "pushes.png")
    plot_pose_vs_time(results, out / "pose_vs_time.png")
    summary = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "pushes": {
            title: {
                "start_pose": [float(v) for v in r.poses[0]],
                "final_pose": [float(v) for v in r.final_pose],
                "net_displacement_um_deg": [float(r.final_pose[0] - r.poses[0, 0]),
                                            float(r.final_pose[1] - r.poses[0, 1]),
                                            math.degrees(r.final_pose[2] - r.poses[0, 2])],
                "modes_seen": sorted(r.modes_seen),
                "jammed": r.jammed,
            }
            for title, r in results.items()
        },
    }
    (out / "pushes.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
    for title, s in summary["pushes"].items():
        dx, dy, dth = s["net_displacement_um_deg"]
        print(f"{title:45s} Δx {dx:8.1f} µm  Δy {dy:7.1f} µm  Δθ {dth:7.2f}°  modes {s['modes_seen']}"
              + ("  JAMMED" if s["jammed"] else ""))
    print(f"wrote {out / 'pushes.png'}, {out / 'pose_vs_time.png'}, {out / 'pushes.json'}")
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/demo"))
    main(parser.parse_args().out)
