"""meso_gym: meso-scale peg-in-hole pushing under uncertainty.

``import meso_gym`` registers :data:`meso_gym.envs.ENV_ID` (``meso_gym/PegInHole-v1``),
without a ``TimeLimit``: the env ends its episodes itself after ``max_pushes`` pushes,
which ``gym.make(..., max_episode_steps=N)`` sets to ``N`` where ``max_pushes`` is not given.
"""

from gymnasium.envs.registration import register

from meso_gym import _jit_cache

_jit_cache.refresh()  # before any compiled module loads: numba's cache misses edits in callees

from meso_gym.envs import ENV_ID  # noqa: E402

register(
    id=ENV_ID,
    entry_point="meso_gym.envs.peg_in_hole:PegInHoleEnv",
    vector_entry_point="meso_gym.envs.vector:PegInHoleVectorEnv",
)
