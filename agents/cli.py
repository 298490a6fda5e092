"""The project's commands as console scripts (``[project.scripts]`` in ``pyproject.toml``).

===================== ================================
command               runs
===================== ================================
``meso-train``        ``scripts/train.py``
``meso-benchmark``    ``scripts/benchmark.py``
``meso-enjoy``        ``scripts/enjoy.py``
``meso-evaluate-ppo`` ``scripts/evaluate_ppo.py``
``meso-sweep``        ``scripts/sweep.py``
``meso-identify``     ``scripts/identify.py``
``meso-reproduce``    ``scripts/reproduce_paper.py``
===================== ================================

The scripts stay plain files in ``scripts/`` (read top to bottom, run as
``python scripts/x.py``), not a package: a wheel does not ship them. So each command runs
its script from the source checkout beside this package, as ``python scripts/x.py ARGS``
would (``runpy``, ``__name__ == "__main__"``), which an editable install
(``pip install -e .``) has; an install without the checkout says so instead.
"""

from __future__ import annotations

import runpy
import sys
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "SCRIPTS_DIR", "COMMANDS", "script_path", "run_command", "train", "benchmark", "enjoy",
    "evaluate_ppo", "sweep", "identify", "reproduce"
]

SCRIPTS_DIR = Path(__file__).resolve().parent.parent / "scripts"
"""Where the scripts are in a source checkout."""
COMMANDS = {
    "meso-train": "train.py",
    "meso-benchmark": "benchmark.py",
    "meso-enjoy": "enjoy.py",
    "meso-evaluate-ppo": "evaluate_ppo.py",
    "meso-sweep": "sweep.py",
    "meso-identify": "identify.py",
    "meso-reproduce": "reproduce_paper.py",
}
"""Each command and the file of ``scripts/`` it runs."""


def script_path(command: str) -> Path:
    """The script ``command`` runs.

    :raises KeyError: an unknown command.
    :raises FileNotFoundError: no source checkout beside the installed package.
    """
    if command not in COMMANDS:
        raise KeyError(f"unknown command {command!r}; the commands are {', '.join(COMMANDS)}")
    path = SCRIPTS_DIR / COMMANDS[command]
    if not path.is_file():
        raise FileNotFoundError(
            f"{command} runs scripts/{COMMANDS[command]} of a source checkout, and there is none at "
            f"{str(path)!r} (this meso_gym was installed without one): clone the repository and "
            f"install it editable (pip install -e .), or run python scripts/{COMMANDS[command]} there")
    return path


def run_command(command: str, argv: list[str] | None = None) -> int:
    """Run ``command``'s script with ``argv`` (default: this process's arguments) as its
    ``sys.argv[1:]``; its exit status (0 when it returns without ``sys.exit``)."""
    try:
        path = script_path(command)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    saved, saved_path = sys.argv, list(sys.path)
    sys.argv = [command, *(sys.argv[1:] if argv is None else argv)]
    sys.path.insert(0, str(path.parent))  # as `python scripts/x.py` puts scripts/ first
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as exc:
        return _exit_status(exc.code)
    finally:
        sys.argv, sys.path[:] = saved, saved_path
    return 0


def _exit_status(code) -> int:
    if code is None or isinstance(code, int):
        return code or 0
    print(code, file=sys.stderr)  # sys.exit("message"), as the interpreter does
    return 1


def _entry_point(command: str) -> Callable[[], int]:
    def main() -> int:
        return run_command(command)

    main.__name__ = command.removeprefix("meso-").replace("-", "_")
    main.__doc__ = f"``{command}``: ``python scripts/{COMMANDS[command]}`` with this process's arguments."
    return main


train = _entry_point("meso-train")
benchmark = _entry_point("meso-benchmark")
enjoy = _entry_point("meso-enjoy")
evaluate_ppo = _entry_point("meso-evaluate-ppo")
sweep = _entry_point("meso-sweep")
identify = _entry_point("meso-identify")
reproduce = _entry_point("meso-reproduce")
