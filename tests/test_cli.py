"""The console scripts of ``[project.scripts]``: each resolves to agents.cli and runs its script."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from agents import cli

REINSTALL = ".venv/bin/pip install -q -c constraints.txt -e '.[dev]' --no-deps"


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_each_command_is_an_entry_point_and_its_help_runs(command, capsys):
    found = entry_points(group="console_scripts", name=command)
    assert found, f"no console script {command!r} is installed: re-run {REINSTALL}"
    (entry,) = found
    assert entry.value.startswith("agents.cli:")
    main = entry.load()
    assert main is getattr(cli, entry.value.split(":")[1])
    assert cli.run_command(command, ["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ") and cli.COMMANDS[command] in out


def test_every_command_s_script_exists_and_is_documented():
    for command, script in cli.COMMANDS.items():
        assert cli.script_path(command) == cli.SCRIPTS_DIR / script
        assert f"``{command}``" in cli.__doc__ and f"``scripts/{script}``" in cli.__doc__
    with pytest.raises(KeyError, match="unknown command 'meso-fly'; the commands are meso-train"):
        cli.script_path("meso-fly")


def test_the_installed_script_runs_from_another_folder(tmp_path):
    exe = Path(sys.executable).parent / "meso-enjoy"
    assert exe.is_file(), f"{exe} is missing: re-run {REINSTALL}"
    done = subprocess.run([str(exe), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "--agent" in done.stdout and "--out" in done.stdout


def test_exit_status_and_arguments_pass_through(capsys):
    # scripts/enjoy.py exits 2 on a bad --out before it loads anything
    assert cli.run_command("meso-enjoy", ["--agent", "random", "--out", "x.avi"]) == 2
    assert "must end in .gif or .mp4" in capsys.readouterr().err
    saved = list(sys.argv)
    cli.run_command("meso-train", ["--help"])
    assert sys.argv == saved   # restored


def test_an_install_without_the_checkout_says_so(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(cli, "SCRIPTS_DIR", tmp_path / "site-packages" / "scripts")
    assert cli.run_command("meso-benchmark", ["--help"]) == 2
    err = capsys.readouterr().err
    assert "meso-benchmark runs scripts/benchmark.py of a source checkout" in err
    assert "pip install -e ." in err
