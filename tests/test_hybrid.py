"""The primitive-choice action space (agents/hybrid.py): every action is a valid push, each
primitive is the planner's own, and a run trained over it loads as an agent."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import meso_gym  # noqa: F401
from agents.hybrid import PRIMITIVES, ROTATION_EXTRA_UM, PrimitiveAction, PrimitiveCodec
from meso_gym.envs.spaces import action_space
from meso_gym.planning import primitives as prim
from meso_gym.task import encode_observation, parse_action

ROOT = Path(__file__).resolve().parents[1]
CODEC = PrimitiveCodec("paper")


def _obs(pose):
    return encode_observation(np.array(pose, dtype=float), 1.0)


def _action(choice: str, *params: float) -> np.ndarray:
    a = np.zeros(len(PRIMITIVES) + 4, dtype=np.float32)
    a[PRIMITIVES.index(choice)] = 1.0
    a[len(PRIMITIVES):len(PRIMITIVES) + len(params)] = params
    return a


def test_every_action_from_any_pose_is_a_push_in_the_env_space():
    rng = np.random.default_rng(0)
    space = action_space()
    for _ in range(300):
        pose = (rng.uniform(-800, 2500), rng.uniform(-1200, 1200), rng.uniform(0, math.pi))
        native = CODEC.decode(rng.uniform(-1, 1, CODEC.space.shape), _obs(pose))
        assert space.contains(native)
        parse_action(native)


def test_the_rotation_is_the_planners_at_the_chosen_separation_and_offset():
    dv_low = prim.rotation_separation(CODEC.uncertainty)
    # u_offset = -1: the lowest offset; u_separation = +1: the largest separation
    got = CODEC.command(_action("rotation", -1.0, 1.0), _obs((2060.0, 0.0, 0.5 * math.pi)))
    dv = dv_low + ROTATION_EXTRA_UM
    low, _ = prim.rotation_offset_range(dv, CODEC.nominal)
    assert got == prim.rotation_command(low, dv, CODEC.nominal)
    assert got.use_stp and got.dtp_height_um - got.stp_height_um == pytest.approx(
        dv + CODEC.nominal.d4 * math.cos(CODEC.nominal.beta))


def test_the_x_move_ends_at_the_slots_x_in_the_nominal_prediction():
    pose = np.array([900.0, 10.0, math.pi - 0.01])
    command = CODEC.command(_action("x_move", 0.0, 0.0, 0.0), _obs(pose))
    final = prim.predict(pose, command, CODEC.nominal).final_pose  # float32 encoding: µm-close
    assert abs(final[0]) < 5.0


def test_a_tilt_on_the_short_edge_maps_to_the_aligning_t2():
    pose = (900.0, 0.0, math.pi - 0.02)  # the short edge faces +x
    tilt = CODEC.command(_action("tilt", 0.0, 0.0, 0.3, 0.5), _obs(pose))
    assert CODEC.last_choice == "t2"
    assert tilt == CODEC.command(_action("t2", 0.0, 0.0, 0.3, 0.5), _obs(pose))


def test_a_tilt_near_upright_is_the_planners_tilt():
    pose = np.array([2060.0, 0.0, 0.5 * math.pi])
    got = CODEC.command(_action("tilt", 0.0, 0.0, 0.0, 0.5), _obs(pose))
    assert CODEC.last_choice == "tilt"
    want = prim.tilt_command(pose, math.radians(6.0), CODEC.nominal)
    assert got.dtp_height_um == pytest.approx(want.dtp_height_um)
    assert got.push_um == pytest.approx(want.push_um, abs=0.5)


def test_warm_up_runs_every_primitive_and_changes_no_decision():
    """The benchmark's warm-up makes one push of each primitive (so none compiles during a
    timed decision); it leaves the codec's decisions as they were."""
    upright = _obs(np.array([2060.0, 0.0, 0.5 * math.pi]))
    action = _action("t2", 0.0, 0.0, 0.3, 0.5)
    before = CODEC.command(action, upright)
    assert CODEC.warm_up(upright) == list(PRIMITIVES)
    assert CODEC.last_choice is None
    assert CODEC.command(action, upright) == before
    short_edge = _obs((900.0, 0.0, math.pi - 0.02))
    assert CODEC.warm_up(short_edge) == ["rotation", "t2", "x_move", "t2"]


def test_bad_actions_are_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="8 finite numbers"):
        CODEC.command(np.full(8, np.nan), _obs((0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="current observation"):
        CODEC.decode(np.zeros(8))


def test_a_run_trained_over_primitives_loads_as_an_agent(tmp_path):
    from agents.registry import load_agent
    from agents.training import load_config, train

    cfg = load_config(ROOT / "configs" / "ppo" / "hybrid-paper.yaml")
    raw = dict(cfg.raw)
    block = dict(raw[cfg.env_id], n_envs=2, n_steps=32, batch_size=32, n_epochs=1)
    raw[cfg.env_id] = block
    raw["evaluation"] = {"episodes": 2, "seed_start": 900000000, "freq": 64}
    raw["checkpoint"] = {"freq": 64}
    train(raw, out_dir=tmp_path / "run", n_timesteps=128, progress=False)
    agent = load_agent(f"ppo:{tmp_path / 'run'}")
    env = gym.make("meso_gym/PegInHole-v2")
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs)
    env.step(action)
    wrapped = PrimitiveAction(gym.make("meso_gym/PegInHole-v2"))
    assert wrapped.codec.uncertainty.name == "paper" and wrapped.action_space == CODEC.space
