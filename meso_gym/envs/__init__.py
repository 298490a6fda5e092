"""Gymnasium environments of meso_gym (see :mod:`meso_gym.envs.peg_in_hole`).

Importing this package is cheap; the environment classes load the simulator on first use.
"""

from __future__ import annotations

ENV_ID = "meso_gym/PegInHole-v1"
"""The v1 id, kept as ``ENV_ID`` so that the published v1 figures remake as they were
(see the env's Version History; v0 is no longer registered). New work: :data:`ENV_ID_V2`."""
ENV_ID_V1 = ENV_ID
"""``meso_gym/PegInHole-v1``: jams cost only their time, fixed-step integrator."""
ENV_ID_V2 = "meso_gym/PegInHole-v2"
"""``meso_gym/PegInHole-v2``: a jam ends the episode as a failure, event-driven integrator
(:data:`ENV_DEFAULTS`)."""
ENV_DEFAULTS = {ENV_ID_V1: {}, ENV_ID_V2: {"jam": "fail", "integrator": "ode"}}
"""Each registered id's defaults over :class:`~meso_gym.envs.config.PegInHoleConfig`'s
(which are v1's): what ``gym.make`` and ``gym.make_vec`` pass, and what to pass a directly
built env, e.g. ``PegInHoleVecEnv(8, **ENV_DEFAULTS[ENV_ID_V2])``."""
DEFAULT_MAX_PUSHES = 10
"""Default episode length (pushes), ``max_pushes``; the env truncates itself there (the
id is registered without a ``TimeLimit``). ``max_episode_steps=N`` of ``gym.make`` or
``gym.make_vec`` sets it to ``N`` where ``max_pushes`` is not given."""

__all__ = ["DEFAULT_MAX_PUSHES", "ENV_DEFAULTS", "ENV_ID", "ENV_ID_V1", "ENV_ID_V2", "PegInHoleEnv",
           "PegInHoleVecEnv", "PegInHoleVectorEnv"]


def __getattr__(name: str):
    if name == "PegInHoleEnv":
        from meso_gym.envs.peg_in_hole import PegInHoleEnv

        return PegInHoleEnv
    if name in ("PegInHoleVectorEnv", "PegInHoleVecEnv"):
        from meso_gym.envs import vector

        return getattr(vector, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
