"""Fit μ, e_θ/e_x and β to sensed push trajectories by Nelder–Mead (paper, section V-A).

Usage::

    # synthetic trials from hidden true parameters, with the paper's sensing error
    .venv/bin/python scripts/identify.py --synthetic \\
        --true mu=0.36,e_theta=55,e_x=160.89,beta_deg=0.5 --trials 12 --seed 0
    # fit a trials file (the JSON format of meso_gym.sysid; e.g. one written by a synthetic run)
    .venv/bin/python scripts/identify.py --trials-file results/sysid/trials.json --out /tmp/refit

``--true`` takes ``mu``, ``e_theta`` (the paper's number), ``e_x`` (N·s/m), ``beta_deg`` and
``d4`` (µm); keys left out keep the paper's nominal values. A fraction ``--holdout`` of the
trials (of each probe arrangement) is left out of the fit and only validated on.

Writes to ``--out`` (default ``results/sysid/``): ``fit.json`` (estimates, RMS on the fit
and held-out trials, evaluations, true values when synthetic, the command), ``trajectories.png``
(measured against fitted x, y, θ for one fit and one held-out trial, as the paper's Fig. 8),
``sensitivity.md`` (which pushes identify which parameter), ``README.md``, and for a
synthetic run ``trials.json`` (the trials, to refit with ``--trials-file``).
The method, the file format and the weights are in ``meso_gym/sysid/`` (its package
docstring) and ``docs/sysid.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import scipy

from meso_gym import sysid
from meso_gym.physics.model import ModelParams
from meso_gym.task import signed_angle_errors_pi_rad

DEFAULT_OUT = Path("results/sysid")


def command_line(argv: list[str]) -> str:
    """The command as typed from the repository root (interpreter and script relative)."""
    exe = os.path.relpath(sys.executable)
    script = os.path.relpath(__file__)
    return shlex.join([exe if not exe.startswith("..") else Path(sys.executable).name,
                       script if not script.startswith("..") else __file__, *argv])


def parse_args(argv: list[str]) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--synthetic", action="store_true", help="generate trials from --true parameters")
    src.add_argument("--trials-file", type=Path, help="fit the trials in this JSON file")
    ap.add_argument("--true", help="hidden true parameters of --synthetic, e.g. "
                    "mu=0.36,e_theta=55,e_x=160.89,beta_deg=0.5 (default: the paper's nominal values)")
    ap.add_argument("--trials", type=int, default=12, help="synthetic trials (default 12)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic trials and the split")
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="multiplies the sensing bounds ±5 µm, ±0.3° (0: noise-free; default 1)")
    ap.add_argument("--holdout", type=float, default=0.25, help="fraction of trials held out (default 0.25)")
    ap.add_argument("--initial", help="start of the fit, keys mu, e_theta_over_e_x (µm²), beta_deg "
                    "(default: the paper's nominal values)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT}/)")
    ap.add_argument("--repeat", type=int, default=0,
                    help="with --synthetic: also repeat synthesis and fit for seeds seed .. seed+N-1 and "
                         "report the spread of the recovery errors (default 0: no study)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ns = ap.parse_args(argv)
    if ns.trials_file is not None and ns.true is not None:
        ap.error("--true is only for --synthetic (a trials file carries its own true values, if any)")
    if ns.repeat < 0 or (ns.repeat and not ns.synthetic):
        ap.error("--repeat takes N >= 0 and only works with --synthetic")
    if ns.trials < 1:
        ap.error(f"--trials must be >= 1, got {ns.trials}")
    if not 0.0 <= ns.holdout < 1.0:
        ap.error(f"--holdout must be in [0, 1), got {ns.holdout}")
    if not ns.noise_scale >= 0.0:
        ap.error(f"--noise-scale must be >= 0, got {ns.noise_scale}")
    return ap, ns


def true_dict(params: ModelParams) -> dict[str, float]:
    k = sysid.Kinematics.from_params(params)
    return {"mu": params.mu, "e_x": params.e_x, "e_theta": params.e_theta,
            "beta_deg": math.degrees(params.beta), "d4": params.d4,
            "e_theta_over_e_x": k.e_theta_over_e_x, "gyration_radius_um": k.gyration_radius_um}


def pick_trial(trials: list[sysid.Trial]) -> sysid.Trial | None:
    """The STP trial that turns the part most (as the paper's Fig. 8), else the first one."""
    stp = [t for t in trials if t.arrangement == "stp"] or trials
    if not stp:
        return None
    return max(stp, key=lambda t: abs(float(signed_angle_errors_pi_rad(t.poses[-1, 2] - t.poses[0, 2]))))


def plot(path: Path, rows: list[tuple[str, sysid.Trial]], fitted: ModelParams, true: ModelParams | None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(rows), 3, figsize=(12, 3.2 * len(rows)), squeeze=False)
    for r, (label, trial) in enumerate(rows):
        fine_t = np.linspace(0.0, trial.times_s[-1], 400)
        fit_q = sysid.sample_poses(sysid.simulate_trial(trial, fitted), fine_t)
        true_q = (sysid.sample_poses(sysid.simulate_trial(trial, true), fine_t) if true is not None
                  else None)
        theta0 = trial.poses[0, 2]
        measured_theta = theta0 + signed_angle_errors_pi_rad(trial.poses[:, 2] - theta0)
        for c, (name, unit) in enumerate((("x", "µm"), ("y", "µm"), ("θ", "°"))):
            ax = axes[r, c]
            scale = math.degrees(1.0) if c == 2 else 1.0
            measured = measured_theta if c == 2 else trial.poses[:, c]
            ax.plot(trial.times_s, measured * scale, ".", ms=3, color="0.45", label="measured (sensed)")
            ax.plot(fine_t, fit_q[:, c] * scale, "-", color="C0", lw=1.6, label="fitted model")
            if true_q is not None:
                ax.plot(fine_t, true_q[:, c] * scale, "--", color="C3", lw=1.0, label="true model")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{name} ({unit})")
            ax.grid(alpha=0.3)
            if c == 0:
                ax.set_title(f"{label}: {trial.name} ({trial.arrangement}, {trial.speed_um_s:g} µm/s)",
                             loc="left", fontsize=10)
        axes[r, 0].legend(fontsize=8)
    fig.suptitle("System identification: measured vs fitted trajectories (cf. the paper's Fig. 8)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fmt(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def sensitivity_markdown(report: dict) -> str:
    sens = report["sensitivity"]
    steps = sens["steps"]
    ratio_step = 100 * steps["e_theta_over_e_x"]
    head = (f"| push kind | trials | μ (per {steps['mu']:g}) | e_θ/e_x (per {ratio_step:g} %) "
            f"| β (per {steps['beta_deg']:g}°) | scale (e_x, e_θ × {steps['scale']:g}) | identifies |")
    lines = ["# Which pushes identify which parameter", "",
             f"Written by `{report['command']}`.", "",
             "Each number is the weighted RMS change (µm) of a push's predicted trajectory at the "
             "30 Hz frames when one parameter changes by the stated step around the estimates "
             "(central differences; angle weighted by "
             f"L_θ = {report['weights']['angle_length_um']:g} µm, so 1° ≈ "
             f"{report['weights']['angle_length_um'] * math.pi / 180:.1f} µm). `scale` multiplies e_x and "
             "e_θ together: it is zero for every push, so the scale of e_x is not identifiable from "
             "kinematics, only the ratio e_θ/e_x.", "",
             f"One frame's sensing noise has an RMS of {sens['noise_rms_per_frame_um']:.2f} µm in the same "
             "metric; a trial *identifies* a parameter when its change exceeds that noise divided by "
             "the square root of the trial's frame count (the noise of a mean over its frames).", "",
             "## By push kind (mean over trials; max in brackets)", "", head,
             "|---|---|---|---|---|---|---|"]
    for row in sens["by_kind"]:
        cells = [f"{row['mean_um'][n]:.3f} ({row['max_um'][n]:.3f})"
                 for n in ("mu", "e_theta_over_e_x", "beta_deg", "scale")]
        lines.append(f"| {row['kind']} | {row['n_trials']} | " + " | ".join(cells)
                     + f" | {', '.join(row['identifies']) or 'nothing'} |")
    lines += ["", "## Per trial", "",
              "| trial | set | kind | frames | μ | e_θ/e_x | β | scale | noise floor | identifies |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    held = set(report["trials"]["holdout"])
    for row in sens["per_trial"]:
        s = row["sensitivity_um"]
        cells = [row["trial"], "held out" if row["trial"] in held else "fit", row["kind"],
                 str(row["n_frames"]), f"{s['mu']:.3f}", f"{s['e_theta_over_e_x']:.3f}",
                 f"{s['beta_deg']:.3f}", f"{s['scale']:.3g}", f"{row['noise_floor_um']:.3f}",
                 ", ".join(row["identifies"]) or "nothing"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def outcome(report: dict) -> str:
    """Whether the fit is a success, and if not, why (from ``fit.json``'s fields)."""
    if report["success"]:
        return "success"
    reasons = [f"estimate at a search bound: {', '.join(report['at_bound'])}"] if report["at_bound"] else []
    if report["not_identifiable"]:
        reasons.append(f"not identifiable from these trials: {', '.join(report['not_identifiable'])}")
    if not report["converged"] and report["n_evaluations"] > 0:
        reasons.append("the search did not converge")
    return f"NOT a success ({'; '.join(reasons)})"


def readme_markdown(report: dict) -> str:
    est, true, init = report["estimates"], report["true"] or {}, report["initial"]
    err, derived = report["errors"] or {}, report["derived"]

    def row(label: str, key: str, spec: str, err_key: str, err_spec: str) -> str:
        cells = [label, fmt(true.get(key), spec), format(init[key], spec), format(est[key], spec),
                 fmt(err.get(err_key), err_spec)]
        return "| " + " | ".join(cells) + " |"

    def cell(r: dict) -> str:
        return f"{r['weighted_um']:.3f} / {r['position_um']:.3f} / {r['angle_deg']:.4f}"

    lines = ["# System identification (paper, section V-A)", "",
             "Written by `scripts/identify.py`; do not edit by hand. The command:", "",
             f"    {report['command']}", "",
             f"Source: {report['source']}. Fit on {len(report['trials']['fit'])} trials "
             f"({report['rms_fit']['n_frames']} frames), validated on {len(report['trials']['holdout'])} "
             "held-out trials. Nelder–Mead on the weighted RMS of the pose error "
             f"(angle × {report['weights']['angle_length_um']:g} µm), {report['n_evaluations']} evaluations "
             f"in {report['timing_s']['fit']:.2f} s ({report['message']}). Method, file format and what is "
             "identifiable: [`docs/sysid.md`](../../docs/sysid.md).", "",
             f"Outcome: {outcome(report)}.", "",
             "| parameter | true | initial | estimate | error |", "|---|---|---|---|---|",
             row("μ", "mu", ".4f", "mu", "+.4f"),
             row("e_θ/e_x (µm²)", "e_theta_over_e_x", ".4g", "e_theta_over_e_x_relative", "+.2%"),
             row("β (°)", "beta_deg", ".3f", "beta_deg", "+.3f"),
             f"| radius of gyration (µm) | {fmt(true.get('gyration_radius_um'), '.1f')} "
             f"| {math.sqrt(init['e_theta_over_e_x']):.1f} | {derived['gyration_radius_um']:.1f} | |", "",
             f"e_x is not identifiable from kinematics: at e_x = {derived['e_x']:g} N·s/m (held fixed) "
             f"the estimate means e_θ = {derived['e_theta']:.2f} in the paper's units (N·µm·s).",
             "", "| RMS (weighted µm / position µm / angle °) | fitted | at the true parameters |",
             "|---|---|---|"]
    for label, key in (("fit trials", "fit"), ("held-out trials", "holdout")):
        rms, at_true = report[f"rms_{key}"], report.get(f"rms_{key}_at_true")
        if rms is None:
            continue
        lines.append(f"| {label} | {cell(rms)} | {cell(at_true) if at_true else '—'} |")
    study = report.get("recovery_study")
    if study:
        first, last = study["seeds"]
        lines += ["", f"Recovery study: the same synthesis, split and fit for seeds {first}–{last} "
                  f"({last - first + 1} runs; all converged: {study['all_converged']}; at most "
                  f"{study['max_evaluations']} evaluations).", "",
                  "| error | mean | RMS | max abs |", "|---|---|---|---|"]
        for label, key, spec in (("μ", "mu", "+.4f"), ("β (°)", "beta_deg", "+.4f"),
                                 ("e_θ/e_x (relative)", "e_theta_over_e_x_relative", "+.2%")):
            cells = [format(study["mean"][key], spec), format(study["rms"][key], spec.lstrip("+")),
                     format(study["max_abs"][key], spec.lstrip("+"))]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Files: `fit.json` (everything above, and the sensitivity table), `trajectories.png` "
              "(measured vs fitted, one fit and one held-out trial), `sensitivity.md` (which pushes "
              "identify which parameter)" + (", `trials.json` (the synthetic trials; refit with "
              "`--trials-file`)" if report["source"] == "synthetic" else "") + ".", ""]
    return "\n".join(lines)


def recovery_errors(estimates: sysid.Kinematics, truth: ModelParams) -> dict[str, float]:
    """Estimate minus truth: μ, relative e_θ/e_x, β (degrees)."""
    k = sysid.Kinematics.from_params(truth)
    return {"mu": estimates.mu - k.mu,
            "e_theta_over_e_x_relative": estimates.e_theta_over_e_x / k.e_theta_over_e_x - 1.0,
            "beta_deg": estimates.beta_deg - k.beta_deg}


def recovery_study(truth: ModelParams, args: argparse.Namespace, initial: sysid.Kinematics,
                   progress: bool) -> dict:
    """Synthesis, split and fit repeated for seeds ``seed .. seed + repeat − 1``."""
    from tqdm import tqdm

    rows = []
    for seed in tqdm(range(args.seed, args.seed + args.repeat), desc="recovery study", disable=not progress):
        trial_set = sysid.synthesize_trials(truth, args.trials, seed, noise_scale=args.noise_scale)
        fit_trials, held = sysid.split_trials(trial_set.trials, args.holdout, seed)
        result = sysid.fit_parameters(fit_trials, trial_set.base_params, initial)
        fitted = result.estimates.to_params(trial_set.base_params)
        rows.append({"seed": seed, "errors": recovery_errors(result.estimates, truth),
                     "n_evaluations": result.n_evaluations, "success": result.success,
                     "converged": result.converged,
                     "rms_fit_um": result.rms.weighted_um,
                     "rms_holdout_um": sysid.rms_error(held, fitted).weighted_um if held else None})
    names = list(rows[0]["errors"])
    errors = np.array([[r["errors"][n] for n in names] for r in rows])
    return {"seeds": [args.seed, args.seed + args.repeat - 1], "per_seed": rows,
            "max_abs": dict(zip(names, np.abs(errors).max(axis=0).tolist(), strict=True)),
            "rms": dict(zip(names, np.sqrt(np.mean(errors**2, axis=0)).tolist(), strict=True)),
            "mean": dict(zip(names, errors.mean(axis=0).tolist(), strict=True)),
            "max_evaluations": int(max(r["n_evaluations"] for r in rows)),
            "all_converged": all(r["converged"] for r in rows),
            "all_success": all(r["success"] for r in rows)}


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser, args = parse_args(argv)
    progress = not args.no_progress
    t_start = time.perf_counter()
    timing: dict[str, float] = {}
    try:
        if args.synthetic:
            truth = sysid.parse_true_params(args.true) if args.true is not None else ModelParams()
            t0 = time.perf_counter()
            trial_set = sysid.synthesize_trials(truth, args.trials, args.seed, noise_scale=args.noise_scale,
                                                progress=progress)
            timing["synthesize"] = time.perf_counter() - t0
        else:
            trial_set = sysid.load_trials(args.trials_file)
        base = trial_set.base_params
        initial = sysid.Kinematics.from_params(base)
        if args.initial is not None:
            initial = sysid.parse_kinematics(args.initial, initial)
        # every trial, held-out ones included, before any fitting: nothing is half-written
        try:
            sysid.check_trials(trial_set.trials, initial.to_params(base))
        except ValueError as exc:
            source = "synthetic trials" if args.synthetic else repr(str(args.trials_file))
            raise ValueError(f"{source}, at the fit's start {initial.as_dict()}: {exc}") from None
        fit_trials, held = sysid.split_trials(trial_set.trials, args.holdout, args.seed)
    except ValueError as exc:
        parser.error(str(exc))
    result = sysid.fit_parameters(fit_trials, base, initial, progress=progress)
    timing["fit"] = result.wall_s
    fitted = result.estimates.to_params(base)
    truth = trial_set.true_params

    t0 = time.perf_counter()
    rows = sysid.sensitivity_table(trial_set.trials, fitted, progress=progress)
    timing["sensitivity"] = time.perf_counter() - t0

    est = result.estimates
    report: dict = {
        "command": command_line(argv),
        "source": "synthetic" if args.synthetic else str(args.trials_file),
        "estimates": est.as_dict(),
        "derived": {"gyration_radius_um": est.gyration_radius_um, "e_x": base.e_x, "e_theta": fitted.e_theta,
                    "note": "e_x is not identifiable from kinematics and is held at its nominal value; "
                            "e_theta is the paper's number (N·µm·s) that gives the fitted ratio at that e_x"},
        "initial": initial.as_dict(),
        "true": true_dict(truth) if truth is not None else None,
        "errors": None,
        "rms_fit": result.rms.as_dict(),
        "rms_holdout": sysid.rms_error(held, fitted).as_dict() if held else None,
        "rms_fit_at_initial": sysid.rms_error(fit_trials, initial.to_params(base)).as_dict(),
        "n_evaluations": result.n_evaluations,
        "n_iterations": result.n_iterations,
        "success": result.success,
        "converged": result.converged,
        "at_bound": list(result.at_bound),
        "not_identifiable": list(result.not_identifiable),
        "uninformative_trials": list(result.uninformative_trials),
        "information_um": result.information_um,
        "message": result.message,
        "trials": {"fit": [t.name for t in fit_trials], "holdout": [t.name for t in held],
                   "holdout_fraction": args.holdout, "split_seed": args.seed},
        "weights": {"angle_length_um": sysid.ANGLE_LENGTH_UM,
                    "metric": "sqrt(mean over frames of dx^2 + dy^2 + (angle_length_um * dtheta_rad)^2), "
                              "dtheta taken modulo pi into [-pi/2, pi/2)"},
        "bounds": sysid.DEFAULT_BOUNDS,
        "fixed": {"e_x": base.e_x, "d4_um": base.d4, "length_um": base.length, "width_um": base.width},
        "noise": trial_set.noise,
        "sensitivity": {"steps": sysid.SENSITIVITY_STEPS, "noise_rms_per_frame_um": sysid.noise_rms_um(),
                        "by_kind": sysid.summarize_sensitivity(rows), "per_trial": rows},
        "timing_s": timing,
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "scipy": scipy.__version__},
    }
    if truth is not None:
        report["errors"] = recovery_errors(est, truth)
        report["rms_fit_at_true"] = sysid.rms_error(fit_trials, truth).as_dict()
        report["rms_holdout_at_true"] = sysid.rms_error(held, truth).as_dict() if held else None
    if args.repeat:
        t0 = time.perf_counter()
        report["recovery_study"] = recovery_study(truth, args, initial, progress)
        timing["recovery_study"] = time.perf_counter() - t0

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    if args.synthetic:
        sysid.save_trials(out / "trials.json", trial_set)
    panels = [("fit trial", pick_trial(fit_trials)), ("held-out trial", pick_trial(held))]
    plot(out / "trajectories.png", [(label, t) for label, t in panels if t is not None], fitted, truth)
    (out / "sensitivity.md").write_text(sensitivity_markdown(report), encoding="utf-8")
    timing["total"] = time.perf_counter() - t_start
    (out / "README.md").write_text(readme_markdown(report), encoding="utf-8")
    (out / "fit.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")

    print(f"estimates: mu={est.mu:.4f}, e_theta/e_x={est.e_theta_over_e_x:.5g} µm², beta={est.beta_deg:.4f}°"
          f" ({result.n_evaluations} evaluations, {result.wall_s:.2f} s)")
    print(f"fit: {outcome(report)}: {result.message}")
    if report["errors"] is not None:
        e = report["errors"]
        print(f"errors: mu {e['mu']:+.4f}, ratio {e['e_theta_over_e_x_relative']:+.2%}, "
              f"beta {e['beta_deg']:+.4f}°")
    held_text = f", held-out {report['rms_holdout']['weighted_um']:.3f}" if held else ""
    print(f"RMS (weighted µm): fit {result.rms.weighted_um:.3f}{held_text}; wrote {out}/")
    return report


if __name__ == "__main__":
    main()
