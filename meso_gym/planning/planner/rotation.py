"""The planner's rotation (step 2, eq. 6–7): the paper's own set-up with the common
vertical offset chosen so that the part ends at ``y = 0`` (:meth:`RotationSearch.rotation_offset`),
and, beyond the paper, the search over every rotation set-up of
:func:`~meso_gym.planning.pair_rotation.rotation_candidates` (clockwise and
counter-clockwise, STP and DTP heights free), each followed by the x translation and
ranked by :attr:`~meso_gym.planning.planner.plans.RotationPlan.key` in the set's cases
(:meth:`RotationSearch.best_rotation`).

The mixin :class:`RotationSearch` works on the state
:class:`~meso_gym.planning.planner.Planner`'s constructor sets: ``nominal``, ``dv_um``,
``robust``, ``integrator``, ``_rotations`` and ``_fallback_rotations``.
"""

from __future__ import annotations

import math

import numpy as np

from meso_gym.planning import primitives as prim
from meso_gym.planning.planner.plans import Decision, RotationPlan
from meso_gym.task import GOAL_POSITION_TOL_UM

__all__ = [
    "RotationSearch"
]


class RotationSearch:
    """The paper's rotation with its offset, and the look-ahead search over set-ups."""

    y_shift_threshold_um = 0.75 * GOAL_POSITION_TOL_UM
    """The predicted final |y| (µm) beyond which the paper's plan (:meth:`_rotate_or_shift`)
    makes a y translation before the rotation."""
    x_reserve_um = 600.0
    """The sensed x (µm) the paper's plan keeps for the rotation and the x translation: it
    makes a y translation only while the sensed x exceeds this by :attr:`y_move_x_cost_um`."""
    y_move_x_cost_um = 550.0
    """About the x (µm) that one y translation (a tilt, then the aligning t2) uses up."""

    paper_rotation_accept_um = 0.6 * GOAL_POSITION_TOL_UM
    """The paper's rotation is taken when its plan ends this close to the goal in every
    case of :func:`~meso_gym.planning.primitives.rotation_check_cases` (µm)."""
    search_good_um = 0.5 * GOAL_POSITION_TOL_UM
    """A rotation whose plan ends this close to the goal in every case is taken without
    trying a push before it (µm)."""
    robust_top_k = 2
    """How many of the nominally best rotations :meth:`best_rotation` re-checks at every
    parameter corner: 2 reached the goal as often as 4 on the tuning seeds (under ``4x``,
    with one y-move tilt, :attr:`y_move_tilts_deg`), for fewer predictions per decision."""

    def best_rotation(self, sensed) -> RotationPlan | None:
        """The rotation set-up (:func:`~meso_gym.planning.pair_rotation.rotation_candidates`)
        whose plan (the rotation, then the x translation) is best in the set's cases
        (:meth:`case_misses`: parameter corners, sensing and placement errors), among
        the :attr:`robust_top_k` nominally best (:class:`RotationPlan`, ordered by
        :attr:`RotationPlan.key`). When none of those is robust, the same is done over the
        fallback set-ups at the nominal jam-free separation (:attr:`fallback_dv_um`) and
        the least-bad plan, the one that reaches the goal in the most cases, is
        returned. Without any candidate within :attr:`search_accept_um` nominally: the
        nominally best, unchecked. None when none ends near horizontal."""
        return self.best_rotations([sensed])[0]

    def best_rotations(self, poses) -> list[RotationPlan | None]:
        """:meth:`best_rotation` from each sensed pose of ``poses``, the predictions of
        them all batched together (the same plans)."""
        bests = self._best_of_many(poses, self._rotations, "rotation")
        if not self._fallback_rotations:
            return bests
        todo = [i for i, best in enumerate(bests) if best is None or not best.robust]
        fallbacks = self._best_of_many([poses[i] for i in todo], self._fallback_rotations,
                                       "fallback rotation")
        for i, fallback in zip(todo, fallbacks, strict=True):
            if fallback is not None and (bests[i] is None or fallback.key < bests[i].key):
                bests[i] = fallback
        return bests

    def _best_of_many(self, poses, candidates, name: str) -> list[RotationPlan | None]:
        """The best plan of ``candidates`` from each sensed pose (:meth:`best_rotation`'s
        ranking), every pose's pushes and x translations in the same batched calls."""
        if not len(poses):
            return []
        keys = [(name, k) for k in range(len(candidates))]
        ranked = self._nominal_rankings(poses, candidates, keys)
        bests = self._checked_bests(poses, ranked, keys, name != "rotation")
        for i, mine in enumerate(ranked):
            if bests[i] is None and mine:
                miss, direction, cmd, _ = mine[0]
                bests[i] = RotationPlan(miss, direction, cmd, False, 0.0, name != "rotation")
        return bests

    def _nominal_rankings(self, poses, candidates, keys) -> list[list[tuple]]:
        """For each sensed pose, its ``(nominal miss µm, direction, command, k)`` of each
        candidate ``k`` that does not jam and ends within 12° of horizontal, then the x
        translation, smallest miss first (the pushes from the cache of
        :meth:`push_outcome`, all filled in one batch)."""
        self._fill_push_caches([(sensed, [(cmd, None, key) for (*_, cmd), key
                                          in zip(candidates, keys, strict=True)])
                                for sensed in poses])
        near = []  # (pose index, end pose, direction, command, k): ends within 12° of horizontal
        near_rad = math.radians(12.0)
        for i, sensed in enumerate(poses):
            x, y, theta = float(sensed[0]), float(sensed[1]), float(sensed[2])
            q = round(theta / self.cache_quantum_rad)
            for k, (direction, _, _, cmd) in enumerate(candidates):
                rel = self._push_rel(cmd, None, keys[k], q)  # push_outcome's, filled above
                if rel is None:  # it jams
                    continue
                t = math.fmod(theta + rel[2], math.pi) % math.pi
                if min(t, math.pi - t) <= near_rad:
                    near.append((i, np.array([x + rel[0], y + rel[1], theta + rel[2]]), direction,
                                 cmd, k))
        ends = self.x_translation_outcomes([n[1] for n in near], [self.nominal] * len(near))
        ranked = [[] for _ in poses]
        for (i, _, direction, cmd, k), end in zip(near, ends, strict=True):
            ranked[i].append((self.miss_um(end), direction, cmd, k))
        for mine in ranked:
            mine.sort(key=lambda r: r[0])
        return ranked

    def _checked_bests(self, poses, ranked, keys, fallback: bool) -> list[RotationPlan | None]:
        """For each sensed pose, the best (:attr:`RotationPlan.key`) of its
        :attr:`robust_top_k` nominally best plans within :attr:`search_accept_um`, each
        checked in the set's cases (:meth:`_case_misses`, all in one batch); None where
        none is within it."""
        checks = []  # (pose index, nominal miss, direction, command, k)
        for i, mine in enumerate(ranked):
            for miss, direction, cmd, k in mine[:self.robust_top_k]:
                if miss > self.search_accept_um:
                    break
                checks.append((i, miss, direction, cmd, k))
        misses = self._case_misses_many([(poses[i], cmd, keys[k]) for i, _, _, cmd, k in checks])
        bests = [None] * len(poses)
        for (i, miss, direction, cmd, _), mine in zip(checks, misses, strict=True):
            worst = max(mine)
            frac = sum(m <= self.search_accept_um for m in mine) / len(mine)
            plan = RotationPlan(max(miss, worst), direction, cmd, bool(self.robust), frac, fallback)
            if bests[i] is None or plan.key < bests[i].key:
                bests[i] = plan
        return bests

    @staticmethod
    def _rotation_decision(plan: RotationPlan) -> Decision:
        """The decision of a searched rotation plan (not robust unless checked)."""
        return Decision(plan.command, f"rotation ({plan.direction}, searched set-up)",
                        plan.describe(), plan.robust if plan.checked else False)

    def predicted_final_y(self, sensed, offset_um: float) -> float:
        """Nominal prediction of the final y after the rotation at ``offset_um`` and the
        x translation that follows."""
        rot = prim.rotation_command(offset_um, self.dv_um, self.nominal)
        after = prim.predict(sensed, rot, self.nominal, integrator=self.integrator)
        if after.jammed:
            return math.nan
        pose = after.final_pose.copy()
        cmd = self._x_translation(pose, y_corrections=False).command
        return float(prim.predict(pose, cmd, self.nominal, integrator=self.integrator).final_pose[1])

    def rotation_offset(self, sensed) -> tuple[float, float]:
        """The offset whose nominal final y is 0 (secant), clipped to the feasible range;
        returns ``(offset, predicted final y)``."""
        lo, hi = prim.rotation_offset_range(self.dv_um, self.nominal)
        o1 = min(160.0, hi)
        o0 = o1 - 60.0
        y0, y1 = self.predicted_final_y(sensed, o0), self.predicted_final_y(sensed, o1)
        for _ in range(4):
            if not (math.isfinite(y0) and math.isfinite(y1)) or y1 == y0:
                break
            o2 = min(max(o1 - y1 * (o1 - o0) / (y1 - y0), lo), hi)
            o0, y0, o1 = o1, y1, o2
            y1 = self.predicted_final_y(sensed, o1)
            if abs(y1) < 0.5 or o1 in (lo, hi):
                break
        return o1, y1

    def _paper_rotation(self, sensed) -> Decision | None:
        """The paper's own rotation (towards π, the centred set-up plus the offset of
        :meth:`rotation_offset`) when its plan ends within :attr:`paper_rotation_accept_um`
        of the goal in every case (:meth:`worst_miss_um`), else None."""
        offset, _ = self.rotation_offset(sensed)
        rot = prim.rotation_command(offset, self.dv_um, self.nominal)
        miss = self.worst_miss_um(sensed, rot)
        if miss <= self.paper_rotation_accept_um:
            what = "worst" if self.robust else "nominal"
            return Decision(rot, "rotation (eq. 6-7)",
                            f"offset {offset:.1f} µm, {what} predicted miss {miss:.1f} µm",
                            True if self.robust else None)
        return None

    def _rotate_or_shift(self, sensed) -> Decision:
        """The paper's rotation at the offset of :meth:`rotation_offset`, or, when its
        predicted final y is out of the rotation's reach and the x left allows it, the
        tilt of a y translation first (Fig. 7)."""
        offset, y_final = self.rotation_offset(sensed)
        tol = self.y_shift_threshold_um
        # a y translation costs about 500 µm of x: only while the x budget allows it
        x_budget = sensed[0] - self.x_reserve_um
        if math.isfinite(y_final) and abs(y_final) > tol and x_budget > self.y_move_x_cost_um:
            # out of the rotation's reach in y: a y translation first (Fig. 7), its tilt half
            l_ab = 600.0
            phi = math.acos(max(1.0 - min(abs(y_final), 15.0) / l_ab, 0.0))
            phi = min(phi, math.radians(12.0))
            # the final y is too low (y_final < 0) → move up: a counter-clockwise tilt
            # then the aligning t2 nets +l_AB (1 − cos φ) (tested against the env)
            signed = phi if y_final < 0 else -phi
            tilt = self._tilt(sensed, signed, "(y translation)")
            tilt.note += f"; predicted final y {y_final:.1f} µm out of the rotation's reach"
            return tilt
        return Decision(prim.rotation_command(offset, self.dv_um, self.nominal),
                        "rotation (eq. 6-7)", f"offset {offset:.1f} µm, predicted y {y_final:.1f}")
