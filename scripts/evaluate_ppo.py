"""Evaluate every committed PPO run on fresh seeds and pick each set's best seed.

    python scripts/evaluate_ppo.py                       # all sets, 1,000 episodes per cell
    python scripts/evaluate_ppo.py --sets paper --episodes 200 --out /tmp/ppo_eval
    python scripts/evaluate_ppo.py --kind ppo-v2 --env v2     # models/ppo_v2/ → results/ppo_v2
    python scripts/evaluate_ppo.py --kind hybrid --env v2     # models/hybrid/ → results/hybrid

For each training set with runs in ``models/ppo/<set>/seed<k>/`` (``--kind ppo-v2``: the
runs trained on PegInHole-v2, ``models/ppo_v2/``):

* **selection** (``<out>/<set>/best.json``): the seed whose *training-time* held-out
  evaluation (``summary.json``: ``best_success_rate`` on the config's evaluation seeds,
  mean return as the tie-break) is best. The test episodes below play no part in it, so
  the reported test rate of the selected seed is not cherry-picked. The committed
  selection, ``models/ppo/<set>/best.json`` (what ``load_agent("ppo:<set>")`` loads), is
  rewritten only by the committed evaluation (the default ``--out``) or with
  ``--write-selection``; ``--no-write-selection`` leaves it alone there too;
* **test**: every seed on its own training set, ``init="paper"`` and ``init="wide"``,
  ``--episodes`` episodes on seeds ``--seed-start + i`` (apart from training, seeds
  ``0…``, and from the training evaluation, ``9e8…``), through the benchmark's episode
  runner (:mod:`agents.evaluation`) on ``--env`` (v2 by default, where a jam fails the
  episode): success rates with Wilson 95 % intervals, and the median over seeds beside
  the best;
* **aggregate over seeds** (:mod:`agents.evaluation.seed_stats`, Agarwal et al. 2021): the IQM and
  the mean of the seeds' test rates over both starts, with stratified-bootstrap 95 %
  intervals, the worst and the best seed, a performance profile (``profile.png``) and the
  learning curves of every seed in one plot per set (``curves_<set>.png``). The selected
  seed is shown apart, labelled as selected.

Writes ``<out>/evaluation.json`` and ``<out>/README.md`` (with each run's timesteps, wall
time and the command that trained it; ``<out>`` is ``results/ppo`` by default). Cells are
stored under ``<out>/evaluation_cells/`` and a rerun skips those already done.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agents.evaluation import seed_stats
from agents.evaluation.episodes import DEFAULT_ENV_ID, ENV_IDS
from agents.evaluation.runner import make_cells, run_cells
from agents.evaluation.statistics import summarize
from agents.ppo_agent import MODELS_DIR, PPO_MODELS, committed_seeds
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("results/ppo")
"""The committed evaluation's folder (from the repository root)."""
OUTS = {"ppo": OUT, "ppo-v2": Path("results/ppo_v2"), "hybrid": Path("results/hybrid")}
"""Each kind's committed evaluation folder."""
CONFIGS = {"ppo": "{set}.yaml", "ppo-v2": "{set}-v2.yaml", "hybrid": "hybrid-{set}.yaml"}
"""Each kind's training config under ``configs/ppo/``."""
SEED_START = 800_000_000
PROFILE_TAUS = np.linspace(0.0, 1.0, 101)
"""The thresholds of the performance profile (success rate)."""


def choose_best(train_set: str, models_dir: Path = MODELS_DIR) -> dict:
    """The seed with the best training-time evaluation of ``train_set``'s runs in
    ``models_dir``, with the rule and the candidates (the content of ``best.json``).

    :raises FileNotFoundError: when no run of ``train_set`` is there."""
    ranked = []
    for seed in committed_seeds(train_set, models_dir):
        summary = json.loads((models_dir / train_set / f"seed{seed}" / "summary.json").read_text())
        ranked.append((summary["best_success_rate"], summary["best_mean_return"], -seed, seed))
    if not ranked:
        raise FileNotFoundError(f"no committed runs for {train_set!r} in {models_dir / train_set}")
    rate, ret, _, seed = max(ranked)
    choice = {
        "seed": seed,
        "training_eval_success_rate": rate,
        "training_eval_mean_return": ret,
        "rule": "best training-time held-out evaluation (summary.json best_success_rate, then mean "
        "return); the test seeds of scripts/evaluate_ppo.py are not used",
        "candidates": sorted(s for *_, s in ranked),
    }
    return choice


