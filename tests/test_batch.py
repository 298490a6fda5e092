"""The batched push (:func:`meso_gym.physics.batch_simulator.simulate_pushes`) against one call per push."""

from __future__ import annotations

import math

import numpy as np
import pytest

from meso_gym.physics.batch_simulator import modes_from_mask, simulate_pushes
from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import simulate_push


def random_pushes(n: int, seed: int):
    """``n`` pushes of every arrangement from random tilted poses, probes clear of the
    part, long enough that many end in jams (the wedge between the DTP and the STP)."""
    rng = np.random.default_rng(seed)
    out = {"poses": [], "params": [], "pushers": [], "arrangement": [], "stp": [], "duration": [],
           "speed": []}
    for j in range(n):
        pose = np.array([2000.0 + rng.uniform(-100, 100), rng.uniform(-50, 50),
                         math.pi / 2 + rng.uniform(-0.6, 0.6)])
        out["poses"].append(pose)
        out["params"].append(ModelParams(mu=rng.uniform(0.2, 0.5), beta=rng.uniform(-0.02, 0.02),
                                         e_theta=rng.uniform(40.0, 80.0)))
        out["pushers"].append([pose[0] + 920 + rng.uniform(0, 30), pose[1] + rng.uniform(-300, 700)])
        out["arrangement"].append(("dtp", "stp", "dtp+stp")[j % 3])
        out["stp"].append([pose[0] - 920 - rng.uniform(0, 30), pose[1] + rng.uniform(-400, 400)])
        speed = (7.4, 140.0)[j % 2]
        out["speed"].append(speed)
        out["duration"].append(rng.uniform(0.0, 2500.0) / speed)
    return out


def one_by_one(p, j, **kw):
    stp = p["stp"][j] if p["arrangement"][j] == "dtp+stp" else None
    return simulate_push(p["poses"][j], p["params"][j], p["pushers"][j], speed_um_s=p["speed"][j],
                         duration_s=p["duration"][j], arrangement=p["arrangement"][j], stp_um=stp, **kw)


@pytest.mark.parametrize("solver", ["modes", "lemke"])
def test_batched_pushes_equal_single_pushes_bit_for_bit(solver):
    p = random_pushes(90 if solver == "modes" else 30, seed=3)
    batch = simulate_pushes(p["poses"], p["params"], p["pushers"], speed_um_s=p["speed"],
                            duration_s=p["duration"], arrangement=p["arrangement"], stp_um=p["stp"],
                            solver=solver, trajectories=True)
    plain = simulate_pushes(p["poses"], p["params"], p["pushers"], speed_um_s=p["speed"],
                            duration_s=p["duration"], arrangement=p["arrangement"], stp_um=p["stp"],
                            solver=solver, parallel=False)  # one thread: the same pushes
    assert plain.results is None and len(plain) == len(p["poses"])
    kinds = set()
    for j in range(len(p["poses"])):
        ref = one_by_one(p, j, solver=solver)
        kinds.add((p["arrangement"][j], ref.jammed))
        for b in (batch, plain):
            assert np.array_equal(b.final_poses[j], ref.final_pose)
            assert b.jammed[j] == ref.jammed
            assert b.duration_s[j] == ref.duration_s
            assert b.n_steps[j] == ref.n_steps
            assert b.max_penetration_um[j] == ref.max_penetration_um
            assert b.modes_seen(j) == ref.modes_seen
        got = batch.results[j]
        for name in ("times_s", "poses", "velocities", "modes", "normal_force_uN",
                     "tangential_force_uN", "normals", "tips0_um", "tip_velocity_um_s"):
            assert np.array_equal(getattr(got, name), getattr(ref, name), equal_nan=True), name
        assert (got.jam is None) == (ref.jam is None)
        if ref.jam is not None:
            assert got.jam.time_s == ref.jam.time_s
            assert np.array_equal(got.jam.tips_um, ref.jam.tips_um, equal_nan=True)
    # every arrangement, with and without jams, was exercised
    assert {("dtp+stp", True), ("dtp+stp", False), ("dtp", False), ("stp", False)} <= kinds


