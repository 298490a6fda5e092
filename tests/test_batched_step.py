"""The vector envs' array step (meso_gym.envs.batched) gives the bits of single envs:
observations, rewards, flags, every info entry (types and key order included), reset
infos, the sub-envs' states and their generators' positions; and its helpers equal the
forms they replace."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from env_oracle import reference
from lockstep import lockstep, same_start, sampled
from recording_codec import RecordingCodec
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import meso_gym  # noqa: F401
from meso_gym.action_frames import GoalFrameCodec
from meso_gym.envs import ENV_ID
from meso_gym.envs.core import PegInHoleState, params_info
from meso_gym.envs.vector import PegInHoleVecEnv, PegInHoleVectorEnv
from meso_gym.physics.batch_simulator import simulate_pushes
from meso_gym.physics.model import ModelParams
from meso_gym.task import PushCommand, PushCommands, parse_action
from meso_gym.uncertainty import load_uncertainty_set
from meso_gym.wrappers import CodecAction, FlatBoxAction, FlatBoxCodec, MultiDiscreteCodec


def _same(a, b) -> bool:
    """Equal values of equal types, arrays of equal dtype and shape (NaN equal to NaN),
    dicts with equal keys in the same order."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _same_state(a: PegInHoleState, b: PegInHoleState) -> bool:
    if not all(_same(getattr(a, f), getattr(b, f))
               for f in ("true_pose", "sensed_pose", "params", "pushes", "elapsed_s", "jams")):
        return False
    if a.true_pose.flags.writeable or a.sensed_pose.flags.writeable:
        return False
    if (a.last_push is None) != (b.last_push is None):
        return False
    if a.last_push is None:
        return True
    p, q = a.last_push, b.last_push
    fields = ("command", "travel_um", "dtp_top_command_um", "dtp_top_um", "stp_command_um", "stp_um",
              "backoff_um", "push_time_s")
    results = ("final_pose", "duration_s", "jammed", "n_steps")  # of a PushSummary or PushResult
    return (all(_same(getattr(p, f), getattr(q, f)) for f in fields)
            and all(_same(getattr(p.result, f), getattr(q.result, f)) for f in results)
            and set(p.result.modes_seen) == set(q.result.modes_seen)
            and not p.dtp_top_um.flags.writeable and not p.result.final_pose.flags.writeable)


def _untimed(info: dict) -> dict:
    """``info`` without the wall-clock time of its episode statistics."""
    if "episode" not in info:
        return info
    return {**info, "episode": {k: v for k, v in info["episode"].items() if k != "t"}}


def _inner(env):
    return env.unwrapped


