"""meso_gym: meso-scale peg-in-hole pushing under uncertainty."""

from gymnasium.envs.registration import register

from meso_gym.envs import DEFAULT_MAX_PUSHES, ENV_ID

register(
    id=ENV_ID,
    entry_point="meso_gym.envs.peg_in_hole:PegInHoleEnv",
    vector_entry_point="meso_gym.envs.vector:PegInHoleVectorEnv",
    max_episode_steps=DEFAULT_MAX_PUSHES,
)
