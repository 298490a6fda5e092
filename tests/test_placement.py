"""The probe placement (:mod:`meso_gym.physics.placement`, and the task's functions over it)
against the plain-Python oracle in ``tests/placement_oracle.py``, bit for bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from placement_oracle import back_off_um, probe_commands

from meso_gym import task
from meso_gym.physics.model import ModelParams, dtp_bottom_offset_um
from meso_gym.physics.placement import place_batch
from meso_gym.task import PushCommand


def reference(sensed, true, command, nominal, params, dtp_err, stp_err, standoff):
    """What ``place_probes`` did before the compiled placement, in plain Python."""
    dtp_cmd, stp_cmd = probe_commands(sensed, command, nominal, standoff)
    top = dtp_cmd + dtp_err
    bdx, bdy = dtp_bottom_offset_um(params)
    shift = back_off_um(true, (top, (top[0] + bdx, top[1] + bdy)), params, +1.0)
    top = top + np.array([shift, 0.0])
    stp, stp_shift = None, 0.0
    if stp_cmd is not None:
        stp = stp_cmd + stp_err
        stp_shift = back_off_um(true, (stp,), params, -1.0)
        stp = stp - np.array([stp_shift, 0.0])
    return dtp_cmd, top, stp_cmd, stp, (shift, stp_shift)


def test_compiled_placement_equals_the_reference_bit_for_bit():
    rng = np.random.default_rng(5)
    nominal = ModelParams()
    n = 400
    sensed = np.column_stack([rng.uniform(-500, 2500, n), rng.uniform(-600, 600, n),
                              rng.uniform(0, math.pi, n)])
    # true poses near the sensed ones, some far enough that probes land inside the part
    true = sensed + np.column_stack([rng.uniform(-60, 60, n), rng.uniform(-60, 60, n),
                                     rng.uniform(-0.1, 0.1, n)])
    params = [ModelParams(beta=rng.uniform(-0.02, 0.02), d4=rng.uniform(590, 610)) for _ in range(n)]
    commands = [PushCommand(int(rng.integers(3)), rng.uniform(-1200, 1200), rng.uniform(0, 2000),
                            bool(rng.integers(2)), rng.uniform(-1200, 1200)) for _ in range(n)]
    dtp_err, stp_err = rng.uniform(-20, 20, (n, 2)), rng.uniform(-20, 20, (n, 2))
    got = place_batch(sensed, true, np.array([c.dtp_height_um for c in commands]),
                      np.array([c.stp_height_um for c in commands]),
                      np.array([c.use_stp for c in commands]),
                      np.array([nominal.d4, nominal.beta, nominal.length, nominal.width]),
                      np.array([[p.d4, p.beta, p.length, p.width] for p in params]),
                      dtp_err, stp_err, 20.0)
    backed, missed = 0, 0
    for j in range(n):
        want = reference(sensed[j], true[j], commands[j], nominal, params[j], dtp_err[j],
                         stp_err[j], 20.0)
        assert np.array_equal(got[0][j], want[0]) and np.array_equal(got[1][j], want[1]), j
        if commands[j].use_stp:
            assert np.array_equal(got[2][j], want[2]) and np.array_equal(got[3][j], want[3]), j
        else:
            assert np.isnan(got[2][j]).all() and want[2] is None
        assert (got[4][j, 0], got[4][j, 1]) == want[4], j
        backed += want[4][0] > 0 or want[4][1] > 0
        missed += abs(commands[j].dtp_height_um) > 900  # the DTP's line can miss the part
    assert backed > 20 and missed > 20  # both branches exercised


@pytest.mark.parametrize("integrator", ["fixed", "ode"])
def test_planner_batch_execution_equals_one_push_at_a_time(integrator):
    """``primitives.execute_batch`` (the planner's batched look-ahead, its inputs built as
    arrays) gives ``primitives.execute``'s final poses and jams, bit for bit, over a set's
    cases with placement errors and overshoots, and the same pushes as its
    ``trajectories`` path (through ``simulate_pushes``)."""
    from meso_gym.planning import primitives as prim
    from meso_gym.uncertainty import load_uncertainty_set

    uset = load_uncertainty_set("2x")
    rng = np.random.default_rng(8)
    cases = [dataclasses.replace(c, overshoot_um=float(rng.uniform(0.0, 40.0)))
             for c in prim.extreme_cases(uset, full=True)[::7]]
    nominal = uset.nominal
    poses, commands, picked = [], [], []
    for k in range(90):
        poses.append([rng.uniform(1200, 2200), rng.uniform(-300, 300),
                      0.5 * math.pi + rng.uniform(-0.5, 0.5)])
        commands.append(PushCommand(int(rng.integers(3)), rng.uniform(-700, 700),
                                    rng.uniform(0, 2000), bool(k % 2), rng.uniform(-700, 700)))
        picked.append(cases[k % len(cases)])
    batch = prim.execute_batch(poses, commands, picked, nominal, integrator=integrator)
    full = prim.execute_batch(poses, commands, picked, nominal, integrator=integrator,
                              trajectories=True)
    assert np.array_equal(batch.final_poses, full.final_poses)
    assert np.array_equal(batch.jammed, full.jammed)
    jams = 0
    for j in range(len(poses)):
        one = prim.execute(poses[j], commands[j], picked[j], nominal, integrator=integrator)
        assert np.array_equal(batch.final_poses[j], one.final_pose) and batch.jammed[j] == one.jammed
        jams += one.jammed
    assert 0 < jams < len(poses)
    assert len(prim.execute_batch([], [], [], nominal)) == 0


def test_planner_batch_execution_refuses_bad_input():
    """``execute_batch`` names what is wrong with its input instead of pushing."""
    from meso_gym.planning import primitives as prim
    from meso_gym.uncertainty import load_uncertainty_set

    nominal = load_uncertainty_set("paper").nominal
    case = prim.nominal_case(nominal)
    command = PushCommand(0, 0.0, 100.0, False, 0.0)
    with pytest.raises(ValueError, match="finite"):
        prim.execute_batch([[1500.0, math.nan, 1.5]], [command], [case], nominal)
    with pytest.raises(ValueError, match="one true pose"):
        prim.execute_batch([[1500.0, 0.0, 1.5]] * 2, [command], [case], nominal)


def test_the_task_functions_equal_the_oracle_bit_for_bit():
    """``task.probe_commands`` and ``task.back_off_um`` (one row of the compiled placement)
    give the oracle's bits, with and without the STP, where the lines miss the part and
    where a probe lands inside it."""
    rng = np.random.default_rng(6)
    nominal = ModelParams()
    backed = 0
    for _ in range(300):
        sensed = np.array([rng.uniform(-500, 2500), rng.uniform(-600, 600), rng.uniform(0, math.pi)])
        command = PushCommand(int(rng.integers(3)), rng.uniform(-1200, 1200), rng.uniform(0, 2000),
                              bool(rng.integers(2)), rng.uniform(-1200, 1200))
        got, want = task.probe_commands(sensed, command, nominal, 20.0), probe_commands(sensed, command,
                                                                                         nominal, 20.0)
        assert np.array_equal(got[0], want[0])
        assert (got[1] is None and want[1] is None) or np.array_equal(got[1], want[1])
        true = sensed + rng.uniform(-60, 60, 3) * np.array([1.0, 1.0, 0.002])
        points = (got[0], got[0] + rng.uniform(-30, 30, 2))
        for direction in (1.0, -1.0):
            shift = task.back_off_um(true, points, nominal, direction)
            assert shift == back_off_um(true, points, nominal, direction)
            backed += shift > 0
    assert backed > 20