@pytest.mark.parametrize("uncertainty, integrator, init, max_pushes, codec", [
    ("paper", "ode", "wide", 10, "box"),
    ("paper", "fixed", "paper", 3, "box"),
    ("4x", "ode", "wide", 4, "box"),
    ("worst", "ode", "wide", 4, "box"),
    ("2x", "ode", "wide", 5, "goal"),
])
def test_array_step_equals_single_envs_bit_for_bit(uncertainty, integrator, init, max_pushes, codec):
    uset = load_uncertainty_set("paper").as_worst_case() if uncertainty == "worst" else uncertainty
    n = 12
    kwargs = {"uncertainty": uset, "init": init, "max_pushes": max_pushes,
              "record_trajectory": False, "integrator": integrator}
    make_codec = GoalFrameCodec if codec == "goal" else FlatBoxCodec
    ours = PegInHoleVecEnv(num_envs=n, action_format=make_codec(), **kwargs)
    assert ours._episodes is not None  # the array step serves this config
    ref = VecMonitor(DummyVecEnv([lambda: reference(CodecAction(gym.make(ENV_ID, **kwargs), make_codec()))
                                  for _ in range(n)]))
    same_start(ours, ref, 3, _same)
    rng = np.random.default_rng(4)

    def actions():
        batch = rng.uniform(-1.0, 1.0, size=(n, 5)).astype(np.float32)
        batch[: n // 2, 2] = rng.uniform(-1.0, -0.5, size=n // 2)  # short pushes: longer episodes
        return batch

    ends = 0
    for step, d1, i1, i2 in lockstep(ours, ref, 25, actions, _same):
        for a, b in zip(i1, i2, strict=True):
            assert _same(_untimed(a), _untimed(b)), (step, [k for k in b if not _same(a.get(k), b[k])])
        ends += int(d1.sum())
        assert all(_same(a, b) for a, b in zip(ours.reset_infos, ref.venv.reset_infos, strict=True))
        if step % 3 == 0:  # reading the states builds them; not reading them must not matter
            for env, wrapped in zip(ours.envs, ref.venv.envs, strict=True):
                assert _same_state(env.state, _inner(wrapped).state)
                assert (env.np_random.bit_generator.state
                        == _inner(wrapped).np_random.bit_generator.state)
    assert ends >= n


def test_a_state_set_from_outside_is_read_back_before_the_next_step():
    n = 4
    kwargs = {"uncertainty": "paper", "init": "wide", "record_trajectory": False, "integrator": "ode"}
    ours = PegInHoleVecEnv(num_envs=n, **kwargs)
    ref = DummyVecEnv([lambda: reference(FlatBoxAction(gym.make(ENV_ID, **kwargs))) for _ in range(n)])
    ours.seed(8)
    ref.seed(8)
    ours.reset()
    ref.reset()
    actions = np.zeros((n, 5), dtype=np.float32)
    actions[:, 2] = -0.8
    ours.step(actions)
    ref.step(actions)
    # sub-env 1 reset with options, sub-env 2 given sub-env 3's state
    ours.env_method("reset", options={"pose": (1500.0, 100.0, 1.5)}, indices=[1])
    ref.env_method("reset", options={"pose": (1500.0, 100.0, 1.5)}, indices=[1])
    ours.set_attr("state", ours.envs[3].state, indices=[2])
    _inner(ref.envs[2]).state = _inner(ref.envs[3]).state  # set_attr would set the wrapper's
    for _, _, i1, i2 in lockstep(ours, ref, 3, lambda: actions, _same):
        assert all(_same(_untimed(a), _untimed(b)) for a, b in zip(i1, i2, strict=True))


def test_stepping_an_ended_state_set_from_outside_raises_reset_needed():
    ours = PegInHoleVecEnv(num_envs=2, record_trajectory=False)
    ours.reset()
    state = ours.envs[0].state
    done = PegInHoleState(true_pose=np.array([0.0, 0.0, 0.0]), sensed_pose=state.sensed_pose.copy(),
                          params=state.params)
    ours.set_attr("state", done, indices=[0])
    with pytest.raises(gym.error.ResetNeeded, match="terminated"):
        ours.step(np.zeros((2, 5), dtype=np.float32))
    fresh = PegInHoleVecEnv(num_envs=2, record_trajectory=False)
    with pytest.raises(gym.error.ResetNeeded):
        fresh.step(np.zeros((2, 5), dtype=np.float32))


def test_the_vector_envs_push_in_python_only_with_trajectories_renders_or_pymunk():
    for vector_env in (PegInHoleVecEnv, PegInHoleVectorEnv):
        assert vector_env(num_envs=2).compiled_pushes  # issue 26: record_trajectory=False by default
        assert vector_env(num_envs=2)._episodes is not None
        assert not vector_env(num_envs=2).config.record_trajectory
        assert not vector_env(num_envs=2, record_trajectory=True).compiled_pushes
        assert not vector_env(num_envs=2, render_mode="rgb_array").compiled_pushes
        assert not vector_env(num_envs=2, backend="pymunk").compiled_pushes


@pytest.mark.parametrize("action_format", ["box", "multidiscrete", "goal", "needs-observation"])
def test_every_action_format_takes_the_fast_path_by_default_with_single_envs_bits(action_format):
    """Issue 26: ``PegInHoleVecEnv(num_envs, action_format)`` with its defaults keeps no
    trajectory and steps through the array step in every action format (``"box"`` and
    the goal-frame codec decode as arrays, ``"multidiscrete"`` and a codec that needs the
    observation row by row), with the bits of single envs without trajectories."""
    codec = {"box": FlatBoxCodec, "multidiscrete": MultiDiscreteCodec, "goal": GoalFrameCodec,
             "needs-observation": RecordingCodec}[action_format]
    n = 6
    kwargs = {"uncertainty": "paper", "init": "wide", "max_pushes": 4}
    named = action_format in ("box", "multidiscrete")  # make_codec's names
    ours = PegInHoleVecEnv(num_envs=n, action_format=action_format if named else codec(), **kwargs)
    assert ours.compiled_pushes
    ref = VecMonitor(DummyVecEnv([lambda: reference(CodecAction(
        gym.make(ENV_ID, record_trajectory=False, **kwargs), codec())) for _ in range(n)]))
    same_start(ours, ref, 6, _same)
    ours.action_space.seed(2)
    ends = 0
    for step, d1, i1, i2 in lockstep(ours, ref, 10, sampled(ours), _same):
        for a, b in zip(i1, i2, strict=True):
            assert "trajectory" not in a
            assert _same(_untimed(a), _untimed(b)), (step, [k for k in b if not _same(a.get(k), b[k])])
        ends += int(d1.sum())
    assert ends >= n


def test_the_gymnasium_vector_env_takes_the_fast_path_by_default_with_single_envs_bits():
    """Issue 26: ``gym.make_vec``'s env with its defaults keeps no trajectory and steps
    native actions through the array step, with the bits of single envs (next-step
    autoreset)."""
    n = 4
    kwargs = {"uncertainty": "paper", "init": "wide", "max_pushes": 3}
    ours = gym.make_vec(ENV_ID, num_envs=n, **kwargs)
    assert ours.unwrapped.compiled_pushes
    singles = [reference(gym.make(ENV_ID, record_trajectory=False, **kwargs)) for _ in range(n)]
    obs, infos = ours.reset(seed=9)
    for i, env in enumerate(singles):
        assert _same(obs[i], env.reset(seed=9 + i)[0])
    ours.action_space.seed(0)
    done = [False] * n
    resets = 0
    for _ in range(8):
        actions = ours.action_space.sample()
        obs, rewards, terms, truncs, infos = ours.step(actions)
        assert "trajectory" not in infos
        for i, env in enumerate(singles):
            if done[i]:
                expected, info = env.reset()
                reward, term, trunc = 0.0, False, False
                resets += 1
            else:
                expected, reward, term, trunc, info = env.step({k: v[i] for k, v in actions.items()})
            assert _same(obs[i], expected) and rewards[i] == reward
            assert terms[i] == term and truncs[i] == trunc
            assert _same(infos["true_pose"][i], info["true_pose"]) and infos["pushes"][i] == info["pushes"]
            done[i] = term or trunc
    assert resets >= n


def test_before_pushes_and_run_tip_batch_equal_the_numpy_forms_and_simulate_pushes():
    """The array step's compiled set-up of the pushes equals the numpy forms it replaces
    (the travel, the actuation errors into ``place_batch``), and its pushes
    (``run_tip_batch`` of those tips) equal ``simulate_pushes`` of the same probes."""
    from meso_gym.envs.config import make_config
    from meso_gym.envs.step_kernel import before_pushes
    from meso_gym.physics.batch_simulator import param_row, run_tip_batch
    from meso_gym.physics.fixed_step import STATUS_JAMMED
    from meso_gym.physics.placement import place_batch
    from meso_gym.physics.simulator import INTEGRATORS, SOLVERS
    from meso_gym.task import SPEEDS_UM_S

    config = make_config("2x")
    unc = config.uncertainty
    rng = np.random.default_rng(0)
    n = 60
    true = np.column_stack([rng.uniform(400, 2000, n), rng.uniform(-400, 400, n), rng.uniform(0, 3.2, n)])
    sensed = true + unc.sensing_errors(rng.uniform(-1, 1, (n, 3)))
    params = [ModelParams(mu=float(m), beta=float(b)) for m, b in
              zip(rng.uniform(0.2, 0.4, n), rng.uniform(-0.01, 0.01, n), strict=True)]
    rows = np.array([param_row(p) for p in params])
    geometry = np.array([[p.d4, p.beta, p.length, p.width] for p in params])
    nom = unc.nominal
    nominal = np.array([nom.d4, nom.beta, nom.length, nom.width])
    speed_index = rng.integers(0, 3, n)
    push_um = rng.uniform(0, 1500, n)
    dtp_h, stp_h = rng.uniform(-600, 600, n), rng.uniform(-600, 600, n)
    use_stp = rng.random(n) < 0.5
    unit = rng.uniform(-1, 1, (n, 8))
    out = before_pushes(speed_index, push_um, unit, np.array(SPEEDS_UM_S), unc.actuation_um,
                        unc.stop_latency_s, sensed, true, dtp_h, stp_h, use_stp, nominal, geometry,
                        config.standoff_um, np.ascontiguousarray(rows[:, 4:6]))
    speeds, travel, command_s, dtp_cmd, dtp_top, stp_cmd, stp, backoff, tips, present, velocity = out
    ref_speeds = np.array(SPEEDS_UM_S)[speed_index]
    ref_travel = push_um + unc.stop_overshoots_um(unit[:, 4], ref_speeds)
    errors = unc.actuation_um * unit[:, :4]
    ref_place = place_batch(sensed, true, dtp_h, stp_h, use_stp, nominal, geometry,
                            np.ascontiguousarray(errors[:, :2]), np.ascontiguousarray(errors[:, 2:]),
                            config.standoff_um)
    assert _same(speeds, ref_speeds) and _same(travel, ref_travel)
    assert _same(command_s, ref_travel / ref_speeds)
    assert all(_same(a, b) for a, b in zip((dtp_cmd, dtp_top, stp_cmd, stp, backoff), ref_place,
                                           strict=True))
    for integrator in ("fixed", "ode"):
        final, status, elapsed, steps, _, seen = run_tip_batch(
            true, rows, tips, present, velocity, command_s, config.step_um, config.record_um,
            SOLVERS["modes"], np.zeros(n + 1, dtype=np.int64), INTEGRATORS[integrator], None)[:6]
        ref = simulate_pushes(true, params, dtp_top, speed_um_s=speeds, duration_s=command_s,
                              arrangement=["dtp+stp" if u else "dtp" for u in use_stp],
                              stp_um=stp, step_um=config.step_um, record_um=config.record_um,
                              integrator=integrator)
        assert _same(final, ref.final_poses) and _same(status == STATUS_JAMMED, ref.jammed)
        assert _same(elapsed, ref.duration_s) and _same(steps, ref.n_steps)
        assert _same(seen, ref.modes_seen_mask)
        assert (final != true).any(axis=1).sum() > n // 4  # most pushes move the part


def test_decode_command_arrays_equals_parsing_each_decoded_action():
    codec = FlatBoxCodec()
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.0, 1.0, size=(50, 5)).astype(np.float32)
    actions[0] = [-1.0, -1.0, -1.0, 0.0, -1.0]
    actions[1] = [1.0, 1.0, 1.0, 1.0, 1.0]
    batch = codec.decode_command_arrays(actions)
    expected = [parse_action(codec.decode(a)) for a in actions]
    assert [batch.command(j) for j in range(len(batch))] == expected
    assert all(_same(batch.command(j), e) for j, e in enumerate(expected))
    assert all(type(getattr(batch.command(0), f)) is type(getattr(expected[0], f))
               for f in ("speed_index", "dtp_height_um", "push_um", "use_stp", "stp_height_um"))
    assert codec.decode_commands(actions) == expected
    again = PushCommands.from_commands(expected)
    for f in ("speed_index", "dtp_height_um", "push_um", "use_stp", "stp_height_um"):
        assert _same(getattr(again, f), getattr(batch, f))
    assert again.command(3) is expected[3]
    assert _same(batch.speeds_um_s(), np.array([c.speed_um_s for c in expected]))
    with pytest.raises(ValueError, match="sub-env 2: .*lie in"):
        codec.decode_command_arrays(np.vstack([actions[:2], [[2.0, 0, 0, 0, 0]]]))


