"""Compiled arithmetic of the batched env step (:class:`meso_gym.envs.batched.EpisodeArrays`),
one sub-env at a time: before its pushes (:func:`before_pushes`: the travel, the
placement, the tips), after them (:func:`after_pushes`) and for new episodes
(:func:`initial_arrays`); :func:`push_step` (and :func:`push_step_parallel`) runs a whole
step in one call: those, the pushes, the goal distances and the observation's
``cos 2θ``, ``sin 2θ``, writing the sub-envs' state arrays in place.

:func:`after_pushes` is :func:`~meso_gym.envs.core.outcome_arrays` (rewards,
ends, the observation's positions and pushes left) and the state's update (sensed pose,
episode time, pushes, jams) written element by element with the same floating point
operations in the same order, so it gives the same bits (``tests/test_batched_step.py``
checks each function against the numpy forms it replaces and against single envs). The
goal distances are :func:`python_hypot`, CPython's ``math.hypot`` with the same
operations; ``math.cos``/``sin`` call the C library as Python's do. Lengths in µm,
angles in rad, times in s.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from meso_gym.physics.batch import (
    ARRANGEMENT_DTP,
    ARRANGEMENT_DTP_STP,
    _batch_arrays,
    longest_first,
    push_batch_serial,
    take_pushes,
    tips_batch,
)
from meso_gym.physics.fixed_step import STATUS_BAD_START, STATUS_JAMMED
from meso_gym.physics.model import E_THETA_UNIT_UM2
from meso_gym.physics.placement import place_batch

JAM_FREE, JAM_PENALTY, JAM_FAIL = 0, 1, 2
"""The codes of the env's ``jam`` modes (:data:`meso_gym.task.JAM_MODES`, in its order)."""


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
                 obs_limit, rewards, max_pushes, jam_mode):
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
        time_cost_per_s, success_reward, failure_reward, jam_penalty)``.
    :param jam_mode: :data:`JAM_FREE`, :data:`JAM_PENALTY` (a jammed push costs
        ``jam_penalty``) or :data:`JAM_FAIL` (a jammed push ends the episode as a
        failure: never a success, ``failure_reward`` added once).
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
    ppu, par, push_cost, time_cost, success_reward, failure_reward, jam_penalty = rewards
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
        failed = jam_mode == JAM_FAIL and jammed[j]
        ok = dist1_um[j] <= goal[3] and angle1 <= goal[4] and not failed
        seen = fov[0] <= true1[j, 0] <= fov[1] and fov[2] <= true1[j, 1] <= fov[3]
        old_potential = -(dist0_um[j] / ppu + angle0 / par)
        new_potential = -(dist1_um[j] / ppu + angle1 / par)
        value = new_potential - old_potential - push_cost - time_cost * (elapsed1[j] - elapsed0_s[j])
        if ok:
            value = value + success_reward
        elif failed or not seen:
            value = value + failure_reward
        if jam_mode == JAM_PENALTY and jammed[j]:
            value = value - jam_penalty
        reward[j] = value
        success[j] = ok
        view[j] = seen
        terminated[j] = ok or not seen or failed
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
    values, :func:`~meso_gym.envs.core.initial`'s pose and sensed pose, and what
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
    and duration, the probes' placement (:func:`meso_gym.physics.placement.place_batch` with
    the actuation errors ``actuation_um × unit[:, :4]``) and the tips of a push along −x
    (:func:`meso_gym.physics.batch.tips_batch`, as :func:`meso_gym.physics.batch_simulator.simulate_pushes`
    builds them).

    :param unit: each push's draws in [-1, 1], shape (M, 8) (``push_unit_draws``).
    :param bottom_offsets_um: the DTP bottom tips' offsets, ``param_row``'s last two.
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


_T27 = 134217729.0  # 2**27 + 1, the Veltkamp–Dekker splitting factor


@numba.njit(cache=True, inline="always")
def _split(x):
    t = x * _T27
    hi = t - (t - x)
    return hi, x - hi


