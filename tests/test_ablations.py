"""The planner's ablations (agents.ablations) do what their names say."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from episodes import play_episode

import meso_gym  # noqa: F401  (registers the env)
from agents.registry import load_agent
from meso_gym.envs import ENV_ID, ENV_ID_V2
from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props


@pytest.mark.parametrize("spec", ["planner:paper:fixed-t2", "planner:2x:open-loop", "paper-plan",
                                  "paper-plan:corrected-dv"])
def test_ablations_play_valid_episodes(spec):
    agent = load_agent(spec)
    env = gym.make(ENV_ID, uncertainty="paper", init="paper")
    obs, _ = env.reset(seed=1)
    done, first = False, True
    while not done:
        action, _ = agent.predict(obs, episode_start=np.array([first]))
        first = False
        assert env.action_space.contains(action)
        obs, _, term, trunc, _ = env.step(action)
        done = term or trunc


def test_paper_plan_uses_the_printed_or_the_corrected_separation():
    printed, corrected = load_agent("paper-plan"), load_agent("paper-plan:corrected-dv")
    assert printed.planner.dv_um == pytest.approx(837.0 + 20.0)   # d_w + 2s + 2c
    assert corrected.planner.dv_um == pytest.approx(prim.rotation_separation(corrected.uncertainty))
    d = printed.planner.decide(np.array([2060.0, -10.0, 0.5 * math.pi + printed.planner.nominal.beta]))
    assert d.step == "rotation (eq. 6-7)"
    assert d.command.stp_height_um == pytest.approx(-0.5 * 857.0)   # centred: offset 0


def test_fixed_t2_skips_the_lemma3_search(monkeypatch):
    agent = load_agent("planner:paper:fixed-t2")
    calls = []
    monkeypatch.setattr(props, "lemma3_holds", lambda *a, **k: calls.append(a) or True)
    d = agent.planner._x_translation(np.array([900.0, 0.0, math.pi - math.radians(4.0)]))
    assert "fixed t2 offset +300" in d.note and not calls


def test_open_loop_replays_its_first_plan_whatever_it_observes():
    agent = load_agent("planner:paper:open-loop")
    env = gym.make(ENV_ID, uncertainty="paper", init="paper")
    obs, _ = env.reset(seed=3)
    first, _ = agent.predict(obs, episode_start=np.array([True]))
    plan = [d.command.as_action() for d in agent._plan]
    assert first == plan[0] and len(plan) >= 2
    noise = np.array([0.2, -0.2, 0.0, 0.0, -0.1], np.float32)  # a different pose, mid-episode
    second, _ = agent.predict(obs + noise, episode_start=np.array([False]))
    assert second == plan[1]
    # a new episode plans again
    again, _ = agent.predict(obs, episode_start=np.array([True]))
    assert again == plan[0] and agent._next == 1


# ---- the margin-only baseline against the zero-margin nominal planner --------------------------
def rotation_separation_of(command, nominal) -> float:
    """The tips' vertical separation of an STP/DTP rotation command (µm): from the DTP's pushing
    tip (its bottom tip for a counter-clockwise set-up, the STP below; its top tip for a
    clockwise one, the STP above) to the STP."""
    top, stp = command.dtp_height_um, command.stp_height_um
    if stp < top:
        return top - nominal.d4 * math.cos(nominal.beta) - stp
    return stp - top


def test_margin_planner_differs_from_the_nominal_planner_only_in_its_separation():
    margin, nominal = load_agent("margin-planner"), load_agent("nominal-planner")
    nom = nominal.planner.nominal
    assert margin.planner.nominal == nom and not margin.planner.robust and not nominal.planner.robust
    assert margin.planner.dv_um == pytest.approx(prim.rotation_separation(margin.uncertainty))
    assert margin.planner.dv_um - nominal.planner.dv_um == pytest.approx(18.19, abs=0.01)
    env = gym.make(ENV_ID, uncertainty="paper", init="wide")
    rotations = same = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:   # the nominal planner's episode; both decide on each of its observations
            ours, theirs = margin.decide(obs), nominal.decide(obs)
            if prim.pushed_edge(theirs_theta := float(0.5 * math.atan2(obs[3], obs[2]) % math.pi)) == "short":
                assert ours.command == theirs.command, theirs_theta  # x translations: no rotation
                same += 1
            for d, dv in ((ours, margin.planner.dv_um), (theirs, nominal.planner.dv_um)):
                if d.step.startswith("rotation"):
                    rotations += 1
                    assert rotation_separation_of(d.command, nom) >= dv - 1e-6
            obs, _, term, trunc, _ = env.step(theirs.command.as_action())
            done = term or trunc
    assert same and rotations


def test_margin_planner_succeeds_where_the_nominal_planner_jams():
    """Seeds of the ``paper`` set whose true μ is high enough to jam the nominal planner's
    rotation (found by running both): on v2, where the jam ends the episode as a failure,
    the margin planner solves each without a jam. (On v1 the nominal planner can go on
    after the jam and, since it checks its x translation by its nominal prediction, it
    corrects the y the jam left and succeeds on some of them.)"""
    env = gym.make(ENV_ID_V2, uncertainty="paper", init="paper")

    def play(agent, seed):
        info = play_episode(env, agent, seed)
        return bool(info["is_success"]), int(info["jams"]), float(info["params"]["mu"])

    margin, nominal = load_agent("margin-planner"), load_agent("nominal-planner")
    for seed in (0, 4, 7, 13):
        ok, jams, mu = play(nominal, seed)
        assert not ok and jams >= 1 and mu > nominal.planner.nominal.mu
        assert play(margin, seed)[:2] == (True, 0)
