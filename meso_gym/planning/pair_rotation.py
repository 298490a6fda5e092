"""Beyond the paper: the STP/DTP rotation couple of eq. 6–7 with free tip heights and
separation, clockwise (towards ``θ = 0``) as well as counter-clockwise (towards ``π``), so
that the rotation's y shift becomes a control. :func:`rotation_candidates` lists the
set-ups the planner's search picks among; the paper's own centred rotation is
:func:`~meso_gym.planning.primitives.rotation_command`. Kept apart from the paper's
primitives (:mod:`meso_gym.planning.primitives`), which it builds on."""

from __future__ import annotations

import math

import numpy as np

from meso_gym.physics.model import ModelParams
from meso_gym.planning.primitives import FAST, make_command
from meso_gym.task import PushCommand

__all__ = ["ROTATION_EXTRA_SEPARATION_UM", "ROTATION_STP_RANGE_UM", "pair_rotation_command",
           "rotation_candidates"]


def pair_rotation_command(direction: str, pusher_um: float, stp_um: float, nominal: ModelParams,
                          push_um: float = 1900.0, speed_index: int = FAST) -> PushCommand:
    """The STP/DTP couple of eq. 6–7 with free heights, in either direction (beyond the
    paper, which uses the counter-clockwise, centred set-up only).

    ``"ccw"`` (towards ``θ = π``): the DTP's bottom tip pushes at ``pusher_um`` above the
    sensed centre, its top tip ``d4`` higher; the STP at ``stp_um`` below it. ``"cw"``
    (towards ``θ = 0``, the mirror image in y): the DTP's top tip pushes at ``pusher_um``
    and its bottom tip is ``d4`` lower; the STP at ``stp_um`` above it. The heights are
    relative to the sensed centre (µm); the separation ``|pusher − stp|`` should be at
    least :func:`~meso_gym.planning.primitives.rotation_separation`.
    """
    if direction == "ccw":
        top = pusher_um + nominal.d4 * math.cos(nominal.beta)
    elif direction == "cw":
        top = pusher_um
    else:
        raise ValueError(f"direction must be 'ccw' or 'cw', got {direction!r}")
    return make_command(top, push_um, speed_index, stp_height_um=stp_um)


ROTATION_STP_RANGE_UM = (300.0, 790.0)
"""Distances of the STP below (ccw) or above (cw) the sensed centre that the planner's
rotation search tries (µm): up to just inside the part's end (808 µm)."""
ROTATION_EXTRA_SEPARATION_UM = (0.0, 150.0, 300.0)
"""Separations beyond :func:`~meso_gym.planning.primitives.rotation_separation` that the
search tries (µm): a wider couple stops the rotation earlier (a larger final tilt for the x
translation to undo)."""


def rotation_candidates(dv_um: float, nominal: ModelParams, *, stp_step_um: float = 35.0,
                        max_pusher_um: float = 600.0) -> list[tuple[str, float, float, PushCommand]]:
    """The rotation set-ups the planner's search tries (beyond the paper):
    ``(direction, pusher_um, stp_um, command)`` for both directions, the STP at
    :data:`ROTATION_STP_RANGE_UM` from the centre every ``stp_step_um``, the pusher
    ``dv_um`` plus :data:`ROTATION_EXTRA_SEPARATION_UM` from it and at most
    ``max_pusher_um`` from the centre (so that the DTP's other tip, ``d4`` beyond it, stays
    within the environment's ±1200 µm)."""
    lo, hi = ROTATION_STP_RANGE_UM
    out = []
    for dist in np.arange(lo, hi + 1e-9, stp_step_um):
        for extra in ROTATION_EXTRA_SEPARATION_UM:
            pusher = dv_um + extra - dist  # ccw: bottom tip above the centre by this
            if pusher > max_pusher_um:
                continue
            out.append(("ccw", pusher, -dist, pair_rotation_command("ccw", pusher, -dist, nominal)))
            out.append(("cw", -pusher, dist, pair_rotation_command("cw", -pusher, dist, nominal)))
    return out