def test_params_info_names_and_units():
    p = ModelParams(beta=np.radians(0.25))
    info = params_info(p)
    assert list(info) == ["mu", "e_x", "e_theta", "beta_deg", "d4", "length", "width"]
    assert info["beta_deg"] == pytest.approx(0.25) and info["mu"] == p.mu


def test_push_command_rows_keep_python_types():
    c = PushCommands(np.array([2]), np.array([1.5]), np.array([3.0]), np.array([True]), np.array([-2.0]))
    assert c.command(0) == PushCommand(2, 1.5, 3.0, True, -2.0)
    assert type(c.command(0).speed_index) is int and type(c.command(0).use_stp) is bool


def test_goal_frame_batch_decode_equals_parsing_each_decoded_action():
    codec = GoalFrameCodec(standoff_um=15.0)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.0, 1.0, size=(60, 5)).astype(np.float32)
    actions[:3, 2] = [-1.0, 1.0, 0.0]
    obs = np.column_stack([rng.uniform(-0.6, 1.6, 60), rng.uniform(-1, 1, (60, 4))]).astype(np.float32)
    batch = codec.decode_command_arrays_at(actions, obs)
    expected = [parse_action(codec.decode(a, o)) for a, o in zip(actions, obs, strict=True)]
    assert all(_same(batch.command(j), e) for j, e in enumerate(expected))
    assert {e.push_um for e in expected} >= {0.0, 2000.0}  # both ends of the clip reached
    bad = obs.copy()
    bad[7, 0] = np.nan
    with pytest.raises(ValueError, match="sub-env 7: the observation must be a finite"):
        codec.decode_command_arrays_at(actions, bad)
    worse = actions.copy()
    worse[4, 1] = 3.0
    with pytest.raises(ValueError, match="sub-env 4: .*lie in"):
        codec.decode_command_arrays_at(worse, bad)
    with pytest.raises(ValueError, match="shape"):
        codec.decode_command_arrays_at(actions, obs[:-1])


