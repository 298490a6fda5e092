"""The planner's x translation to the goal (step 4): the t2 push on the short edge whose
length puts the predicted centre at ``x = 0``, with the leading tip's offset from the
robust search, or, when no offset is robust, the offset judged by simulation in the set's
cases, weighed against the y corrections of :mod:`meso_gym.planning.planner.y_corrections`.

The mixin :class:`XTranslation` works on the state
:class:`~meso_gym.planning.planner.Planner`'s constructor sets: ``nominal``, ``robust``
and ``integrator``.
"""

from __future__ import annotations

import numpy as np

from meso_gym.planning import primitives as prim
from meso_gym.planning.planner.plans import Decision, best_first
from meso_gym.planning.planner.t2 import t2_offset_range
from meso_gym.task import is_success

__all__ = [
    "XTranslation"
]


class XTranslation:
    """Step 4, the x translation, and its least-bad choice by simulation."""

    x_fallback_offsets = 6
    """Offsets per leading tip that :meth:`simulated_x_offsets` tries."""

    y_correction_gain = 0.1
    """How much more of the set's cases (a fraction) the plan of a y correction
    (:meth:`y_correction_plans`, :meth:`y_push_plans`, :meth:`y_pivot_plans`) must reach
    the goal in than the x translation made now, for the decision to take it: the
    correction spends a push and some of the x left."""

    def _x_translation(self, sensed, simulate_fallback: bool = True,
                       y_corrections: bool = True) -> Decision:
        """Step 4: the t2 push on the short edge whose nominal end is at ``x = 0``, with
        the leading tip's offset from the robust search. When no offset is robust and
        ``simulate_fallback`` (the decision, not the look-ahead), the offset is chosen by
        simulation instead (:meth:`_least_bad_x_translation`), and, with ``y_corrections``,
        a y correction whose plan does better is taken instead; predictions of the x
        translation pass False."""
        offset, lead, robust, note = self._t2_offset_or_fallback(sensed, "short", 300.0)
        if simulate_fallback and not self._x_translation_checks(sensed, robust):
            return self._least_bad_x_translation(sensed, y_corrections)
        cmd = prim.t2_command(sensed, offset, self.nominal, lead=lead, target_x_um=0.0,
                              speed_index=prim.SLOW, integrator=self.integrator)
        return Decision(cmd, "x translation (t2, short edge)", note, robust)

    def _x_translation_checks(self, sensed, robust: bool) -> bool:
        """Whether the x translation planned by Lemma 3 passes its check: for the robust
        planner, an offset robust in every case of :meth:`t2_cases` (``robust``); for the
        non-robust planner, whose only case is the nominal one, that its nominal
        prediction (:meth:`x_translation_outcome`) ends in the goal. A part the rotation
        left far off in y fails it, and the planner weighs the y corrections instead of
        repeating an x translation that cannot reach the goal."""
        if self.robust:
            return robust is not False
        end = self.x_translation_outcome(sensed, self.nominal)
        return end is not None and is_success(end)

    def _least_bad_x_translation(self, sensed, y_corrections: bool) -> Decision:
        """The x translation at the offset that reaches the goal in the most of the set's
        cases (:meth:`simulated_x_offsets`), or, with ``y_corrections``, the best y
        correction (:meth:`y_correction_plans`, :meth:`y_push_plans`,
        :meth:`y_pivot_plans`) when its plan reaches the goal in :attr:`y_correction_gain`
        more of the cases."""
        (frac, worst), offset, lead, cmd = self.simulated_x_offsets(sensed)[0]
        note = (f"no robust t2 offset under this set: least-bad by simulation, offset "
                f"{offset:+.0f} µm ({lead} tip) reaches the goal in {100 * frac:.0f}% of "
                f"the set's cases (worst miss {worst:.0f} µm)")
        # a correction is taken only if its plan reaches the goal in y_correction_gain
        # more of the cases; when that would take more than all of them, none can be
        plans = [] if not y_corrections or frac + self.y_correction_gain > 1.0 else sorted(
            [*self.y_correction_plans(sensed), *self.y_push_plans(sensed),
             *self.y_pivot_plans(sensed)],
            key=lambda p: best_first(p[0]))
        if plans and plans[0][0][0] >= frac + self.y_correction_gain:
            (frac_y, worst_y), correction = plans[0]
            correction.note += (f"; then the x translation reaches the goal in "
                                f"{100 * frac_y:.0f}% of the set's cases (worst miss "
                                f"{worst_y:.0f} µm), against {100 * frac:.0f}% for the x "
                                f"translation now ({note})")
            return correction
        return Decision(cmd, "x translation (t2, short edge)", note, False)

    def simulated_x_offsets(self, sensed) -> list[tuple]:
        """The x translation's offsets judged by simulation in the set's cases (nominal and
        :func:`~meso_gym.planning.primitives.rotation_check_cases`), best first:
        ``((fraction of cases ending in the goal, worst miss µm), offset µm, lead,
        command)``, for :attr:`x_fallback_offsets` offsets across each tip's usable range
        on the short edge (a jam is an infinite miss)."""
        _, half = prim.edge_geometry(self.nominal, "short")
        ranges = {lead: t2_offset_range(lead, half, self.nominal.d4) for lead in ("top", "bottom")}
        tried = [(float(offset), lead) for lead, (low, high) in ranges.items() if high > low
                 for offset in np.linspace(low, high, self.x_fallback_offsets)]
        commands = prim.t2_commands([sensed] * len(tried), [o for o, _ in tried], self.nominal,
                                    leads=[lead for _, lead in tried], target_x_um=0.0,
                                    speed_index=prim.SLOW, integrator=self.integrator)
        scores = self._case_scores(sensed, commands, then_x=False)
        scored = [(score, offset, lead, cmd)
                  for score, (offset, lead), cmd in zip(scores, tried, commands, strict=True)]
        scored.sort(key=lambda r: best_first(r[0]))
        return scored
