"""The planner's look-ahead scores: how near the goal a plan ends, on the nominal model
and in each case of :func:`~meso_gym.planning.primitives.rotation_check_cases` (the set's
parameter corners, sensing and placement errors), a push and then the x translation.

The mixin :class:`Lookahead` predicts through the caches of
:mod:`meso_gym.planning.planner.caches`.
"""

from __future__ import annotations

import math

import numpy as np

from meso_gym.planning import primitives as prim
from meso_gym.task import GOAL_POSITION_TOL_UM, is_success

__all__ = [
    "Lookahead"
]


class Lookahead:
    """Plans' misses (µm) and pass fractions in the set's cases."""

    search_accept_um = 0.8 * GOAL_POSITION_TOL_UM
    """Rotations whose nominal miss is below this (µm) are checked in the set's cases."""

    @staticmethod
    def miss_um(pose) -> float:
        """Distance of a pose from the goal (µm), plus 1000 when its orientation is off by
        more than 3° (modulo π)."""
        if pose is None:
            return math.inf
        t = math.fmod(pose[2], math.pi) % math.pi
        off = min(t, math.pi - t) > math.radians(3.0)
        return math.hypot(pose[0], pose[1]) + 1000.0 * off

    def predict_plan(self, pose, commands_or_none, params=None) -> np.ndarray | None:
        """The end pose of ``commands`` (``None`` entries: the x translation, planned from
        the pose reached, :meth:`x_translation_outcome`), each planned with the nominal
        model and run with ``params`` (default nominal) and no other error; None when a
        push jams."""
        pose = np.asarray(pose, float).copy()
        params = self.nominal if params is None else params
        for cmd in commands_or_none:
            if cmd is None:
                pose = self.x_translation_outcome(pose, params)
            else:
                res = prim.execute(pose, cmd, self._params_case(params), self.nominal,
                                   integrator=self.integrator)
                pose = None if res.jammed else res.final_pose.copy()
            if pose is None:
                return None
        return pose

    def _case_misses(self, sensed, command, key=None):
        """The miss (:meth:`miss_um`) of the plan ``command`` then the x translation in the
        nominal case, then in each of :func:`~meso_gym.planning.primitives.rotation_check_cases`
        (none for the non-robust planner), the x translations batched. ``key``: see
        :meth:`push_outcome`."""
        return self._case_misses_many([(sensed, command, key)])[0]

    def _case_misses_many(self, plans) -> list[list[float]]:
        """:meth:`_case_misses` of each ``(sensed, command, key)`` plan, the pushes of them
        all in one batched call and their x translations in another (the same misses)."""
        indices = [None, *range(len(self._rotation_cases))]
        params = [self.nominal if i is None else self._rotation_cases[i].params for i in indices]
        self._fill_push_caches([(sensed, [(command, i, key) for i in indices])
                                for sensed, command, key in plans if key is not None])
        outcomes = []
        for sensed, command, key in plans:
            outcomes += (self.push_outcomes(sensed, command, indices) if key is None
                         else [self.push_outcome(sensed, command, i, key) for i in indices])
        ends = self.x_translation_outcomes(outcomes, params * len(plans))
        n = len(indices)
        return [[self.miss_um(end) for end in ends[k * n:(k + 1) * n]] for k in range(len(plans))]

    def worst_miss_um(self, sensed, command, key=None) -> float:
        """The largest miss of :meth:`_case_misses` (every case, in one batch)."""
        return max(self._case_misses(sensed, command, key))

    def case_misses(self, sensed, command, key=None) -> tuple[float, float]:
        """``(worst miss µm, fraction of cases within :attr:`search_accept_um`)`` of the
        plan ``command`` then the x translation over :meth:`_case_misses` (a jam is an
        infinite miss)."""
        misses = self._case_misses(sensed, command, key)
        return max(misses), sum(m <= self.search_accept_um for m in misses) / len(misses)

    def _then_x_scores(self, sensed, commands, jams_stop: bool = False) -> list[tuple[float, float]]:
        """:meth:`_case_scores` of each plan "``command`` from the sensed pose, then the x
        translation"."""
        return self._case_scores(sensed, commands, then_x=True, jams_stop=jams_stop)

    def _case_scores(self, sensed, commands, *, then_x: bool,
                     jams_stop: bool = False) -> list[tuple[float, float]]:
        """``(fraction of the cases ending in the goal, worst miss µm)`` of each command
        from the sensed pose (followed, with ``then_x``, by the x translation), simulated
        in the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`, all in one batch (a
        jam is an infinite miss, or with ``jams_stop`` where it stopped the push)."""
        cases = [self._nominal_case, *self._rotation_cases]
        ends = self._end_poses([sensed - c.sensing for _ in commands for c in cases],
                               [cmd for cmd in commands for _ in cases],
                               [c for _ in commands for c in cases], jams_stop=jams_stop)
        if then_x:
            ends = self.x_translation_outcomes(ends, [c.params for _ in commands for c in cases])
        scores = []
        for k in range(len(commands)):
            mine = ends[k * len(cases):(k + 1) * len(cases)]
            scores.append((sum(e is not None and is_success(e) for e in mine) / len(mine),
                           max(self.miss_um(e) for e in mine)))
        return scores
