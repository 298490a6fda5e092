"""Robust search (IV-C) and the planner agent through the environment."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import meso_gym  # noqa: F401
from agents.planner import PlannerAgent
from meso_gym.planning.planner import Planner
from meso_gym.planning.robust_search import grid, robust_search
from meso_gym.task import sensed_pose_from_observation
from meso_gym.uncertainty import load_uncertainty_set


def test_grid_and_search_on_a_known_set():
    pts = grid([0.0], [8.0], [4.0])
    assert np.allclose(pts[:, 0], [0.0, 4.0, 8.0])
    # property: |u - 3| + |case| < 1 ; robust iff the margins fit
    ok = lambda u, c: abs(u[0] - 3.0) + (0.0 if c is None else c) < 1.0  # noqa: E731
    found = robust_search(ok, [0.0], [8.0], [0.25], [0.5, -0.5], nominal=None)
    assert found.found and abs(found.input[0] - 3.0) + 0.5 < 1.0
    none = robust_search(lambda u, c: abs(u[0] - 3.0) + (0 if c is None else abs(c)) < 1.0,
                         [0.0], [8.0], [0.25], [1.5])
    assert not none.found and "none keeps" in none.reason


def test_robust_t2_offset_exists_for_paper_and_not_for_a_wide_set():
    paper = Planner(load_uncertainty_set("paper"))
    offset, lead = paper.robust_t2_offset(math.pi - math.radians(5.0), "short")
    assert offset is not None and lead == "top"
    wide = Planner(load_uncertainty_set("paper").scaled(8.0))
    assert wide.robust_t2_offset(math.pi - math.radians(5.0), "short")[0] is None


def test_check_task_reports_failing_conditions():
    _, failed = Planner(load_uncertainty_set("paper")).check_task()
    assert failed == []
    _, failed = Planner(load_uncertainty_set("paper").scaled(8.0)).check_task()
    assert failed


def test_agent_solves_the_paper_task():
    env = gym.make("meso_gym/PegInHole-v1", uncertainty="paper", init="paper")
    agent = PlannerAgent("paper")
    wins = 0
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert np.allclose(sensed_pose_from_observation(obs)[:2], info["sensed_pose"][:2], atol=1e-3)
        for _ in range(10):
            action, _ = agent.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        wins += int(info["is_success"])
    assert wins == 20


def test_search_over_whole_levels_equals_the_point_by_point_search():
    """``robust_search_many`` returns ``robust_search``'s input and fallback on random
    properties (1-D and 2-D boxes, with and without robust inputs), case by case and with
    every case's table at once (``admissible_all``)."""
    from meso_gym.planning.robust_search import robust_search_many

    rng = np.random.default_rng(4)
    found = fell_back = 0
    for trial in range(60):
        dim = 1 + trial % 2
        low, high = rng.uniform(-100, 0, dim), rng.uniform(10, 100, dim)
        centres = rng.uniform(low, high, (6, dim))
        radius = rng.uniform(5.0, 60.0, 6)

        def many(points, case, centres=centres, radius=radius):
            c = 0 if case is None else case
            return np.linalg.norm(points - centres[c], axis=1) < radius[c] + (10.0 if c == 0 else 0.0)

        cases = list(range(1, 1 + trial % 6))
        pref = None if trial % 3 else list(rng.uniform(low, high))
        a = robust_search(lambda u, c: bool(many(u[None], c)[0]), low, high, [2.0] * dim, cases,
                          preferred=pref, fallback=True)
        b = robust_search_many(many, low, high, [2.0] * dim, cases, preferred=pref, fallback=True)
        # every case at once (the planner's compiled Lemma 3 table) answers the same
        c = robust_search_many(None, low, high, [2.0] * dim, cases, preferred=pref, fallback=True,
                               admissible_all=lambda pts, cs=cases: [many(pts, k) for k in (None, *cs)])
        assert (b.input is None) == (c.input is None) and b.reason == c.reason
        assert all(np.array_equal(getattr(b, k), getattr(c, k)) for k in ("input", "fallback"))
        assert b.fallback_pass_fraction == c.fallback_pass_fraction
        assert (a.input is None) == (b.input is None)
        if a.input is not None:
            found += 1
            assert np.array_equal(a.input, b.input) and np.array_equal(a.dispersion, b.dispersion)
        else:
            assert a.reason == b.reason
            assert (a.fallback is None) == (b.fallback is None)
            if a.fallback is not None:
                fell_back += 1
                assert np.array_equal(a.fallback, b.fallback)
                assert a.fallback_pass_fraction == b.fallback_pass_fraction
    assert found and fell_back
