"""Compiled reading of :func:`meso_gym.planning.primitives.t2_commands`' probe pushes:
for each recorded probe, the travel at which the part's centre first reaches a target x
or, without one, the travel to two-point contact
(:func:`meso_gym.planning.primitives.first_two_point_sample`); ``tests/probe_oracle.py``
is its readable form, which ``tests/test_planning_robustness.py`` checks it against, bit
for bit. Lengths in µm, times in s."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def probe_travels(rec_t, rec_q, rec_modes, offsets, n_rec, target_x_um, has_target, speed_um_s,
                  extra_um, stick_code, slope_low, slope_high):
    """``(travel µm, slope d(x)/d(travel), crossing s)`` of each probe's records (rows ``offsets[j] …
    offsets[j] + n_rec[j]`` of ``rec_t`` s, ``rec_q`` poses, ``rec_modes``): with
    ``has_target``, where the centre first reaches ``target_x_um``, interpolated linearly
    between the samples around it, the slope clipped to ``[slope_low, slope_high]``;
    without, or where it never gets there or is there already, the travel at the first
    sample with both DTP tips in ``stick_code`` (400 µm when none) plus ``extra_um``, the
    slope −1 (1:1 in two-point sticking). ``crossing`` is the time of the first sample at
    or past the target where the travel was interpolated there, NaN where not."""
    n = n_rec.shape[0]
    travel = np.empty(n)
    slope = np.empty(n)
    crossing = np.full(n, np.nan)
    for j in range(n):
        start, count = offsets[j], n_rec[j]
        if has_target:
            k = -1
            for i in range(count):
                if rec_q[start + i, 0] <= target_x_um:
                    k = i
                    break
            if k > 0:
                x0, x1 = rec_q[start + k - 1, 0], rec_q[start + k, 0]
                s0, s1 = rec_t[start + k - 1] * speed_um_s, rec_t[start + k] * speed_um_s
                if x1 < x0 and s1 > s0:
                    m = (x1 - x0) / (s1 - s0)
                    travel[j] = s0 + (target_x_um - x0) / m
                    slope[j] = min(max(m, slope_low), slope_high)
                    crossing[j] = rec_t[start + k]
                    continue
        both = -1
        for i in range(count):
            if rec_modes[start + i, 0] == stick_code and rec_modes[start + i, 1] == stick_code:
                both = i
                break
        travel[j] = (rec_t[start + both] * speed_um_s if both >= 0 else 400.0) + extra_um
        slope[j] = -1.0
    return travel, slope, crossing