@numba.njit(cache=True)
def python_hypot(x, y):
    """``math.hypot(x, y)`` of CPython 3.11 (its ``vector_norm`` of two values: lossless
    scaling, Veltkamp–Dekker squaring, compensated sums and a differential correction of
    the square root), with the same operations, so the same bits (tested against
    ``math.hypot``); the C library's ``hypot``, what numba's ``math.hypot`` calls, may
    differ by an ulp."""
    x = abs(x)
    y = abs(y)
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if math.isnan(x) or math.isnan(y):
        return math.nan
    top = max(x, y)
    if top == 0.0:
        return top
    max_e = math.frexp(top)[1]
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    if max_e < -1023:  # ldexp(1.0, -max_e) would overflow: divide by the largest instead
        for v in (x, y):
            v = v / top
            v = v * v
            old = csum
            csum += v
            frac1 += (old - csum) + v
        return top * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -max_e)
    for v in (x, y):
        hi, lo = _split(v * scale)
        v = hi * hi
        old = csum
        csum += v
        frac1 += (old - csum) + v
        v = 2.0 * hi * lo
        old = csum
        csum += v
        frac2 += (old - csum) + v
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    hi, lo = _split(h)
    v = -hi * hi
    old = csum
    csum += v
    frac1 += (old - csum) + v
    v = -2.0 * hi * lo
    old = csum
    csum += v
    frac2 += (old - csum) + v
    v = -lo * lo
    old = csum
    csum += v
    frac3 += (old - csum) + v
    v = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + v / (2.0 * h)) / scale


# The columns of push_step's record tables (what a sub-env's state is built from).
TRUE, SENSED, FINAL, TRAVEL, DTP_COMMAND, DTP_TOP, STP_COMMAND, STP, BACKOFF = 0, 3, 6, 9, 10, 12, 14, 16, 18
DURATION, PUSH_TIME, ELAPSED, MAX_FORCE, N_FLOATS = 20, 21, 22, 23, 24
"""Float columns: the true and sensed poses after the push, the kernel's final pose (3
each), the travel, the DTP's commanded and real top tip, the STP's commanded and real tip
(NaN without STP), the back-offs (2 each), the time pushed, the push's time, the episode
time, the push's largest tip normal force divided by ``e_x`` (µm/s, the kernel's)."""
PUSHES, JAMS, MODES_SEEN, N_STEPS, N_INTS = 0, 1, 2, 3, 4
"""Integer columns: the episode's pushes and jams, the push's modes-seen mask and steps."""
SUCCESS, IN_VIEW, TERMINATED, TRUNCATED, JAMMED, N_FLAGS = 0, 1, 2, 3, 4, 5
"""Boolean columns."""
STEP_OK, STEP_NOT_FINITE, STEP_BAD_START = 0, 1, 2
""":func:`push_step`'s codes: done, a pose not finite, a tip starting inside the part."""


@numba.njit(cache=True)
def _step_start(idx, commands, draws, uniform, state, episode, setup):
    """:func:`push_step` before the pushes: the draws mapped to [-1, 1], the stepped
    sub-envs' rows gathered, their poses checked finite, :func:`before_pushes`."""
    unit = -1.0 + 2.0 * draws if uniform else draws
    true_pose, sensed_pose, elapsed_s, pushes, jams, _ = state
    param_rows, geometry = episode
    speed_index, push_um, dtp_height_um, stp_height_um, use_stp = commands
    speeds_um_s, actuation_um, stop_latency_s, nominal, standoff_um = setup[:5]
    m = idx.shape[0]
    true0 = np.empty((m, 3))
    sensed0 = np.empty((m, 3))
    geom = np.empty((m, 4))
    bottom = np.empty((m, 2))
    rows = np.empty((4, m))  # μ, e_x/e_θ, L/2, W/2
    elapsed0 = np.empty(m)
    pushes0 = np.empty(m, np.int64)
    jams0 = np.empty(m, np.int64)
    finite = True
    for j in range(m):
        i = idx[j]
        for k in range(3):
            true0[j, k] = true_pose[i, k]
            sensed0[j, k] = sensed_pose[i, k]
            finite = finite and math.isfinite(true0[j, k])
        for k in range(4):
            geom[j, k] = geometry[i, k]
            rows[k, j] = param_rows[i, k]
        bottom[j, 0], bottom[j, 1] = param_rows[i, 4], param_rows[i, 5]
        elapsed0[j] = elapsed_s[i]
        pushes0[j] = pushes[i]
        jams0[j] = jams[i]
    placed = before_pushes(speed_index, push_um, unit, speeds_um_s, actuation_um, stop_latency_s,
                           sensed0, true0, dtp_height_um, stp_height_um, use_stp, nominal, geom,
                           standoff_um, bottom)
    return finite, unit, true0, rows, elapsed0, pushes0, jams0, placed


