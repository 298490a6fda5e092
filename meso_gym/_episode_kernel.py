"""Compiled arithmetic of the batched env step (:class:`meso_gym.envs.batched.EpisodeArrays`),
one sub-env at a time: before its pushes (:func:`before_pushes`: the travel, the
placement, the tips), after them (:func:`after_pushes`) and for new episodes
(:func:`initial_arrays`).

:func:`after_pushes` is :func:`~meso_gym.envs.peg_in_hole.outcome_arrays` (rewards,
ends, the observation's positions and pushes left) and the state's update (sensed pose,
episode time, pushes, jams) written element by element with the same floating point
operations in the same order, so it gives the same bits (``tests/test_batched_step.py``
checks each function against the numpy forms it replaces and against single envs). The
goal distances (``math.hypot``) and the observation's ``cos 2θ``, ``sin 2θ`` stay with
the caller, as the scalar functions compute them. Lengths in µm, angles in rad, times in s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from meso_gym._batch import ARRANGEMENT_DTP, ARRANGEMENT_DTP_STP, tips_batch
from meso_gym._placement import place_batch


@numba.njit(cache=True, inline="always")
def _wrap_pi(theta_rad):
    """:func:`meso_gym.task.wrap_angle_pi`."""
    value = np.fmod(theta_rad, math.pi)  # exact, as math.fmod
    if value < 0.0:
        value += math.pi
    return 0.0 if value >= math.pi else value


@numba.njit(cache=True, inline="always")
def _angle_error(theta_rad, goal_rad):
    """:func:`meso_gym.task.angle_error_pi_rad`."""
    d = _wrap_pi(theta_rad - goal_rad)
    return min(d, math.pi - d)


@numba.njit(cache=True)
def after_pushes(true0, true1, dist0_um, dist1_um, unit_sensing, sensing_scale, duration_s,
                 push_overhead_s, elapsed0_s, pushes0, jams0, jammed, goal, fov, obs_scale_um,
                 obs_limit, rewards, max_pushes):
    """The outcomes of ``M`` pushes that took the parts from ``true0`` to ``true1`` (N, 3).

    :param dist0_um: goal distances of ``true0`` (``meso_gym.task.goal_distances_um``).
    :param dist1_um: goal distances of ``true1``.
    :param unit_sensing: the next sensing error's draws in [-1, 1], shape (M, 3), and
        ``sensing_scale`` their scales (µm, µm, rad).
    :param duration_s: time pushed; ``push_overhead_s`` added per push.
    :param goal: ``(x, y, θ, position tolerance µm, angle tolerance rad)``.
    :param fov: ``(x_low, x_high, y_low, y_high)`` of the field of view (µm).
    :param obs_scale_um: the observation's position scales, ``obs_limit`` its clip.
    :param rewards: ``(progress_position_um, progress_angle_rad, push_cost,
        time_cost_per_s, success_reward, failure_reward)``.
    :returns: ``(sensed (M, 3), push_time_s, elapsed_s, pushes, jams, reward, success,
        in_view, terminated, truncated, observations (M, 5) float32 with columns 2 and 3
        left 0)``.
    """
    m = true1.shape[0]
    sensed = np.empty((m, 3))
    push_time = np.empty(m)
    elapsed1 = np.empty(m)
    pushes1 = np.empty(m, np.int64)
    jams1 = np.empty(m, np.int64)
    reward = np.empty(m)
    success = np.empty(m, np.bool_)
    view = np.empty(m, np.bool_)
    terminated = np.empty(m, np.bool_)
    truncated = np.empty(m, np.bool_)
    obs = np.zeros((m, 5), np.float32)
    ppu, par, push_cost, time_cost, success_reward, failure_reward = rewards
    for j in range(m):
        for k in range(3):
            sensed[j, k] = true1[j, k] + sensing_scale[k] * unit_sensing[j, k]
        sensed[j, 2] = _wrap_pi(sensed[j, 2])
        push_time[j] = duration_s[j] + push_overhead_s
        elapsed1[j] = elapsed0_s[j] + push_time[j]
        pushes1[j] = pushes0[j] + 1
        jams1[j] = jams0[j] + (1 if jammed[j] else 0)
        angle0 = _angle_error(true0[j, 2], goal[2])
        angle1 = _angle_error(true1[j, 2], goal[2])
        ok = dist1_um[j] <= goal[3] and angle1 <= goal[4]
        seen = fov[0] <= true1[j, 0] <= fov[1] and fov[2] <= true1[j, 1] <= fov[3]
        old_potential = -(dist0_um[j] / ppu + angle0 / par)
        new_potential = -(dist1_um[j] / ppu + angle1 / par)
        value = new_potential - old_potential - push_cost - time_cost * (elapsed1[j] - elapsed0_s[j])
        if ok:
            value = value + success_reward
        elif not seen:
            value = value + failure_reward
        reward[j] = value
        success[j] = ok
        view[j] = seen
        terminated[j] = ok or not seen
        truncated[j] = pushes1[j] >= max_pushes
        obs[j, 0] = min(max(sensed[j, 0] / obs_scale_um[0], -obs_limit), obs_limit)
        obs[j, 1] = min(max(sensed[j, 1] / obs_scale_um[1], -obs_limit), obs_limit)
        obs[j, 4] = max(max_pushes - pushes1[j], 0) / max_pushes
    return (sensed, push_time, elapsed1, pushes1, jams1, reward, success, view, terminated,
            truncated, obs)


@numba.njit(cache=True)
def initial_arrays(unit_params, pose_u, unit_sensing, param_low, param_high, init_low, init_span,
                   sensing_scale, fov, goal_theta_rad, obs_scale_um, obs_limit):
    """New episodes from their draws: :meth:`~meso_gym.uncertainty.UncertaintySet.sample_params`'
    values, :func:`~meso_gym.envs.peg_in_hole.initial`'s pose and sensed pose, and what
    the first observation and info read of them.

    :param unit_params: the parameters' draws in [-1, 1], shape (M, P); ``param_low``,
        ``param_high`` (P,) their bounds (a field the set does not vary is the caller's).
    :param pose_u: the pose's draws in [0, 1], shape (M, 3), over the box ``init_low`` +
        ``init_span`` ``(x µm, y µm, θ rad)``.
    :param unit_sensing: the sensing error's draws in [-1, 1], shape (M, 3), and
        ``sensing_scale`` their scales (µm, µm, rad).
    :returns: ``(parameter values (M, P), true poses (M, 3), sensed poses (M, 3), in view
        (M,), angle errors (M,) rad, observations (M, 5) float32 with columns 2 and 3
        left 0)``.
    """
    m, n_params = unit_params.shape
    values = np.empty((m, n_params))
    true = np.empty((m, 3))
    sensed = np.empty((m, 3))
    view = np.empty(m, np.bool_)
    angle = np.empty(m)
    obs = np.zeros((m, 5), np.float32)
    for j in range(m):
        for k in range(n_params):
            u = 0.5 * (unit_params[j, k] + 1.0)  # in [0, 1]
            values[j, k] = param_low[k] + u * (param_high[k] - param_low[k])
        for k in range(3):
            true[j, k] = init_low[k] + pose_u[j, k] * init_span[k]
            sensed[j, k] = true[j, k] + sensing_scale[k] * unit_sensing[j, k]
        sensed[j, 2] = _wrap_pi(sensed[j, 2])
        view[j] = fov[0] <= true[j, 0] <= fov[1] and fov[2] <= true[j, 1] <= fov[3]
        angle[j] = _angle_error(true[j, 2], goal_theta_rad)
        obs[j, 0] = min(max(sensed[j, 0] / obs_scale_um[0], -obs_limit), obs_limit)
        obs[j, 1] = min(max(sensed[j, 1] / obs_scale_um[1], -obs_limit), obs_limit)
        obs[j, 4] = 1.0
    return values, true, sensed, view, angle, obs


@numba.njit(cache=True)
def before_pushes(speed_index, push_um, unit, speeds_um_s, actuation_um, stop_latency_s, sensed,
                  true_pose, dtp_height_um, stp_height_um, use_stp, nominal, true_geom, standoff_um,
                  bottom_offsets_um):
    """What the pushes start from: each push's probe speed, travel (the command plus the
    stopping overshoot, :meth:`~meso_gym.uncertainty.UncertaintySet.stop_overshoots_um`)
    and duration, the probes' placement (:func:`meso_gym._placement.place_batch` with
    the actuation errors ``actuation_um × unit[:, :4]``) and the tips of a push along −x
    (:func:`meso_gym._batch.tips_batch`, as :func:`meso_gym.simulator.simulate_pushes_rows`
    builds them).

    :param unit: each push's draws in [-1, 1], shape (M, 8) (``push_unit_draws``).
    :param bottom_offsets_um: the DTP bottom tips' offsets, ``_param_row``'s last two.
    :returns: ``(speeds, travel, duration, dtp_command, dtp_top, stp_command, stp,
        backoff, tips, present, velocity)``.
    """
    m = speed_index.shape[0]
    speeds = np.empty(m)
    travel = np.empty(m)
    duration = np.empty(m)
    dtp_error = np.empty((m, 2))
    stp_error = np.empty((m, 2))
    codes = np.empty(m, np.int64)
    velocity = np.empty((m, 2))
    for j in range(m):
        speed = speeds_um_s[speed_index[j]]
        speeds[j] = speed
        travel[j] = push_um[j] + 0.5 * (unit[j, 4] + 1.0) * speed * stop_latency_s
        duration[j] = travel[j] / speed
        for k in range(2):
            dtp_error[j, k] = actuation_um * unit[j, k]
            stp_error[j, k] = actuation_um * unit[j, 2 + k]
        codes[j] = ARRANGEMENT_DTP_STP if use_stp[j] else ARRANGEMENT_DTP
        velocity[j, 0] = -speed  # along (-1, 0): simulate_pushes' speed * d / |d|, exactly
        velocity[j, 1] = 0.0
    dtp_cmd, dtp_top, stp_cmd, stp, backoff = place_batch(
        sensed, true_pose, dtp_height_um, stp_height_um, use_stp, nominal, true_geom, dtp_error,
        stp_error, standoff_um)
    tips, present, tip_velocity = tips_batch(dtp_top, bottom_offsets_um, codes, stp, velocity)
    return (speeds, travel, duration, dtp_cmd, dtp_top, stp_cmd, stp, backoff, tips, present,
            tip_velocity)
