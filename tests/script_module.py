"""Load a file of ``scripts/`` as a module, and run its ``main`` into a usage error."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(name: str, module_name: str | None = None) -> ModuleType:
    """``scripts/<name>.py`` executed as a fresh module named ``module_name``
    (``<name>_script`` by default), and returned.

    The module is registered in ``sys.modules`` under that name before it runs, since a
    dataclass (and pickle) looks its module up there; a later load of the same name
    replaces it there.
    """
    module_name = module_name or f"{name}_script"
    spec = importlib.util.spec_from_file_location(module_name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module


def usage_error(script: ModuleType, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """What ``script.main(argv)`` wrote to stderr, asserting that it exited with status 2
    (argparse's usage error)."""
    with pytest.raises(SystemExit) as exit_:
        script.main(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err
