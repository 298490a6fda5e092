"""An action space of the planner's primitives, for a policy learned over them.

:class:`PrimitiveCodec` is a codec (see :mod:`meso_gym.wrappers`) whose flat action picks
one of the paper's primitives and sets its parameters; it is turned into a native push
from the *sensed* pose by the planner's own primitive constructors
(:mod:`meso_gym.planning.primitives`), with the nominal parameters of an uncertainty set:

============ ========================================================================
primitive    the push, and its parameter(s) (each from one action entry in [-1, 1])
============ ========================================================================
rotation     DTP + still STP (Fig. 5 left, :func:`~meso_gym.planning.primitives.rotation_command`):
             the separation ``d_v`` from the robust closed form
             (:func:`~meso_gym.planning.primitives.rotation_separation`) up to
             :data:`ROTATION_EXTRA_UM` above it, and the offset over the whole
             :func:`~meso_gym.planning.primitives.rotation_offset_range`
t2 (align)   the to-two-contact push (Lemma 3) on the +x edge, the leading tip at a world-y
             offset over the middle :data:`T2_EDGE_SHARE` of that edge, until two-point
             contact plus 30 µm (:func:`~meso_gym.planning.primitives.t2_command`)
x move       the same t2, pushed until the predicted centre reaches the slot's x (step 4)
tilt         the one-point sticking rotation by ``φ`` in ±:data:`TILT_MAX_DEG`
             (Lemma 1, :func:`~meso_gym.planning.primitives.tilt_command`), the y move's
             first half (the aligning t2 is the next choice)
============ ========================================================================

The flat action is ``[score_rotation, score_t2, score_x_move, score_tilt, u_offset,
u_separation, u_t2_offset, u_tilt]``: the primitive with the highest score is taken
(ties: the first), and only its parameters are read. A choice that is not valid for the
sensed pose is mapped to its nearest valid form, never an exception: a tilt when the
short edge faces +x (the tilt is defined near θ = π/2) becomes an aligning t2; a t2 or
tilt whose probe heights would leave the env's ±1200 µm range is moved back along the
edge until they fit, and, failing that, is the push at the edge's centre.

:class:`PrimitiveAction` is the wrapper (``env_wrapper`` in a training config, as
``GoalFrameAction`` is); a run trained with it loads with ``load_agent("hybrid:<set>")``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from meso_gym.planning import primitives as prim
from meso_gym.task import GOAL_POSE, PushCommand, sensed_pose_from_observation
from meso_gym.uncertainty import load_uncertainty_set
from meso_gym.wrappers import CodecAction

__all__ = ["PRIMITIVES", "PrimitiveCodec", "PrimitiveAction"]

PRIMITIVES = ("rotation", "t2", "x_move", "tilt")
"""The primitives, in the order of their scores in the flat action."""
ROTATION_EXTRA_UM = 100.0
"""The most the rotation's separation may exceed the robust closed form (µm)."""
T2_EDGE_SHARE = 0.8
"""The share of the pushed edge's length (centred) a t2's leading tip may meet it at."""
TILT_MAX_DEG = 12.0
"""The largest tilt angle (°), either way."""
_BACK_OFF_STEPS = (1.0, 0.75, 0.5, 0.25, 0.0)
"""Fractions of a t2 offset tried, in order, until the push's heights fit the env's range."""


def _unit(u: float, low: float, high: float) -> float:
    """``u`` in [-1, 1] (clipped) mapped linearly onto ``[low, high]``."""
    u = min(max(float(u), -1.0), 1.0)
    return low + 0.5 * (u + 1.0) * (high - low)


class PrimitiveCodec:
    """The primitive-choice codec (module docstring).

    :param uncertainty: the set (name, path or object) whose nominal parameters the
        primitives are planned with and whose μ range sets the rotation's separation.
    """

    needs_observation = True

    def __init__(self, uncertainty="paper"):
        self.uncertainty = load_uncertainty_set(uncertainty)
        self.nominal = self.uncertainty.nominal
        self.dv_robust_um = prim.rotation_separation(self.uncertainty)
        self.space = spaces.Box(-1.0, 1.0, shape=(len(PRIMITIVES) + 4,), dtype=np.float32)
        self.last_choice: str | None = None
        """The primitive the last decoded action ran (after any mapping to a valid form)."""

    def choice(self, action) -> str:
        """The primitive an action picks (the highest score; ties: the first)."""
        scores = np.asarray(action, dtype=np.float64)[: len(PRIMITIVES)]
        return PRIMITIVES[int(np.argmax(scores))]

    def command(self, action, observation) -> PushCommand:
        """The push an action makes from the pose ``observation`` encodes."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"a primitive action is {self.space.shape[0]} finite numbers, got {action!r}")
        sensed = sensed_pose_from_observation(observation)
        choice = self.choice(a)
        u_offset, u_separation, u_t2, u_tilt = a[len(PRIMITIVES):]
        if choice == "tilt" and prim.pushed_edge(sensed[2]) != "long":
            choice = "t2"  # the tilt is defined near θ = π/2: its nearest valid form
        self.last_choice = choice
        if choice == "rotation":
            dv = _unit(u_separation, self.dv_robust_um, self.dv_robust_um + ROTATION_EXTRA_UM)
            offset = _unit(u_offset, *prim.rotation_offset_range(dv, self.nominal))
            return prim.rotation_command(offset, dv, self.nominal)
        if choice == "tilt":
            phi = math.radians(_unit(u_tilt, -TILT_MAX_DEG, TILT_MAX_DEG))
            try:
                return prim.tilt_command(sensed, phi, self.nominal)
            except ValueError:  # heights out of range: the aligning t2 instead
                self.last_choice = choice = "t2"
        _, half_edge = prim.edge_geometry(self.nominal, prim.pushed_edge(sensed[2]))
        offset = _unit(u_t2, -T2_EDGE_SHARE * half_edge, T2_EDGE_SHARE * half_edge)
        target = GOAL_POSE[0] if choice == "x_move" else None
        for share in _BACK_OFF_STEPS:
            try:
                return prim.t2_command(sensed, share * offset, self.nominal, target_x_um=target)
            except ValueError:  # a probe height outside the env's range: closer to the centre
                continue
        raise AssertionError("the t2 at the edge's centre is always inside the env's range")

    def warm_up(self, observation) -> list[str]:
        """Make one push of each primitive from ``observation`` (a pose the tilt is defined
        at, the long edge facing +x, runs all four), so that the compiled code each one
        calls is compiled, or loaded from numba's cache, before the first timed decision;
        returns the primitives that ran. Decisions are not changed by it."""
        ran = []
        for i in range(len(PRIMITIVES)):
            action = np.zeros(self.space.shape, dtype=np.float32)
            action[i] = 1.0
            self.command(action, observation)
            ran.append(self.last_choice)
        self.last_choice = None
        return ran

    def decode(self, action, observation=None) -> dict[str, Any]:
        """The native action of :meth:`command`."""
        if observation is None:
            raise ValueError("a primitive action is decoded from the current observation")
        return self.command(action, observation).as_action()


class PrimitiveAction(CodecAction):
    """The env with the primitive-choice action (:class:`PrimitiveCodec`).

    :param env: a ``meso_gym/PegInHole`` env.
    :param uncertainty: the set the primitives are planned with (default: the env's).
    """

    def __init__(self, env: gym.Env, uncertainty=None):
        if uncertainty is None:
            uncertainty = getattr(getattr(env.unwrapped, "config", None), "uncertainty", "paper")
        super().__init__(env, PrimitiveCodec(uncertainty))
