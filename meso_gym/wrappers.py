"""Action spaces that stable-baselines3 accepts, over the native ``Dict`` action.

PPO takes ``Box``, ``Discrete``, ``MultiDiscrete`` or ``MultiBinary`` actions only, while
:class:`meso_gym.envs.peg_in_hole.PegInHoleEnv` keeps the paper's hybrid controls (a
discrete speed, continuous placements). A *codec* maps one to the other; the
``ActionWrapper`` classes wrap an env with it, and
:class:`meso_gym.envs.vector.PegInHoleVecEnv` uses the same codecs, so both read actions
identically.

**The action order.** Every flat layout follows the canonical order of the native
action's keys, :data:`meso_gym.task.ACTION_KEYS` =
``(speed, dtp_height_um, push_um, stp, stp_height_um)``, which is also the order of the
env's ``Dict`` space and of ``gymnasium.spaces.flatten``; each codec says its order in
``codec.keys``.

**The codec interface** (what :class:`CodecAction` and ``PegInHoleVecEnv`` use; any
object with these attributes works, see :func:`make_codec`):

* ``space``: the flat action's Gymnasium space;
* ``keys``: the native keys, in the order of the flat action's components;
* ``decode(action, observation=None) -> dict``: the native action for a flat one;
  raises ``ValueError`` for an action outside ``space`` (nothing is clipped);
* ``encode(native, observation=None)``: a flat action that decodes to ``native``;
* ``needs_observation`` (optional, default False): when True, ``decode`` is given the
  sub-env's **current native observation** (float32, shape (5,), the one the policy
  chose the action from: the last one ``reset`` or ``step`` returned), so that a codec
  can decode relative to the sensed pose. :class:`CodecAction` (and so
  :class:`FlatBoxAction` and :class:`MultiDiscreteAction`) keeps the last observation of
  the env it wraps, and ``PegInHoleVecEnv`` the last one of each sub-env; they pass it
  only to codecs that ask for it. The wrapper must then sit directly on the env (or
  below any observation wrapper), so that what it keeps is the native observation.
  :class:`FlatBoxCodec` and :class:`MultiDiscreteCodec` accept the argument and ignore it.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces

from meso_gym.task import (
    ACTION_KEYS,
    DTP_HEIGHT_RANGE_UM,
    PUSH_RANGE_UM,
    SPEEDS_UM_S,
    STP_HEIGHT_RANGE_UM,
    PushCommand,
    PushCommands,
    parse_action,
)

__all__ = [
    "FlatBoxCodec", "MultiDiscreteCodec", "make_codec", "CodecAction", "FlatBoxAction",
    "MultiDiscreteAction"
]


def _native(speed: int, dtp_height_um: float, push_um: float, stp: int, stp_height_um: float):
    def box(value, bounds):
        return np.array(min(max(value, bounds[0]), bounds[1]), dtype=np.float32)

    return {"speed": int(speed), "dtp_height_um": box(dtp_height_um, DTP_HEIGHT_RANGE_UM),
            "push_um": box(push_um, PUSH_RANGE_UM), "stp": int(stp),
            "stp_height_um": box(stp_height_um, STP_HEIGHT_RANGE_UM)}


@numba.njit(cache=True)
def _decode_flat_rows(arr, low, high, last_speed):
    """:meth:`FlatBoxCodec.decode` of each row of ``arr`` (N, 5), then ``parse_action``:
    the same operations (:meth:`FlatBoxCodec._scale`, clipped against rounding, float32
    as the native action holds the reals), element by element.

    :param low: the real components' lower bounds (DTP height, push, STP height) (µm);
        ``high`` their upper bounds.
    :returns: ``(all rows finite and in [-1, 1], speed indices, DTP heights, pushes, STP
        used, STP heights)``.
    """
    n = arr.shape[0]
    speed = np.empty(n, np.int64)
    reals = np.empty((3, n))
    stp = np.empty(n, np.bool_)
    ok = True
    for j in range(n):
        for k in range(5):
            if not abs(arr[j, k]) <= 1.0:  # NaN fails too
                ok = False
        speed[j] = int(min(np.floor(1.5 * (arr[j, 0] + 1.0)), last_speed))
        for r, k in enumerate((1, 2, 4)):
            value = low[r] + 0.5 * (arr[j, k] + 1.0) * (high[r] - low[r])
            reals[r, j] = np.float64(np.float32(min(max(value, low[r]), high[r])))
        stp[j] = arr[j, 3] > 0.0
    return ok, speed, reals[0], reals[1], stp, reals[2]


_REAL_LOW = np.array([DTP_HEIGHT_RANGE_UM[0], PUSH_RANGE_UM[0], STP_HEIGHT_RANGE_UM[0]])
_REAL_HIGH = np.array([DTP_HEIGHT_RANGE_UM[1], PUSH_RANGE_UM[1], STP_HEIGHT_RANGE_UM[1]])
"""The real components' ranges (µm): DTP height, push, STP height."""


