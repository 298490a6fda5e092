"""The env step's plain numpy form, the oracle the array step is tested against.

Each function is what the library's env step did before it had one form
(:class:`~meso_gym.envs.batched.EpisodeArrays`): :func:`transition` (one push: placement,
the simulator, the sensing of the result), :func:`transition_batch` (several, the pushes in
one batched call) and :func:`step_outcomes` / :func:`outcome_arrays` (observations,
rewards, ends and infos of steps given as states), written with numpy and the scalar
definitions of :mod:`meso_gym.task` and :mod:`meso_gym.envs.core`. :func:`reference`
makes an env step and reset through them. Lengths in µm, angles in rad, times in s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from meso_gym.envs.config import PegInHoleConfig
from meso_gym.envs.core import (
    PegInHoleState,
    PushSetup,
    _info,
    _modes_of_mask,
    _place,
    episode_over,
    jammed_last,
    place_probes,
    sense,
)
from meso_gym.envs.records import PushRecord, PushSummary
from meso_gym.physics.batch_simulator import simulate_pushes
from meso_gym.physics.simulator import PushResult, simulate_push
from meso_gym.task import (
    GOAL_POSE,
    PushCommand,
    angle_errors_pi_rad,
    encode_observations,
    goal_distances_um,
    in_views,
    successes,
    wrap_angle_pi,
)


def finish_push(config: PegInHoleConfig, state: PegInHoleState, setup: PushSetup,
                result: PushResult | PushSummary, rng: np.random.Generator) -> PegInHoleState:
    """The second half of :func:`transition`: the state after the simulated push
    ``result`` of ``setup``, with one sensing error drawn for the new observation."""
    true_pose = np.array(result.final_pose, dtype=float)
    return _finish(config, state, setup, result, true_pose, sense(config, true_pose, rng))


def _finish(config: PegInHoleConfig, state: PegInHoleState, setup: PushSetup,
            result: PushResult | PushSummary, true_pose: np.ndarray,
            sensed_pose: np.ndarray) -> PegInHoleState:
    push_time_s = result.duration_s + config.push_overhead_s
    record = PushRecord(result=result, command=setup.command, travel_um=setup.travel_um,
                        dtp_top_command_um=setup.dtp_top_command_um, dtp_top_um=setup.dtp_top_um,
                        stp_command_um=setup.stp_command_um, stp_um=setup.stp_um,
                        backoff_um=setup.backoff_um, push_time_s=push_time_s)
    return PegInHoleState(true_pose=true_pose, sensed_pose=sensed_pose,
                          params=state.params, pushes=state.pushes + 1,
                          elapsed_s=state.elapsed_s + push_time_s,
                          jams=state.jams + int(result.jammed), last_push=record)


def transition(config: PegInHoleConfig, state: PegInHoleState, command: PushCommand,
               rng: np.random.Generator) -> PegInHoleState:
    """One push: place the probes from the sensed pose, add actuation error, back off a
    probe that would land inside the true part, push by the commanded travel plus the
    stopping overshoot, then sense the result (:func:`place_probes`, the simulator,
    :func:`finish_push`).

    Draws, in order: the DTP's placement error, the STP's (always, used or not), the
    stopping overshoot, the next sensing error. It pushes whatever the state; the env
    refuses to step an ended episode (:func:`episode_over`).
    """
    setup = place_probes(config, state, command, rng)
    speed = command.speed_um_s
    kwargs = {"speed_um_s": speed, "duration_s": setup.travel_um / speed,
              "arrangement": setup.arrangement, "stp_um": setup.stp_um,
              "record_um": config.record_um}
    if config.backend == "pymunk":
        from meso_gym.backends.pymunk import simulate_push_pymunk

        result = simulate_push_pymunk(state.true_pose, state.params, setup.dtp_top_um, **kwargs)
    else:
        result = simulate_push(state.true_pose, state.params, setup.dtp_top_um,
                               step_um=config.step_um, integrator=config.integrator, **kwargs)
    return finish_push(config, state, setup, result, rng)


def transition_batch(config: PegInHoleConfig, states: Sequence[PegInHoleState],
                     commands: Sequence[PushCommand], rngs: Sequence[np.random.Generator],
                     trajectories: bool = True) -> list[PegInHoleState]:
    """:func:`transition` for several episodes of one config, their pushes simulated in
    one parallel call (:func:`~meso_gym.physics.batch_simulator.simulate_pushes`); each state is what
    :func:`transition` gives with its own generator, the same draws (each episode's in
    one call, :meth:`~meso_gym.uncertainty.UncertaintySet.push_unit_draws`). With
    ``trajectories=False`` the pushes keep no trajectory (:class:`PushSummary`)."""
    if not states:
        return []
    if config.backend != "quasi-static":  # no batched form: one push at a time
        return [transition(config, s, c, r) for s, c, r in zip(states, commands, rngs, strict=True)]
    unc = config.uncertainty
    unit = np.array([unc.push_unit_draws(rng) for rng in rngs])
    setups = _place(config, states, commands, unit)
    speeds = np.array([c.speed_um_s for c in commands])
    batch = simulate_pushes(
        np.array([s.true_pose for s in states]), [s.params for s in states],
        np.array([u.dtp_top_um for u in setups]), speed_um_s=speeds,
        duration_s=np.array([u.travel_um for u in setups]) / speeds,
        arrangement=[u.arrangement for u in setups],
        stp_um=np.array([u.stp_um if u.stp_um is not None else (math.nan, math.nan) for u in setups]),
        step_um=config.step_um, record_um=config.record_um, trajectories=trajectories,
        integrator=config.integrator,
    )
    true_poses = np.array(batch.final_poses, dtype=float)
    sensed = true_poses + unc.sensing_errors(unit[:, 5:])
    sensed[:, 2] = [wrap_angle_pi(v) for v in sensed[:, 2].tolist()]
    durations, jammed, steps = batch.duration_s.tolist(), batch.jammed.tolist(), batch.n_steps.tolist()
    max_forces = batch.max_normal_force_uN.tolist()
    out = []
    for i, (state, setup) in enumerate(zip(states, setups, strict=True)):
        if trajectories:
            result = batch.results[i]
        else:
            result = PushSummary(final_pose=batch.final_poses[i], duration_s=durations[i],
                                 jammed=jammed[i], modes_seen=_modes_of_mask(int(batch.modes_seen_mask[i])),
                                 n_steps=steps[i], max_normal_force_uN=max_forces[i])
        out.append(_finish(config, state, setup, result, true_poses[i], sensed[i]))
    return out


def step_outcomes(config: PegInHoleConfig, states: Sequence[PegInHoleState],
                  next_states: Sequence[PegInHoleState]):
    """What :func:`observation`, :func:`reward`, :func:`terminal`, :func:`truncated` and
    :func:`step_info` give for the steps ``states[i] → next_states[i]``, computed for all
    at once (:func:`~meso_gym.task.successes` and the other batched tests of
    :mod:`meso_gym.task`, the same bits as the scalar functions; tested).

    :returns: ``(observations (N, 5) float32, rewards, terminated, truncated, infos)``,
        the last four lists of Python floats, bools and dicts.
    """
    obs, value, success, view, truncated_, failed = outcome_arrays(
        config, np.array([s.true_pose for s in states]), np.array([s.true_pose for s in next_states]),
        np.array([s.elapsed_s for s in states]), np.array([s.elapsed_s for s in next_states]),
        np.array([s.pushes for s in next_states]), np.array([s.sensed_pose for s in next_states]),
        np.array([jammed_last(s) for s in next_states], dtype=np.bool_))
    success_list, view_list, failed_list = success.tolist(), view.tolist(), failed.tolist()
    infos = [_info(config, s, ok, seen, jam) for s, ok, seen, jam
             in zip(next_states, success_list, view_list, failed_list, strict=True)]
    terminated = [ok or not seen or jam for ok, seen, jam in zip(success_list, view_list, failed_list,
                                                                 strict=True)]
    return obs, value.tolist(), terminated, truncated_.tolist(), infos


def outcome_arrays(config: PegInHoleConfig, old_poses: np.ndarray, new_poses: np.ndarray,
                   old_elapsed_s: np.ndarray, new_elapsed_s: np.ndarray, pushes: np.ndarray,
                   sensed_poses: np.ndarray, jammed: np.ndarray):
    """:func:`step_outcomes` of steps given as arrays: true poses before and after
    ``(x µm, y µm, θ rad)`` (N, 3), episode times before and after (s) (N,), pushes done
    after (N,), the sensed poses after (N, 3) and whether each push jammed (N,).

    :returns: ``(observations (N, 5) float32, rewards (N,), success (N,), in view (N,),
        truncated (N,), jam failures (N,))``; a jam failure (``jam="fail"``) is never a
        success.
    """
    dist = goal_distances_um(new_poses)
    angle = angle_errors_pi_rad(new_poses[:, 2], GOAL_POSE[2])
    failed = jammed & (config.jam == "fail")
    success, view = successes(new_poses, dist, angle) & ~failed, in_views(new_poses)
    old_potential = -(goal_distances_um(old_poses) / config.progress_position_um
                      + angle_errors_pi_rad(old_poses[:, 2], GOAL_POSE[2]) / config.progress_angle_rad)
    new_potential = -(dist / config.progress_position_um + angle / config.progress_angle_rad)
    push_time_s = new_elapsed_s - old_elapsed_s
    value = new_potential - old_potential - config.push_cost - config.time_cost_per_s * push_time_s
    value = np.where(success, value + config.success_reward,
                     np.where(view & ~failed, value, value + config.failure_reward))
    if config.jam == "penalty":
        value = np.where(jammed, value - config.jam_penalty, value)
    obs = encode_observations(sensed_poses, np.maximum(config.max_pushes - pushes, 0) / config.max_pushes)
    return obs, value, success, view, pushes >= config.max_pushes, failed


# ---- an env stepped through the oracle --------------------------------------------------
def reference(env):
    """``env`` (a ``PegInHoleEnv``, wrapped or not) made to step and reset through the
    state functions (:func:`~meso_gym.envs.core.initial`, :func:`transition`,
    :func:`step_outcomes`) instead of its own one-row ``EpisodeArrays``: what the array
    step is compared with. Returns ``env``."""
    base = env.unwrapped
    base._step_command = lambda command: _oracle_step(base, command)
    base.reset = lambda *, seed=None, options=None: _oracle_reset(base, seed, options)
    return env


def _oracle_reset(base, seed, options):
    import gymnasium as gym

    from meso_gym.envs.core import initial, observation, step_info
    from meso_gym.envs.peg_in_hole import parse_reset_options

    pose, params = parse_reset_options(options, base.config.uncertainty)
    gym.Env.reset(base, seed=seed)
    base.state = initial(base.config, base.np_random, pose=pose, params=params)
    return observation(base.config, base.state), step_info(base.config, base.state)


def _oracle_step(base, command: PushCommand):
    import gymnasium as gym

    state = base.state
    if state is None:
        raise gym.error.ResetNeeded("call reset() before step()")
    ended = episode_over(base.config, state)
    if ended is not None:
        raise gym.error.ResetNeeded(f"the episode has ended ({ended} after {state.pushes} "
                                    "pushes); call reset() before step()")
    next_state = transition(base.config, state, command, base.np_random)
    base.state = next_state
    obs, rewards, terminated, truncated_, infos = step_outcomes(base.config, (state,), (next_state,))
    return obs[0], rewards[0], terminated[0], truncated_[0], infos[0]
