"""meso_gym: meso-scale peg-in-hole pushing under uncertainty.

``import meso_gym`` registers ``meso_gym/PegInHole-v1`` (:data:`meso_gym.envs.ENV_ID`, jams
cost only their time) and ``meso_gym/PegInHole-v2`` (:data:`meso_gym.envs.ENV_ID_V2`, a jam
ends the episode as a failure; the event-driven integrator), each with its defaults
(:data:`meso_gym.envs.ENV_DEFAULTS`) and without a ``TimeLimit``: the env ends its episodes
itself after ``max_pushes`` pushes, which ``gym.make(..., max_episode_steps=N)`` sets to
``N`` where ``max_pushes`` is not given.
"""

from gymnasium.envs.registration import register

from meso_gym import _jit_cache

_jit_cache.refresh()  # before any compiled module loads: numba's cache misses edits in callees

from meso_gym.envs import ENV_DEFAULTS  # noqa: E402

for _env_id, _defaults in ENV_DEFAULTS.items():
    register(
        id=_env_id,
        entry_point="meso_gym.envs.peg_in_hole:PegInHoleEnv",
        vector_entry_point="meso_gym.envs.vector:PegInHoleVectorEnv",
        kwargs=dict(_defaults),
    )