def write_selection(choice: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(choice, indent=2) + "\n")


def select_best(train_set: str, models_dir: Path = MODELS_DIR) -> dict:
    """:func:`choose_best`, written as the committed selection ``models_dir/<set>/best.json``."""
    choice = choose_best(train_set, models_dir)
    write_selection(choice, models_dir / train_set / "best.json")
    return choice


def commits_selection(out: Path, write: bool | None, committed: Path = OUT) -> bool:
    """Whether a run into ``out`` rewrites ``models/ppo/<set>/best.json``: ``write`` when
    given (``--write-selection`` / ``--no-write-selection``), else only when ``out`` is the
    committed evaluation's folder."""
    if write is not None:
        return write
    return Path(out).resolve() == (ROOT / committed).resolve()


def save_selection(choice: dict, train_set: str, out: Path, commit: bool,
                   models_dir: Path = MODELS_DIR) -> list[Path]:
    """Writes ``choice`` as ``out/<set>/best.json`` and, with ``commit``, as the committed
    ``models_dir/<set>/best.json``; the paths written."""
    paths = [Path(out) / train_set / "best.json"]
    if commit:
        paths.append(Path(models_dir) / train_set / "best.json")
    for path in paths:
        write_selection(choice, path)
    return paths


def run_info(train_set: str, seed: int, models_dir: Path = MODELS_DIR, kind: str = "ppo") -> dict:
    folder = models_dir / train_set / f"seed{seed}"
    shown = models_dir.relative_to(ROOT) if models_dir.is_relative_to(ROOT) else models_dir
    summary = json.loads((folder / "summary.json").read_text())
    return {
        "seed": seed,
        "timesteps": summary["timesteps"],
        "wall_s": summary["wall_s"],
        "training_eval_best": summary["best_success_rate"],
        "best_at": summary["best_timesteps"],
        "command": f"python scripts/train.py configs/ppo/{CONFIGS[kind].format(set=train_set)} "
        f"--seed {seed} --out {shown}/{train_set}/seed{seed}",
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sets", default=",".join(UNCERTAINTY_SET_NAMES))
    parser.add_argument("--inits", default="paper,wide")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed-start", type=int, default=SEED_START)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--kind", choices=sorted(PPO_MODELS), default="ppo",
                        help="ppo: the runs of models/ppo/ (trained on v1); ppo-v2: those of "
                        "models/ppo_v2/ (trained on v2, where a jam fails the episode); hybrid: "
                        "those of models/hybrid/ (PPO over the planner's primitives, agents/hybrid.py)")
    parser.add_argument("--out", type=Path, default=None,
                        help="default results/ppo (--kind ppo) or results/ppo_v2 (--kind ppo-v2)")
    parser.add_argument("--env", choices=sorted(ENV_IDS),
                        default=next(k for k, v in ENV_IDS.items() if v == DEFAULT_ENV_ID),
                        help="the env version the episodes run on: v2 (default: a jammed push ends "
                        "the episode as a failure) or v1 (jams cost only their time)")
    parser.add_argument("--write-selection", action=argparse.BooleanOptionalAction, default=None,
                        help="rewrite the committed models/ppo/<set>/best.json (default: only when "
                        "--out is the committed results/ppo)")
    args = parser.parse_args(argv)
    models_dir = PPO_MODELS[args.kind]
    if args.out is None:
        args.out = OUTS[args.kind]
    sets = [s for s in args.sets.split(",") if s]
    unknown = [s for s in sets if s not in UNCERTAINTY_SET_NAMES]
    if unknown:
        print(f"error: unknown set(s) {unknown}; valid: {list(UNCERTAINTY_SET_NAMES)}", file=sys.stderr)
        return 2
    sets = [s for s in sets if committed_seeds(s, models_dir)]
    if not sets:
        print(f"error: no committed PPO runs under {models_dir}", file=sys.stderr)
        return 2
    inits = [i for i in args.inits.split(",") if i]
    args.out.mkdir(parents=True, exist_ok=True)
    commit = commits_selection(args.out, args.write_selection, OUTS[args.kind])
    report = {"kind": args.kind, "env_id": ENV_IDS[args.env], "episodes": args.episodes,
              "seed_start": args.seed_start, "sets": {}}
    for train_set in sets:
        best = choose_best(train_set, models_dir)
        save_selection(best, train_set, args.out, commit, models_dir)
        specs = [f"{args.kind}:{train_set}:seed{s}" for s in committed_seeds(train_set, models_dir)]
        cells = make_cells(specs, [train_set], inits, args.episodes, args.seed_start, ENV_IDS[args.env])
        results = run_cells(cells, args.out / "evaluation_cells", workers=args.workers)
        runs = []
        for seed in committed_seeds(train_set, models_dir):
            row = run_info(train_set, seed, models_dir, args.kind)
            for cell, rows in results.items():
                if cell.agent == f"{args.kind}:{train_set}:seed{seed}":
                    s = summarize(cell, rows)
                    row[cell.init] = {
                        k: s[k]
                        for k in (
                            "successes",
                            "episodes",
                            "rate",
                            "ci95",
                            "mean_pushes",
                            "jams",
                            "fov_exits",
                            "agent_errors",
                        )
                    }
            runs.append(row)
        medians = {init: float(np.median([r[init]["rate"] for r in runs])) for init in inits}
        scores = [[r[init]["rate"] for init in inits] for r in runs]
        agg = seed_stats.aggregate(scores, [f"seed{r['seed']}" for r in runs], inits)
        selected = next(r for r in runs if r["seed"] == best["seed"])
        agg["selected"] = {"run": f"seed{best['seed']}", **{i: selected[i]["rate"] for i in inits}}
        agg["profile"] = seed_stats.performance_profile(scores, PROFILE_TAUS)
        report["sets"][train_set] = {"best": best, "runs": runs, "median_rate_over_seeds": medians,
                                     "aggregate": agg}
        plot_curves(train_set, models_dir, best["seed"], args.out / f"curves_{train_set}.png")
    plot_profiles(report, args.out / "profile.png")
    command = "python scripts/evaluate_ppo.py " + " ".join(argv if argv is not None else sys.argv[1:])
    report["command"] = command.strip()
    (args.out / "evaluation.json").write_text(json.dumps(report, indent=1) + "\n")
    write_readme(report, inits, args.out / "README.md")
    print((args.out / "README.md").read_text())
    return 0


