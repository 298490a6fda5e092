"""The planner's look-ahead search and its two-direction rotation (beyond the paper)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import meso_gym  # noqa: F401  (registers the env)
from agents.planner import PlannerAgent
from meso_gym.planning import pair_rotation as pair
from meso_gym.planning import primitives as prim
from meso_gym.planning.planner import Planner
from meso_gym.uncertainty import load_uncertainty_set


@pytest.fixture(scope="module")
def planner():
    return Planner(load_uncertainty_set("paper"))


@pytest.mark.parametrize("pusher, stp, y0, tilt_deg", [(200.0, -750.0, 40.0, 0.0),
                                                      (450.0, -500.0, -60.0, 8.0)])
def test_cw_rotation_is_the_mirror_image_of_ccw(planner, pusher, stp, y0, tilt_deg):
    # with an aligned DTP (β = 0) the clockwise set-up is the y-mirror of the ccw one:
    # (x, y, θ) -> (x, −y, π − θ) maps one trajectory onto the other
    nominal = planner.nominal.replace(beta=0.0)
    start = np.array([1800.0, y0, 0.5 * math.pi + math.radians(tilt_deg)])
    mirror = np.array([start[0], -start[1], math.pi - start[2]])
    ccw = prim.predict(start, pair.pair_rotation_command("ccw", pusher, stp, nominal), nominal)
    cw = prim.predict(mirror, pair.pair_rotation_command("cw", -pusher, -stp, nominal), nominal)
    a, b = ccw.final_pose, cw.final_pose
    assert abs(a[2] - start[2]) > math.radians(60.0)  # it did rotate
    assert a[0] == pytest.approx(b[0], abs=1.0)
    assert a[1] == pytest.approx(-b[1], abs=1.0)
    assert math.sin(2 * a[2]) == pytest.approx(-math.sin(2 * b[2]), abs=1e-3)


def test_rotation_candidates_respect_the_ranges(planner):
    cands = pair.rotation_candidates(planner.dv_um, planner.nominal)
    assert {c[0] for c in cands} == {"ccw", "cw"}
    for direction, pusher, stp, cmd in cands:
        assert abs(pusher - stp) >= planner.dv_um - 1e-9
        assert abs(cmd.dtp_height_um) <= 1200.0 and abs(cmd.stp_height_um) <= 1200.0
        assert cmd.use_stp and (stp < 0 < cmd.dtp_height_um if direction == "ccw"
                                else cmd.dtp_height_um < 0 < stp)


@pytest.mark.parametrize("pose", [(1400.0, 330.0, 90.0), (1600.0, -330.0, 72.0),
                                  (2100.0, 250.0, 110.0)])
def test_the_plan_the_search_predicts_is_what_the_env_does(planner, pose):
    # an independent path: the noise-free env's transition against the planner's prediction
    start = np.array([pose[0], pose[1], math.radians(pose[2])])
    first = planner.search(start)
    assert first is not None and first.step.startswith("rotation")
    plan_end = planner.predict_plan(start, [first.command, None])
    env = gym.make("meso_gym/PegInHole-v1", uncertainty="nominal")
    env.reset(seed=0, options={"pose": tuple(start)})
    env.step(first.command.as_action())
    sensed = env.unwrapped.state.sensed_pose
    _, _, _, _, info = env.step(planner.decide(sensed).command.as_action())
    assert np.allclose(info["true_pose"][:2], plan_end[:2], atol=2.0)
    assert math.hypot(*plan_end[:2]) < planner.search_accept_um


@pytest.mark.parametrize("pose", [(1300.0, 350.0, 90.0), (1500.0, -350.0, 70.0),
                                  (2100.0, 300.0, 65.0), (1800.0, -380.0, 118.0)])
def test_agent_solves_wide_starts_out_of_the_paper_rotation_reach(pose):
    # |y0| beyond the paper rotation's y reach, tilted up to 30°: solved under the paper's noise
    agent = PlannerAgent("paper")
    env = gym.make("meso_gym/PegInHole-v1", uncertainty="paper")
    start = (pose[0], pose[1], math.radians(pose[2]))
    for seed in range(2):
        obs, info = env.reset(seed=seed, options={"pose": start})
        while True:
            obs, _, term, trunc, info = env.step(agent.predict(obs)[0])
            if term or trunc:
                break
        assert info["is_success"], (pose, seed, info["true_pose"])


# ---- the margin-only baseline's separation (Planner(robust=False, dv_um=...)) --------------
def jam_free_separation_by_root(width_um: float, mu: float) -> float:
    """The smallest tip separation ``d`` at which the rotation's friction cones no longer face
    each other, solved numerically: the along-edge separation ``√(d² − d_w²)`` of the tips
    (normal distance ``d_w``) reaches ``μ d_w``."""
    from scipy.optimize import brentq

    return brentq(lambda d: math.sqrt(d * d - width_um ** 2) - mu * width_um, width_um, 3.0 * width_um,
                  xtol=1e-9)


@pytest.mark.parametrize("name", ["paper", "2x", "4x"])
def test_margin_separation_is_the_robust_closed_form(name):
    from agents.registry import MarginPlannerAgent

    uset = load_uncertainty_set(name)
    mu_max = uset.param_bounds["mu"][1]
    expected = jam_free_separation_by_root(uset.nominal.width, mu_max) + 2.0 * uset.actuation_um + 2.0
    agent = MarginPlannerAgent(name)
    assert agent.planner.dv_um == pytest.approx(expected, abs=1e-6)
    assert agent.planner.dv_um == pytest.approx(prim.rotation_separation(uset))
    assert not agent.planner.robust
    if name == "paper":
        assert agent.planner.dv_um == pytest.approx(901.59, abs=0.01)


def test_margin_separation_keeps_the_worst_mu_rotation_jam_free():
    """At the set's largest μ, the paper's centred rotation at the margin separation less both
    placement errors (the closest the tips can come) runs; at the nominal planner's
    separation it jams."""
    uset = load_uncertainty_set("paper")
    worst = uset.nominal.replace(mu=uset.param_bounds["mu"][1])
    pose = np.array([2060.0, 0.0, 0.5 * math.pi + worst.beta])
    margin = prim.rotation_separation(uset) - 2.0 * uset.actuation_um
    nominal = Planner(uset, robust=False).dv_um
    assert not prim.predict(pose, prim.rotation_command(0.0, margin, worst), worst).jammed
    assert prim.predict(pose, prim.rotation_command(0.0, nominal, worst), worst).jammed


def test_dv_um_is_the_only_thing_it_sets():
    uset = load_uncertainty_set("paper")
    default = Planner(uset, robust=False)
    same = Planner(uset, robust=False, dv_um=default.dv_um)
    wider = Planner(uset, robust=False, dv_um=prim.rotation_separation(uset))
    assert [c[3] for c in same._rotations] == [c[3] for c in default._rotations]
    assert [c[3] for c in wider._rotations] == [c[3] for c in pair.rotation_candidates(wider.dv_um,
                                                                                         uset.nominal)]
    assert not wider._corners and not wider._rotation_cases and not wider._fallback_rotations
    for pose in ([2060.0, 40.0, 0.5 * math.pi + uset.nominal.beta], [2400.0, -300.0, 1.9],
                 [900.0, 20.0, math.pi - 0.05]):
        assert same.decide(np.array(pose)).command == default.decide(np.array(pose)).command
    for bad in (0.0, -5.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="dv_um must be a positive finite separation"):
            Planner(uset, dv_um=bad)


def test_the_nominal_planner_checks_its_x_translation_by_its_nominal_prediction():
    """The non-robust planner's only case is the nominal one: where the plain Lemma 3 x
    translation, simulated directly on the nominal model, ends in the goal it is made; where
    it cannot (the part left 250 µm off in y), the planner chooses the offset by simulation
    or a y correction instead of repeating a push that cannot reach the goal."""
    from meso_gym.task import is_success

    uset = load_uncertainty_set("paper")
    planner = Planner(uset, robust=False)
    for y_um, lands in ((5.0, True), (-250.0, False)):
        pose = np.array([600.0, y_um, math.pi - 0.05])
        offset, lead, _, _ = planner._t2_offset_or_fallback(pose, "short", 300.0)
        plain = prim.t2_command(pose, offset, uset.nominal, lead=lead, target_x_um=0.0,
                                speed_index=prim.SLOW, integrator=planner.integrator)
        end = prim.predict(pose, plain, uset.nominal, integrator=planner.integrator)
        assert (not end.jammed and is_success(end.final_pose)) is lands
        decision = planner.decide(pose)
        if lands:
            assert decision.command == plain and decision.robust is True
        else:
            assert decision.robust is False and "least-bad by simulation" in decision.note
