"""The planner never crashes and never leaves the action space; its robust checks cover
sensing and placement errors; its caches agree with exact predictions; the y move goes
the way the env moves the part (issue 10)."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from script_module import load_script

import meso_gym  # noqa: F401  (registers the env)
from agents.planner import PlannerAgent
from meso_gym.envs import ENV_ID
from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.planner import Planner, RotationPlan
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES, UncertaintySet, load_uncertainty_set


@pytest.mark.parametrize("uset", UNCERTAINTY_SET_NAMES)
def test_predict_on_random_observations_returns_valid_actions(uset):
    # observations drawn from the whole observation space, not only reachable ones
    env = gym.make(ENV_ID, uncertainty=uset)
    agent = PlannerAgent(uset)
    env.observation_space.seed(12345)
    for _ in range(25):
        obs = env.observation_space.sample()
        action, _ = agent.predict(obs)
        assert env.action_space.contains(action), (obs, action)


@pytest.mark.parametrize("uset", ["2x", "4x"])
def test_planner_actions_stay_in_the_space_along_episodes(uset):
    env = gym.make(ENV_ID, uncertainty=uset, init="paper")
    agent = PlannerAgent(uset)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = agent.predict(obs)
            assert env.action_space.contains(action)
            obs, _, term, trunc, _ = env.step(action)
            done = term or trunc


def test_rotation_offset_range_keeps_the_dtp_inside_the_height_range():
    for name in UNCERTAINTY_SET_NAMES:
        u = load_uncertainty_set(name)
        dv = prim.rotation_separation(u)
        low, high = prim.rotation_offset_range(dv, u.nominal)
        top = prim.rotation_command(high, dv, u.nominal).dtp_height_um
        assert top == pytest.approx(1200.0 - prim.HEIGHT_MARGIN_UM)
        assert low < high
    with pytest.raises(ValueError, match="dtp_height_um"):
        prim.make_command(1200.5, 100.0)
    with pytest.raises(ValueError, match=r"dtp_height_um = nan µm is outside"):
        prim.make_command(math.nan, 100.0)
    with pytest.raises(ValueError, match=r"stp_height_um = 5000.0 µm is outside the environment's"):
        prim.make_command(0.0, 100.0, stp_height_um=5000.0)
    assert prim.make_command(-1200.0, 2500.0, prim.SLOW, stp_height_um=0.0).push_um == prim.MAX_PUSH_UM


def test_sticking_travel_to_an_unreachable_angle_is_a_clear_error():
    nominal = load_uncertainty_set("paper").nominal
    theta0 = math.radians(126.0)
    start, end = props.sticking_reach(theta0, 300.0, nominal)
    assert start == theta0 and end > theta0
    # reachable: the travel matches the closed-form path
    target = 0.5 * (theta0 + end)
    travel = props.sticking_travel_to(theta0, target, 300.0, nominal)
    assert props.sticking_path_theta(theta0, 300.0, travel, nominal) == pytest.approx(target)
    for unreachable in (end + 0.01, theta0 - 0.1):
        with pytest.raises(ValueError, match="cannot turn the part"):
            props.sticking_travel_to(theta0, unreachable, 300.0, nominal)
    # the planner's former crash (a tilt planned > 35.6° from vertical) now decides
    assert Planner(load_uncertainty_set("paper")).decide((1300.0, -300.0, math.radians(126.0)))


def placement_only_set(actuation_um: float) -> UncertaintySet:
    """The nominal set with probe placement errors of ± ``actuation_um`` only."""
    return dataclasses.replace(load_uncertainty_set("nominal"), name=f"placement ±{actuation_um}",
                               actuation_um=actuation_um)


def test_the_robust_t2_check_catches_an_offset_that_fails_only_under_placement_error():
    exact, placed = Planner(placement_only_set(0.0)), Planner(placement_only_set(40.0))
    theta = math.pi - math.radians(5.0)   # the short edge, top tip leading
    lever, half = prim.edge_geometry(exact.nominal, "short")
    delta = prim.edge_tilt(theta)
    candidate = 366.0                      # Lemma 3 holds for d2 in [182, 374] here
    assert props.lemma3_holds(delta, candidate, exact.nominal, lever, half, "top")
    assert not props.lemma3_holds(delta, candidate + 40.0, exact.nominal, lever, half, "top")
    assert exact.t2_offset_is_robust(theta, "short", candidate)
    assert not placed.t2_offset_is_robust(theta, "short", candidate)
    robust, lead = placed.robust_t2_offset(theta, "short", preferred=candidate)
    assert lead == "top" and robust is not None
    for shift in (-40.0, 0.0, 40.0):
        assert props.lemma3_holds(delta, robust + shift, exact.nominal, lever, half, "top")


def test_rotation_check_cases_carry_sensing_and_placement_errors():
    u = load_uncertainty_set("paper")
    cases = prim.rotation_check_cases(u)
    assert len(cases) == len(u.param_corners()) + 8
    errs = [c for c in cases if np.any(c.sensing)]
    assert len(errs) == 8
    assert {tuple(np.abs(c.sensing)) for c in errs} == {(5.0, 5.0, u.sensing_angle_rad)}
    assert all(np.abs(c.dtp_error_um).max() == 5.0 for c in errs)
    assert prim.rotation_check_cases(load_uncertainty_set("nominal")) == []


def test_no_robust_short_edge_t2_under_4x_is_said_and_least_bad():
    planner = Planner(load_uncertainty_set("4x"))
    offset, lead, robust, frac = planner.robust_t2_offset(math.pi - math.radians(5.0), "short",
                                                         fallback=True)
    assert offset is not None and not robust and 0.5 < frac < 1.0
    d = planner._x_translation(np.array([900.0, 0.0, math.pi - math.radians(5.0)]))
    # the x translation, not robust and said so, or a y correction that beats it, whose
    # note says that the x translation now would be the least-bad one (an STP pivot push
    # here, robust: its plan ends within the goal in every case checked)
    assert d.step.startswith(("x translation", "y correction")), d.step
    assert "least-bad" in d.note
    assert d.robust is False if d.step.startswith("x translation") else "x translation now" in d.note
    assert Planner(load_uncertainty_set("paper"))._x_translation(
        np.array([900.0, 0.0, math.pi - math.radians(5.0)])).robust is True


def test_the_x_translation_push_ends_on_its_target():
    """``t2_command(target_x_um=...)`` reads the push off the probe prediction and
    corrects it by secant steps: the nominal prediction of the command it returns ends
    within ``TARGET_X_TOL_UM`` of the target wherever the part reaches two-point contact
    before the target (starts from 450 µm, tilts to 12°), and also where the centre
    passes the target while the part still turns in one-point contact (starts from 120
    to 450 µm: the 1:1 correction of the two-point phase left 0.05 µm there, median of
    95 starts, and up to 0.4 µm); from beyond one push's reach the push is the full
    range."""
    nominal = load_uncertainty_set("paper").nominal

    def end_and_two_point_x(pose, offset, lead, target):
        """The command's predicted final x, and the centre x where the full-range push
        first reaches two-point contact (None: never)."""
        cmd = prim.t2_command(pose, offset, nominal, lead=lead, target_x_um=target,
                              speed_index=prim.SLOW, integrator="ode")
        end = prim.predict(pose, cmd, nominal, integrator="ode").final_pose
        top = offset if lead == "top" else offset + nominal.d4 * math.cos(nominal.beta)
        probe = prim.predict(pose, prim.make_command(top, prim.MAX_PUSH_UM), nominal,
                             integrator="ode", record_um=5.0)
        two = np.flatnonzero(np.all(probe.modes[:, :2] == props.MODE_STICK, axis=1))
        return end[0], (probe.poses[two[0], 0] if two.size else None)

    turning = 0
    for x in (120.0, 200.0, 300.0, 450.0):
        for theta_deg in (168.0, 176.0, 184.0, 4.0, 12.0):
            for offset, lead in ((200.0, "top"), (-320.0, "bottom")):
                pose = np.array([x, 20.0, math.radians(theta_deg)])
                end_x, two_x = end_and_two_point_x(pose, offset, lead, 0.0)
                turning += two_x is None or two_x <= 1.0
                assert abs(end_x) <= prim.TARGET_X_TOL_UM, (pose, offset, end_x)
    assert turning >= 20
    checked = 0
    for x in (450.0, 800.0, 1300.0, 1900.0):
        for theta_deg in (168.0, 176.0, 180.0, 184.0, 4.0, 12.0):
            for offset, lead in ((200.0, "top"), (-200.0, "bottom")):
                for target in (0.0, 35.0):
                    pose = np.array([x, 20.0, math.radians(theta_deg)])
                    end_x, two_x = end_and_two_point_x(pose, offset, lead, target)
                    # where the full-range push is in two-point contact before the target
                    if two_x is not None and two_x > target + 1.0:
                        checked += 1
                        assert abs(end_x - target) <= prim.TARGET_X_TOL_UM, (pose, offset, end_x)
    assert checked >= 40
    far = np.array([2600.0, 0.0, math.pi])
    cmd = prim.t2_command(far, 200.0, nominal, lead="top", target_x_um=0.0, integrator="ode")
    assert cmd.push_um == prim.MAX_PUSH_UM


@pytest.mark.parametrize("theta_deg", [180.0, 0.0])
def test_the_short_edge_tilt_of_step_3_turns_the_part_by_phi(theta_deg):
    """Step 3's tilt is Lemma 1's closed-form sticking path in the quarter-turned frame
    (lever L/2): the simulated push from an aligned part turns it by φ (to 0.01°), sticks by
    Lemma 1, and the look-ahead ranks its plans best first; from an aligned part inside
    the goal's y band the ±4° plans reach the goal in every nominal case."""
    planner = Planner(load_uncertainty_set("4x"))
    start = np.array([1500.0, 0.0, math.radians(theta_deg)])
    for phi_deg in (4.0, -4.0, 8.0, -8.0, 12.0, -12.0):
        phi = math.radians(phi_deg)
        cmd = prim.tilt_command(start, phi, planner._short_edge_frame)
        res = prim.predict(start, cmd, planner.nominal, integrator="ode")
        assert not res.jammed and abs(res.final_pose[2] - start[2] - phi) < math.radians(0.01)
        assert prim.tilt_sticks(start, phi, planner._short_edge_frame)
    plans = planner.y_correction_plans(start)
    keys = [(-fw[0], fw[1]) for fw, _ in plans]
    assert len(plans) == 6 and keys == sorted(keys)
    assert all(d.step.startswith("y correction, short edge (step 3)") for _, d in plans)
    four = [fw for fw, d in plans if d.note.startswith(("phi 4.0", "phi -4.0"))]
    assert len(four) == 2 and all(f == 1.0 for f, _ in four)


