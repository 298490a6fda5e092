"""How long a new user's first run takes: the README's main command in a fresh clone.

The script clones the repository's committed ``HEAD`` into a temporary folder (nothing
installed, nothing compiled, no stored cells), runs the README's main command there exactly
as written (the line after ``<!-- main-command -->``: the virtual environment, the install,
then the benchmark with its compile on an empty numba cache), then runs it a second time
(the install already done, the compile cache and the stored cells kept), and checks that
both runs exit 0 and print the same table. It writes ``results/first_run.json`` and
``results/first_run.md``.

    python scripts/time_first_run.py            # about 5-10 minutes, most of it pip
    python scripts/time_first_run.py --keep     # keep the clone (its path is printed)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MARKER = "<!-- main-command -->"


@dataclass
class Args:
    out: str
    """folder for first_run.json and first_run.md"""
    keep: bool
    """keep the temporary clone"""


def main_command(readme: Path) -> str:
    """The README's main command: the first line after :data:`MARKER` (as ``.ci/run`` reads
    the test command)."""
    lines = readme.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if line.strip() == MARKER:
            return lines[i + 1].strip()
    raise ValueError(f"{readme} has no {MARKER!r} line")


def table(stdout: str) -> list[str]:
    """The success table the benchmark prints (its markdown rows), timing columns dropped."""
    rows = [line for line in stdout.splitlines() if line.startswith("| ") and not line.startswith("| agent")]
    return [" | ".join(row.split(" | ")[:7]) for row in rows]  # agent … Wilson interval


def run(command: str, cwd: Path) -> dict:
    """Run ``command`` with bash in ``cwd``, echoing its output; returns its exit status,
    wall time and output."""
    print(f"+ (in {cwd}) {command}", flush=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(["bash", "-c", command], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    out = []
    for line in proc.stdout:
        out.append(line)
        sys.stdout.write(line)
    proc.wait()
    return {"rc": proc.returncode, "wall_s": round(time.perf_counter() - t0, 1), "output": "".join(out)}


def compile_seconds(output: str) -> float | None:
    """The benchmark's warm-up (compile) time as it logs it, if it logged one."""
    found = re.search(r"compiled and warmed up \d+ agent\(s\) in (\d+) s", output)
    return float(found.group(1)) if found else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "results"),
                    help="folder for first_run.json and first_run.md (default results/)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary clone")
    args = Args(**vars(ap.parse_args(argv)))
    command = main_command(ROOT / "README.md")
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.strip()
    if dirty:
        print("note: the working tree has uncommitted changes; the clone runs the committed HEAD "
              f"({head})", file=sys.stderr)
    work = Path(tempfile.mkdtemp(prefix="meso_gym_first_run_"))
    clone = work / "meso_gym"
    load_before = os.getloadavg()[0]
    try:
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        first = run(command, clone)
        second = run(command, clone) if first["rc"] == 0 else None
    except KeyboardInterrupt:
        print(f"\ninterrupted; nothing written (the clone is {clone})", file=sys.stderr)
        return 130
    finally:
        if args.keep:
            print(f"the clone is kept in {clone}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    runs = []
    for name, r in (("first", first), ("second", second)):
        if r is None:
            continue
        runs.append({"run": name, "rc": r["rc"], "wall_s": r["wall_s"],
                     "compile_s": compile_seconds(r["output"]), "table": table(r["output"])})
    same = len(runs) == 2 and runs[0]["table"] == runs[1]["table"] and bool(runs[0]["table"])
    doc = {"script": "python scripts/time_first_run.py", "commit": head, "command": command,
           "python": platform.python_version(), "cpus": os.cpu_count(),
           "load_average_at_start": round(load_before, 2), "runs": runs, "same_table": same}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "first_run.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = ["# The first run: the README's main command in a fresh clone", "",
             f"Command: `python scripts/time_first_run.py` at `{head}`, Python {doc['python']}, "
             f"{doc['cpus']} CPUs (load average {doc['load_average_at_start']} at the start). "
             "It clones the committed HEAD (nothing installed, numba's cache empty) and runs, "
             "twice:", "", f"    {command}", "",
             "| run | exit | wall s (set-up + benchmark) | of it compile and warm-up s |",
             "|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['run']} | {r['rc']} | {r['wall_s']:.0f} | "
                     + ("-" if r["compile_s"] is None else f"{r['compile_s']:.0f}") + " |")
    lines += ["", "Both runs print the same table." if same else
              "**The two runs do not print the same table.**", "", "The first run's table:", "",
              "| agent | test set | init | episodes | successes | rate | Wilson 95 % |",
              "|---|---|---|---|---|---|---|", *[f"{row} |" for row in (runs[0]["table"] if runs else [])]]
    (out / "first_run.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    ok = bool(runs) and all(r["rc"] == 0 for r in runs) and same
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
