"""Probe placement, one implementation for the env, the vector envs and the planner.

Where the controller places the probes from the sensed pose (:func:`commands_batch`, the
geometry of :func:`meso_gym.task.probe_commands`) and how a probe that would land inside
the true part is slid out along x (:func:`back_off`, :func:`meso_gym.task.back_off_um`),
compiled: the env's :func:`~meso_gym.envs.core.place_probes`, the vector envs' batched
step, the planner's :func:`~meso_gym.planning.primitives.execute` and the task's
functions all call these, so a vector env, ``N`` single envs and the planner's
prediction of a push agree by construction. ``tests/placement_oracle.py`` keeps a plain
Python form of the geometry as the test's oracle. Lengths in µm, angles in rad.
"""

from __future__ import annotations

import math

import numba
import numpy as np

BACKOFF_MARGIN_UM = 0.1
"""Gap (µm) left after a probe that would land inside the true part is backed off."""


@numba.njit(cache=True, inline="always")
def _x_extent(x, y, th, y_line, length, width):
    """:func:`meso_gym.task.x_extent_at_height`: ``(crosses, x_min, x_max)`` (µm)."""
    c, s = math.cos(th), math.sin(th)
    a, b = 0.5 * length, 0.5 * width
    cx = np.empty(4)
    cy = np.empty(4)
    us = (a, -a, -a, a)
    vs = (b, b, -b, -b)
    for k in range(4):
        cx[k] = x + c * us[k] - s * vs[k]
        cy[k] = y + s * us[k] + c * vs[k]
    lo, hi = math.inf, -math.inf
    found = False
    for i in range(4):
        px, py = cx[i], cy[i]
        qx, qy = cx[(i + 1) % 4], cy[(i + 1) % 4]
        if (py - y_line) * (qy - y_line) > 0.0:
            continue
        found = True
        if py == qy:
            lo, hi = min(lo, px, qx), max(hi, px, qx)
        else:
            v = px + (y_line - py) * (qx - px) / (qy - py)
            lo, hi = min(lo, v), max(hi, v)
    return found, lo, hi


@numba.njit(cache=True, inline="always")
def _inside(x, y, th, px, py, length, width):
    """:func:`meso_gym.task.point_in_part`."""
    c, s = math.cos(th), math.sin(th)
    dx, dy = px - x, py - y
    return abs(c * dx + s * dy) < 0.5 * length and abs(-s * dx + c * dy) < 0.5 * width


@numba.njit(cache=True)
def back_off(x, y, th, pts, n_pts, length, width, direction):
    """The shift (µm, along ``direction`` = +1 or −1 in x) that moves the first ``n_pts``
    rows of ``pts`` (µm) out of the part at pose ``(x, y, th)`` (µm, µm, rad) of that
    ``length`` and ``width``, :data:`BACKOFF_MARGIN_UM` clear: the probe is lowered at its
    command and slid in along x until clear, as it would stop on contact while being
    brought in."""
    total = 0.0
    for _ in range(4):
        shift = 0.0
        for k in range(n_pts):
            mx, my = pts[k, 0] + direction * total, pts[k, 1]
            if _inside(x, y, th, mx, my, length, width):
                _, lo, hi = _x_extent(x, y, th, my, length, width)
                edge = hi if direction > 0 else lo
                shift = max(shift, direction * (edge - mx) + BACKOFF_MARGIN_UM)
        if shift == 0.0:
            return total
        total += shift
    return total


@numba.njit(cache=True, inline="always")
def _dtp_command(sx, sy, sth, height_um, bottom_dx, bottom_dy, length, width, standoff_um):
    """The DTP top tip's command from the sensed pose ``(sx, sy, sth)`` (µm, µm, rad): at
    height ``sy + height_um``, the smallest x that leaves both tips (the bottom one at
    ``(bottom_dx, bottom_dy)`` from the top) whose horizontal line crosses the sensed part
    ``standoff_um`` to its +x side; ``standoff_um`` beyond the part's half x-extent when
    neither line crosses it."""
    top_y = sy + height_um
    top_x = -math.inf
    found_any = False
    for dx, dy in ((0.0, 0.0), (bottom_dx, bottom_dy)):
        found, _, hi = _x_extent(sx, sy, sth, top_y + dy, length, width)
        if found:
            top_x = max(top_x, hi + standoff_um - dx)
            found_any = True
    if not found_any:
        half = 0.5 * (length * abs(math.cos(sth)) + width * abs(math.sin(sth)))
        top_x = sx + half + standoff_um - min(0.0, bottom_dx)
    return top_x, top_y


@numba.njit(cache=True, inline="always")
def _stp_command(sx, sy, sth, height_um, length, width, standoff_um):
    """The STP tip's command: at height ``sy + height_um``, ``standoff_um`` to the −x side
    of the sensed part on its line (or of its half x-extent)."""
    stp_y = sy + height_um
    found, lo, _ = _x_extent(sx, sy, sth, stp_y, length, width)
    if found:
        return lo - standoff_um, stp_y
    half = 0.5 * (length * abs(math.cos(sth)) + width * abs(math.sin(sth)))
    return sx - half - standoff_um, stp_y


