"""The task module: its own definitions, imported by the env, planner, wrappers and renderer."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import meso_gym.envs.peg_in_hole as env_module
from meso_gym import task

# every name the task's users imported from meso_gym.envs.peg_in_hole before task.py existed,
# and its one home now (the env module re-exports none of them)
HOMES = {
    "meso_gym.task": [
        "ACTION_KEYS", "BACKOFF_MARGIN_UM", "DTP_HEIGHT_RANGE_UM", "FOV_X_UM", "FOV_Y_UM",
        "GOAL_ANGLE_TOL_RAD", "GOAL_POSE", "GOAL_POSITION_TOL_UM", "INIT_REGIONS", "OBS_POSITION_LIMIT",
        "OBS_POSITION_SCALE_UM", "PAPER_START_POSE", "PROBE_STANDOFF_UM", "PUSH_OVERHEAD_S",
        "PUSH_RANGE_UM", "PushCommand", "SPEEDS_UM_S", "STP_HEIGHT_RANGE_UM", "angle_error_pi_rad",
        "half_x_extent_um", "in_view", "is_success", "parse_action", "probe_commands", "wrap_angle_pi",
        "x_extent_at_height"],
    "meso_gym.envs": ["DEFAULT_MAX_PUSHES"],
    "meso_gym.uncertainty": ["PARAM_FIELDS"],
    "meso_gym.envs.config": ["PegInHoleConfig", "_box_corners", "make_config"],
    "meso_gym.envs.core": [
        "PegInHoleState", "check_params", "check_pose", "initial", "observation", "potential",
        "reward", "sense", "step_info", "terminal", "truncated"],
    "meso_gym.envs.records": ["PushRecord", "PushTrajectory"],
    "meso_gym.envs.spaces": ["action_space", "observation_space"],
    "meso_gym.envs.peg_in_hole": ["PegInHoleEnv", "display_available", "parse_reset_options"],
}


@pytest.mark.parametrize("module", sorted(HOMES))
def test_old_names_live_in_one_module_each(module):
    import importlib

    mod = importlib.import_module(module)
    assert [name for name in HOMES[module] if not hasattr(mod, name)] == []


def test_the_env_module_exports_the_env_only():
    assert set(env_module.__all__) <= {"PegInHoleEnv", "display_available", "episode_length",
                                       "parse_reset_options", "render_state"}
    assert not set(env_module.__all__) & set(vars(task))


def test_planner_wrappers_and_renderer_use_the_task_not_the_env():
    code = ("import sys\n"
            "import meso_gym.task, meso_gym.wrappers, meso_gym.rendering\n"
            "import meso_gym.planning.planner, meso_gym.planning.primitives, agents.planner\n"
            "print(sorted(m for m in sys.modules if m.startswith('meso_gym.envs.')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    from meso_gym import rendering, wrappers
    from meso_gym.planning import planner, primitives

    assert primitives.PushCommand is task.PushCommand and planner.PushCommand is task.PushCommand
    assert not hasattr(primitives, "probe_commands")  # the planner places probes as the env does
    assert wrappers.parse_action is task.parse_action and rendering.is_success is task.is_success


def test_success_view_and_angles():
    assert task.is_success((76.0, 0.0, math.pi + math.radians(4.9)))
    assert not task.is_success((76.1, 0.0, 0.0)) and not task.is_success((0.0, 0.0, math.radians(5.1)))
    assert task.in_view((task.FOV_X_UM[0], task.FOV_Y_UM[1], 0.0)) and not task.in_view((0.0, 1261.0, 0.0))
    assert task.wrap_angle_pi(-0.1) == pytest.approx(math.pi - 0.1)
    assert task.signed_angle_error_pi_rad(math.pi - 0.1) == pytest.approx(-0.1)
    assert task.angle_error_pi_rad(math.pi - 0.1) == pytest.approx(0.1)


def test_observation_round_trip():
    pose = np.array([1234.5, -321.0, 2.5])
    obs = task.encode_observation(pose, 0.7)
    assert obs.dtype == np.float32 and obs[4] == np.float32(0.7)
    back = task.sensed_pose_from_observation(obs)
    assert back[:2] == pytest.approx(pose[:2], abs=1e-3) and back[2] == pytest.approx(2.5, abs=1e-6)


def test_probe_placement_at_the_paper_start():
    from meso_gym.physics.model import ModelParams

    pose = np.array([2060.4, -9.2, 0.5 * math.pi])
    command = task.PushCommand(0, 200.0, 1000.0, True, -300.0)
    dtp, stp = task.probe_commands(pose, command, ModelParams(beta=0.0), task.PROBE_STANDOFF_UM)
    assert dtp == pytest.approx([pose[0] + 837.0 / 2 + 20.0, pose[1] + 200.0])
    assert stp == pytest.approx([pose[0] - 837.0 / 2 - 20.0, pose[1] - 300.0])
    assert task.parse_action(command.as_action()) == command
    assert tuple(command.as_action()) == task.ACTION_KEYS


def _edge_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random poses plus the edges the tests decide on: the goal's tolerances, the view's
    border, θ at multiples of π and just off them, negative and large θ."""
    poses = np.column_stack([rng.uniform(-1000, 2700, n), rng.uniform(-1400, 1400, n),
                             rng.uniform(-20.0, 20.0, n)])
    tol = task.GOAL_POSITION_TOL_UM
    edges = [(tol, 0.0, 0.0), (0.0, -tol, task.GOAL_ANGLE_TOL_RAD), (tol * 0.6, tol * 0.8, math.pi),
             (np.nextafter(tol, 100.0), 0.0, 0.0), (0.0, 0.0, -task.GOAL_ANGLE_TOL_RAD),
             (0.0, 0.0, math.pi - task.GOAL_ANGLE_TOL_RAD), (0.0, 0.0, np.nextafter(math.pi, 0.0)),
             (0.0, 0.0, -0.0), (0.0, 0.0, -math.pi), (0.0, 0.0, 7 * math.pi),
             (task.FOV_X_UM[0], task.FOV_Y_UM[1], 1.0), (np.nextafter(task.FOV_X_UM[1], 1e4), 0.0, 0.0)]
    return np.vstack([poses, np.array(edges)])