def _same_batched_info(a: dict, b: dict) -> bool:
    """Gymnasium's batched infos (a value array and a ``_key`` mask per key) equal entry
    by entry."""
    if list(a) != list(b):
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, dict):
            if not _same_batched_info(x, y):
                return False
        elif not (type(x) is type(y) and x.dtype == y.dtype and x.shape == y.shape
                  and all(_same(u, v) for u, v in zip(x, y, strict=True))):
            return False
    return True


@pytest.mark.parametrize("integrator", ["fixed", "ode"])
def test_gymnasium_vector_env_array_step_equals_sync_vector_env(integrator):
    n = 6
    kwargs = {"uncertainty": "paper", "init": "wide", "max_pushes": 4, "record_trajectory": False,
              "integrator": integrator}
    ours = gym.make_vec(ENV_ID, num_envs=n, **kwargs)
    assert ours.unwrapped._episodes is not None
    ref = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", **kwargs)
    for env in ref.envs:
        reference(env)
    o1, i1 = ours.reset(seed=9)
    o2, i2 = ref.reset(seed=9)
    assert _same(o1, o2) and _same_batched_info(i1, i2)
    rng = np.random.default_rng(3)
    resets = 0
    for _ in range(16):
        actions = ours.action_space.sample()
        actions["push_um"] = rng.uniform(0.0, 600.0, n).astype(np.float32)
        out1, out2 = ours.step(actions), ref.step(actions)
        assert all(_same(x, y) for x, y in zip(out1[:4], out2[:4], strict=True))
        assert _same_batched_info(out1[4], out2[4])
        resets += int((out1[2] | out1[3]).sum())
    assert resets >= n
    for env, wrapped in zip(ours.unwrapped.envs, ref.envs, strict=True):
        assert _same_state(env.state, wrapped.unwrapped.state)


