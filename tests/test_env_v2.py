"""PegInHole-v2 (issue 27): jams are an outcome (``jam`` = "fail", "penalty", "free"),
``info["outcome"]`` and ``info["max_tip_force"]``, the event-driven integrator by default;
every env form honours ``jam`` step for step."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from env_oracle import reference
from lockstep import lockstep, same_start
from stable_baselines3.common.vec_env import DummyVecEnv

import meso_gym  # noqa: F401
from meso_gym.envs import ENV_DEFAULTS, ENV_ID, ENV_ID_V1, ENV_ID_V2
from meso_gym.envs.vector import PegInHoleVecEnv, PegInHoleVectorEnv
from meso_gym.physics.batch_simulator import simulate_pushes
from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import simulate_push
from meso_gym.task import FOV_X_UM, OUTCOMES, PAPER_START_POSE, half_x_extent_um
from meso_gym.wrappers import FlatBoxAction, FlatBoxCodec


def act(speed=0, height=200.0, push=1000.0, stp=0, stp_height=0.0):
    return {"speed": speed, "dtp_height_um": np.float32(height), "push_um": np.float32(push),
            "stp": stp, "stp_height_um": np.float32(stp_height)}


SQUEEZE = act(speed=0, height=0.0, push=200.0, stp=1, stp_height=0.0)
"""The DTP's top tip and the still STP on one horizontal line through the part's centre:
the part is wedged between them (a jam under every set, from the paper's start)."""
APPROACH = act(speed=0, height=200.0, push=300.0)
"""A push from the paper's start that touches and moves the part, no jam."""


def test_v2_is_registered_with_its_defaults_and_v1_keeps_its_own():
    for env_id in (ENV_ID_V1, ENV_ID_V2):
        spec = gym.spec(env_id)
        assert spec.entry_point == "meso_gym.envs.peg_in_hole:PegInHoleEnv"
        assert spec.vector_entry_point == "meso_gym.envs.vector:PegInHoleVectorEnv"
        assert spec.max_episode_steps is None and spec.kwargs == ENV_DEFAULTS[env_id]
    assert ENV_ID == ENV_ID_V1 == "meso_gym/PegInHole-v1"
    v1, v2 = gym.make(ENV_ID_V1).unwrapped.config, gym.make(ENV_ID_V2).unwrapped.config
    assert (v1.jam, v1.integrator) == ("free", "fixed") and (v2.jam, v2.integrator) == ("fail", "ode")
    assert gym.make(ENV_ID_V2, jam="penalty", integrator="fixed").unwrapped.config.jam == "penalty"
    vec = gym.make_vec(ENV_ID_V2, num_envs=2)
    assert isinstance(vec.unwrapped, PegInHoleVectorEnv)
    assert (vec.unwrapped.config.jam, vec.unwrapped.config.integrator) == ("fail", "ode")
    assert PegInHoleVecEnv(2, **ENV_DEFAULTS[ENV_ID_V2]).config.jam == "fail"


@pytest.mark.parametrize("kwargs, match", [({"jam": "crash"}, "unknown jam mode 'crash'"),
                                           ({"jam": None}, "unknown jam mode None"),
                                           ({"jam_penalty": -1.0}, "jam_penalty must be >= 0"),
                                           ({"jam_penalty": math.nan}, "jam_penalty must be a finite")])
def test_bad_jam_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID_V2, **kwargs)


def _jam_episode(env_id: str, seed: int, **kwargs):
    env = gym.make(env_id, uncertainty="paper", **kwargs)
    _, info = env.reset(seed=seed, options={"pose": PAPER_START_POSE})
    first = env.step(APPROACH)
    second = env.step(SQUEEZE)
    return env, info, first, second


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_jam_ends_a_v2_episode_as_a_failure(seed):
    """The squeeze jams under the paper set; v2 ends the episode there, outcome "jammed",
    with the reward of the same push under "free" plus ``failure_reward`` (as a push out
    of the view is charged)."""
    free_env, _, free_first, free_second = _jam_episode(ENV_ID_V2, seed, jam="free")
    env, reset_info, first, second = _jam_episode(ENV_ID_V2, seed)
    assert reset_info["outcome"] == "running"
    assert first[4]["outcome"] == "running" and not first[4]["jammed"] and first[1] == free_first[1]
    _, reward, terminated, truncated, info = second
    assert info["jammed"] and info["jams"] == 1 and info["outcome"] == "jammed"
    assert terminated and not truncated and not info["is_success"]
    assert reward == free_second[1] + env.unwrapped.config.failure_reward
    assert free_second[4]["jammed"] and not free_second[2] and free_second[4]["outcome"] == "running"
    with pytest.raises(gym.error.ResetNeeded, match="terminated"):
        env.step(APPROACH)
    free_env.step(APPROACH)  # "free" (v1's rule) goes on


