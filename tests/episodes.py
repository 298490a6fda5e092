"""Playing one episode of an agent in a Gymnasium env."""

from __future__ import annotations


def play_episode(env, agent, seed: int) -> dict:
    """The info of the last step of ``agent``'s episode in ``env`` from ``env.reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    done = False
    while not done:
        action, _ = agent.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return info
