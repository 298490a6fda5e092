"""The planner's y corrections near horizontal, weighed against the x translation made at
once (:meth:`~meso_gym.planning.planner.x_translation.XTranslation._x_translation`): the
paper's step 3, a one-point tilt of the short edge then the x translation
(:meth:`YCorrections.y_correction_plans`), and, beyond the paper, one DTP push at a
searched height and length (:meth:`YCorrections.y_push_plans`) or an STP pivot push
(:meth:`YCorrections.y_pivot_plans`) before it. Each plan is scored in the nominal case
and every case of :func:`~meso_gym.planning.primitives.rotation_check_cases`.

The mixin :class:`YCorrections` works on the state
:class:`~meso_gym.planning.planner.Planner`'s constructor sets: ``nominal`` and
``_short_edge_frame``.
"""

from __future__ import annotations

import math

import numpy as np

from meso_gym.planning import primitives as prim
from meso_gym.planning.planner.plans import Decision, best_first
from meso_gym.task import GOAL_POSITION_TOL_UM

__all__ = [
    "YCorrections"
]


class YCorrections:
    """y corrections on a part near horizontal, planned by look-ahead."""

    y_correction_tilts_deg = (4.0, 8.0, 12.0)
    """The tilts (degrees, each sign) of the short-edge y correction
    (:meth:`y_correction_plans`)."""

    y_push_heights_um = tuple(float(h) for h in range(-1200, 1201, 50))
    """The DTP top-tip heights (µm from the sensed centre) :meth:`y_push_plans` tries."""
    y_push_lengths_um = (300.0, 700.0)
    """The push lengths (µm) :meth:`y_push_plans` tries at each height."""
    y_push_top_k = 10
    """How many of the nominally best searched pushes are simulated in the set's cases."""

    y_pivot_dtp_heights_um = tuple(float(h) for h in range(-1200, 1201, 100))
    """The DTP top-tip heights (µm from the sensed centre) :meth:`y_pivot_plans` tries."""
    y_pivot_stp_heights_um = (-600.0, -400.0, -200.0, 200.0, 400.0, 600.0)
    """The still STP's heights (µm from the sensed centre) :meth:`y_pivot_plans` tries."""
    y_pivot_lengths_um = (300.0, 700.0)
    """The push lengths (µm) :meth:`y_pivot_plans` tries at each pair of heights."""
    y_pivot_top_k = 10
    """How many of the nominally best pivot pushes are simulated in the set's cases."""

    def y_correction_plans(self, sensed) -> list[tuple[tuple[float, float], Decision]]:
        """The paper's step 3, the y correction on the short edge, planned by look-ahead
        from a sensed pose near horizontal: a one-point sticking tilt by ``±φ``
        (:attr:`y_correction_tilts_deg`) of the short edge, which faces +x there
        (:func:`~meso_gym.planning.primitives.tilt_command` in the short edge's frame:
        lever ``L/2``, the tip ``300 µm`` from the centre), then the x translation, whose
        t2 turns the part back into two-point contact: from a tilted part the pair moves y
        by tens of µm, from an aligned one by a few (``results/paper/``). Each plan is
        simulated in the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`. Returns ``((fraction
        of the cases ending in the goal, worst miss µm), the tilt's decision)``, best
        first; the decision's ``robust`` is whether the plan ends within the goal's 76 µm
        in every case (:meth:`miss_um`, as :attr:`RotationPlan.robust`)."""
        short = self._short_edge_frame
        tilts = [sign * math.radians(deg) for deg in self.y_correction_tilts_deg
                 for sign in (1.0, -1.0)]
        commands = [prim.tilt_command(sensed, phi, short) for phi in tilts]
        plans = []
        for phi, cmd, (frac, worst) in zip(tilts, commands, self._then_x_scores(sensed, commands),
                                           strict=True):
            sticks = prim.tilt_sticks(sensed, phi, short)
            label = "tilt (Lemma 1)" if sticks else "tilt (sliding)"
            note = f"phi {math.degrees(phi):.1f} deg on the short edge"
            plans.append(((frac, worst), Decision(cmd, f"y correction, short edge (step 3): {label}",
                                                  note, worst <= GOAL_POSITION_TOL_UM)))
        plans.sort(key=lambda p: best_first(p[0]))
        return plans

    def y_push_plans(self, sensed) -> list[tuple[tuple[float, float], Decision]]:
        """A y correction beyond the paper, planned by look-ahead from a sensed pose near
        horizontal: one DTP push at a searched height and length before the x
        translation. Where a tip meets the tilted part decides how the part turns and
        slides, and so where its y is when the x translation starts: a tip above or below
        the short edge meets the tilted long edge near its end, which acts as a ramp (the
        part slides off in y, tens of µm for a few µm of x); a tip on the short edge turns
        the part about it on the way towards the goal. Every height of
        :attr:`y_push_heights_um` and length of :attr:`y_push_lengths_um` is predicted
        nominally, then the x translation; the :attr:`y_push_top_k` pushes whose plan ends
        nearest the goal are simulated in the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`. Returns ``((fraction
        of the cases ending in the goal, worst miss µm), decision)``, best first; the
        decision's ``robust`` is whether the plan ends within the goal's 76 µm in every
        case (:meth:`miss_um`, as :attr:`RotationPlan.robust`)."""
        commands = [prim.make_command(h, push, prim.FAST) for h in self.y_push_heights_um
                    for push in self.y_push_lengths_um]

        def describe(cmd, after):
            return (f"DTP at {cmd.dtp_height_um:+.0f} µm, push {cmd.push_um:.0f} "
                    f"µm: predicted y {sensed[1]:+.1f} -> {after[1]:+.1f} µm")

        return self._searched_plans(sensed, commands, self.y_push_top_k,
                                    "y correction, searched DTP push", describe)

    def _searched_plans(self, sensed, commands, top_k: int, step: str, describe,
                        jams_stop: bool = False) -> list[tuple[tuple[float, float], Decision]]:
        """The search of :meth:`y_push_plans` and :meth:`y_pivot_plans`: each command
        predicted nominally from the sensed pose (where it moves the part by over 1 µm),
        then the x translation; the ``top_k`` whose plan ends nearest the goal simulated in
        every case (:meth:`_then_x_scores`; ``jams_stop``: a jam ends the push where it
        stops, else it is no outcome). Returns ``((fraction of the cases ending in the
        goal, worst miss µm), decision)``, best first, the decision named ``step`` with
        the note ``describe(command, nominal end pose)``."""
        firsts = self.nominal_outcomes([sensed] * len(commands), commands, jams_stop=jams_stop)
        moved = [j for j, end in enumerate(firsts)
                 if end is not None and np.abs(end - sensed).max() > 1.0]
        ends = self.x_translation_outcomes([firsts[j] for j in moved], [self.nominal] * len(moved))
        ranked = sorted((self.miss_um(end), j) for j, end in zip(moved, ends, strict=True))
        chosen = [j for miss, j in ranked[:top_k] if math.isfinite(miss)]
        if not chosen:
            return []
        scores = self._then_x_scores(sensed, [commands[j] for j in chosen], jams_stop=jams_stop)
        plans = [((frac, worst), Decision(commands[j], step, describe(commands[j], firsts[j]),
                                          worst <= GOAL_POSITION_TOL_UM))
                 for j, (frac, worst) in zip(chosen, scores, strict=True)]
        plans.sort(key=lambda p: best_first(p[0]))
        return plans

    def y_pivot_plans(self, sensed) -> list[tuple[tuple[float, float], Decision]]:
        """A y correction beyond the paper, planned by look-ahead from a sensed pose near
        horizontal: the STP held still at a searched height on the part's far (−x) side
        while the DTP pushes at another, before the x translation. The part turns about
        the STP's contact and slides along it, which straightens a part the rotation left
        tilted and moves its y by tens of µm on the way (from ``(1063, 76.5, 8.2°)`` the
        chosen push ends at ``(416, 48.6, 1.1°)``), what the other corrections cannot do
        from there; where the part wedges between the probes the jam ends the push, and
        the env leaves it there, so a jam is an outcome here, not a miss. The trained
        ``ppo:4x`` policy makes such pushes; under ``4x`` from wide on the tuning seeds
        (from 987654) the planner went from 288 to 296 successes of 300 with them. Every
        pair of :attr:`y_pivot_dtp_heights_um` and :attr:`y_pivot_stp_heights_um` and each
        of :attr:`y_pivot_lengths_um` is predicted nominally, then the x translation;
        the :attr:`y_pivot_top_k` pushes whose plan ends nearest the goal are simulated in
        the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`, a jam ending the push
        where it stops (:meth:`_case_scores`). Returns ``((fraction of the cases ending in
        the goal, worst miss µm), decision)``, best first, as :meth:`y_push_plans`."""
        commands = [prim.make_command(h, push, prim.FAST, stp_height_um=stp)
                    for h in self.y_pivot_dtp_heights_um for stp in self.y_pivot_stp_heights_um
                    for push in self.y_pivot_lengths_um]

        def describe(cmd, after):
            return (f"DTP at {cmd.dtp_height_um:+.0f} µm against the STP at "
                    f"{cmd.stp_height_um:+.0f} µm, push {cmd.push_um:.0f} µm: predicted y "
                    f"{sensed[1]:+.1f} -> {after[1]:+.1f} µm, tilt "
                    f"{math.degrees(prim.edge_tilt(sensed[2])):+.1f} -> "
                    f"{math.degrees(prim.edge_tilt(after[2])):+.1f} deg")

        return self._searched_plans(sensed, commands, self.y_pivot_top_k,
                                    "y correction, STP pivot push", describe, jams_stop=True)
