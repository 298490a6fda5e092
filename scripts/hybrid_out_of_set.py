"""The hybrid agent outside its training set, value by value, against the better of the
planner and flat PPO: the hybrid issue's out-of-set target, read from the committed
robustness sweep.

    python scripts/hybrid_out_of_set.py        # results/robustness → results/hybrid/out_of_set.{md,json}
    python scripts/hybrid_out_of_set.py --set paper --robustness results/robustness

For every parameter value of the sweep outside the design set (``in_range`` false), the
rates with their Wilson 95 % intervals of ``planner:<set>``, of flat PPO's selected seed
(``ppo-v2:<set>``, what ``load_agent`` loads; its median over seeds beside it) and of the
hybrid's selected seed (``hybrid:<set>``, the median over its seeds beside it). The
verdict compares the hybrid's selected seed with the better of the other two: **level or
better** when its rate is at least the better one's or the better one's rate lies in the
hybrid's interval, **below** otherwise. Nothing is run: the figures are the sweep's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _selected_seed(kind: str, train_set: str) -> int:
    models = {"hybrid": "models/hybrid", "ppo-v2": "models/ppo_v2"}[kind]
    return int(json.loads((ROOT / models / train_set / "best.json").read_text())["seed"])


def _cells(summary: dict) -> dict[tuple[str, str, float], dict]:
    return {(c["agent"], c["parameter"], float(c["value"])): c for c in summary["cells"]}


def _medians(summary: dict) -> dict[tuple[str, str, float], float]:
    return {(m["agent"], m["parameter"], float(m["value"])): float(m["median"])
            for m in summary["ppo_seed_medians"]}


def compare(summary: dict, train_set: str) -> list[dict]:
    """One row per out-of-range parameter value: the three agents' rates and the verdict."""
    cells, medians = _cells(summary), _medians(summary)
    planner = f"planner:{train_set}"
    ppo = f"ppo-v2:{train_set}:seed{_selected_seed('ppo-v2', train_set)}"
    hybrid = f"hybrid:{train_set}:seed{_selected_seed('hybrid', train_set)}"
    rows = []
    for (agent, parameter, value), cell in sorted(cells.items(), key=lambda kv: (kv[0][1], kv[0][2])):
        if agent != planner or cell["in_range"]:
            continue
        try:
            p, f, h = cell, cells[(ppo, parameter, value)], cells[(hybrid, parameter, value)]
        except KeyError as exc:
            raise SystemExit(f"error: the sweep has no cell {exc.args[0]}; run scripts/robustness.py "
                             f"with {ppo} and {hybrid}") from None
        better = max((p, f), key=lambda c: c["rate"])
        lo, hi = h["ci95"]
        level = h["rate"] >= better["rate"] or lo <= better["rate"] <= hi
        rows.append({
            "parameter": parameter, "value": value,
            "planner": {"agent": planner, "rate": p["rate"], "ci95": p["ci95"]},
            "ppo": {"agent": ppo, "rate": f["rate"], "ci95": f["ci95"],
                    "median_over_seeds": medians.get((f"ppo-v2:{train_set}", parameter, value))},
            "hybrid": {"agent": hybrid, "rate": h["rate"], "ci95": h["ci95"],
                       "median_over_seeds": medians.get((f"hybrid:{train_set}", parameter, value))},
            "better_of_others": better["agent"], "verdict": "level or better" if level else "below",
        })
    return rows


def _pct(rate: float | None) -> str:
    return "–" if rate is None else f"{100 * rate:.0f} %"


def _rate(entry: dict) -> str:
    lo, hi = entry["ci95"]
    return f"{100 * entry['rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def write(rows: list[dict], summary: dict, command: str, out: Path) -> str:
    below = [r for r in rows if r["verdict"] == "below"]
    lines = [
        "# The hybrid agent outside its training set", "",
        f"Written by `{command}` from the robustness sweep (`{summary['command']}`: "
        f"{summary['env_id']}, start `{summary['init']}`, {summary['episodes']} episodes per cell "
        "on common seeds). Each row is one parameter value outside the design set; rates with "
        "Wilson 95 % intervals of the selected seeds (what `load_agent` loads), the median over "
        "the ten seeds in brackets. Verdict: the hybrid against the better of the planner and "
        "flat PPO, level when the better rate lies in the hybrid's interval.", "",
        f"**{len(rows) - len(below)} of {len(rows)} values level or better, {len(below)} below.**", "",
        "| parameter | value | planner | flat PPO (median) | hybrid (median) | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['parameter']} | {r['value']:g} | {_rate(r['planner'])} | {_rate(r['ppo'])} "
            f"({_pct(r['ppo']['median_over_seeds'])}) | {_rate(r['hybrid'])} "
            f"({_pct(r['hybrid']['median_over_seeds'])}) | {r['verdict']} |")
    text = "\n".join(lines) + "\n"
    out.with_suffix(".md").write_text(text)
    out.with_suffix(".json").write_text(json.dumps({"command": command, "rows": rows}, indent=1) + "\n")
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--set", default="paper", help="the training set of the agents (default paper)")
    parser.add_argument("--robustness", type=Path, default=ROOT / "results" / "robustness",
                        help="the sweep's folder (its summary.json)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "hybrid" / "out_of_set",
                        help="output path without suffix (.md and .json are written)")
    args = parser.parse_args(argv)
    path = args.robustness / "summary.json"
    if not path.is_file():
        print(f"error: no {path}; run scripts/robustness.py first", file=sys.stderr)
        return 2
    summary = json.loads(path.read_text())
    rows = compare(summary, args.set)
    command = "python scripts/hybrid_out_of_set.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(write(rows, summary, command.strip(), args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