@numba.njit(cache=True)
def _refused(code, m):
    """:func:`push_step`'s outputs for a step it refused (``code``): nothing computed."""
    return (code, np.zeros((m, 5), np.float32), np.zeros(m), np.zeros((m, N_FLAGS), np.bool_),
            np.zeros((m, N_FLOATS)), np.zeros((m, N_INTS), np.int64), np.zeros((m, 3)), np.zeros((m, 3)),
            np.zeros((m, 2)))


@numba.njit(cache=True, inline="always")
def _store_poses(obs, j, true_pose, sensed_pose, i, true, sensed):
    """Row ``j``'s observation ``cos 2θ``, ``sin 2θ`` of its sensed θ (as
    ``encode_observation`` has them), and sub-env ``i``'s true and sensed poses from row
    ``j`` of ``true`` and ``sensed``."""
    double = 2.0 * sensed[j, 2]
    obs[j, 2] = math.cos(double)
    obs[j, 3] = math.sin(double)
    for k in range(3):
        true_pose[i, k] = true[j, k]
        sensed_pose[i, k] = sensed[j, k]


@numba.njit(cache=True)
def _step_finish(idx, unit, state, outcome, true0, elapsed0, pushes0, jams0, placed, pushed):
    """:func:`push_step` after the pushes (``pushed``, the batch kernel's outputs)."""
    true_pose, sensed_pose, elapsed_s, pushes, jams, ended = state
    (sensing_scale, push_overhead_s, goal, fov, obs_scale_um, obs_limit, rewards, max_pushes,
     jam_mode) = outcome
    travel, (dtp_cmd, dtp_top, stp_cmd, stp, backoff) = placed[1], placed[3:8]
    final, status, duration, n_steps, seen = pushed[0], pushed[1], pushed[2], pushed[3], pushed[5]
    max_force = pushed[14]
    m = idx.shape[0]
    flags = np.zeros((m, N_FLAGS), np.bool_)
    floats = np.empty((m, N_FLOATS))
    ints = np.empty((m, N_INTS), np.int64)
    jammed = np.empty(m, np.bool_)
    dist0 = np.empty(m)
    dist1 = np.empty(m)
    for j in range(m):
        if status[j] == STATUS_BAD_START:
            return _refused(STEP_BAD_START, m)
        jammed[j] = status[j] == STATUS_JAMMED
        dist0[j] = python_hypot(true0[j, 0] - goal[0], true0[j, 1] - goal[1])
        dist1[j] = python_hypot(final[j, 0] - goal[0], final[j, 1] - goal[1])
    (sensed1, push_time, elapsed1, pushes1, jams1, reward, success, view, terminated, truncated,
     obs) = after_pushes(true0, final, dist0, dist1, np.ascontiguousarray(unit[:, 5:]), sensing_scale,
                         duration, push_overhead_s, elapsed0, pushes0, jams0, jammed, goal, fov,
                         obs_scale_um, obs_limit, rewards, max_pushes, jam_mode)
    for j in range(m):
        i = idx[j]
        _store_poses(obs, j, true_pose, sensed_pose, i, final, sensed1)
        for k in range(3):
            floats[j, TRUE + k] = final[j, k]
            floats[j, SENSED + k] = sensed1[j, k]
            floats[j, FINAL + k] = final[j, k]
        elapsed_s[i] = elapsed1[j]
        pushes[i] = pushes1[j]
        jams[i] = jams1[j]
        ended[i] = terminated[j] or truncated[j]
        floats[j, TRAVEL] = travel[j]
        for k in range(2):
            floats[j, DTP_COMMAND + k] = dtp_cmd[j, k]
            floats[j, DTP_TOP + k] = dtp_top[j, k]
            floats[j, STP_COMMAND + k] = stp_cmd[j, k]
            floats[j, STP + k] = stp[j, k]
            floats[j, BACKOFF + k] = backoff[j, k]
        floats[j, DURATION] = duration[j]
        floats[j, PUSH_TIME] = push_time[j]
        floats[j, ELAPSED] = elapsed1[j]
        floats[j, MAX_FORCE] = max_force[j]
        ints[j, PUSHES] = pushes1[j]
        ints[j, JAMS] = jams1[j]
        ints[j, MODES_SEEN] = seen[j]
        ints[j, N_STEPS] = n_steps[j]
        flags[j, SUCCESS] = success[j]
        flags[j, IN_VIEW] = view[j]
        flags[j, TERMINATED] = terminated[j]
        flags[j, TRUNCATED] = truncated[j]
        flags[j, JAMMED] = jammed[j]
    info_true, info_sensed, info_backoff = final.copy(), sensed1.copy(), backoff.copy()
    return STEP_OK, obs, reward, flags, floats, ints, info_true, info_sensed, info_backoff