def test_batched_goal_view_and_observation_tests_equal_the_scalar_ones_bit_for_bit():
    """The vector envs' batched forms against the scalar functions, element by element."""
    rng = np.random.default_rng(11)
    poses = _edge_poses(rng, 3000)
    rows = poses.tolist()
    assert task.wrap_angles_pi(poses[:, 2]).tolist() == [task.wrap_angle_pi(p[2]) for p in rows]
    assert task.angle_errors_pi_rad(poses[:, 2]).tolist() == [task.angle_error_pi_rad(p[2]) for p in rows]
    assert task.successes(poses).tolist() == [task.is_success(p) for p in rows]
    assert task.in_views(poses).tolist() == [task.in_view(p) for p in rows]
    assert task.goal_distances_um(poses).tolist() == [math.hypot(p[0], p[1]) for p in rows]
    left = rng.uniform(0.0, 1.0, len(poses))
    expected = np.array([task.encode_observation(p, f) for p, f in zip(rows, left.tolist(), strict=True)])
    batch = task.encode_observations(poses, left)
    assert batch.dtype == np.float32 and np.array_equal(batch, expected)
    assert task.successes(poses).any() and not task.in_views(poses).all()


def test_signed_angle_errors_are_the_scalar_form_element_by_element():
    theta = np.random.default_rng(5).uniform(-10.0, 10.0, 500)
    got = task.signed_angle_errors_pi_rad(theta, 0.3)
    assert got.tolist() == [task.signed_angle_error_pi_rad(t, 0.3) for t in theta]
    assert np.all((got >= -0.5 * math.pi) & (got < 0.5 * math.pi))