def test_a_searched_dtp_push_corrects_y_where_the_x_translation_would_miss():
    """From a tilted pose a 4x rotation left in a failed episode (tuning seeds), the x
    translation reaches the goal in about three quarters of the set's cases; the
    decision takes a searched DTP push instead, whose plan reaches it in more of them,
    as its note says, and which moves y by over 20 µm towards 0 nominally. Among the
    candidates, a tip below the short edge meets the tilted long edge's end as a ramp:
    y moves by over 20 µm for under 30 µm of x."""
    planner = Planner(load_uncertainty_set("4x"))
    planner.y_pivot_plans = lambda s: []  # here an STP pivot push does better still
    sensed = np.array([1141.0, -87.0, math.radians(11.2)])
    (direct, _), *_ = planner.simulated_x_offsets(sensed)[0]
    plans = planner.y_push_plans(sensed)
    assert plans and plans[0][0][0] >= direct + planner.y_correction_gain
    decision = planner.decide(sensed)
    assert decision.step == "y correction, searched DTP push" and "x translation now" in decision.note
    after = prim.predict(sensed, decision.command, planner.nominal, integrator="ode").final_pose
    assert after[1] - sensed[1] > 20.0 and abs(after[2] - sensed[2]) < math.radians(5.0)
    ramps = []
    for _, d in plans:
        end = prim.predict(sensed, d.command, planner.nominal, integrator="ode").final_pose
        if end[1] - sensed[1] > 20.0 and sensed[0] - end[0] < 30.0:
            ramps.append(d.command.dtp_height_um)
    assert ramps and max(ramps) < -planner.nominal.width / 2