@numba.njit(cache=True)
def push_step(idx, commands, draws, uniform, state, episode, setup, outcome):
    """One push in each sub-env ``idx[j]`` with command row ``j``, in one call:
    :func:`before_pushes`, the pushes (:func:`~meso_gym.physics.batch.push_batch_serial`; see
    :func:`push_step_parallel`), the goal distances (:func:`python_hypot`),
    :func:`after_pushes` and the observation's ``cos 2θ``, ``sin 2θ``; then the
    sub-envs' rows of the ``state`` arrays are updated in place. Nothing is written
    when the code is not :data:`STEP_OK`.

    :param idx: the stepped sub-envs (M,).
    :param commands: ``(speed_index, push_um, dtp_height_um, stp_height_um, use_stp)``,
        :class:`~meso_gym.task.PushCommands`' arrays (M,).
    :param draws: each push's draws in [-1, 1], shape (M, 8) (``push_unit_draws``), or
        with ``uniform`` doubles ``u`` in [0, 1) that ``-1 + 2 u`` maps there
        (``UncertaintySet.unit_draws_rows``' operations).
    :param state: ``(true_pose (N, 3), sensed_pose (N, 3), elapsed_s, pushes, jams,
        ended)``, indexed by sub-env.
    :param episode: ``(param_rows (N, 6), geometry (N, 4))``: each sub-env's
        ``batch_simulator.param_row`` and ``(d4, β, L, W)``.
    :param setup: ``(speeds_um_s, actuation_um, stop_latency_s, nominal geometry,
        standoff_um, step_um, record_um, solver, integrator)``.
    :param outcome: :func:`after_pushes`' ``(sensing_scale, push_overhead_s, goal, fov,
        obs_scale_um, obs_limit, rewards, max_pushes, jam_mode)``.
    :returns: ``(code, observations (M, 5) float32, rewards (M,), flags (M, N_FLAGS),
        floats (M, N_FLOATS), ints (M, N_INTS), and for the infos copies of the true and
        sensed poses (M, 3) and the back-offs (M, 2))``, the tables' columns named above.
    """
    finite, unit, true0, rows, elapsed0, pushes0, jams0, placed = _step_start(
        idx, commands, draws, uniform, state, episode, setup)
    m = idx.shape[0]
    if not finite:
        return _refused(STEP_NOT_FINITE, m)
    step_um, record_um, solver, integrator = setup[5:]
    tips, present, velocity, duration = placed[8], placed[9], placed[10], placed[2]
    pushed = push_batch_serial(true0, tips, present, velocity, duration, step_um, record_um, rows[0],
                               rows[1], rows[2], rows[3], solver, np.zeros(m + 1, np.int64), integrator)
    return _step_finish(idx, unit, state, outcome, true0, elapsed0, pushes0, jams0, placed, pushed)


@numba.njit(cache=True, parallel=True)
def push_step_parallel(idx, commands, draws, uniform, state, episode, setup, outcome):
    """:func:`push_step` with the pushes on all cores (:func:`~meso_gym.physics.batch.push_batch`'s
    loop and schedule: a cached function may not call a parallel one)."""
    finite, unit, true0, rows, elapsed0, pushes0, jams0, placed = _step_start(
        idx, commands, draws, uniform, state, episode, setup)
    m = idx.shape[0]
    if not finite:
        return _refused(STEP_NOT_FINITE, m)
    step_um, record_um, solver, integrator = setup[5:]
    tips, present, velocity, duration = placed[8], placed[9], placed[10], placed[2]
    no_records = np.zeros(m + 1, np.int64)
    pushed = _batch_arrays(m, 0)
    mu, inv_rho2, half_l, half_w = rows[0], rows[1], rows[2], rows[3]
    order = longest_first(true0, tips, present, velocity, duration, half_l, half_w)
    taken = np.zeros(1, np.int64)
    for _ in numba.prange(m):  # a thread's first turn takes pushes until none is left
        take_pushes(taken, order, pushed, true0, tips, present, velocity, duration, step_um,
                    record_um, mu, inv_rho2, half_l, half_w, solver, no_records, integrator)
    return _step_finish(idx, unit, state, outcome, true0, elapsed0, pushes0, jams0, placed, pushed)