@pytest.mark.parametrize("jam", ["free", "penalty", "fail"])
def test_after_pushes_equals_outcome_arrays_and_the_state_update(jam):
    """The compiled outcomes of the array step against ``outcome_arrays`` and the numpy
    update they replace, on poses at the goal, out of view and in between, jammed or
    not, in each jam mode."""
    from env_oracle import outcome_arrays

    from meso_gym.envs.batched import _JAM_CODES
    from meso_gym.envs.config import make_config
    from meso_gym.envs.step_kernel import after_pushes
    from meso_gym.task import (
        FOV_X_UM,
        FOV_Y_UM,
        GOAL_ANGLE_TOL_RAD,
        GOAL_POSE,
        GOAL_POSITION_TOL_UM,
        OBS_POSITION_LIMIT,
        OBS_POSITION_SCALE_UM,
        goal_distances_um,
        wrap_angles_pi,
    )

    config = make_config("2x", max_pushes=4, push_cost=0.03, success_reward=7.0, jam=jam, jam_penalty=0.7)
    unc = config.uncertainty
    rng = np.random.default_rng(6)
    m = 400
    true0 = np.column_stack([rng.uniform(-900, 2600, m), rng.uniform(-1300, 1300, m),
                             rng.uniform(-7, 7, m)])
    true1 = np.column_stack([rng.uniform(-900, 2600, m), rng.uniform(-1300, 1300, m),
                             rng.uniform(-7, 7, m)])
    true1[:80, :2] = rng.uniform(-80, 80, (80, 2))  # near the goal: some successes
    true1[:80, 2] = rng.choice([0.0, np.pi, -np.pi]) + rng.uniform(-0.1, 0.1, 80)
    unit = rng.uniform(-1, 1, (m, 3))
    duration = rng.uniform(0, 200, m)
    elapsed0 = rng.uniform(0, 500, m)
    pushes0 = rng.integers(0, 4, m)
    jams0 = rng.integers(0, 3, m)
    jammed = rng.random(m) < 0.2
    terms = (config.progress_position_um, config.progress_angle_rad, config.push_cost,
             config.time_cost_per_s, config.success_reward, config.failure_reward, config.jam_penalty)
    scale = np.array([unc.sensing_position_um, unc.sensing_position_um, unc.sensing_angle_rad])
    dist0, dist1 = goal_distances_um(true0), goal_distances_um(true1)
    (sensed, push_time, elapsed1, pushes1, jams1, reward, success, view, terminated, truncated,
     obs) = after_pushes(true0, true1, dist0, dist1, unit, scale, duration, config.push_overhead_s,
                         elapsed0, pushes0, jams0, jammed,
                         np.array([*GOAL_POSE, GOAL_POSITION_TOL_UM, GOAL_ANGLE_TOL_RAD]),
                         np.array([*FOV_X_UM, *FOV_Y_UM]), np.array(OBS_POSITION_SCALE_UM),
                         OBS_POSITION_LIMIT, terms, config.max_pushes, _JAM_CODES[jam])
    ref_sensed = true1 + unc.sensing_errors(unit)
    ref_sensed[:, 2] = wrap_angles_pi(ref_sensed[:, 2])
    ref_time = duration + config.push_overhead_s
    assert _same(sensed, ref_sensed) and _same(push_time, ref_time)
    assert _same(elapsed1, elapsed0 + ref_time) and _same(pushes1, pushes0 + 1)
    assert _same(jams1, jams0 + jammed)
    ref = outcome_arrays(config, true0, true1, elapsed0, elapsed0 + ref_time, pushes0 + 1, ref_sensed,
                         jammed)
    ref_obs, ref_reward, ref_success, ref_view, ref_truncated, ref_failed = ref
    assert _same(reward, ref_reward) and _same(success, ref_success) and _same(view, ref_view)
    assert _same(truncated, ref_truncated) and _same(terminated, ref_success | ~ref_view | ref_failed)
    assert _same(ref_failed, jammed & (jam == "fail"))
    assert _same(obs[:, [0, 1, 4]], ref_obs[:, [0, 1, 4]])
    assert success.sum() > 5 and (~view).sum() > 5 and truncated.sum() > 5
    assert (success & jammed).any() == (jam != "fail")  # a jam that fails is never a success
    free = make_config("2x", max_pushes=4, push_cost=0.03, success_reward=7.0)
    free_reward = outcome_arrays(free, true0, true1, elapsed0, elapsed0 + ref_time, pushes0 + 1,
                                 ref_sensed, jammed)[1]
    calm = ~jammed
    assert _same(reward[calm], free_reward[calm]) and (jam == "free") == _same(reward, free_reward)
    if jam == "penalty":
        assert _same(reward[jammed], free_reward[jammed] - 0.7)


@pytest.mark.parametrize("uncertainty", ["paper", "4x", "worst"])
def test_array_reset_equals_initial(uncertainty):
    """``EpisodeArrays.reset`` (draws in one call, ``initial_arrays``) gives each
    generator's ``initial`` state, observation and info, bit for bit."""
    from meso_gym.envs.batched import EpisodeArrays
    from meso_gym.envs.config import make_config
    from meso_gym.envs.core import initial, observation, step_info
    from meso_gym.envs.peg_in_hole import PegInHoleEnv
    from meso_gym.physics.batch_simulator import param_row
    from meso_gym.task import in_view, is_success

    uset = load_uncertainty_set("paper").as_worst_case() if uncertainty == "worst" else uncertainty
    config = make_config(uset, init="wide", record_trajectory=False)
    envs = [PegInHoleEnv.from_config(config) for _ in range(40)]
    for i, env in enumerate(envs):
        env.reset(seed=100 + i)
    rngs = [np.random.default_rng(100 + i) for i in range(40)]
    for rng in rngs:  # where env.reset left the generators
        initial(config, rng)
    arrays = EpisodeArrays(config, 40)
    for i, env in enumerate(envs):
        arrays.set_state(i, env.state)
    idx = np.arange(0, 40, 3)
    obs, infos = arrays.reset([envs[i].np_random for i in idx.tolist()], idx)
    for j, i in enumerate(idx.tolist()):
        state = initial(config, rngs[i])
        assert _same_state(arrays.state(i), state)
        assert _same(obs[j], observation(config, state)) and _same(infos[j], step_info(config, state))
        assert envs[i].np_random.bit_generator.state == rngs[i].bit_generator.state
        # the kernel's rows of the new episode (new_episodes), as _load would write them
        p = state.params
        assert _same(arrays.param_rows[i], np.array(param_row.__wrapped__(p)))
        assert _same(arrays.geometry[i], np.array([p.d4, p.beta, p.length, p.width]))
        assert _same(arrays.true_pose[i], state.true_pose) and _same(arrays.sensed_pose[i], state.sensed_pose)
        assert arrays.pushes[i] == 0 and arrays.elapsed_s[i] == 0.0 and arrays.jams[i] == 0
        assert arrays.ended[i] == (is_success(state.true_pose) or not in_view(state.true_pose))


def test_python_hypot_equals_math_hypot():
    """The compiled goal distance has ``math.hypot``'s bits: random pairs over many
    scales (ratios up to 1e8), zeros, subnormals, the largest doubles, infinities, NaN."""
    import math

    from meso_gym.envs.step_kernel import python_hypot

    rng = np.random.default_rng(5)
    pairs = [(float(x), float(y)) for scale in (1e-3, 1.0, 1e3, 4e3, 1e6, 1e-300, 1e300)
             for x, y in zip(rng.normal(size=3000) * scale,
                             rng.normal(size=3000) * scale * rng.choice([1.0, 1e-8, 1e3], 3000),
                             strict=True)]
    special = [0.0, -0.0, 5e-324, 1e-310, 2.2250738585072014e-308, 1.0, 3.0, 4.0, 1e308,
               math.inf, -math.inf, math.nan]
    pairs += [(x, y) for x in special for y in special]
    for x, y in pairs:
        got, ref = python_hypot(x, y), math.hypot(x, y)
        assert got == ref or (math.isnan(got) and math.isnan(ref)), (x, y, got, ref)


