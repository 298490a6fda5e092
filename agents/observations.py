"""The check every agent makes of the observation it is given, before it decides anything.

An agent takes the env's native observation, ``Box(5,)`` float32
``[x/sx, y/sy, cos 2θ, sin 2θ, pushes_left]`` (:func:`meso_gym.envs.peg_in_hole.
observation_space`), or a batch of them ``(n, 5)``. A wrong shape or a non-finite entry
would otherwise surface far from its cause (torch's ``Normal`` error in a PPO policy, an
``IndexError`` in the open-loop planner, or a silently wrong push); :func:`check_observations`
turns it into a ``ValueError`` that names the agent, the expected shape and the bad entries.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "OBSERVATION_ENTRIES", "OBSERVATION_SIZE", "check_observations"
]

OBSERVATION_ENTRIES = ("x/sx", "y/sy", "cos 2θ", "sin 2θ", "pushes_left")
"""The names of the observation's entries, in order."""
OBSERVATION_SIZE = len(OBSERVATION_ENTRIES)

_MAX_LISTED = 8
"""At most this many bad entries are listed in a message."""


def check_observations(observation, agent: str) -> tuple[np.ndarray, bool]:
    """``(the observations as an (n, 5) array of their own float dtype, whether a batch was given)``.

    :param observation: one observation ``(5,)`` or a batch ``(n, 5)``.
    :param agent: the agent's name for the message (its spec or class).
    :raises ValueError: a shape other than ``(5,)`` or ``(n, 5)``, or a NaN / ±inf entry;
        the message names ``agent``, the expected shape and the bad entries.
    """
    try:
        obs = np.asarray(observation)
        if not np.issubdtype(obs.dtype, np.floating):
            obs = obs.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{agent}: an observation is a numeric array of shape ({OBSERVATION_SIZE},) "
                         f"(or (n, {OBSERVATION_SIZE}) for a batch); got {observation!r}") from exc
    batched = obs.ndim == 2
    if obs.shape != (OBSERVATION_SIZE,) and not (batched and obs.shape[1] == OBSERVATION_SIZE):
        raise ValueError(f"{agent}: an observation has shape ({OBSERVATION_SIZE},) "
                         f"[{', '.join(OBSERVATION_ENTRIES)}] (or (n, {OBSERVATION_SIZE}) for a batch), "
                         f"got shape {obs.shape}")
    rows = obs.reshape(-1, OBSERVATION_SIZE)
    bad = np.argwhere(~np.isfinite(rows))
    if len(bad):
        listed = [(f"row {r} " if batched else "") + f"entry {c} ({OBSERVATION_ENTRIES[c]}) = {rows[r, c]}"
                  for r, c in bad[:_MAX_LISTED]]
        more = f" and {len(bad) - _MAX_LISTED} more" if len(bad) > _MAX_LISTED else ""
        raise ValueError(f"{agent}: the observation (shape {obs.shape}) has non-finite entries: "
                         f"{', '.join(listed)}{more}")
    return rows, batched