@numba.njit(cache=True)
def new_episodes(idx, draws, uniform, bounded, nominal_values, param_low, param_high, init_low,
                 init_span, state, episode, sensing_scale, fov, goal, obs_scale_um, obs_limit):
    """New episodes in the sub-envs ``idx[j]``, in one call: :func:`initial_arrays` of
    each row's draws, the fields a set does not vary at their nominal values, the success
    test (:func:`python_hypot`, ``meso_gym.task.successes``' operations), the
    observation's ``cos 2θ``, ``sin 2θ``, and the sub-envs' rows of the ``state`` and
    ``episode`` arrays written in place (pushes, time and jams 0; each episode's
    ``batch_simulator.param_row`` and geometry from its parameters, with ``param_row``'s
    operations).

    :param draws: each episode's draws (M, P + 6): the parameters' (P), the pose's (3,
        in [0, 1]) and the sensing error's (3); the first and last groups are in [-1, 1],
        or with ``uniform`` doubles ``u`` in [0, 1) that ``-1 + 2 u`` maps there
        (``UncertaintySet.unit_draws_rows``' operations).
    :param bounded: which parameters the set varies (P,) bool; ``nominal_values`` (P,)
        the others' values, ``param_low``, ``param_high`` (P,) the bounds.
    :param state: :func:`push_step`'s ``(true_pose, sensed_pose, elapsed_s, pushes, jams,
        ended)``; ``episode`` its ``(param_rows, geometry)``.
    :param goal: ``(x, y, θ, position tolerance µm, angle tolerance rad)``.
    :returns: ``(parameter values (M, P), observations (M, 5) float32, poses (M, 6): the
        true then the sensed pose, success (M,), in view (M,))``.
    """
    m = idx.shape[0]
    n_params = bounded.shape[0]
    unit_params = np.empty((m, n_params))
    pose_u = np.empty((m, 3))
    unit_sensing = np.empty((m, 3))
    for j in range(m):
        for k in range(n_params):
            d = draws[j, k]
            unit_params[j, k] = -1.0 + 2.0 * d if uniform else d
        for k in range(3):
            pose_u[j, k] = draws[j, n_params + k]
            d = draws[j, n_params + 3 + k]
            unit_sensing[j, k] = -1.0 + 2.0 * d if uniform else d
    values, true, sensed, view, angle, obs = initial_arrays(
        unit_params, pose_u, unit_sensing, param_low, param_high, init_low, init_span, sensing_scale,
        fov, goal[2], obs_scale_um, obs_limit)
    true_pose, sensed_pose, elapsed_s, pushes, jams, ended = state
    param_rows, geometry = episode
    poses = np.empty((m, 6))
    success = np.empty(m, np.bool_)
    for j in range(m):
        for k in range(n_params):
            if not bounded[k]:
                values[j, k] = nominal_values[k]
        mu, e_x, e_theta, beta, d4, length, width = (values[j, 0], values[j, 1], values[j, 2],
                                                      values[j, 3], values[j, 4], values[j, 5],
                                                      values[j, 6])
        dist = python_hypot(true[j, 0] - goal[0], true[j, 1] - goal[1])
        success[j] = dist <= goal[3] and angle[j] <= goal[4]
        i = idx[j]
        _store_poses(obs, j, true_pose, sensed_pose, i, true, sensed)
        for k in range(3):
            poses[j, k] = true[j, k]
            poses[j, 3 + k] = sensed[j, k]
        elapsed_s[i] = 0.0
        pushes[i] = 0
        jams[i] = 0
        ended[i] = success[j] or not view[j]
        param_rows[i, 0] = mu
        param_rows[i, 1] = e_x / (e_theta * E_THETA_UNIT_UM2)
        param_rows[i, 2] = 0.5 * length
        param_rows[i, 3] = 0.5 * width
        param_rows[i, 4] = d4 * math.sin(beta)  # model.dtp_bottom_offset_um
        param_rows[i, 5] = -d4 * math.cos(beta)
        geometry[i, 0], geometry[i, 1], geometry[i, 2], geometry[i, 3] = d4, beta, length, width
    return values, obs, poses, success, view
