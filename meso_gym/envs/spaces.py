"""The env's action and observation spaces, whose ``contains`` accepts exactly what the
env's ``step`` does (:mod:`meso_gym.task`'s parsers)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from meso_gym.task import (
    ACTION_KEYS,
    DTP_HEIGHT_RANGE_UM,
    OBS_POSITION_LIMIT,
    PUSH_RANGE_UM,
    SPEEDS_UM_S,
    STP_HEIGHT_RANGE_UM,
    integer_scalar,
    parse_action,
    real_scalar,
)

__all__ = [
    "RealScalar", "IntegerChoice", "NativeActionSpace", "action_space", "observation_space"
]


# ---- spaces ----------------------------------------------------------------------------------
class RealScalar(spaces.Box):
    """A bounded real number: a float32 ``Box`` of shape ``()`` whose :meth:`contains`
    accepts exactly what the env's ``step`` does (:func:`meso_gym.task.real_scalar`:
    a Python or NumPy number or a 0-d array, finite and in range; not a bool, a string
    or a shape-(1,) array)."""

    def __init__(self, bounds: tuple[float, float], seed=None):
        super().__init__(np.float32(bounds[0]), np.float32(bounds[1]), shape=(), dtype=np.float32,
                         seed=seed)

    def contains(self, x: Any) -> bool:
        value = real_scalar(x)
        return bool(value is not None and math.isfinite(value)
                    and float(self.low) <= value <= float(self.high))


class IntegerChoice(spaces.Discrete):
    """``Discrete(n)`` whose :meth:`contains` accepts exactly what the env's ``step``
    does (:func:`meso_gym.task.integer_scalar`: a Python int, a NumPy integer or a 0-d
    integer array; not a bool or a float)."""

    def contains(self, x: Any) -> bool:
        value = integer_scalar(x)
        return bool(value is not None and int(self.start) <= value < int(self.start) + int(self.n))


class NativeActionSpace(spaces.Dict):
    """The native ``Dict`` action, its keys in the canonical order :data:`ACTION_KEYS`;
    :meth:`contains` is true exactly when :func:`parse_action` accepts the action."""

    def contains(self, x: Any) -> bool:
        try:
            parse_action(x)
        except ValueError:
            return False
        return True


def action_space() -> NativeActionSpace:
    """The native action space (see the env's Action Space)."""
    subspaces = {"speed": IntegerChoice(len(SPEEDS_UM_S)),
                 "dtp_height_um": RealScalar(DTP_HEIGHT_RANGE_UM),
                 "push_um": RealScalar(PUSH_RANGE_UM),
                 "stp": IntegerChoice(2),
                 "stp_height_um": RealScalar(STP_HEIGHT_RANGE_UM)}
    return NativeActionSpace([(key, subspaces[key]) for key in ACTION_KEYS], sort_keys=False)


def observation_space() -> spaces.Box:
    """The observation space (see the env's Observation Space)."""
    lim = OBS_POSITION_LIMIT
    return spaces.Box(low=np.array([-lim, -lim, -1.0, -1.0, 0.0], dtype=np.float32),
                      high=np.array([lim, lim, 1.0, 1.0, 1.0], dtype=np.float32), dtype=np.float32)