@numba.njit(cache=True)
def commands_batch(sensed, dtp_height_um, stp_height_um, use_stp, nominal, standoff_um):
    """The probes' commands (where the controller places them) from the sensed poses
    (N, 3) with the controller's model ``nominal = (d4, β, length, width)``: ``(dtp_top
    (N, 2), stp (N, 2))``, the STP rows NaN without STP."""
    n = sensed.shape[0]
    dtp_cmd = np.empty((n, 2))
    stp_cmd = np.full((n, 2), np.nan)
    nd4, nbeta, nl, nw = nominal[0], nominal[1], nominal[2], nominal[3]
    nbdx, nbdy = nd4 * math.sin(nbeta), -nd4 * math.cos(nbeta)
    for j in range(n):
        sx, sy, sth = sensed[j, 0], sensed[j, 1], sensed[j, 2]
        dtp_cmd[j, 0], dtp_cmd[j, 1] = _dtp_command(sx, sy, sth, dtp_height_um[j], nbdx, nbdy, nl,
                                                    nw, standoff_um)
        if use_stp[j]:
            stp_cmd[j, 0], stp_cmd[j, 1] = _stp_command(sx, sy, sth, stp_height_um[j], nl, nw,
                                                        standoff_um)
    return dtp_cmd, stp_cmd


@numba.njit(cache=True)
def place_batch(sensed, true_pose, dtp_height_um, stp_height_um, use_stp, nominal, true_geom,
                dtp_error_um, stp_error_um, standoff_um):
    """Probe commands from the sensed poses and the real starts after placement error
    and back-off, for ``N`` pushes.

    :param sensed: sensed poses (N, 3); ``true_pose``: true poses (N, 3).
    :param dtp_height_um: the DTP top tip's height above the sensed centre (N,);
        ``stp_height_um`` the STP's (N,); ``use_stp`` (N,) bool.
    :param nominal: the controller's model ``(d4, β, length, width)``.
    :param true_geom: each episode's true ``(d4, β, length, width)``, shape (N, 4).
    :param dtp_error_um: the DTP's placement error (N, 2); ``stp_error_um`` the STP's.
    :returns: ``(dtp_command (N, 2), dtp_top (N, 2), stp_command (N, 2), stp (N, 2),
        backoff (N, 2))``; the STP rows are NaN without STP.
    """
    n = sensed.shape[0]
    dtp_cmd = np.empty((n, 2))
    dtp_top = np.empty((n, 2))
    stp_cmd = np.full((n, 2), np.nan)
    stp = np.full((n, 2), np.nan)
    backoff = np.zeros((n, 2))
    nd4, nbeta, nl, nw = nominal[0], nominal[1], nominal[2], nominal[3]
    nbdx, nbdy = nd4 * math.sin(nbeta), -nd4 * math.cos(nbeta)
    pts = np.empty((2, 2))
    for j in range(n):
        sx, sy, sth = sensed[j, 0], sensed[j, 1], sensed[j, 2]
        top_x, top_y = _dtp_command(sx, sy, sth, dtp_height_um[j], nbdx, nbdy, nl, nw, standoff_um)
        dtp_cmd[j, 0], dtp_cmd[j, 1] = top_x, top_y
        tx, ty, tth = true_pose[j, 0], true_pose[j, 1], true_pose[j, 2]
        d4, beta, length, width = true_geom[j, 0], true_geom[j, 1], true_geom[j, 2], true_geom[j, 3]
        ax, ay = top_x + dtp_error_um[j, 0], top_y + dtp_error_um[j, 1]
        pts[0, 0], pts[0, 1] = ax, ay
        pts[1, 0], pts[1, 1] = ax + d4 * math.sin(beta), ay + -d4 * math.cos(beta)
        shift = back_off(tx, ty, tth, pts, 2, length, width, 1.0)
        dtp_top[j, 0], dtp_top[j, 1] = ax + shift, ay + 0.0
        backoff[j, 0] = shift
        if use_stp[j]:
            stp_x, stp_y = _stp_command(sx, sy, sth, stp_height_um[j], nl, nw, standoff_um)
            stp_cmd[j, 0], stp_cmd[j, 1] = stp_x, stp_y
            bx, by = stp_x + stp_error_um[j, 0], stp_y + stp_error_um[j, 1]
            pts[0, 0], pts[0, 1] = bx, by
            shift = back_off(tx, ty, tth, pts, 1, length, width, -1.0)
            stp[j, 0], stp[j, 1] = bx - shift, by - 0.0
            backoff[j, 1] = shift
    return dtp_cmd, dtp_top, stp_cmd, stp, backoff
