"""Action spaces that stable-baselines3 accepts, over the native ``Dict`` action.

PPO takes ``Box``, ``Discrete``, ``MultiDiscrete`` or ``MultiBinary`` actions only, while
:class:`meso_gym.envs.peg_in_hole.PegInHoleEnv` keeps the paper's hybrid controls (a
discrete speed, continuous placements). A *codec* maps one to the other; the
``ActionWrapper`` classes wrap an env with it, and
:class:`meso_gym.envs.vector.PegInHoleVecEnv` uses the same codecs, so both read actions
identically.

Both flat layouts are ``[speed, dtp_height_um, push_um, stp, stp_height_um]``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from meso_gym.envs.peg_in_hole import (
    DTP_HEIGHT_RANGE_UM,
    PUSH_RANGE_UM,
    SPEEDS_UM_S,
    STP_HEIGHT_RANGE_UM,
    parse_action,
)


def _native(speed: int, dtp_height_um: float, push_um: float, stp: int, stp_height_um: float):
    def box(value, bounds):
        return np.array(min(max(value, bounds[0]), bounds[1]), dtype=np.float32)

    return {"dtp_height_um": box(dtp_height_um, DTP_HEIGHT_RANGE_UM),
            "push_um": box(push_um, PUSH_RANGE_UM), "speed": int(speed), "stp": int(stp),
            "stp_height_um": box(stp_height_um, STP_HEIGHT_RANGE_UM)}


class FlatBoxCodec:
    """``Box(-1, 1, (5,))`` float32 ↔ native action.

    * ``a[0]`` → speed: [−1, −⅓) → 140.0, [−⅓, ⅓) → 75.0, [⅓, 1] → 7.4 µm/s;
    * ``a[1]``, ``a[2]``, ``a[4]`` → ``dtp_height_um``, ``push_um``, ``stp_height_um``,
      mapped linearly from [−1, 1] onto their ranges;
    * ``a[3]`` → ``stp``: 1 when ``a[3] > 0``.
    """

    def __init__(self):
        self.space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)

    @staticmethod
    def _scale(u: float, bounds: tuple[float, float]) -> float:
        return bounds[0] + 0.5 * (u + 1.0) * (bounds[1] - bounds[0])

    @staticmethod
    def _unscale(value: float, bounds: tuple[float, float]) -> float:
        return 2.0 * (value - bounds[0]) / (bounds[1] - bounds[0]) - 1.0

    def decode(self, action) -> dict[str, Any]:
        """The native action for a flat one; ``ValueError`` if it is not in :attr:`space`."""
        arr = np.asarray(action, dtype=np.float64)
        if arr.shape != (5,):
            raise ValueError(f"a flat action must have shape (5,), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"a flat action must be finite, got {arr.tolist()}")
        if np.any(np.abs(arr) > 1.0):
            raise ValueError(f"a flat action must lie in [-1, 1], got {arr.tolist()}")
        speed = min(int(math.floor(1.5 * (arr[0] + 1.0))), len(SPEEDS_UM_S) - 1)
        return _native(speed, self._scale(arr[1], DTP_HEIGHT_RANGE_UM),
                       self._scale(arr[2], PUSH_RANGE_UM), int(arr[3] > 0.0),
                       self._scale(arr[4], STP_HEIGHT_RANGE_UM))

    def encode(self, native) -> np.ndarray:
        """A flat action that decodes to ``native`` (up to float32 rounding)."""
        c = parse_action(native)
        return np.array([-2.0 / 3.0 + 2.0 / 3.0 * c.speed_index,
                         self._unscale(c.dtp_height_um, DTP_HEIGHT_RANGE_UM),
                         self._unscale(c.push_um, PUSH_RANGE_UM), 0.5 if c.use_stp else -0.5,
                         self._unscale(c.stp_height_um, STP_HEIGHT_RANGE_UM)], dtype=np.float32)


class MultiDiscreteCodec:
    """``MultiDiscrete([3, H, P, 2, H])`` ↔ native action, over even grids.

    :param height_bins: ``H``, grid points over each height range (both ends included;
        25 gives 100 µm steps over [−1200, 1200]).
    :param push_bins: ``P``, grid points over the push range (21 gives 100 µm steps
        over [0, 2000]).
    """

    def __init__(self, height_bins: int = 25, push_bins: int = 21):
        if height_bins < 2 or push_bins < 2:
            raise ValueError(f"need at least 2 bins per grid, got {height_bins}, {push_bins}")
        self.dtp_heights_um = np.linspace(*DTP_HEIGHT_RANGE_UM, height_bins)
        self.stp_heights_um = np.linspace(*STP_HEIGHT_RANGE_UM, height_bins)
        self.pushes_um = np.linspace(*PUSH_RANGE_UM, push_bins)
        self.space = spaces.MultiDiscrete([len(SPEEDS_UM_S), height_bins, push_bins, 2, height_bins])

    def decode(self, action) -> dict[str, Any]:
        """The native action for grid indices; ``ValueError`` if not in :attr:`space`."""
        arr = np.asarray(action)
        if arr.shape != (5,) or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"a MultiDiscrete action must be 5 integers, got {action!r}")
        if np.any(arr < 0) or np.any(arr >= self.space.nvec):
            raise ValueError(f"a MultiDiscrete action must lie in [0, {self.space.nvec.tolist()}), "
                             f"got {arr.tolist()}")
        i = [int(v) for v in arr]
        return _native(i[0], self.dtp_heights_um[i[1]], self.pushes_um[i[2]], i[3],
                       self.stp_heights_um[i[4]])

    def encode(self, native) -> np.ndarray:
        """The grid indices nearest to ``native``."""
        c = parse_action(native)
        return np.array([c.speed_index, np.abs(self.dtp_heights_um - c.dtp_height_um).argmin(),
                         np.abs(self.pushes_um - c.push_um).argmin(), int(c.use_stp),
                         np.abs(self.stp_heights_um - c.stp_height_um).argmin()], dtype=np.int64)


def make_codec(action_format: str | FlatBoxCodec | MultiDiscreteCodec):
    """A codec from ``"box"``, ``"multidiscrete"`` or a codec instance."""
    if isinstance(action_format, FlatBoxCodec | MultiDiscreteCodec):
        return action_format
    if action_format == "box":
        return FlatBoxCodec()
    if action_format == "multidiscrete":
        return MultiDiscreteCodec()
    raise ValueError(f"unknown action format {action_format!r}; expected 'box' or 'multidiscrete'")


class FlatBoxAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """The env with a ``Box(-1, 1, (5,))`` action (see :class:`FlatBoxCodec`)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.codec = FlatBoxCodec()
        self.action_space = self.codec.space

    def action(self, action):
        return self.codec.decode(action)


class MultiDiscreteAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """The env with a ``MultiDiscrete([3, H, P, 2, H])`` action (see :class:`MultiDiscreteCodec`)."""

    def __init__(self, env: gym.Env, height_bins: int = 25, push_bins: int = 21):
        gym.utils.RecordConstructorArgs.__init__(self, height_bins=height_bins, push_bins=push_bins)
        gym.ActionWrapper.__init__(self, env)
        self.codec = MultiDiscreteCodec(height_bins, push_bins)
        self.action_space = self.codec.space

    def action(self, action):
        return self.codec.decode(action)
