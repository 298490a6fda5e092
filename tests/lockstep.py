"""Stepping a vector env and its reference side by side (Stable-Baselines3 ``VecEnv`` API)."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np


def same_start(ours, ref, seed: int, same: Callable = np.array_equal) -> None:
    """Seed ``ours`` and ``ref`` with ``seed``, reset both and assert the same observations."""
    ours.seed(seed)
    ref.seed(seed)
    assert same(ours.reset(), ref.reset())


def sampled(venv) -> Callable[[], np.ndarray]:
    """Actions for ``venv``: one draw of its action space for each of its envs, stacked."""
    return lambda: np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])


def lockstep(ours, ref, steps: int, actions: Callable[[], np.ndarray],
             same: Callable = np.array_equal) -> Iterator[tuple[int, np.ndarray, list, list]]:
    """Step ``ours`` and ``ref`` ``steps`` times with the same actions (``actions()``, called
    once a step), asserting after each step that their observations, rewards and dones are
    ``same``; yields ``(step, dones, infos of ours, infos of ref)`` for the step's own checks."""
    for step in range(steps):
        batch = actions()
        o1, r1, d1, i1 = ours.step(batch)
        o2, r2, d2, i2 = ref.step(batch)
        assert same(o1, o2) and same(r1, r2) and same(d1, d2)
        yield step, d1, i1, i2
