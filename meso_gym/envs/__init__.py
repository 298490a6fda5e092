"""Gymnasium environments of meso_gym (see :mod:`meso_gym.envs.peg_in_hole`).

Importing this package is cheap; the environment classes load the simulator on first use.
"""

from __future__ import annotations

ENV_ID = "meso_gym/PegInHole-v1"
"""The id that ``import meso_gym`` registers (see the env's Version History; v0 is no
longer registered)."""
DEFAULT_MAX_PUSHES = 10
"""Default episode length (pushes), ``max_pushes``; the env truncates itself there (the
id is registered without a ``TimeLimit``). ``max_episode_steps=N`` of ``gym.make`` or
``gym.make_vec`` sets it to ``N`` where ``max_pushes`` is not given."""

__all__ = ["DEFAULT_MAX_PUSHES", "ENV_ID", "PegInHoleEnv", "PegInHoleVecEnv", "PegInHoleVectorEnv"]


def __getattr__(name: str):
    if name == "PegInHoleEnv":
        from meso_gym.envs.peg_in_hole import PegInHoleEnv

        return PegInHoleEnv
    if name in ("PegInHoleVectorEnv", "PegInHoleVecEnv"):
        from meso_gym.envs import vector

        return getattr(vector, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
