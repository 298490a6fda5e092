"""A floor for the benchmark: uniform samples of the environment's native action space."""

from __future__ import annotations

import numpy as np

from agents.observations import check_observations
from meso_gym.envs.spaces import action_space

__all__ = [
    "RandomAgent"
]


class RandomAgent:
    """``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``
    with a uniform sample of the native ``Dict`` action space, whatever the (well-formed)
    observation.

    Reproducible: the draws come from a generator seeded with ``seed``, and
    :meth:`reset` re-seeds it per episode from ``(seed, episode seed)``, so an episode's
    actions do not depend on which episodes the agent played before it (the benchmark
    calls it at every reset, so chunks of episodes run in any order give the same rows).

    :param seed: the agent's own seed.
    """

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self.name = f"RandomAgent(seed={self.seed})"
        self.action_space = action_space()
        self.action_space.seed(self.seed)

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the draws for an episode played on env seed ``seed``."""
        words = [self.seed] if seed is None else [self.seed, int(seed)]
        self.action_space.seed(int(np.random.SeedSequence(words).generate_state(1)[0]))

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """One sampled native action per observation (a list of them for a batch), and ``state``.

        :raises ValueError: an observation of the wrong shape or with non-finite entries (it
            is not read, but a bad one is a caller's bug the other agents would reject).
        """
        rows, batched = check_observations(observation, self.name)
        if batched:
            return [self.action_space.sample() for _ in rows], state
        return self.action_space.sample(), state