def test_an_stp_pivot_push_straightens_the_part_and_moves_y_as_the_env_does():
    """From the pose a 4x rotation left in a failed episode (tuning seed 987919: the x
    translation reaches the goal in none of the set's cases), the decision holds the STP
    still and pushes the part against it: its plan reaches the goal in most cases, the
    nominal prediction straightens the part and moves y towards 0, and the noise-free env
    (fixed steps, an independent integrator) ends within 0.5 µm and 0.05° of it."""
    planner = Planner(load_uncertainty_set("4x"))
    sensed = np.array([1062.9, 76.5, math.radians(8.2)])
    (direct, _), *_ = planner.simulated_x_offsets(sensed)[0]
    plans = planner.y_pivot_plans(sensed)
    assert plans and all(d.step == "y correction, STP pivot push" and d.command.use_stp
                         for _, d in plans)
    keys = [(-fw[0], fw[1]) for fw, _ in plans]
    assert keys == sorted(keys) and plans[0][0][0] >= direct + planner.y_correction_gain
    decision = planner.decide(sensed)
    assert decision.step == "y correction, STP pivot push" and decision.command == plans[0][1].command
    after = prim.predict(sensed, decision.command, planner.nominal, integrator="ode").final_pose
    assert abs(prim.edge_tilt(after[2])) < 0.5 * abs(prim.edge_tilt(sensed[2]))
    assert 10.0 < sensed[1] - after[1] < sensed[1]
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": tuple(sensed)})
    _, _, _, _, info = env.step(decision.command.as_action())
    assert np.allclose(info["true_pose"][:2], after[:2], atol=0.5)
    assert abs(info["true_pose"][2] - after[2]) < math.radians(0.05)


