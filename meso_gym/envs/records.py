"""What the peg-in-hole env keeps of a push: :class:`PushRecord` (a push's command,
probes and result, for ``info`` and rendering), :class:`PushSummary` (a result without its
trajectory) and :class:`PushTrajectory` (the read-only trajectory put in
``info["trajectory"]``). They are the records the functional core
(:mod:`meso_gym.envs.core`) and the batched step (:mod:`meso_gym.envs.batched`) build,
kept apart from the state and its pure functions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meso_gym.physics.simulator import PushResult
from meso_gym.task import PushCommand

__all__ = ["PushRecord", "PushSummary", "PushTrajectory"]


def _freeze(array: np.ndarray) -> np.ndarray:
    """``array`` itself, made read-only."""
    array.setflags(write=False)
    return array


def _readonly_copy(array: np.ndarray) -> np.ndarray:
    """A read-only view of a read-only copy of ``array``: its writeable flag cannot be
    set again, and it shares nothing with ``array``."""
    view = _freeze(np.array(array, copy=True)).view()
    view.flags.writeable = False
    return view


class PushTrajectory:
    """The trajectory of one push, as put in ``info["trajectory"]`` (compared by value).

    Its arrays are read-only copies of the env's own record of the push: writing into
    them raises (it could not change what
    :meth:`~meso_gym.envs.peg_in_hole.PegInHoleEnv.render` draws anyway);
    ``np.array(traj.poses)`` gives a writeable array of your own.

    :param times_s: sample times from the start of the push (s), shape (n,).
    :param poses: true part poses ``(x µm, y µm, θ rad)``, shape (n, 3), θ continuous.
    :param tip_positions_um: tips (DTP top, DTP bottom, STP), shape (n, 3, 2), NaN absent.
    :param modes: contact mode codes (0 none, 1 stick, 2 slide), shape (n, 3).
    """

    __slots__ = ("times_s", "poses", "tip_positions_um", "modes")

    def __init__(self, result: PushResult):
        self.times_s = _readonly_copy(result.times_s)
        self.poses = _readonly_copy(result.poses)
        self.tip_positions_um = _readonly_copy(result.tip_positions_um)
        self.modes = _readonly_copy(result.modes)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PushTrajectory):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k), equal_nan=True)
                   for k in self.__slots__)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"PushTrajectory({len(self.times_s)} samples, {self.times_s[-1]:.3g} s)"


@dataclass(frozen=True)
class PushRecord:
    """What one push did, for ``info`` and rendering (its arrays are read-only).

    :param result: the simulator's trajectory (a :class:`PushSummary` when a batched
        step kept none).
    :param command: the action.
    :param travel_um: actual probe travel, the command plus the stopping overshoot (µm).
    :param dtp_top_command_um: commanded DTP top tip start (µm), from the sensed pose.
    :param dtp_top_um: the real start after actuation error and any back-off (µm).
    :param stp_command_um: commanded STP tip (µm), or None without STP.
    :param stp_um: real STP tip (µm), or None.
    :param backoff_um: how far the DTP (+x) and the STP (−x) were backed off (µm).
    :param push_time_s: elapsed time of this push, travel plus overhead (s).
    """

    result: PushResult | PushSummary
    command: PushCommand
    travel_um: float
    dtp_top_command_um: np.ndarray
    dtp_top_um: np.ndarray
    stp_command_um: np.ndarray | None
    stp_um: np.ndarray | None
    backoff_um: tuple[float, float]
    push_time_s: float

    def __post_init__(self) -> None:
        res = self.result
        arrays = ((res.times_s, res.poses, res.modes, res.tips0_um, res.tip_velocity_um_s)
                  if isinstance(res, PushResult) else (res.final_pose,))
        for array in (*arrays, self.dtp_top_command_um, self.dtp_top_um, self.stp_command_um,
                      self.stp_um):
            if array is not None:
                _freeze(array)


@dataclass(frozen=True)
class PushSummary:
    """What a push did without its trajectory (a batched step that keeps none): the
    attributes of :class:`~meso_gym.physics.simulator.PushResult` the env reads.

    :param final_pose: the part's pose at the end of the push or its jam (µm, µm, rad).
    :param duration_s: time actually pushed (s).
    :param jammed: whether the push stopped early on a jam.
    :param modes_seen: names of the contact modes that occurred.
    :param n_steps: time steps taken.
    :param max_normal_force_uN: the largest tip normal force of the push
        (:attr:`~meso_gym.physics.simulator.PushResult.max_normal_force_uN`).
    """

    final_pose: np.ndarray
    duration_s: float
    jammed: bool
    modes_seen: frozenset[str]
    n_steps: int
    max_normal_force_uN: float = 0.0