def test_a_jam_costs_the_penalty_in_penalty_mode_and_the_episode_goes_on():
    free_env, _, _, free_second = _jam_episode(ENV_ID_V2, 0, jam="free", max_pushes=4)
    env, _, _, second = _jam_episode(ENV_ID_V2, 0, jam="penalty", jam_penalty=2.5, max_pushes=4)
    _, reward, terminated, truncated, info = second
    assert info["jammed"] and not terminated and not truncated and info["outcome"] == "running"
    assert reward == free_second[1] - 2.5
    third = env.step(SQUEEZE)  # jams again, charged again
    assert third[4]["jams"] == 2 and third[1] == free_env.step(SQUEEZE)[1] - 2.5
    last = env.step(act(push=10.0))
    assert last[3] and not last[2] and last[4]["outcome"] == "out_of_pushes"


def test_v1_charges_a_jam_only_its_time():
    _, _, _, v1 = _jam_episode(ENV_ID_V1, 0)
    _, _, _, free = _jam_episode(ENV_ID_V2, 0, jam="free", integrator="fixed")
    assert v1[4]["jammed"] and not v1[2] and v1[4]["outcome"] == "running"
    assert v1[1] == free[1] and np.array_equal(v1[0], free[0])


@pytest.mark.parametrize("jam", ["free", "penalty", "fail"])
def test_outcomes_success_and_fov_exit(jam):
    env = gym.make(ENV_ID_V2, uncertainty="nominal", jam=jam)
    env.reset(seed=0, options={"pose": (100.0, 0.0, 0.0)})
    info = env.step(act(speed=2, height=0.0, push=70.0))[4]
    assert info["is_success"] and info["outcome"] == "success"
    env.reset(seed=0, options={"pose": (-700.0, 0.0, 0.5 * math.pi)})
    _, reward, terminated, _, info = env.step(act(speed=0, height=300.0, push=300.0))
    assert info["true_pose"][0] < FOV_X_UM[0] and terminated and info["outcome"] == "fov_exit"
    assert reward < -10.0 and set(OUTCOMES) == {"running", "success", "jammed", "fov_exit", "out_of_pushes"}


# ---- the largest tip force of a push ------------------------------------------------------
def _pushes(n: int, seed: int):
    """Pushes of a part at the origin at any angle: the DTP alone, and against the still STP
    near the DTP's line (many of those jam)."""
    rng = np.random.default_rng(seed)
    params = ModelParams()
    out = []
    for _ in range(n):
        theta = rng.uniform(0.0, math.pi)
        reach = half_x_extent_um(theta, params.length, params.width)  # both tips start clear
        tip = (reach + rng.uniform(1.0, 60.0), rng.uniform(-100.0, 500.0))
        stp = None
        if rng.random() < 0.5:
            stp = (-reach - rng.uniform(1.0, 50.0), tip[1] + rng.uniform(-100.0, 100.0))  # jams often
        out.append(((0.0, 0.0, theta), params, tip, stp, rng.uniform(0.5, 6.0)))
    return out


def _push(push, integrator, **kwargs):
    pose, params, tip, stp, duration = push
    return simulate_push(pose, params, tip, speed_um_s=140.0, duration_s=duration,
                         arrangement="dtp+stp" if stp is not None else "dtp", stp_um=stp,
                         integrator=integrator, **kwargs)