def test_a_jam_ends_a_pivot_push_where_the_env_leaves_the_part():
    """``_end_poses`` reports a jammed push as no outcome, or with ``jams_stop`` as the
    pose where the jam stopped it, which is the env's state after such a push: the
    noise-free env (fixed steps, its own jam search) jams too and leaves the part within
    1 µm and 0.25° (measured: 0.8 µm and 0.19° at worst over the 48 jammed pushes)."""
    planner = Planner(load_uncertainty_set("4x"))
    sensed = np.array([1062.9, 76.5, math.radians(8.2)])
    nominal = prim.nominal_case(planner.nominal)
    commands = [prim.make_command(h, 700.0, prim.FAST, stp_height_um=stp)
                for h in planner.y_pivot_dtp_heights_um for stp in planner.y_pivot_stp_heights_um]
    results = [prim.predict(sensed, cmd, planner.nominal, integrator="ode") for cmd in commands]
    jammed = [j for j, res in enumerate(results) if res.jammed]
    assert jammed
    cmds = [commands[j] for j in jammed]
    plain = planner._end_poses([sensed] * len(cmds), cmds, [nominal] * len(cmds))
    stopped = planner._end_poses([sensed] * len(cmds), cmds, [nominal] * len(cmds), jams_stop=True)
    assert all(end is None for end in plain)
    env = gym.make(ENV_ID, uncertainty="nominal")
    for j, end in zip(jammed, stopped, strict=True):
        assert np.array_equal(end, results[j].final_pose)
        assert results[j].times_s[-1] < commands[j].push_um / commands[j].speed_um_s
        env.reset(seed=0, options={"pose": tuple(sensed)})
        _, _, _, _, info = env.step(commands[j].as_action())
        assert info["jammed"]
        assert np.allclose(info["true_pose"][:2], end[:2], atol=1.0)
        assert abs(info["true_pose"][2] - end[2]) < math.radians(0.25)


def test_predictions_of_the_x_translation_weigh_no_y_correction():
    """The y corrections belong to the decision only: the rotation offset's prediction of
    the final y (and the look-ahead) plans the x translation itself, and the paper's
    literal plan never takes them."""
    from agents.ablations import PaperPlanPlanner

    for planner in (Planner(load_uncertainty_set("4x")), PaperPlanPlanner(load_uncertainty_set("4x"))):
        asked = []
        planner.y_push_plans = planner.y_correction_plans = planner.y_pivot_plans = \
            lambda s, asked=asked: asked.append(s) or []
        planner.predicted_final_y(np.array([2060.0, -9.0, 0.5 * math.pi]), 100.0)
        planner.x_translation_outcome(np.array([300.0, 0.0, math.radians(172.0)]))
        assert not asked
        decision = planner.decide(np.array([1141.0, -87.0, math.radians(11.2)]))
        assert decision.step.startswith("x translation")
        assert bool(asked) == (type(planner) is Planner)


def test_no_y_correction_is_weighed_where_none_could_be_taken():
    """A correction is taken only when its plan reaches the goal in ``y_correction_gain``
    more of the set's cases than the x translation now; when the x translation already
    reaches it in more than ``1 - y_correction_gain`` of them, no plan can, so none is
    simulated (the same decision, without the corrections' look-ahead), while below
    that they are weighed as before."""
    planner = Planner(load_uncertainty_set("4x"))
    sensed = np.array([1141.0, -87.0, math.radians(11.2)])
    best = planner.simulated_x_offsets(sensed)[0]
    asked = []
    planner.y_push_plans = planner.y_correction_plans = planner.y_pivot_plans = \
        lambda s: asked.append(s) or []
    for frac, weighed in ((1.0, False), (0.95, False), (0.9, True), (0.25, True)):
        asked.clear()
        planner.simulated_x_offsets = lambda s, frac=frac: [((frac, 50.0), *best[1:])]
        decision = planner.decide(sensed)
        assert decision.step == "x translation (t2, short edge)" and decision.command == best[3]
        assert bool(asked) == weighed, frac


