"""The README's headline table, written from the committed benchmark's ``summary.json``.

The table between ``<!-- headline:start -->`` and ``<!-- headline:end -->`` in
``README.md``, and the line after ``<!-- first-run -->`` (from ``results/first_run.json``,
by ``scripts/time_first_run.py``), are generated, never typed: each agent's success from both starts with its
Wilson 95 % interval, the successes without a jammed push, the episodes with one, and the
median time of a success, with the command that produced the figures. ``tests/test_docs.py``
fails when the README's table differs from what this script writes, so a figure cannot
go stale.

    python scripts/headline.py           # rewrite the README's table from results/benchmark/
    python scripts/headline.py --check   # exit 1 when the README's table is not the current one
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
START, END = "<!-- headline:start -->", "<!-- headline:end -->"
SUMMARY = ROOT / "results" / "benchmark" / "summary.json"
FIRST_RUN_MARKER = "<!-- first-run -->"
"""The README line after it says how long the first run takes, from :data:`FIRST_RUN`."""
FIRST_RUN = ROOT / "results" / "first_run.json"


def _success(cell: dict) -> str:
    if cell["rate"] is None:
        return "**error** (every episode an agent error)"
    lo, hi = cell["ci95"]
    return f"{cell['successes']}/{cell['episodes']} [{100 * lo:.1f}, {100 * hi:.1f}] %"


def _jams(cell: dict, v2: bool) -> str:
    if v2:  # a jam ended the episode: every success is jam-free
        return f"{cell.get('jam_failures', cell['jammed_episodes'])}/{cell['episodes']}"
    free = cell.get("jam_free_successes")
    free_text = "-" if free is None else f"{free}/{cell['episodes']}"
    return f"{free_text} ({cell['jammed_episodes']} jammed)"


def headline_lines(doc: dict, source: str) -> list[str]:
    """The markdown of the headline: one row per agent, the starts as column groups."""
    cells = doc["cells"]
    inits = list(dict.fromkeys(c["init"] for c in cells))
    agents = list(dict.fromkeys(c["agent"] for c in cells))
    sets = sorted({c["test_set"] for c in cells})
    by = {(c["agent"], c["init"]): c for c in cells}
    env_id = doc.get("env_id", "meso_gym/PegInHole-v1")
    v2 = env_id.endswith("-v2")
    head = ["agent"]
    for init in inits:
        head += [f"start `{init}`: success, Wilson 95 %",
                 f"`{init}`: " + ("episodes ended by a jam" if v2 else "jam-free successes")]
    head.append("median time of a success (s), " + " / ".join(f"`{i}`" for i in inits))
    jam_rule = ("a jam (the part wedged between the probes) ends the episode as a failure" if v2 else
                "a jam (the part wedged between the probes) does not end a v1 episode: jam-free successes "
                "count the successes of episodes without one")
    lines = [f"`{env_id}`, test set {', '.join(f'`{s}`' for s in sets)}, {doc['episodes']} episodes a "
             f"cell on common seeds from {doc['seed_start']:,}; {jam_rule}. Written by "
             f"`python scripts/headline.py` from [`{source}`]({source}) (`{doc['command']}`).",
             "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for agent in agents:
        row = [f"`{agent}`"]
        for init in inits:
            cell = by.get((agent, init))
            row += ["-", "-"] if cell is None else [_success(cell), _jams(cell, v2)]
        times = [by.get((agent, i), {}).get("median_elapsed_s") for i in inits]
        row.append(" / ".join("-" if t is None else f"{t:.0f}" for t in times))
        lines.append("| " + " | ".join(row) + " |")
    return lines


def first_run_line(first_run: dict) -> str:
    """The README's sentence on the first run, from ``scripts/time_first_run.py``'s JSON."""
    runs = {r["run"]: r for r in first_run["runs"]}
    first, second = runs["first"], runs.get("second")
    compile_s = f", {first['compile_s']:.0f} s of it numba's first compile" if first.get("compile_s") else ""
    again = f"; the same command again takes {second['wall_s']:.0f} s" if second else ""
    return (f"Measured in a fresh clone on {first_run['cpus']} CPUs, the main command's first run "
            f"takes {first['wall_s']:.0f} s, the install included{compile_s}{again} "
            "([results/first_run.md](results/first_run.md), by `python scripts/time_first_run.py`).")


def render(readme: str, doc: dict, source: str, first_run: dict | None = None) -> str:
    """``readme`` with its headline block replaced by :func:`headline_lines` and, given
    ``first_run``, the line after :data:`FIRST_RUN_MARKER` by :func:`first_run_line`."""
    if readme.count(START) != 1 or readme.count(END) != 1 or readme.index(START) > readme.index(END):
        raise ValueError(f"README.md needs exactly one {START} … {END} block")
    before, rest = readme.split(START)
    _, after = rest.split(END)
    readme = before + START + "\n" + "\n".join(headline_lines(doc, source)) + "\n" + END + after
    if first_run is not None:
        lines = readme.split("\n")
        at = [i for i, line in enumerate(lines) if line.strip() == FIRST_RUN_MARKER]
        if len(at) != 1 or at[0] + 1 >= len(lines):
            raise ValueError(f"README.md needs exactly one {FIRST_RUN_MARKER} line with a line after it")
        lines[at[0] + 1] = first_run_line(first_run)
        readme = "\n".join(lines)
    return readme


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only check: exit 1 when the README's table "
                    "differs from the one the summary gives")
    ap.add_argument("--summary", default=str(SUMMARY), help="the benchmark's summary.json "
                    "(default results/benchmark/summary.json)")
    ap.add_argument("--readme", default=str(ROOT / "README.md"), help="the README to update")
    args = ap.parse_args(argv)
    summary, readme_path = Path(args.summary), Path(args.readme)
    try:
        doc = json.loads(summary.read_text(encoding="utf-8"))
        source = summary.resolve().relative_to(ROOT).as_posix() if summary.resolve().is_relative_to(ROOT) \
            else str(summary)
        readme = readme_path.read_text(encoding="utf-8")
        first_run = json.loads(FIRST_RUN.read_text(encoding="utf-8")) if FIRST_RUN.is_file() else None
        new = render(readme, doc, source, first_run)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        if new != readme:
            print(f"{readme_path}'s headline table is not the one {summary} gives: run "
                  "python scripts/headline.py", file=sys.stderr)
            return 1
        return 0
    readme_path.write_text(new, encoding="utf-8")
    print(f"wrote the headline table of {readme_path} from {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
