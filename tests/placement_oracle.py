"""A plain-Python form of the probe placement (:mod:`meso_gym.physics.placement`), the oracle
its tests compare the compiled one with: where the controller places the probes from the
sensed pose, and how a probe that would land inside the true part is slid out along x,
written from the task's geometry (:func:`meso_gym.task.x_extent_at_height`,
:func:`~meso_gym.task.half_x_extent_um`, :func:`~meso_gym.task.point_in_part`)."""

from __future__ import annotations

import numpy as np

from meso_gym.physics.model import ModelParams, dtp_bottom_offset_um
from meso_gym.physics.placement import BACKOFF_MARGIN_UM
from meso_gym.task import PushCommand, half_x_extent_um, point_in_part, x_extent_at_height


def probe_commands(sensed_pose, command: PushCommand, model: ModelParams, standoff_um: float):
    """:func:`meso_gym.task.probe_commands` in plain Python: ``(dtp_top_um, stp_um or None)``."""
    length, width = model.length, model.width
    top_y = float(sensed_pose[1] + command.dtp_height_um)
    bottom_dx, bottom_dy = dtp_bottom_offset_um(model)
    xs = []
    for dx, dy in ((0.0, 0.0), (bottom_dx, bottom_dy)):
        span = x_extent_at_height(sensed_pose, top_y + dy, length, width)
        if span is not None:
            xs.append(span[1] + standoff_um - dx)
    if xs:
        top_x = max(xs)
    else:
        top_x = sensed_pose[0] + half_x_extent_um(sensed_pose[2], length, width) + standoff_um \
            - min(0.0, bottom_dx)
    stp = None
    if command.use_stp:
        stp_y = sensed_pose[1] + command.stp_height_um
        span = x_extent_at_height(sensed_pose, stp_y, length, width)
        if span is not None:
            stp_x = span[0] - standoff_um
        else:
            stp_x = sensed_pose[0] - half_x_extent_um(sensed_pose[2], length, width) - standoff_um
        stp = np.array([stp_x, stp_y])
    return np.array([top_x, top_y]), stp


def back_off_um(true_pose, points, params: ModelParams, direction: float) -> float:
    """:func:`meso_gym.task.back_off_um` in plain Python (µm)."""
    total = 0.0
    points = [(float(p[0]), float(p[1])) for p in points]
    for _ in range(4):
        shift = 0.0
        for point in points:
            moved = (point[0] + direction * total, point[1])
            if point_in_part(true_pose, moved, params.length, params.width):
                span = x_extent_at_height(true_pose, moved[1], params.length, params.width)
                edge = span[1] if direction > 0 else span[0]
                shift = max(shift, direction * (edge - moved[0]) + BACKOFF_MARGIN_UM)
        if shift == 0.0:
            return total
        total += shift
    return total