def test_batched_t2_commands_and_x_translations_equal_one_at_a_time():
    """``t2_commands`` over many poses equals ``t2_command`` pose by pose (both kinds of
    push, both leads), and ``x_translation_outcomes`` (the look-ahead's batch, cached and
    exact predictions mixed) equals ``x_translation_outcome`` case by case, bit for bit."""
    rng = np.random.default_rng(12)
    planner = Planner(load_uncertainty_set("4x"))
    nominal = planner.nominal
    poses = np.column_stack([rng.uniform(-80.0, 2300.0, 30), rng.uniform(-60.0, 60.0, 30),
                             np.radians(rng.choice([0.0, 180.0], 30) + rng.uniform(-14, 14, 30))])
    offsets = rng.uniform(-380.0, 380.0, 30)
    leads = ["top" if o > 0 else "bottom" for o in offsets]
    for target in (None, 0.0):
        batch = prim.t2_commands(poses, list(offsets), nominal, leads=leads, target_x_um=target,
                                 speed_index=prim.SLOW, integrator="ode")
        singles = [prim.t2_command(p, o, nominal, lead=lead, target_x_um=target,
                                   speed_index=prim.SLOW, integrator="ode")
                   for p, o, lead in zip(poses, offsets, leads, strict=True)]
        assert batch == singles
    params = [planner._corners[j % len(planner._corners)] for j in range(30)]
    many = planner.x_translation_outcomes([*poses, None], [*params, nominal])
    assert many[-1] is None
    for pose, p, end in zip(poses, params, many[:-1], strict=True):
        one = Planner(load_uncertainty_set("4x")).x_translation_outcome(pose, p)
        assert (end is None and one is None) or np.array_equal(end, one)


def test_t2_commands_return_the_prediction_that_accepted_each_command():
    """``t2_commands(with_ends=True)``: each end is the nominal prediction of the command
    returned, bit for bit, and lies within the tolerance asked for."""
    rng = np.random.default_rng(3)
    nominal = load_uncertainty_set("4x").nominal
    poses = np.column_stack([rng.uniform(100.0, 2000.0, 24), rng.uniform(-60.0, 60.0, 24),
                             np.radians(180.0 + rng.uniform(-12, 12, 24))])
    offsets = list(rng.choice([200.0, -200.0], 24))
    leads = ["top" if o > 0 else "bottom" for o in offsets]
    for tol in (prim.TARGET_X_TOL_UM, 0.05):
        commands, ends = prim.t2_commands(poses, offsets, nominal, leads=leads, target_x_um=0.0,
                                          speed_index=prim.SLOW, integrator="ode",
                                          with_ends=True, tol_um=tol)
        run = prim.execute_batch(poses, commands, [prim.nominal_case(nominal)] * 24, nominal,
                                 integrator="ode")
        assert sum(end is not None for end in ends) >= 22
        for j, end in enumerate(ends):
            if end is not None:
                assert np.array_equal(end[0], run.final_poses[j]) and end[1] == run.jammed[j]
                assert abs(end[0][0]) <= tol or commands[j].push_um in (0.0, prim.MAX_PUSH_UM)


def test_the_batched_look_ahead_equals_one_pose_at_a_time():
    """``best_rotations`` over many sensed poses, ``nominal_outcomes`` and ``_aligns`` (the
    search's batched look-ahead) equal ``best_rotation``, ``push_outcome`` and
    ``_align`` pose by pose on fresh planners, bit for bit."""
    uset = load_uncertainty_set("4x")
    planner = Planner(uset)
    poses = [np.array([1900.0, -120.0, math.radians(96.0)]),
             np.array([1500.0, 60.0, math.radians(84.0)]),
             np.array([2100.0, 10.0, math.radians(90.5)]),
             np.array([1900.0, -120.0, math.radians(96.0)])]
    many = planner.best_rotations(poses)
    assert sum(plan is not None for plan in many) >= 3
    for pose, plan in zip(poses, many, strict=True):
        one = Planner(uset).best_rotation(pose)
        assert (plan is None and one is None) or (plan.key == one.key
                                                  and plan.command == one.command)
    pres = Planner(uset).pre_rotation_pushes(poses[0])
    outcomes = planner.nominal_outcomes([poses[0]] * len(pres), [p.command for p in pres])
    for pre, after in zip(pres, outcomes, strict=True):
        one = Planner(uset).push_outcome(poses[0], pre.command)
        assert (after is None and one is None) or np.array_equal(after, one)
    aligns = planner._aligns(poses)
    assert [(a.command, a.note, a.robust) for a in aligns] == [
        (a.command, a.note, a.robust) for a in (Planner(uset)._align(p) for p in poses)]


