"""scripts/enjoy.py: one agent's episode rendered to a file, and its errors."""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import pytest
from episodes import play_episode
from PIL import Image
from script_module import load_script

import meso_gym  # noqa: F401
from agents.registry import load_agent
from meso_gym.envs import ENV_ID


@pytest.fixture(scope="module")
def enjoy():
    """scripts/enjoy.py as a module."""
    return load_script("enjoy")


def pushes_of_episode(spec: str, uncertainty: str, init: str, seed: int) -> int:
    """The pushes of the episode, played without rendering."""
    agent, env = load_agent(spec), gym.make(ENV_ID, uncertainty=uncertainty, init=init)
    return int(play_episode(env, agent, seed)["pushes"])


def test_a_planner_episode_becomes_a_gif_of_one_frame_per_push_and_the_start(enjoy, tmp_path, capsys):
    out = tmp_path / "sub" / "episode.gif"
    rc = enjoy.main(["--agent", "planner:paper", "--uncertainty", "paper", "--init", "paper",
                     "--seed", "3", "--out", str(out), "--fps", "4"])
    assert rc == 0
    pushes = pushes_of_episode("planner:paper", "paper", "paper", 3)
    assert pushes >= 1
    with Image.open(out) as gif:
        assert gif.n_frames == pushes + 1
        assert gif.size == (934, 544)
        assert gif.info["duration"] == 250   # 4 fps
    printed = capsys.readouterr().out
    assert f"after {pushes} pushes; {pushes + 1} frames at 4 fps" in printed and str(out) in printed


def test_an_mp4_without_imageio_names_the_video_extra(enjoy, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)   # import imageio raises ImportError
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    with pytest.raises(ModuleNotFoundError, match=r"pip install -e '\.\[video\]'.*\.gif"):
        enjoy.write_frames([np.zeros((4, 4, 3), np.uint8)], tmp_path / "x.mp4", 2.0)
    assert not (tmp_path / "x.mp4").exists()


@pytest.mark.parametrize("argv, message", [
    (["--agent", "planner:paper", "--out", "episode.avi"], "must end in .gif or .mp4"),
    (["--agent", "planner:5x", "--out", "episode.gif"], "bad agent spec 'planner:5x'"),
    (["--agent", "ppo:./no-such-run", "--out", "episode.gif"], "'ppo:./no-such-run': no run folder"),
    (["--agent", "random", "--uncertainty", "9x", "--out", "episode.gif"], "9x"),
])
def test_bad_arguments_exit_2_with_a_message_and_write_nothing(enjoy, tmp_path, monkeypatch, capsys,
                                                                 argv, message):
    monkeypatch.chdir(tmp_path)
    assert enjoy.main(argv) == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_a_missing_run_folder_is_named_by_its_absolute_path(enjoy, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert enjoy.main(["--agent", "ppo:./no-such-run", "--out", "episode.gif"]) == 2
    assert f"no run folder {str(tmp_path / 'no-such-run')!r}: it does not exist" in capsys.readouterr().err