def test_fixed_steps_max_force_is_the_largest_recorded_force_with_every_step_recorded():
    """With every step recorded (``record_um = step_um``) the fixed-step kernel's largest
    normal force is the largest of the recorded forces, bit for bit; with the default
    record it is at least theirs; jams included."""
    jams = 0
    for push in _pushes(40, 1):
        every = _push(push, "fixed", record_um=2.0)
        assert every.max_normal_force_uN == float(np.max(every.normal_force_uN, initial=0.0))
        coarse = _push(push, "fixed")  # (record_um also bounds the steps' growth: another motion)
        assert coarse.max_normal_force_uN >= np.max(coarse.normal_force_uN, initial=0.0)
        jams += every.jammed
    assert 5 <= jams <= 35


def test_ode_max_force_bounds_the_record():
    """The ODE kernel's largest force (at its segments' ends, near a jam the short steps'
    too) is the same whatever the record, at least the largest of a record of only the
    events (``record_um`` longer than the push), and at most 1 % below a dense record's
    (0.5 µm), whose samples inside an ODE step it does not see (up to 0.29 % above it
    over 146 such pushes)."""
    jams = 0
    for push in _pushes(40, 2):
        sparse = _push(push, "ode", record_um=1e5)
        dense = _push(push, "ode", record_um=0.5)
        assert sparse.max_normal_force_uN == dense.max_normal_force_uN
        assert sparse.max_normal_force_uN >= np.max(sparse.normal_force_uN, initial=0.0)
        assert np.max(dense.normal_force_uN, initial=0.0) <= 1.01 * dense.max_normal_force_uN
        jams += dense.jammed
    assert jams >= 5


@pytest.mark.parametrize("integrator", ["fixed", "ode"])
def test_batched_pushes_report_the_single_pushes_max_force(integrator):
    pushes = [p for p in _pushes(12, 3) if p[3] is None]
    single = [_push(p, integrator).max_normal_force_uN for p in pushes]
    for trajectories in (False, True):
        batch = simulate_pushes(np.array([p[0] for p in pushes]), [p[1] for p in pushes],
                                np.array([p[2] for p in pushes]), speed_um_s=140.0,
                                duration_s=np.array([p[4] for p in pushes]), integrator=integrator,
                                trajectories=trajectories)
        assert batch.max_normal_force_uN.tolist() == single
        if trajectories:
            assert [r.max_normal_force_uN for r in batch.results] == single


@pytest.mark.parametrize("integrator", ["fixed", "ode"])
def test_info_max_tip_force_is_the_pushes_and_bounds_its_trajectory(integrator):
    recorded = gym.make(ENV_ID_V2, uncertainty="paper", integrator=integrator, jam="free")
    lean = gym.make(ENV_ID_V2, uncertainty="paper", integrator=integrator, jam="free",
                    record_trajectory=False)
    for env in (recorded, lean):
        env.reset(seed=4, options={"pose": PAPER_START_POSE})
    for action in (APPROACH, act(speed=1, height=-100.0, push=600.0, stp=1, stp_height=-700.0), SQUEEZE):
        a, b = recorded.step(action)[4], lean.step(action)[4]
        forces = recorded.unwrapped.state.last_push.result.normal_force_uN
        assert a["max_tip_force"] == b["max_tip_force"] >= np.max(forces, initial=0.0)
        assert isinstance(b["max_tip_force"], float) and b["max_tip_force"] > 0.0
    assert a["jammed"]


# ---- every env form honours jam -----------------------------------------------------------
KWARGS = {"uncertainty": "paper", "init": "paper", "max_pushes": 4}


def _actions(rng, space, n):
    """Jam-heavy native actions: half the squeeze (with a random height), the rest random
    with short pushes."""
    out = []
    for _ in range(n):
        a = space.sample()
        a["push_um"] = np.float32(rng.uniform(0.0, 500.0))
        if rng.random() < 0.5:
            height = np.float32(rng.uniform(-150.0, 150.0))
            a.update(stp=1, dtp_height_um=height, stp_height_um=height)
        out.append(a)
    return out


