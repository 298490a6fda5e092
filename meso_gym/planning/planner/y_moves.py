"""The planner's pushes before a rotation: one-point sticking tilts (Lemma 1, corrected)
and the paper's step 1, a y translation (Fig. 7: a tilt, then the aligning t2), each
judged by the best rotation from where it leaves the part.

The mixin :class:`YMoves` works on the state :class:`~meso_gym.planning.planner.Planner`'s
constructor sets: ``uset``, ``nominal``, ``robust`` and ``_corners``.
"""

from __future__ import annotations

import math

from meso_gym.planning import primitives as prim
from meso_gym.planning.planner.plans import Decision

__all__ = [
    "YMoves"
]


class YMoves:
    """Tilts and y translations before the rotation, planned by look-ahead."""

    push_first_gain = 0.1
    """How much more of the set's cases (a fraction) a plan that pushes before its
    rotation (:meth:`pre_rotation_pushes`, :meth:`y_move_plans`) must reach the goal in
    than the best rotation now, when neither is robust: the push spends one of the
    episode's pushes and some of the x left, and the next decision re-plans from a pose
    whose own look-ahead may again favour a push by a case or two, so that without a
    margin the part was tilted back and forth until too little x was left for the
    rotation. Under ``4x`` on the tuning seeds (from 987654, 500 episodes per start) it
    raised the paper's start from 476 to 486 successes and wide from 471 to 475; 0.15
    and 0.2 gave less (0.2: 185 of the first 200 from the paper's start, against 191)."""

    y_move_tilts_deg = (16.0,)
    """The tilts (degrees, each sign) of the y translation :meth:`y_move_plans` tries;
    8° and 24° were tried as well until the measurement of :attr:`robust_top_k` (the two
    changes together)."""

    def pre_rotation_pushes(self, sensed) -> list[Decision]:
        """Pushes tried before the rotation when no rotation alone reaches the goal: the
        aligning t2 (Lemma 3) and one-point sticking tilts towards ``θ = π/2`` (Lemma 1)
        by half and all of the sensed tilt, and y-shifting tilts of ±8° (Fig. 7's first
        half)."""
        delta = prim.edge_tilt(sensed[2]) - self.nominal.beta
        out = [self._align(sensed)]
        for phi in (-0.5 * delta, -delta, math.radians(8.0), -math.radians(8.0)):
            if abs(phi) > math.radians(2.0):
                out.append(self._tilt(sensed, phi, "before the rotation"))
        return out

    def _tilt(self, sensed, phi_rad: float, why: str) -> Decision:
        """The one-point tilt by ``phi_rad``, labelled by Lemma 1 (corrected) checked at
        the nominal parameters: "tilt (Lemma 1)" when it holds, "tilt (sliding)" when it
        does not; ``robust`` says whether it also holds at every parameter corner, the
        sensed tilt ± the angle bound and the contact ± (sensing + placement)."""
        cmd = prim.tilt_command(sensed, phi_rad, self.nominal)
        sticks = prim.tilt_sticks(sensed, phi_rad, self.nominal)
        robust = sticks and prim.tilt_sticks(
            sensed, phi_rad, self.nominal, params=self._corners,
            sensing_rad=self.uset.sensing_angle_rad,
            placement_um=self.uset.sensing_position_um + self.uset.actuation_um)
        label = "tilt (Lemma 1)" if sticks else "tilt (sliding)"
        return Decision(cmd, f"{label} {why}", f"phi {math.degrees(phi_rad):.1f} deg",
                        robust if self.robust else None)

    def _push_first(self, key: tuple) -> tuple:
        """The :attr:`RotationPlan.key` of a plan that pushes once before its rotation, with
        its pass fraction lowered by :attr:`push_first_gain` unless it is robust."""
        if key[0] == 0 or not self.push_first_gain:
            return key
        return (key[0], key[1], key[2] + self.push_first_gain, *key[3:])

    def y_move_plans(self, sensed) -> list[tuple[float, Decision]]:
        """The paper's step 1, a y translation before the rotation (Fig. 7), planned by
        look-ahead: for each tilt ``φ`` of :attr:`y_move_tilts_deg` (a counter-clockwise
        tilt then the aligning t2 moves the part by about ``+l_AB (1 − cos φ)`` in y, a
        clockwise one by as much in −y), the nominal outcome of the tilt and the aligning
        t2 from the sensed pose, then the best rotation from there
        (:meth:`best_rotation`, checked in the set's cases). Returns ``(the
        plan's :attr:`RotationPlan.key`, the tilt's decision)`` for each plan that stays
        on the long edge and does not jam."""
        tilts = [self._tilt(sensed, sign * math.radians(deg), "(y translation, step 1)")
                 for deg in self.y_move_tilts_deg for sign in (1.0, -1.0)]
        afters = self.nominal_outcomes([sensed] * len(tilts), [tilt.command for tilt in tilts])
        tilted = [(tilt, after) for tilt, after in zip(tilts, afters, strict=True)
                  if after is not None and prim.pushed_edge(after[2]) == "long"]
        aligns = self._aligns([after for _, after in tilted])
        ends = self.nominal_outcomes([after for _, after in tilted], [a.command for a in aligns])
        aligned = [(tilt, align, end) for (tilt, _), align, end in zip(tilted, aligns, ends, strict=True)
                   if end is not None and prim.pushed_edge(end[2]) == "long"]
        out = []
        for (tilt, align, end), nxt in zip(aligned, self.best_rotations([a[2] for a in aligned]),
                                           strict=True):
            if nxt is None:
                continue
            robust = (tilt.robust is not False and align.robust is not False and nxt.robust
                      if self.robust else None)
            note = (f"{tilt.note}; then the aligning t2 (predicted y "
                    f"{end[1]:+.1f} µm) and {nxt.describe()}")
            out.append((nxt.key, Decision(tilt.command, tilt.step, note, robust)))
        return out
