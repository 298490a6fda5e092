"""The readable form of the planner's compiled probe reading
(:func:`meso_gym.planning._probe_kernel.probe_travels`), the oracle its test compares it
with, bit for bit."""

from __future__ import annotations

import numpy as np

from meso_gym.planning.primitives import SLOPE_RANGE


def push_to_x_um(times_s: np.ndarray, x: np.ndarray, target_x_um: float,
                  speed_um_s: float) -> tuple[float, float] | None:
    """``(probe travel µm, d(x)/d(travel))`` where the centre of a recorded prediction
    (sample times ``times_s`` s, centre x ``x`` µm) first reaches ``target_x_um``,
    interpolated linearly between the samples around it (the slope clipped to
    :data:`SLOPE_RANGE`), at probe speed ``speed_um_s`` (µm/s); None when it never gets
    there or is there already: what
    :func:`~meso_gym.planning._probe_kernel.probe_travels` computes for each probe of
    :func:`~meso_gym.planning.primitives.t2_commands`."""
    past = np.flatnonzero(x <= target_x_um)
    if not past.size or past[0] == 0:
        return None
    k = int(past[0])
    x0, x1 = x[k - 1], x[k]
    s0, s1 = times_s[k - 1] * speed_um_s, times_s[k] * speed_um_s
    if not (x1 < x0 and s1 > s0):
        return None
    slope = (x1 - x0) / (s1 - s0)
    return float(s0 + (target_x_um - x0) / slope), float(min(max(slope, SLOPE_RANGE[0]),
                                                             SLOPE_RANGE[1]))