@pytest.mark.parametrize("jam", ["free", "penalty", "fail"])
def test_gymnasium_forms_agree_step_for_step_in_each_jam_mode(jam):
    """Single envs through the state functions (trajectories kept), single envs through
    their own arrays, the vector env's array step and its state-function step: the same
    observations, rewards, ends and infos (outcome, jammed, max_tip_force) for the jam
    mode, autoresets included."""
    n = 3
    kwargs = {**KWARGS, "jam": jam, "jam_penalty": 0.5}
    slow = [reference(gym.make(ENV_ID_V2, **kwargs)) for _ in range(n)]
    fast = [gym.make(ENV_ID_V2, record_trajectory=False, **kwargs) for _ in range(n)]
    vectors = [gym.make_vec(ENV_ID_V2, num_envs=n, **kwargs),
               gym.make_vec(ENV_ID_V2, num_envs=n, record_trajectory=True, **kwargs)]
    assert vectors[0].unwrapped.compiled_pushes and not vectors[1].unwrapped.compiled_pushes
    for i in range(n):
        slow[i].reset(seed=30 + i)
        fast[i].reset(seed=30 + i)
    for vec in vectors:
        vec.reset(seed=30)
    rng = np.random.default_rng(7)
    slow[0].action_space.seed(7)  # _actions samples it: unseeded, the outcomes seen would vary
    done = [False] * n
    seen = set()
    for _ in range(14):
        actions = _actions(rng, slow[0].action_space, n)
        batched = {k: np.stack([np.asarray(a[k]) for a in actions]) for k in actions[0]}
        outs = [vec.step(batched) for vec in vectors]
        for i in range(n):
            if done[i]:
                rows = [env.reset() for env in (slow[i], fast[i])]
                rows = [(o, 0.0, False, False, info) for o, info in rows]
            else:
                rows = [env.step(actions[i]) for env in (slow[i], fast[i])]
            (obs, reward, term, trunc, info), other = rows
            assert np.array_equal(obs, other[0]) and (reward, term, trunc) == other[1:4]
            keys = ("outcome", "jammed", "max_tip_force", "is_success", "jams", "elapsed_s")
            assert all(info.get(k) == other[4].get(k) for k in keys)
            for vobs, vrew, vterm, vtrunc, vinfo in outs:
                assert np.array_equal(vobs[i], obs)
                assert (vrew[i], vterm[i], vtrunc[i]) == (reward, term, trunc)
                assert vinfo["outcome"][i] == info["outcome"] and vinfo["jams"][i] == info["jams"]
                if not done[i]:
                    assert vinfo["jammed"][i] == info["jammed"]
                    assert vinfo["max_tip_force"][i] == info["max_tip_force"]
            if not done[i]:
                seen.add(info["outcome"])
                if jam == "fail":
                    assert info["jammed"] == (info["outcome"] == "jammed")
            done[i] = term or trunc
    assert ("jammed" in seen) == (jam == "fail") and "out_of_pushes" in seen


@pytest.mark.parametrize("jam", ["free", "penalty", "fail"])
def test_sb3_vecenv_agrees_with_dummy_vec_env_in_each_jam_mode(jam):
    n = 4
    kwargs = {**KWARGS, "jam": jam, "jam_penalty": 0.5}
    ours = PegInHoleVecEnv(num_envs=n, action_format="box", **{**ENV_DEFAULTS[ENV_ID_V2], **kwargs})
    ref = DummyVecEnv([lambda: reference(FlatBoxAction(gym.make(ENV_ID_V2, **kwargs))) for _ in range(n)])
    assert ours.compiled_pushes
    same_start(ours, ref, 8)
    codec, rng = FlatBoxCodec(), np.random.default_rng(9)
    outcomes = []

    def actions():
        return np.stack([codec.encode(a) for a in _actions(rng, gym.make(ENV_ID_V2).action_space, n)])

    for _, _, i1, i2 in lockstep(ours, ref, 12, actions):
        for a, b in zip(i1, i2, strict=True):
            for key in ("outcome", "jammed", "max_tip_force", "is_success", "TimeLimit.truncated"):
                assert a[key] == b[key], key
            outcomes.append(a["outcome"])
    assert ("jammed" in outcomes) == (jam == "fail")