class FlatBoxCodec:
    """``Box(-1, 1, (5,))`` float32 ↔ native action, components in :attr:`keys` order.

    * ``a[0]`` → speed: [−1, −⅓) → 140.0, [−⅓, ⅓) → 75.0, [⅓, 1] → 7.4 µm/s;
    * ``a[1]``, ``a[2]``, ``a[4]`` → ``dtp_height_um``, ``push_um``, ``stp_height_um``,
      mapped linearly from [−1, 1] onto their ranges;
    * ``a[3]`` → ``stp``: 1 when ``a[3] > 0``.
    """

    keys = ACTION_KEYS
    """Native action keys in the order of the flat action's components."""
    needs_observation = False
    """:meth:`decode` does not use the observation."""

    def __init__(self):
        self.space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)

    @staticmethod
    def _scale(u: float, bounds: tuple[float, float]) -> float:
        return bounds[0] + 0.5 * (u + 1.0) * (bounds[1] - bounds[0])

    @staticmethod
    def _unscale(value: float, bounds: tuple[float, float]) -> float:
        return 2.0 * (value - bounds[0]) / (bounds[1] - bounds[0]) - 1.0

    def decode(self, action, observation=None) -> dict[str, Any]:
        """The native action for a flat one; ``ValueError`` if it is not in :attr:`space`.
        ``observation`` is ignored."""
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

    def decode_commands(self, actions) -> list[PushCommand]:
        """``parse_action(decode(a))`` for each row of a batch ``(N, 5)``, vectorized (the
        same commands, bit for bit).

        :raises ValueError: ``"sub-env i: ..."`` for the first row :meth:`decode` refuses.
        """
        batch = self.decode_command_arrays(actions)
        return [batch.command(j) for j in range(len(batch))]

    def decode_command_arrays(self, actions) -> PushCommands:
        """:meth:`decode_commands` as arrays (row ``j`` is command ``j``, bit for bit); what
        the batched VecEnv calls.

        :raises ValueError: ``"sub-env i: ..."`` for the first row :meth:`decode` refuses.
        """
        arr = np.asarray(actions, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 5:
            raise ValueError(f"a batch of flat actions must have shape (N, 5), got {arr.shape}")
        ok, speed, dtp, push, stp, stp_height = _decode_flat_rows(arr, _REAL_LOW, _REAL_HIGH,
                                                                  len(SPEEDS_UM_S) - 1)
        if not ok:
            bad = ~np.isfinite(arr).all(axis=1) | (np.abs(arr) > 1.0).any(axis=1)
            i = int(np.argmax(bad))
            try:
                self.decode(arr[i])
            except ValueError as err:
                raise ValueError(f"sub-env {i}: {err}") from None
        return PushCommands(speed, dtp, push, stp, stp_height)

    def encode(self, native, observation=None) -> np.ndarray:
        """A flat action that decodes to ``native`` (up to float32 rounding)."""
        c = parse_action(native)
        return np.array([-2.0 / 3.0 + 2.0 / 3.0 * c.speed_index,
                         self._unscale(c.dtp_height_um, DTP_HEIGHT_RANGE_UM),
                         self._unscale(c.push_um, PUSH_RANGE_UM), 0.5 if c.use_stp else -0.5,
                         self._unscale(c.stp_height_um, STP_HEIGHT_RANGE_UM)], dtype=np.float32)


class MultiDiscreteCodec:
    """``MultiDiscrete([3, H, P, 2, H])`` ↔ native action over even grids, components in
    :attr:`keys` order.

    :param height_bins: ``H``, grid points over each height range (both ends included;
        25 gives 100 µm steps over [−1200, 1200]).
    :param push_bins: ``P``, grid points over the push range (21 gives 100 µm steps
        over [0, 2000]).
    """

    keys = ACTION_KEYS
    """Native action keys in the order of the flat action's components."""
    needs_observation = False
    """:meth:`decode` does not use the observation."""

    def __init__(self, height_bins: int = 25, push_bins: int = 21):
        if height_bins < 2 or push_bins < 2:
            raise ValueError(f"need at least 2 bins per grid, got {height_bins}, {push_bins}")
        self.dtp_heights_um = np.linspace(*DTP_HEIGHT_RANGE_UM, height_bins)
        self.stp_heights_um = np.linspace(*STP_HEIGHT_RANGE_UM, height_bins)
        self.pushes_um = np.linspace(*PUSH_RANGE_UM, push_bins)
        self.space = spaces.MultiDiscrete([len(SPEEDS_UM_S), height_bins, push_bins, 2, height_bins])

    def decode(self, action, observation=None) -> dict[str, Any]:
        """The native action for grid indices; ``ValueError`` if not in :attr:`space`.
        ``observation`` is ignored."""
        arr = np.asarray(action)
        if arr.shape != (5,) or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"a MultiDiscrete action must be 5 integers, got {action!r}")
        if np.any(arr < 0) or np.any(arr >= self.space.nvec):
            raise ValueError(f"a MultiDiscrete action must lie in [0, {self.space.nvec.tolist()}), "
                             f"got {arr.tolist()}")
        i = [int(v) for v in arr]
        return _native(i[0], self.dtp_heights_um[i[1]], self.pushes_um[i[2]], i[3],
                       self.stp_heights_um[i[4]])

    def encode(self, native, observation=None) -> np.ndarray:
        """The grid indices nearest to ``native``."""
        c = parse_action(native)
        return np.array([c.speed_index, np.abs(self.dtp_heights_um - c.dtp_height_um).argmin(),
                         np.abs(self.pushes_um - c.push_um).argmin(), int(c.use_stp),
                         np.abs(self.stp_heights_um - c.stp_height_um).argmin()], dtype=np.int64)


