"""Actions expressed in the goal's frame, from the sensed pose: a parametrization for learners.

The native push length ``push_um`` is the probe's travel from its start, which sits
``standoff_um`` beyond the *sensed* part. To put the part at the slot a policy must
therefore output a travel that is a precise function of the sensed position (for the
final x translation ``push_um ≈ x̂ + standoff``, to within the 76 µm goal radius over a
2000 µm range). :class:`GoalFrameCodec` asks for the same push as **the x (µm) where
the part's centre would end if the push translated it rigidly from first contact**:

``push_um = clip(x̂ + standoff_um − x_target_um, 0, 2000)``, ``x_target_um = a[2] × target_scale_um``

so ``a[2] = 0`` means "push the part to the slot's x", whatever the start. Nothing else
changes: the heights stay relative to the sensed centre (as in the native action), and
the codec reads only the observation the policy is given (``x̂ = obs[0] × 1685 µm``),
never the true state. It is a reparametrization of the same action set, computed from
the observation as the planner computes its pushes, and it is what the shipped PPO
configs use (``configs/ppo``); the registered env is unchanged.

Layout of the ``Box(-1, 1, (5,))`` action, in :attr:`GoalFrameCodec.keys` order:

* ``a[0]`` → ``speed``: as :class:`meso_gym.wrappers.FlatBoxCodec` ([−1, −⅓) → 140.0,
  [−⅓, ⅓) → 75.0, [⅓, 1] → 7.4 µm/s);
* ``a[1]`` → ``dtp_height_um`` = ``a[1] × 1200`` (µm above the sensed centre);
* ``a[2]`` → ``push_um`` through ``x_target_um`` above (µm);
* ``a[3]`` → ``stp``: 1 when ``a[3] > 0``;
* ``a[4]`` → ``stp_height_um`` = ``a[4] × 1200`` (µm above the sensed centre).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numba
import numpy as np

from meso_gym.task import (
    ACTION_KEYS,
    OBS_POSITION_SCALE_UM,
    PROBE_STANDOFF_UM,
    PUSH_RANGE_UM,
    SPEEDS_UM_S,
    PushCommands,
    parse_action,
)
from meso_gym.wrappers import _REAL_HIGH, _REAL_LOW, CodecAction, FlatBoxCodec, _decode_flat_rows

__all__ = [
    "GoalFrameCodec", "GoalFrameAction"
]


@numba.njit(cache=True)
def _decode_goal_rows(arr, obs, low, high, last_speed, obs_scale_x_um, standoff_um, target_scale_um,
                      push_low_um, push_high_um):
    """:meth:`GoalFrameCodec.decode` of each row of ``arr`` at observation row ``obs``
    (N, 5), then ``parse_action``: :func:`~meso_gym.wrappers._decode_flat_rows`, and
    the push of :meth:`GoalFrameCodec.push_um` with the same operations (float32 as the
    native action holds it).

    :returns: ``(all actions in the space and all observations finite, speed indices,
        DTP heights, pushes, STP used, STP heights)``.
    """
    ok, speed, dtp, _, stp, stp_height = _decode_flat_rows(arr, low, high, last_speed)
    n = arr.shape[0]
    push = np.empty(n)
    for j in range(n):
        for k in range(5):
            ok = ok and math.isfinite(obs[j, k])
        travel = obs[j, 0] * obs_scale_x_um + standoff_um - arr[j, 2] * target_scale_um
        push[j] = np.float64(np.float32(min(max(travel, push_low_um), push_high_um)))
    return ok, speed, dtp, push, stp, stp_height


class GoalFrameCodec:
    """``Box(-1, 1, (5,))`` float32 ↔ native action, the push given as a target x (see module).

    :param target_scale_um: ``x_target_um`` at ``a[2] = ±1`` (µm); the default 1000 µm
        makes the goal radius (76 µm) 0.076 of the action's unit.
    :param standoff_um: the env's probe standoff (µm); must equal the env's ``standoff_um``.
    """

    keys = ACTION_KEYS
    """Native action keys in the order of the flat action's components."""
    needs_observation = True
    """:meth:`decode` needs the current native observation."""

    def __init__(self, target_scale_um: float = 1000.0, standoff_um: float = PROBE_STANDOFF_UM):
        for name, value in (("target_scale_um", target_scale_um), ("standoff_um", standoff_um)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if target_scale_um <= 0.0:
            raise ValueError(f"target_scale_um must be positive, got {target_scale_um}")
        if standoff_um < 0.0:
            raise ValueError(f"standoff_um must be non-negative, got {standoff_um}")
        self.target_scale_um = float(target_scale_um)
        self.standoff_um = float(standoff_um)
        self._flat = FlatBoxCodec()
        self.space = self._flat.space

    @staticmethod
    def sensed_x_um(observation) -> float:
        """The sensed x (µm) that the observation encodes (``obs[0] × 1685 µm``)."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape != (5,) or not np.all(np.isfinite(obs)):
            raise ValueError(f"the observation must be a finite array of shape (5,), got {observation!r}")
        return float(obs[0]) * OBS_POSITION_SCALE_UM[0]

    def push_um(self, u: float, observation) -> float:
        """The native push (µm) for the flat component ``u = a[2]`` at this observation."""
        travel = self.sensed_x_um(observation) + self.standoff_um - u * self.target_scale_um
        return min(max(travel, PUSH_RANGE_UM[0]), PUSH_RANGE_UM[1])

    def decode(self, action, observation=None) -> dict[str, Any]:
        """The native action for a flat one at ``observation``: :class:`FlatBoxCodec`'s,
        with the push from ``a[2]`` as a target x.

        :raises ValueError: if ``action`` is not in :attr:`space` or no valid observation is given.
        """
        if observation is None:
            raise ValueError(
                "GoalFrameCodec.decode needs the current observation (the push is relative to the sensed x)"
            )
        native = self._flat.decode(action)  # validates; speed, heights and STP as FlatBoxCodec
        u = float(np.asarray(action, dtype=np.float64)[2])
        native["push_um"] = np.array(self.push_um(u, observation), dtype=np.float32)
        return native

    def decode_command_arrays_at(self, actions, observations) -> PushCommands:
        """``parse_action(decode(actions[i], observations[i]))`` for each row, as arrays
        (:class:`~meso_gym.task.PushCommands`, bit for bit; tested): what the batched
        VecEnv calls with its sub-envs' observations, shape (N, 5).

        :raises ValueError: ``"sub-env i: ..."``, :meth:`decode`'s error for the first
            row it refuses.
        """
        arr = np.asarray(actions, dtype=np.float64)
        obs = np.asarray(observations, dtype=np.float64)
        shaped = arr.ndim == 2 and arr.shape[1] == 5 and obs.shape == arr.shape
        if shaped:
            ok, speed, dtp, push, stp, stp_height = _decode_goal_rows(
                arr, obs, _REAL_LOW, _REAL_HIGH, len(SPEEDS_UM_S) - 1, OBS_POSITION_SCALE_UM[0],
                self.standoff_um, self.target_scale_um, PUSH_RANGE_UM[0], PUSH_RANGE_UM[1])
        if not shaped or not ok:
            for i in range(min(len(arr), len(obs))):
                try:
                    self.decode(actions[i], observations[i])
                except ValueError as err:
                    raise ValueError(f"sub-env {i}: {err}") from None
            raise ValueError(f"a batch of flat actions and its observations must both have shape (N, 5), "
                             f"got {arr.shape} and {obs.shape}")
        return PushCommands(speed, dtp, push, stp, stp_height)

    def encode(self, native, observation=None) -> np.ndarray:
        """A flat action that decodes to ``native`` at ``observation`` (a push clipped at
        the range's ends encodes to the nearest in-range target)."""
        if observation is None:
            raise ValueError("GoalFrameCodec.encode needs the current observation")
        flat = self._flat.encode(native)
        u = (
            self.sensed_x_um(observation) + self.standoff_um - parse_action(native).push_um
        ) / self.target_scale_um
        flat[2] = min(max(u, -1.0), 1.0)
        return flat


class GoalFrameAction(CodecAction, gym.utils.RecordConstructorArgs):
    """The env with a :class:`GoalFrameCodec` action: ``Box(-1, 1, (5,))``, the push as a target x.

    It decodes each action against the last observation the env returned
    (:class:`meso_gym.wrappers.CodecAction`).

    :param env: a ``meso_gym/PegInHole`` env (its ``standoff_um`` is read from its config).
    :param target_scale_um: see :class:`GoalFrameCodec`.
    """

    def __init__(self, env: gym.Env, target_scale_um: float = 1000.0):
        gym.utils.RecordConstructorArgs.__init__(self, target_scale_um=target_scale_um)
        standoff = float(env.unwrapped.config.standoff_um)
        CodecAction.__init__(self, env, GoalFrameCodec(target_scale_um=target_scale_um, standoff_um=standoff))
