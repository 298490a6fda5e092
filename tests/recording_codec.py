"""A test codec shared by the wrapper and vector-env tests."""

from __future__ import annotations

import numpy as np

from meso_gym.wrappers import FlatBoxCodec


class RecordingCodec(FlatBoxCodec):
    """A codec that needs the observation and records each one it is given."""

    needs_observation = True

    def __init__(self):
        super().__init__()
        self.seen = []

    def decode(self, action, observation=None):
        if observation is None:
            raise ValueError("needs the observation")
        self.seen.append(np.array(observation))
        return super().decode(action)