def test_a_full_cache_drops_its_oldest_entries_and_changes_no_decision():
    """With a tiny :attr:`Planner.cache_max_entries` the caches keep within it (the older
    entries dropped, the newest kept) and every decision is the unbounded planner's."""
    uset = load_uncertainty_set("4x")
    small, large = Planner(uset), Planner(uset)
    small.cache_max_entries = 300
    poses = [np.array([1900.0, -120.0, math.radians(96.0)]),
             np.array([1500.0, 60.0, math.radians(84.0)]),
             np.array([300.0, 20.0, math.radians(172.0)])]
    for pose in poses:
        a, b = small.decide(pose), large.decide(pose)
        assert (a.command, a.step, a.note, a.robust) == (b.command, b.step, b.note, b.robust)
        assert len(small._push_cache) <= 300 and len(small._x_cache) <= 300
    assert len(large._push_cache) > 300
    newest = list(large._push_cache)[-1]
    assert newest in small._push_cache
    cache = {k: k for k in range(300)}
    assert small._make_room(cache, 10) and list(cache) == list(range(150, 300))
    assert not small._make_room(cache, 150)


@pytest.mark.parametrize("theta_deg", [168.0, 172.0, 176.5, 181.0, 185.0, 192.0, 3.0, 12.0])
def test_the_x_translation_cache_agrees_with_the_exact_prediction(theta_deg):
    planner = Planner(load_uncertainty_set("paper"))
    for x, y in ((-300.0, 5.0), (-60.0, 5.0), (200.0, 40.0), (450.0, 40.0), (700.0, 40.0),
                 (1400.0, -220.0), (2000.0, 10.0)):
        pose = np.array([x, y, math.radians(theta_deg) + 0.49 * planner.x_cache_quantum_rad])
        for params in (planner.nominal, planner._corners[0], planner._corners[-1]):
            exact = planner._x_translation_exact(pose, params)
            cached = planner.x_translation_outcome(pose, params)
            assert np.allclose(cached[:2], exact[:2], atol=1.0), (pose, cached, exact)
            assert abs(cached[2] - exact[2]) < math.radians(0.1)


def test_the_rotation_cache_agrees_with_the_exact_push():
    planner = Planner(load_uncertainty_set("paper"))
    rng = np.random.default_rng(3)
    for _ in range(40):
        k = int(rng.integers(len(planner._rotations)))
        cmd = planner._rotations[k][3]
        sensed = np.array([rng.uniform(1200, 2200), rng.uniform(-400, 400),
                           math.radians(rng.uniform(75, 105))])
        q = planner.cache_quantum_rad    # the worst rounding: half a quantum off the grid
        sensed[2] = (round(sensed[2] / q) + 0.49) * q
        case = int(rng.integers(len(planner._rotation_cases)))
        cached = planner.push_outcome(sensed, cmd, case, key=("rotation", k))
        exact = planner.push_outcome(sensed, cmd, case)
        if exact is None:
            assert cached is None
            continue
        assert np.allclose(cached[:2], exact[:2], atol=2.0)     # µm, at the worst rounding
        assert abs(cached[2] - exact[2]) < math.radians(0.1)


@pytest.mark.parametrize("y0", [-250.0, 250.0])
def test_the_y_move_goes_towards_y_zero_in_the_env(y0):
    # one y translation (Fig. 7): the planner's tilt, then its aligning t2, in the
    # noise-free env; the net y must move towards 0
    planner = Planner(load_uncertainty_set("nominal"))
    env = gym.make(ENV_ID, uncertainty="nominal")
    env.reset(seed=0, options={"pose": (2000.0, y0, 0.5 * math.pi)})
    planner.x_reserve_um = -1e9               # force the y-move branch of the paper's plan
    decision = planner._rotate_or_shift(env.unwrapped.state.sensed_pose)
    assert decision.step.startswith("tilt") and "y translation" in decision.step
    env.step(decision.command.as_action())
    env.step(planner._align(env.unwrapped.state.sensed_pose).command.as_action())
    y1 = env.unwrapped.state.true_pose[1]
    assert abs(y1) < abs(y0) - 2.0, (y0, y1)


def test_tilt_labels_follow_lemma1():
    planner = Planner(load_uncertainty_set("paper"))
    sensed = np.array([2000.0, 0.0, 0.5 * math.pi])
    for phi in (math.radians(8.0), -math.radians(8.0), math.radians(40.0)):
        d = planner._tilt(sensed, phi, "")
        res = prim.predict(sensed, d.command, planner.nominal)
        contact = res.modes[:, :2]
        touching = contact[np.any(contact != props.MODE_NONE, axis=1)]
        slid = bool(np.any(touching == props.MODE_SLIDE))
        assert d.step.startswith("tilt (Lemma 1)") == (not slid), (phi, d.step)


def test_the_evaluation_script_records_an_agent_that_raises(tmp_path):
    module = load_script("evaluate_planner", "evaluate_planner")

    class Raising(PlannerAgent):
        calls = 0

        def predict(self, observation, **kw):
            Raising.calls += 1
            if Raising.calls % 2 == 0:
                raise RuntimeError("boom in predict")
            return super().predict(observation, **kw)

    row = module.evaluate("paper", "paper", 4, 0, agent=Raising("paper"))
    assert row["episodes"] == 4 and row["failures"].get("agent error", 0) >= 1
    errors = [f for f in row["failed_episodes"] if f["cause"] == "agent error"]
    assert errors and all("boom in predict" in f["error"] for f in errors)