def make_codec(action_format):
    """A codec from ``"box"``, ``"multidiscrete"``, or a codec object (anything with a
    Gymnasium ``space`` and a ``decode`` method; see the module docstring), returned as is."""
    if isinstance(action_format, str):
        if action_format == "box":
            return FlatBoxCodec()
        if action_format == "multidiscrete":
            return MultiDiscreteCodec()
    elif isinstance(getattr(action_format, "space", None), spaces.Space) \
            and callable(getattr(action_format, "decode", None)):
        return action_format
    raise ValueError(f"unknown action format {action_format!r}; expected 'box', 'multidiscrete' "
                     "or a codec (an object with a gymnasium `space` and a `decode` method)")


class CodecAction(gym.ActionWrapper):
    """The env with the flat action of ``codec`` (see the module docstring).

    It keeps the last observation the wrapped env returned (from ``reset`` or ``step``)
    and passes it to ``codec.decode`` when ``codec.needs_observation`` is True.

    :param env: a ``meso_gym/PegInHole`` env (put this wrapper directly on it, or below
        observation wrappers, when the codec needs the observation).
    :param codec: a codec object.
    """

    def __init__(self, env: gym.Env, codec):
        gym.ActionWrapper.__init__(self, env)
        self.codec = make_codec(codec)
        self.action_space = self.codec.space
        self._last_observation: np.ndarray | None = None

    @property
    def last_observation(self) -> np.ndarray | None:
        """The wrapped env's last observation (None before the first reset)."""
        return self._last_observation

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_observation = np.array(obs, copy=True)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(self.action(action))
        self._last_observation = np.array(obs, copy=True)
        return obs, reward, terminated, truncated, info

    def action(self, action):
        if not getattr(self.codec, "needs_observation", False):
            return self.codec.decode(action)
        if self._last_observation is None:
            raise gym.error.ResetNeeded("call reset() before step(): the action is decoded "
                                        "relative to the current observation")
        return self.codec.decode(action, self._last_observation.copy())


class FlatBoxAction(CodecAction, gym.utils.RecordConstructorArgs):
    """The env with a ``Box(-1, 1, (5,))`` action (see :class:`FlatBoxCodec`)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        CodecAction.__init__(self, env, FlatBoxCodec())


class MultiDiscreteAction(CodecAction, gym.utils.RecordConstructorArgs):
    """The env with a ``MultiDiscrete([3, H, P, 2, H])`` action (see :class:`MultiDiscreteCodec`)."""

    def __init__(self, env: gym.Env, height_bins: int = 25, push_bins: int = 21):
        gym.utils.RecordConstructorArgs.__init__(self, height_bins=height_bins, push_bins=push_bins)
        CodecAction.__init__(self, env, MultiDiscreteCodec(height_bins, push_bins))
