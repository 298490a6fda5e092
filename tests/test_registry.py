"""agents.load_agent: the specs, their agents, and clear errors for bad ones."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
import meso_gym  # noqa: F401
from agents.planner import PlannerAgent
from agents.random_agent import RandomAgent
from agents.registry import SPEC_FORMS, NominalPlannerAgent, load_agent, parse_spec
from meso_gym.envs import ENV_ID
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES


def test_load_agent_is_reexported():
    assert agents.load_agent is load_agent


@pytest.mark.parametrize("spec, cls, uset", [
    ("random", RandomAgent, None),
    ("nominal-planner", NominalPlannerAgent, "paper"),
    *[(f"planner:{s}", PlannerAgent, s) for s in UNCERTAINTY_SET_NAMES],
])
def test_specs_give_agents_with_native_actions(spec, cls, uset):
    agent = load_agent(spec)
    assert type(agent) is cls
    if uset is not None:
        assert agent.uncertainty.name == uset
    env = gym.make(ENV_ID, uncertainty="paper", init="paper")
    obs, _ = env.reset(seed=3)
    action, state = agent.predict(obs, state=None, episode_start=np.array([True]), deterministic=True)
    assert state is None
    assert env.action_space.contains(
        {k: (np.asarray(v, np.float32) if k.endswith("_um") else v) for k, v in action.items()})
    env.step(action)


@pytest.mark.parametrize("spec, parsed", [
    ("planner:2x", ("planner", "2x", None)), ("ppo:paper", ("ppo", "paper", None)),
    ("ppo:4x:seed3", ("ppo", "4x", 3)), ("random", ("random", None, None)),
    ("nominal-planner", ("nominal-planner", None, None)), (" planner:paper ", ("planner", "paper", None)),
    ("planner:2x:fixed-t2", ("planner-fixed-t2", "2x", None)),
    ("planner:4x:narrower", ("planner-narrower", "4x", None)),
    ("planner:paper:open-loop", ("planner-open-loop", "paper", None)),
    ("paper-plan", ("paper-plan", None, None)),
    ("paper-plan:corrected-dv", ("paper-plan-corrected-dv", None, None)),
])
def test_parse_spec(spec, parsed):
    assert parse_spec(spec) == parsed


@pytest.mark.parametrize("spec", ["", "planner", "planner:5x", "planner:paper:seed1", "ppo", "ppo:8x",
                                  "ppo:paper:3", "ppo:paper:seed", "ppo:paper:seed-1",
                                  "ppo:paper:seed1:x", "random:1", "nominal-planner:paper", "sac:paper",
                                  "planner:paper:closed-loop", "paper-plan:paper"])
def test_bad_specs_name_the_spec_and_the_valid_forms(spec):
    with pytest.raises(ValueError) as err:
        load_agent(spec)
    message = str(err.value)
    assert repr(spec) in message
    assert all(form in message for form in SPEC_FORMS)
    assert all(name in message for name in UNCERTAINTY_SET_NAMES)


def test_ppo_without_a_committed_model_is_a_clear_error():
    # no training seed 987654 is ever committed
    with pytest.raises(FileNotFoundError, match="'ppo:paper:seed987654'"):
        load_agent("ppo:paper:seed987654")


def test_random_agent_is_reproducible_per_episode_seed():
    def actions(agent, seed, n=4):
        agent.reset(seed)
        out = []
        for _ in range(n):
            a, _ = agent.predict(np.zeros(5, np.float32))
            out.append(tuple(float(np.asarray(a[k])) for k in sorted(a)))
        return out

    a, b = load_agent("random"), load_agent("random")
    first = actions(a, 7)
    actions(a, 8)                        # another episode in between changes nothing
    assert actions(a, 7) == first == actions(b, 7)
    assert actions(b, 8) != first
    batch, _ = a.predict(np.zeros((3, 5), np.float32))
    assert len(batch) == 3


def test_nominal_planner_never_looks_at_the_parameter_corners(monkeypatch):
    import meso_gym.planning.primitives as prim
    import meso_gym.planning.properties as props

    robust, nominal = load_agent("planner:paper"), load_agent("nominal-planner")
    assert robust.planner.robust and not nominal.planner.robust
    assert nominal.planner.dv_um < robust.planner.dv_um   # no placement-error margin
    seen = []
    execute, lemma3 = prim.execute, props.lemma3_holds

    def recording_execute(pose, command, case, nominal_params, **kw):
        seen.append((case.params, tuple(case.sensing), tuple(case.dtp_error_um)))
        return execute(pose, command, case, nominal_params, **kw)

    def recording_lemma3(delta, d2, params, *args, **kw):
        seen.append((params, (), ()))
        return lemma3(delta, d2, params, *args, **kw)

    execute_batch = prim.execute_batch

    def recording_execute_batch(poses, commands, cases, nominal_params, **kw):
        seen.extend((c.params, tuple(c.sensing), tuple(c.dtp_error_um)) for c in cases)
        return execute_batch(poses, commands, cases, nominal_params, **kw)

    monkeypatch.setattr(prim, "execute", recording_execute)
    monkeypatch.setattr(prim, "execute_batch", recording_execute_batch)
    monkeypatch.setattr(props, "lemma3_holds", recording_lemma3)
    env = gym.make(ENV_ID, uncertainty="paper", init="wide")
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        action, _ = nominal.predict(obs)
        env.step(action)
    nom = nominal.uncertainty.nominal
    nominal_or_mirror = (nom, nom.replace(beta=-nom.beta))  # Lemma 3's bottom-lead mirror
    assert seen and all(p in nominal_or_mirror and not any(s) and not any(e) for p, s, e in seen)
    seen.clear()
    robust.predict(obs)   # while the robust planner checks corners and sensing errors
    assert any(p not in nominal_or_mirror for p, _, _ in seen) and any(any(s) for _, s, _ in seen)


def test_ppo_specs_dispatch_to_load_ppo_agent(monkeypatch):
    import agents.ppo_agent

    calls = []
    monkeypatch.setattr(agents.ppo_agent, "load_ppo_agent",
                        lambda train_set, seed: calls.append((train_set, seed)))
    load_agent("ppo:paper")
    load_agent("ppo:2x:seed3")
    assert calls == [("paper", None), ("2x", 3)]