def test_check_task_evaluates_the_rotation_separation():
    planner = Planner(load_uncertainty_set("paper"))
    conds, failed = planner.check_task()
    key = next(k for k in conds if k.startswith("step2: rotation separation"))
    value, bound, ok = conds[key]
    assert ok and value >= bound and key not in failed
    planner.dv_um = bound - 1.0              # a separation below the corrected eq. 6
    conds, failed = planner.check_task()
    assert key in failed


def test_narrower_fallback_takes_a_push_robust_under_the_halved_set():
    """Under 4x no push from the paper's start is robust; with fall-back levels the
    planner takes a push robust under a halved set and says which, and 0 levels keeps
    the least-bad choice."""
    pose = np.array([2060.4, -9.2, 0.5 * math.pi])
    four = load_uncertainty_set("4x")
    plain = Planner(four).decide(pose)
    assert plain.robust is False and plain.robust_for is None
    cascade = Planner(four, fallback_levels=2)
    d = cascade.decide(pose)
    assert d.robust is False and d.robust_for in (cascade.narrower.uset.name,
                                                  cascade.narrower.narrower.uset.name)
    assert f"robust under {d.robust_for}" in d.note
    assert cascade.narrower.uset.sensing_position_um == 0.5 * four.sensing_position_um
    # the push is what the narrower planner decides on its own
    assert d.robust_for != cascade.narrower.uset.name or \
        cascade.narrower.decide(pose).command == d.command
    assert Planner(load_uncertainty_set("paper")).decide(pose).robust_for == "paper"
    with pytest.raises(ValueError, match="fallback_levels"):
        Planner(four, fallback_levels=-1)


def test_plans_that_jam_in_a_case_rank_below_jam_free_ones():
    cmd = prim.make_command(0.0, 100.0)
    jamming = RotationPlan(math.inf, "cw", cmd, True, 0.6)
    missing = RotationPlan(120.0, "cw", cmd, True, 0.3)
    robust = RotationPlan(50.0, "ccw", cmd, True, 1.0)
    assert jamming.jams and not missing.jams and robust.robust
    assert sorted([jamming, missing, robust], key=lambda p: p.key) == [robust, missing, jamming]
    # among jam-free plans the pass fraction decides, then the worst miss
    better = RotationPlan(200.0, "cw", cmd, True, 0.5)
    assert better.key < missing.key


def test_a_push_before_the_rotation_must_beat_rotating_now_by_the_gain():
    """``search`` compares a plan that pushes before its rotation with its pass fraction
    lowered by ``push_first_gain`` unless it is robust: 5 % more of the cases does not beat
    rotating now, 15 % more does, and robust plans keep their order by worst miss."""
    planner = Planner(load_uncertainty_set("4x"))
    assert planner.push_first_gain == pytest.approx(0.1)
    rotate_now = RotationPlan(300.0, "ccw", None, True, 0.60, False).key
    slightly = RotationPlan(300.0, "ccw", None, True, 0.65, False).key
    clearly = RotationPlan(300.0, "ccw", None, True, 0.75, False).key
    assert slightly < rotate_now and not planner._push_first(slightly) < rotate_now
    assert planner._push_first(clearly) < rotate_now
    robust = RotationPlan(40.0, "ccw", None, True, 1.0, False).key
    assert planner._push_first(robust) == robust


def test_first_two_point_sample_finds_both_dtp_tips_sticking():
    stick, slide, none = props.MODE_STICK, props.MODE_SLIDE, props.MODE_NONE
    modes = np.array([[none, none, none], [stick, none, none], [stick, slide, none],
                      [stick, stick, none], [stick, stick, stick]], dtype=np.int8)
    assert prim.first_two_point_sample(modes) == 3
    assert prim.first_two_point_sample(modes[:3]) is None