@pytest.mark.parametrize("parallel", [True, False])
def test_batched_ode_pushes_equal_single_ode_pushes(parallel):
    """``integrator="ode"`` in a batch is the single ODE push, bit for bit, and stays
    within the fixed-step integrator's distance of a fine reference (1 µm, 0.05°)."""
    p = random_pushes(40, seed=9)
    batch = simulate_pushes(p["poses"], p["params"], p["pushers"], speed_um_s=p["speed"],
                            duration_s=p["duration"], arrangement=p["arrangement"], stp_um=p["stp"],
                            integrator="ode", parallel=parallel, trajectories=True)
    for j in range(len(p["poses"])):
        one = one_by_one(p, j, integrator="ode")
        assert np.array_equal(batch.final_poses[j], one.final_pose) and batch.jammed[j] == one.jammed
        assert batch.modes_seen(j) == one.modes_seen
        assert np.array_equal(batch.results[j].poses, one.poses)
        fine = one_by_one(p, j, step_um=0.25)
        if not fine.jammed:
            assert np.hypot(*(one.final_pose[:2] - fine.final_pose[:2])) < 1.0
            assert abs(one.final_pose[2] - fine.final_pose[2]) < math.radians(0.05)
    with pytest.raises(ValueError, match="unknown integrator"):
        simulate_pushes(p["poses"], p["params"], p["pushers"], speed_um_s=140.0, duration_s=1.0,
                        integrator="rk4")


def test_zero_length_and_missing_pushes_in_a_batch():
    pose = np.array([2000.0, 0.0, math.pi / 2])
    p = ModelParams()
    batch = simulate_pushes([pose, pose], p, [[3000.0, 0.0], [3000.0, 900.0]], speed_um_s=140.0,
                            duration_s=[0.0, 3.0])
    assert np.array_equal(batch.final_poses, [pose, pose])  # no travel; a probe passing above
    assert batch.modes_seen(0) == {"none"} and batch.modes_seen(1) == {"none"}
    assert batch.duration_s[1] == 3.0 and not batch.jammed.any()


def test_modes_from_mask_reads_each_slot():
    assert modes_from_mask(0) == set()
    assert modes_from_mask(1 << (3 * 2 + 2)) == {"slide"}  # the STP sliding
    assert modes_from_mask((1 << 1) | (1 << 3)) == {"stick", "none"}