def _push_step_set_up(n: int, seed: int, jam: str = "free"):
    """``n`` sub-envs' state arrays and push_step's other arguments (2x set, random
    states and commands), as EpisodeArrays holds them."""
    from meso_gym.envs.batched import EpisodeArrays
    from meso_gym.envs.config import make_config
    from meso_gym.physics.batch_simulator import param_row
    from meso_gym.task import FOV_X_UM, GOAL_POSE

    config = make_config("2x", max_pushes=3, jam=jam, record_trajectory=False)
    arrays = EpisodeArrays(config, n)
    rng = np.random.default_rng(seed)
    arrays.true_pose[:] = np.column_stack([rng.uniform(-300, 2000, n), rng.uniform(-600, 600, n),
                                           rng.uniform(0, 3.2, n)])
    arrays.elapsed_s[:] = rng.uniform(0, 50, n)
    arrays.pushes[:] = rng.integers(0, 3, n)
    arrays.jams[:] = rng.integers(0, 2, n)
    params = [ModelParams(mu=float(m), beta=float(b)) for m, b in
              zip(rng.uniform(0.2, 0.4, n), rng.uniform(-0.01, 0.01, n), strict=True)]
    arrays.param_rows[:] = [param_row(p) for p in params]
    arrays.geometry[:] = [[p.d4, p.beta, p.length, p.width] for p in params]
    push_um = rng.uniform(0, 1500, n)
    arrays.true_pose[: n // 4] = GOAL_POSE  # short pushes at the goal: successes
    push_um[: n // 4] = 0.0
    arrays.true_pose[n // 4: n // 2, 0] = FOV_X_UM[0] + 20.0  # pushed out of view
    arrays.sensed_pose[:] = arrays.true_pose + config.uncertainty.sensing_errors(rng.uniform(-1, 1, (n, 3)))
    commands = PushCommands(rng.integers(0, 3, n), rng.uniform(-600, 600, n), push_um,
                            rng.random(n) < 0.5, rng.uniform(-600, 600, n))
    return arrays, commands, rng.uniform(-1, 1, (n, 8))


@pytest.mark.parametrize("integrator, jam", [("fixed", "free"), ("ode", "free"), ("fixed", "fail"),
                                             ("ode", "penalty")])
def test_push_step_equals_its_parts(integrator, jam):
    """``push_step`` and ``push_step_parallel`` (one call) equal the forms they fuse:
    ``before_pushes``, ``run_tip_batch``, ``goal_distances_um``, ``after_pushes`` and
    ``math.cos``/``sin`` of the doubled sensed angle, then the state rows' update, bit
    for bit, on a subset of the sub-envs (the others untouched)."""
    import math

    from meso_gym.envs import step_kernel as ek
    from meso_gym.physics.batch_simulator import run_tip_batch
    from meso_gym.physics.fixed_step import STATUS_JAMMED
    from meso_gym.physics.simulator import INTEGRATORS, SOLVERS
    from meso_gym.task import SPEEDS_UM_S, goal_distances_um

    for step in (ek.push_step, ek.push_step_parallel):
        arrays, c, unit = _push_step_set_up(80, 3, jam)
        arrays._setup = (*arrays._setup[:8], INTEGRATORS[integrator])
        unc = arrays.config.uncertainty
        idx = np.arange(1, 80, 2)
        before = [a.copy() for a in arrays._state_arrays]
        uniform = step is ek.push_step_parallel  # the doubles u of unit = -1 + 2 u, or unit itself
        code, obs, rewards, flags, floats, ints, *info_arrays = step(
            idx, (c.speed_index[idx], c.push_um[idx], c.dtp_height_um[idx], c.stp_height_um[idx],
                  c.use_stp[idx]), (0.5 * (unit[idx] + 1.0) if uniform else unit[idx]), uniform,
            arrays._state_arrays, arrays._episode_arrays, arrays._setup, arrays._outcome)
        if uniform:
            unit[idx] = -1.0 + 2.0 * (0.5 * (unit[idx] + 1.0))
        assert code == ek.STEP_OK
        true0, sensed0, rows = before[0][idx], before[1][idx], arrays.param_rows[idx]
        (_, travel, command_s, dtp_cmd, dtp_top, stp_cmd, stp, backoff, tips, present,
         velocity) = ek.before_pushes(
            c.speed_index[idx], c.push_um[idx], unit[idx], np.array(SPEEDS_UM_S), float(unc.actuation_um),
            float(unc.stop_latency_s), sensed0, true0, c.dtp_height_um[idx], c.stp_height_um[idx],
            c.use_stp[idx], arrays._nominal_geometry, arrays.geometry[idx], float(arrays.config.standoff_um),
            np.ascontiguousarray(rows[:, 4:6]))
        pushed = run_tip_batch(
            true0, rows, tips, present, velocity, command_s, arrays.config.step_um,
            arrays.config.record_um, SOLVERS["modes"], np.zeros(len(idx) + 1, dtype=np.int64),
            INTEGRATORS[integrator], None)
        final, status, duration, n_steps, _, seen = pushed[:6]
        jammed = status == STATUS_JAMMED
        (sensed1, push_time, elapsed1, pushes1, jams1, ref_rewards, success, view, terminated,
         truncated, ref_obs) = ek.after_pushes(
            true0, final, goal_distances_um(true0), goal_distances_um(final),
            np.ascontiguousarray(unit[idx, 5:]), arrays._outcome[0], duration, arrays._outcome[1],
            before[2][idx], before[3][idx], before[4][idx], jammed, *arrays._outcome[2:])
        ref_obs[:, 2] = [math.cos(2.0 * t) for t in sensed1[:, 2].tolist()]
        ref_obs[:, 3] = [math.sin(2.0 * t) for t in sensed1[:, 2].tolist()]
        assert _same(obs, ref_obs) and _same(rewards, ref_rewards)
        assert all(_same(a, b) for a, b in zip(info_arrays, (final, sensed1, backoff), strict=True))
        for column, ref in ((ek.SUCCESS, success), (ek.IN_VIEW, view), (ek.TERMINATED, terminated),
                            (ek.TRUNCATED, truncated), (ek.JAMMED, jammed)):
            assert _same(flags[:, column], ref)
        for column, ref in ((ek.TRUE, final), (ek.SENSED, sensed1), (ek.FINAL, final),
                            (ek.DTP_COMMAND, dtp_cmd), (ek.DTP_TOP, dtp_top), (ek.STP_COMMAND, stp_cmd),
                            (ek.STP, stp), (ek.BACKOFF, backoff)):
            assert _same(floats[:, column:column + ref.shape[1]], ref)
        for column, ref in ((ek.TRAVEL, travel), (ek.DURATION, duration), (ek.PUSH_TIME, push_time),
                            (ek.ELAPSED, elapsed1), (ek.MAX_FORCE, pushed[14])):
            assert _same(floats[:, column], ref)
        for column, ref in ((ek.PUSHES, pushes1), (ek.JAMS, jams1), (ek.MODES_SEEN, seen),
                            (ek.N_STEPS, n_steps)):
            assert _same(ints[:, column], ref)
        others = np.setdiff1d(np.arange(80), idx)
        for array, old, new in zip(arrays._state_arrays, before,
                                   (final, sensed1, elapsed1, pushes1, jams1, terminated | truncated),
                                   strict=True):
            assert _same(array[idx], new) and _same(array[others], old[others])
        assert success.sum() > 3 and (~view).sum() > 3 and truncated.sum() > 3 and jammed.sum() > 3, (
            success.sum(), (~view).sum(), truncated.sum(), jammed.sum())


def test_push_step_refuses_bad_starts_and_poses_not_finite_without_writing():
    """A pose that is not finite, or a tip that starts inside the part (here the kernel's
    part is larger than the one the placement backs off from), gives push_step's code
    and leaves the state arrays as they were; EpisodeArrays raises the errors of the
    unfused forms."""
    from meso_gym.envs.step_kernel import STEP_BAD_START, STEP_NOT_FINITE, push_step

    for broken, code, message in (("nan", STEP_NOT_FINITE, "must be finite"),
                                  ("larger part", STEP_BAD_START, "inside the part")):
        arrays, c, unit = _push_step_set_up(6, 4)
        arrays.true_pose[:, :2] = [[1000.0, 0.0]] * 6
        c = PushCommands(c.speed_index, np.zeros(6), c.push_um, c.use_stp, c.stp_height_um)
        if broken == "nan":
            arrays.true_pose[2, 0] = np.nan
        else:
            arrays.param_rows[:, 2] *= 1.5
        before = [a.copy() for a in arrays._state_arrays]
        idx = np.arange(6)
        got = push_step(idx, (c.speed_index, c.push_um, c.dtp_height_um, c.stp_height_um, c.use_stp),
                        unit, False, arrays._state_arrays, arrays._episode_arrays, arrays._setup,
                        arrays._outcome)
        assert got[0] == code
        assert all(_same(a, b) for a, b in zip(arrays._state_arrays, before, strict=True))
        with pytest.raises(ValueError, match=message):
            arrays.step([np.random.default_rng(i) for i in range(6)], idx, c)


def test_random_rows_are_each_generators_random_draws():
    """The array step's draws in place (``random_rows``) equal ``rng.random(n)`` of each
    generator and leave it where that call does."""
    from meso_gym.uncertainty import random_rows

    ours = [np.random.default_rng(i) for i in range(5)]
    theirs = [np.random.default_rng(i) for i in range(5)]
    rows = random_rows(ours, 8)
    assert _same(rows, np.array([rng.random(8) for rng in theirs]))
    assert all(a.bit_generator.state == b.bit_generator.state for a, b in zip(ours, theirs, strict=True))
    assert random_rows([], 8).shape == (0, 8)


def test_a_pending_state_is_built_once_per_step_and_moves_on_with_the_steps():
    """A sub-env's state after a batched step is built when read, the same object on
    every read until the next step, whose state replaces it (not the one read before)."""
    venv = PegInHoleVecEnv(num_envs=2, uncertainty="paper", max_pushes=50, record_trajectory=False)
    venv.seed(0)
    venv.reset()
    short = np.array([[0.0, 0.0, -1.0, -1.0, 0.0]] * 2, dtype=np.float32)  # no push: episodes go on
    venv.step(short)
    first = venv.envs[0].state
    assert venv.envs[0].state is first and first.pushes == 1
    venv.step(short)
    second = venv.envs[0].state
    assert second is not first and second.pushes == 2 and venv.envs[0].state is second
    venv.envs[1].state = venv.envs[1].state  # set from outside: read back, then pending again
    venv.step(short)
    assert venv.envs[1].state.pushes == 3 and venv.envs[0].state.pushes == 3


@pytest.mark.parametrize("uncertainty, integrator, codec, pushes", [
    ("paper", "fixed", "box", "compiled"), ("worst", "ode", "goal", "compiled"),
    ("4x", "fixed", "goal", "compiled"), ("4x", "ode", "box", "trajectories"),
    ("paper", "fixed", "box", "pymunk")])
def test_single_env_array_step_equals_the_state_functions(uncertainty, integrator, codec, pushes):
    """A single env on its own one-row arrays equals the state functions' path
    (``tests/env_oracle.py``) step for step: observations, rewards and flags (types
    included), infos (the trajectories too, where kept), states, the generator's
    position; across episode ends, resets with and without options, a state set from
    outside, and a step after the end (refused by both). The pushes in the one compiled
    call (quasi-static, no trajectories), or made in Python between its compiled stages
    (trajectories kept, or the pymunk engine)."""
    uset = load_uncertainty_set("paper").as_worst_case() if uncertainty == "worst" else uncertainty
    kwargs = {"uncertainty": uset, "init": "wide", "max_pushes": 4,
              "record_trajectory": pushes == "trajectories", "integrator": integrator,
              "backend": "pymunk" if pushes == "pymunk" else "quasi-static"}
    make_codec = GoalFrameCodec if codec == "goal" else FlatBoxCodec
    ours = CodecAction(gym.make(ENV_ID, **kwargs), make_codec())
    ref = reference(CodecAction(gym.make(ENV_ID, **kwargs), make_codec()))
    assert ours.unwrapped._arrays_row()[0].compiled is (pushes == "compiled")
    assert _same(ours.reset(seed=11), ref.reset(seed=11))
    rng = np.random.default_rng(12)
    ends = 0
    for step in range(60 if pushes != "pymunk" else 16):
        action = rng.uniform(-1.0, 1.0, size=5).astype(np.float32)
        if step % 2:
            action[2] = rng.uniform(-1.0, -0.5)  # a short push: longer episodes
        out1, out2 = ours.step(action), ref.step(action)
        assert all(_same(x, y) for x, y in zip(out1, out2, strict=True)), step
        assert type(out1[1]) is float and type(out1[2]) is bool and type(out1[3]) is bool
        if step % 4 == 0:
            assert _same_state(ours.unwrapped.state, ref.unwrapped.state)
        assert ours.unwrapped.np_random.bit_generator.state == ref.unwrapped.np_random.bit_generator.state
        if not (out1[2] or out1[3]):
            continue
        ends += 1
        for env in (ours, ref):
            with pytest.raises(gym.error.ResetNeeded, match="ended"):
                env.step(action)
        if ends % 3 == 1:
            options = {"pose": (1200.0, 150.0 * (ends % 2), 0.4)}
            assert _same(ours.reset(options=options), ref.reset(options=options))
        elif ends % 3 == 2:
            assert _same(ours.reset(), ref.reset())
            for env in (ours, ref):  # a state set from outside, read back at the next step
                state = env.unwrapped.state
                env.unwrapped.state = PegInHoleState(true_pose=np.array([900.0, -200.0, 0.3]),
                                                     sensed_pose=state.sensed_pose.copy(),
                                                     params=state.params)
        else:
            assert _same(ours.reset(seed=ends), ref.reset(seed=ends))
    assert ends >= (6 if pushes != "pymunk" else 2)


def test_a_sub_env_stepped_by_itself_and_by_its_vector_env_keeps_one_state():
    """A vector env's sub-env stepped directly (on its row of the vector env's arrays)
    between the vector env's steps: each steps from the state the other left, as single
    envs do."""
    kwargs = {"uncertainty": "paper", "init": "wide", "max_pushes": 50, "record_trajectory": False}
    rng = np.random.default_rng(2)
    batches = [rng.uniform(-1.0, 1.0, size=(2, 5)).astype(np.float32) for _ in range(4)]
    for actions in batches:
        actions[:, 2] = -0.9  # short pushes: the episodes go on

    def run(venv, sub_env_step):
        venv.seed(2)
        outs = [venv.reset()]
        for actions in batches:
            outs.append(venv.step(actions)[:3])
            outs.append(tuple(_untimed(x) if isinstance(x, dict) else x
                              for x in sub_env_step(FlatBoxCodec().decode(actions[0]))))
        return outs

    ours = PegInHoleVecEnv(num_envs=2, **kwargs)
    got = run(ours, ours.envs[0].step)
    assert ours.envs[0]._arrays_row() == (ours._episodes, 0)
    ref = DummyVecEnv([lambda: reference(FlatBoxAction(gym.make(ENV_ID, **kwargs))) for _ in range(2)])
    want = run(ref, ref.envs[0].unwrapped.step)
    assert all(_same(a, b) for a, b in zip(got, want, strict=True))
    assert not any(out[2].any() for out in got[1::2])
    for env, wrapped in zip(ours.envs, ref.envs, strict=True):
        assert _same_state(env.state, wrapped.unwrapped.state)


def test_the_single_env_pushes_run_compiled_only_without_records():
    from meso_gym.envs.peg_in_hole import PegInHoleEnv

    assert PegInHoleEnv(record_trajectory=False)._arrays_row()[0].compiled
    assert not PegInHoleEnv()._arrays_row()[0].compiled  # record_trajectory=True by default
    assert not PegInHoleEnv(record_trajectory=False, render_mode="rgb_array")._arrays_row()[0].compiled
    assert not PegInHoleEnv(record_trajectory=False, backend="pymunk")._arrays_row()[0].compiled
