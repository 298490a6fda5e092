"""A training run's learning curve: the scalars of its tensorboard event files and ``curve.png``.

:func:`agents.training.train` plots it at the end of every run; ``scripts/diagnose_ppo.py``
reads the scalars. Split from :mod:`agents.training` so that each module is one concern.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["read_scalars", "plot_learning_curve"]


def read_scalars(tb_dir: str | os.PathLike) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the tensorboard event files under ``tb_dir``: ``{tag: [(step, value)]}``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars: dict[str, dict[int, float]] = {}
    for events in sorted(Path(tb_dir).rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            for ev in acc.Scalars(tag):
                scalars.setdefault(tag, {})[int(ev.step)] = float(ev.value)
    return {tag: sorted(values.items()) for tag, values in scalars.items()}


def plot_learning_curve(run_dir: str | os.PathLike) -> Path:
    """``curve.png``: eval success rate, episode return (train and eval) and length against steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    s = read_scalars(run_dir / "tb")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    panels = [
        (
            "success rate",
            [("eval/success_rate", "eval (held-out seeds)"), ("rollout/success_rate", "training episodes")],
        ),
        ("episode return", [("eval/mean_return", "eval"), ("rollout/ep_rew_mean", "training")]),
        ("pushes per episode", [("eval/mean_length", "eval"), ("rollout/ep_len_mean", "training")]),
    ]
    for ax, (title, series) in zip(axes, panels, strict=True):
        for tag, label in series:
            if tag in s:
                steps, values = zip(*s[tag], strict=True)
                ax.plot(
                    steps, values, label=label, marker="o" if tag.startswith("eval") else None, markersize=3
                )
        ax.set_title(title)
        ax.set_xlabel("timesteps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylim(-0.03, 1.03)
    fig.suptitle(f"{run_dir}", fontsize=9)
    fig.tight_layout()
    path = run_dir / "curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
