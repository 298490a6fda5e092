"""The reference single env of the array-step tests."""

from __future__ import annotations


def reference(env):
    """``env`` (a ``PegInHoleEnv``, wrapped or not) made to step and reset through the
    state functions (:func:`~meso_gym.envs.core.initial`, ``transition``,
    ``step_outcomes``) instead of its own one-row ``EpisodeArrays``: what the array step is
    compared with. Returns ``env``."""
    env.unwrapped._arrays = False  # _own_arrays: None, the state functions' path
    return env