@pytest.mark.parametrize("kwargs, match", [
    ({"poses": [[0.0, 0.0]]}, "shape"),
    ({"params": [ModelParams()] * 3}, "ModelParams"),
    ({"arrangement": "fork"}, "arrangement"),
    ({"speed_um_s": -1.0}, "speed_um_s"),
    ({"duration_s": [1.0, 2.0, 3.0]}, "duration_s"),
    ({"arrangement": "dtp+stp"}, "stp_um"),
    ({"pushers_um": [[2000.0, 0.0], [3000.0, 0.0]]}, "push 0: tip dtp_top"),
    ({"solver": "magic"}, "solver"),
])
def test_bad_batch_input_raises_clear_errors(kwargs, match):
    args = {"poses": [[2000.0, 0.0, math.pi / 2]] * 2, "params": ModelParams(),
            "pushers_um": [[3000.0, 0.0]] * 2, "speed_um_s": 140.0, "duration_s": 1.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        simulate_pushes(args.pop("poses"), args.pop("params"), args.pop("pushers_um"), **args)


def test_default_threads_follow_numba_thread_count(monkeypatch):
    """``parallel=None`` runs threads only from :data:`PARALLEL_MIN_PUSHES` pushes and only
    when numba may use more than one thread (a worker process limited to one gets the
    serial kernel); the pushes are the same either way."""
    import numba

    from meso_gym.physics import batch_simulator
    from meso_gym.planning import primitives as prim

    launched = []
    monkeypatch.setattr(batch_simulator, "call_kernel",
                        lambda kernel, *a: launched.append(kernel.__name__) or kernel(*a))
    p = random_pushes(12, seed=5)
    before = numba.get_num_threads()
    runs = {}
    try:
        for threads in (1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,):
            numba.set_num_threads(threads)
            assert batch_simulator.use_threads(12) is (threads > 1)
            assert not batch_simulator.use_threads(batch_simulator.PARALLEL_MIN_PUSHES - 1)
            assert batch_simulator.use_threads(2, prim.PLANNER_PARALLEL_MIN_PUSHES) is (threads > 1)
            launched.clear()
            runs[threads] = simulate_pushes(p["poses"], p["params"], p["pushers"], speed_um_s=p["speed"],
                                            duration_s=p["duration"], arrangement=p["arrangement"],
                                            stp_um=p["stp"], integrator="ode")
            assert launched[-1] == ("push_batch" if threads > 1 else "push_batch_serial")
    finally:
        numba.set_num_threads(before)
    for other in runs.values():
        assert np.array_equal(runs[1].final_poses, other.final_poses)
        assert np.array_equal(runs[1].n_steps, other.n_steps)


@pytest.mark.parametrize("integrator", ["fixed", "ode"])
def test_records_are_the_trajectories_samples(integrator):
    """``records=True`` keeps the samples of ``trajectories=True`` (the same times, poses
    and modes, read-only) without building a PushResult per push."""
    p = random_pushes(12, seed=11)
    kw = dict(speed_um_s=p["speed"], duration_s=p["duration"], arrangement=p["arrangement"],
              stp_um=p["stp"], integrator=integrator)
    full = simulate_pushes(p["poses"], p["params"], p["pushers"], trajectories=True, **kw)
    kept = simulate_pushes(p["poses"], p["params"], p["pushers"], records=True, **kw)
    assert kept.results is None and np.array_equal(kept.final_poses, full.final_poses)
    for j, res in enumerate(full.results):
        times_s, poses, modes = kept.record(j)
        assert np.array_equal(times_s, res.times_s) and np.array_equal(poses, res.poses)
        assert np.array_equal(modes, res.modes) and np.array_equal(poses[-1], res.final_pose)
        assert not poses.flags.writeable
    with pytest.raises(ValueError, match="records=True"):
        full.record(0)


def test_contact_travel_is_the_travel_past_the_nearest_moving_gap():
    """The threads' cost estimate (:func:`~meso_gym.physics.batch.contact_travel_um`) against the
    geometry worked by hand: an upright 1000 × 500 µm part (half-sizes 500, 250) at the
    origin, probes moving in -x at 100 µm/s for 3 s (300 µm of travel)."""
    from meso_gym.physics.batch import contact_travel_um, longest_first

    q0 = np.zeros((5, 3))
    tips = np.zeros((5, 3, 2))
    present = np.zeros((5, 3), np.bool_)
    vel = np.zeros((5, 3, 2))
    duration = np.full(5, 3.0)
    half_l, half_w = np.full(5, 500.0), np.full(5, 250.0)
    # 0: one tip 120 µm off the +x face; 1: touching it; 2: 400 µm off (never lands);
    # 3: 120 µm off and a still tip touching (still tips do not count);
    # 4: two moving tips 200 and 50 µm off a corner's faces (the nearer counts)
    for j, (x, y) in enumerate([(620.0, 0.0), (500.0, 0.0), (900.0, 0.0), (620.0, 0.0), (700.0, 0.0)]):
        tips[j, 0] = x, y
        present[j, 0] = True
        vel[j, 0] = -100.0, 0.0
    tips[3, 2] = -500.0, 0.0
    present[3, 2] = True
    tips[4, 1] = 0.0, 300.0
    present[4, 1] = True
    vel[4, 1] = -100.0, 0.0
    travel = contact_travel_um(q0, tips, present, vel, duration, half_l, half_w)
    assert np.allclose(travel, [180.0, 300.0, 0.0, 180.0, 250.0], rtol=0, atol=1e-9)
    assert longest_first(q0, tips, present, vel, duration, half_l, half_w).tolist() == [1, 4, 0, 3, 2]


@pytest.mark.parametrize("n", [1, 2, 3, 17])
def test_threads_take_every_push_once(n):
    """The threads share a batch push by push (:func:`~meso_gym.physics.batch.claim_next`): for
    batches smaller and larger than the thread count, every push is simulated once, into
    its own row (the serial kernel's outputs, bit for bit; rows left unwritten would hold
    whatever the uninitialised outputs held)."""
    p = random_pushes(n, seed=11 + n)
    kwargs = dict(speed_um_s=p["speed"], duration_s=p["duration"], arrangement=p["arrangement"],
                  stp_um=p["stp"])
    for integrator in ("fixed", "ode"):
        threads = simulate_pushes(p["poses"], p["params"], p["pushers"], integrator=integrator,
                                  parallel=True, **kwargs)
        serial = simulate_pushes(p["poses"], p["params"], p["pushers"], integrator=integrator,
                                 parallel=False, **kwargs)
        for name in ("final_poses", "jammed", "duration_s", "n_steps", "max_penetration_um"):
            assert np.array_equal(getattr(threads, name), getattr(serial, name)), (integrator, name)
