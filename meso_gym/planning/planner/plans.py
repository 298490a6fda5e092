"""What the planner decides and how it ranks plans: :class:`Decision` (one push and why)
and :class:`RotationPlan` (a rotation set-up followed by the x translation, judged in the
uncertainty set's cases)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from meso_gym.task import GOAL_POSITION_TOL_UM, PushCommand

__all__ = [
    "best_first", "Decision", "RotationPlan"
]


def best_first(score: tuple[float, float]) -> tuple[float, float]:
    """Sort key of a ``(fraction of the cases ending in the goal, worst miss µm)`` score:
    the most cases first, then the smallest worst miss."""
    return -score[0], score[1]


@dataclass
class Decision:
    """One planned push and why."""

    command: PushCommand
    step: str
    note: str = ""
    robust: bool | None = None
    """Whether the push passed its robust check (``False``: none passed, and this is the
    least-bad choice, :attr:`note` says why); ``None``: a push with no robust check."""
    robust_for: str | None = None
    """The name of the uncertainty set whose robust check the push passed: the planner's
    own set when :attr:`robust`, a narrower one when the planner fell back to it
    (:attr:`Planner.narrower`), ``None`` when it passed none."""


@dataclass(frozen=True)
class RotationPlan:
    """A rotation set-up followed by the x translation, as :meth:`Planner.best_rotation`
    judged it.

    :param worst_um: the largest miss over the checked cases (the nominal miss when not
        checked) (µm).
    :param direction: ``"ccw"`` or ``"cw"``.
    :param command: the rotation's push.
    :param checked: whether it was checked in the set's cases.
    :param pass_fraction: the fraction of those cases that end within
        :attr:`Planner.search_accept_um` of the goal.
    :param fallback: a set-up at the nominal (not the robust) separation.
    """

    worst_um: float
    direction: str
    command: PushCommand
    checked: bool
    pass_fraction: float
    fallback: bool = False

    @property
    def robust(self) -> bool:
        """Checked, and within the goal's 76 µm in every case."""
        return self.checked and self.worst_um <= GOAL_POSITION_TOL_UM

    @property
    def jams(self) -> bool:
        """Whether the plan jams in one of the checked cases (an infinite worst miss)."""
        return math.isinf(self.worst_um)

    @property
    def key(self) -> tuple:
        """Sort key, best first: robust plans, then plans that jam in none of the cases,
        then the most cases reaching the goal, then the smallest worst miss.

        Jam-free before the pass fraction: a plan that misses leaves a part the closed
        loop can still push on, a jam stops the rotation part-way and leaves tens of
        degrees of tilt, from which the x translation fails. Under ``4x`` from the paper's
        start (no plan is robust there) this ordering raised the planner from 59 to 87
        successes in 100 episodes (95 to 95 from wide; seeds from 987654)."""
        return (0 if self.robust else 1, 1 if self.jams else 0, -self.pass_fraction,
                self.worst_um)

    def describe(self) -> str:
        """The plan in words, for :attr:`Decision.note`."""
        what = "fallback " if self.fallback else ""
        if not self.checked:
            return (f"{what}{self.direction} rotation, nominal predicted miss "
                    f"{self.worst_um:.1f} um, not checked in the set's cases")
        if self.robust:
            return (f"{what}{self.direction} rotation, worst predicted miss "
                    f"{self.worst_um:.1f} um over the set's cases")
        return (f"{what}{self.direction} rotation: no rotation reaches the goal in every case; "
                f"least-bad, reaches it in {100 * self.pass_fraction:.0f}% of the cases "
                f"(worst miss {self.worst_um:.1f} um)")