@pytest.mark.parametrize("integrator", ["fixed", "ode"])
def test_probe_travels_equal_the_readable_probe_reading(integrator):
    """The compiled reading of ``t2_commands``' probes (``_probe_kernel.probe_travels``)
    gives, bit for bit, the travel and slope of ``probe_oracle.push_to_x_um`` where the probe's centre
    crosses the target, and else the travel to two-point contact
    (``first_two_point_sample``) plus the extra (400 µm when there is none), on probes
    that cross, that never reach the target and that start past it."""
    from probe_oracle import push_to_x_um

    from meso_gym.planning._probe_kernel import probe_travels

    rng = np.random.default_rng(11)
    nominal = load_uncertainty_set("4x").nominal
    n = 40
    poses = np.column_stack([rng.uniform(-100.0, 2000.0, n), rng.uniform(-60.0, 60.0, n),
                             np.radians(180.0 + rng.uniform(-15, 15, n))])
    tops = rng.uniform(-300.0, 300.0, n)
    probes = prim.execute_batch(poses, [prim.make_command(t, prim.MAX_PUSH_UM, prim.SLOW) for t in tops],
                                [prim.nominal_case(nominal)] * n, nominal, integrator=integrator,
                                record_um=prim.PROBE_RECORD_UM, records=True)
    speed = prim.SPEEDS_UM_S[prim.SLOW]
    crossed = fell_back = 0
    for target in (None, 0.0, -1900.0):
        travel, slope, crossing = probe_travels(*probes.records, 0.0 if target is None else target,
                                      target is not None, speed, 30.0, props.MODE_STICK,
                                      *prim.SLOPE_RANGE)
        for j in range(n):
            times_s, rec_poses, modes = probes.record(j)
            at = None if target is None else push_to_x_um(times_s, rec_poses[:, 0], target, speed)
            if at is None:
                both = prim.first_two_point_sample(modes)
                want = ((times_s[both] * speed if both is not None else 400.0) + 30.0, -1.0)
                fell_back += 1
            else:
                want = at
                crossed += 1
            assert (travel[j], slope[j]) == want, (target, j)
            assert math.isnan(crossing[j]) == (at is None), (target, j)
    assert crossed > 20 and fell_back > n + 10


def test_clipped_push_is_make_commands_clip():
    """``t2_commands``' array clip of its pushes gives ``make_command``'s push lengths,
    signed zeros and both ends included, and its error for a push that is not finite."""
    pushes = np.array([-5.0, -0.0, 0.0, 1e-300, 350.25, 2000.0, 2000.5, 1e9])
    clipped = prim._clipped_push(pushes)
    for value, got in zip(pushes, clipped, strict=True):
        want = prim.make_command(0.0, float(value)).push_um
        assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), value
    with pytest.raises(ValueError, match="not finite"):
        prim._clipped_push(np.array([1.0, math.nan]))


@pytest.mark.parametrize("extra_um", [prim.PROBE_CUT_EXTRA_UM, 50.0, 300.0])
def test_a_cut_probe_gives_the_full_probes_commands(monkeypatch, extra_um):
    """``t2_commands`` with the ODE integrator and a target probes only
    ``PROBE_CUT_EXTRA_UM`` past the centre's distance to the target, and in full where
    the crossing is not found before the probe's last longest step: the commands and
    their predictions are the full-range probe's, bit for bit (a short extra makes most
    poses fall back)."""
    rng = np.random.default_rng(5)
    nominal = load_uncertainty_set("4x").nominal
    n = 48
    poses = np.column_stack([rng.uniform(-80.0, 1900.0, n), rng.uniform(-60.0, 60.0, n),
                             np.radians(180.0 + rng.uniform(-14, 14, n))])
    offsets = list(rng.choice([200.0, -200.0], n))
    leads = ["top" if o > 0 else "bottom" for o in offsets]

    probes = []  # the probe lengths of each probe batch (the batches that keep records)
    execute_batch = prim.execute_batch

    def recording(poses_, commands_, *args, **kw):
        if kw.get("records"):
            probes.append(np.asarray(commands_.push_um).copy())
        return execute_batch(poses_, commands_, *args, **kw)

    monkeypatch.setattr(prim, "execute_batch", recording)

    def plan(extra):
        monkeypatch.setattr(prim, "PROBE_CUT_EXTRA_UM", extra)
        probes.clear()
        return prim.t2_commands(poses, offsets, nominal, leads=leads, target_x_um=0.0,
                                speed_index=prim.SLOW, integrator="ode", with_ends=True,
                                tol_um=0.05)

    full_commands, full_ends = plan(1e9)  # every probe the full range
    assert len(probes) == 1 and (probes[0] == prim.MAX_PUSH_UM).all()
    commands, ends = plan(extra_um)
    assert (probes[0] < prim.MAX_PUSH_UM).sum() > n // 3  # most probes were cut short
    if extra_um < 100.0:  # too short for most crossings: those poses probed again in full
        assert len(probes) == 2 and (probes[1] == prim.MAX_PUSH_UM).all() and probes[1].size > n // 3
    assert commands == full_commands
    for end, want in zip(ends, full_ends, strict=True):
        assert (end is None and want is None) or (np.array_equal(end[0], want[0])
                                                  and end[1] == want[1])