def _rate(cell: dict | None) -> str:
    if not cell:
        return "–"
    lo, hi = cell["ci95"]
    return (
        f"{cell['successes']}/{cell['episodes']} = {100 * cell['rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"
    )


def plot_curves(train_set: str, models_dir: Path, selected: int, path: Path) -> None:
    """Every seed's held-out success rate against training steps, in one plot; the
    selected seed drawn apart and labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for seed in committed_seeds(train_set, models_dir):
        log = models_dir / train_set / f"seed{seed}" / "evaluations.jsonl"
        if not log.is_file():
            continue
        evals = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        steps = [e["timesteps"] for e in evals]
        rates = [100 * e["success_rate"] for e in evals]
        if seed == selected:
            ax.plot(steps, rates, "k-o", lw=2, ms=3, label=f"seed {seed} (selected)", zorder=3)
        else:
            ax.plot(steps, rates, lw=1, alpha=0.7, label=f"seed {seed}")
    fine_tune = " (of the fine-tune, from the v1 run)" if models_dir.name == "ppo_v2" else ""
    ax.set_xlabel("training steps" + fine_tune)
    ax.set_ylabel("held-out success (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(f"{models_dir.name}/{train_set}: every seed's training-time evaluation")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_profiles(report: dict, path: Path) -> None:
    """One performance profile per set: the share of (seed, start) test rates above τ,
    with its stratified-bootstrap 95 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for train_set, s in report["sets"].items():
        prof = s["aggregate"]["profile"]
        tau = 100 * np.asarray(prof["tau"])
        (line,) = ax.step(tau, prof["share"], where="post",
                          label=f"{report['kind']}:{train_set} ({len(s['runs'])} seeds)")
        ax.fill_between(tau, prof["low"], prof["high"], step="post", color=line.get_color(), alpha=0.15)
    ax.set_xlabel("test success rate τ (%)")
    ax.set_ylabel("share of runs with rate > τ")
    ax.set_title("Performance profiles (seeds × starts; 95 % stratified bootstrap)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ci(lo_hi) -> str:
    return f"[{100 * lo_hi[0]:.1f}, {100 * lo_hi[1]:.1f}]"


def aggregate_lines(report: dict, inits: list[str]) -> list[str]:
    """The seed-aggregate table: IQM and mean with their intervals, worst, best and selected."""
    lines = [
        "## Over all seeds",
        "",
        "Aggregates of the seeds' test rates over both starts (each seed × start one score), as "
        "Agarwal et al. (2021) recommend for few runs: the interquartile mean (IQM) and the mean, "
        "each with its stratified-bootstrap 95 % interval (seeds resampled within each start, "
        f"{seed_stats.BOOTSTRAP_REPS} resamples, percentile interval; `agents/evaluation/seed_stats.py`). "
        "Worst and best: the seeds with the lowest and highest mean over the starts. The selected "
        "seed (what `load_agent('<kind>:<set>')` loads, chosen on training-time evaluations only) "
        "is shown apart: it is one sample, not the set's result.",
        "",
        "| set | seeds | IQM [95 % CI] | mean [95 % CI] | "
        + " | ".join(f"median, {i}" for i in inits)
        + " | worst seed | best seed | selected seed ("
        + ", ".join(inits) + ") |",
        "|---|" + "---|" * (6 + len(inits)),
    ]
    for train_set, s in report["sets"].items():
        a = s["aggregate"]
        sel = a["selected"]
        lines.append(
            f"| {train_set} | {len(a['runs'])} | {100 * a['iqm']:.1f}% {_ci(a['iqm_ci95'])} | "
            f"{100 * a['mean']:.1f}% {_ci(a['mean_ci95'])} | "
            + " | ".join(f"{100 * a['median_per_task'][i]:.1f}%" for i in inits)
            + f" | {a['worst_run']['run']} ({100 * a['worst_run']['mean']:.1f}%) | "
            f"{a['best_run']['run']} ({100 * a['best_run']['mean']:.1f}%) | "
            f"{sel['run']} ({', '.join(f'{100 * sel[i]:.1f}%' for i in inits)}) |"
        )
    lines += ["", "![profile.png](profile.png)", ""]
    lines += [f"![curves_{t}.png](curves_{t}.png)" for t in report["sets"]]
    return lines + [""]


def write_readme(report: dict, inits: list[str], path: Path) -> None:
    kind = report.get("kind", "ppo")
    folder = PPO_MODELS[kind].name
    lines = [
        "# PPO on meso_gym: trained runs and their evaluation",
        "",
        f"Written by `{report['command']}`. Each run was trained by the command in its row (the "
        f"config in `configs/ppo/`, the run folder in `models/{folder}/<set>/seed<k>/`: `config.yaml`, "
        f"`best_model.zip` + `best_vecnormalize.pkl` (what `load_agent('{kind}:<set>[:seed<k>]')` loads), "
        "`model.zip` (final), `summary.json`, `evaluations.jsonl`, `curve.png`, `tb/` events). "
        f"Test: {report['episodes']} episodes per cell on seeds {report['seed_start']}+i of the "
        f"run's own uncertainty set on `{report.get('env_id', 'meso_gym/PegInHole-v1')}`, success "
        "rate with its Wilson 95% interval. The seed marked ★ is "
        f"`{kind}:<set>`, chosen by the training-time evaluation only (`best.json`).",
        "",
    ]
    head = (
        "| set | seed | timesteps | wall (min) | training eval (best) | "
        + " | ".join(f"test, init={i}" for i in inits)
        + " |"
    )
    lines += [head, "|" + "---|" * (5 + len(inits))]
    for train_set, s in report["sets"].items():
        for r in s["runs"]:
            star = " ★" if r["seed"] == s["best"]["seed"] else ""
            lines.append(
                f"| {train_set} | {r['seed']}{star} | {r['timesteps']:,} | {r['wall_s'] / 60:.1f} | "
                f"{100 * r['training_eval_best']:.0f}% at {r['best_at']:,} | "
                + " | ".join(_rate(r.get(i)) for i in inits)
                + " |"
            )
        lines.append(
            f"| {train_set} | median over {len(s['runs'])} seeds | | | | "
            + " | ".join(f"{100 * s['median_rate_over_seeds'][i]:.1f}%" for i in inits)
            + " |"
        )
    if all("aggregate" in s for s in report["sets"].values()):
        lines += [""] + aggregate_lines(report, inits)
    lines += ["", "## Commands", ""]
    for s in report["sets"].values():
        for r in s["runs"]:
            lines.append(f"    {r['command']}")
    lines.append("")
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
