"""agents.load_agent: the specs, their agents, and clear errors for bad ones."""

from __future__ import annotations

import json
import re
import shutil
import types
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
import meso_gym  # noqa: F401
from agents.planner import PlannerAgent
from agents.ppo_agent import MODELS_DIR, PPOAgent
from agents.random_agent import RandomAgent
from agents.registry import (
    SPEC_FORMS,
    MarginPlannerAgent,
    NominalPlannerAgent,
    load_agent,
    model_files,
    parse_spec,
    run_folder,
)
from meso_gym.envs import ENV_ID
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

ROOT = Path(__file__).resolve().parent.parent


def test_load_agent_is_reexported():
    assert agents.load_agent is load_agent


@pytest.mark.parametrize("spec, cls, uset", [
    ("random", RandomAgent, None),
    ("nominal-planner", NominalPlannerAgent, "paper"),
    ("margin-planner", MarginPlannerAgent, "paper"),
    ("margin-planner:4x", MarginPlannerAgent, "4x"),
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
    ("margin-planner", ("margin-planner", "paper", None)),
    ("margin-planner:2x", ("margin-planner", "2x", None)),
])
def test_parse_spec(spec, parsed):
    assert parse_spec(spec) == parsed


@pytest.mark.parametrize("spec", ["", "planner", "planner:5x", "planner:paper:seed1", "ppo", "ppo:8x",
                                  "ppo:paper:3", "ppo:paper:seed", "ppo:paper:seed-1",
                                  "ppo:paper:seed1:x", "random:1", "nominal-planner:paper", "sac:paper",
                                  "planner:paper:closed-loop", "paper-plan:paper", "margin-planner:5x",
                                  "margin-planner:paper:fixed-t2"])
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
    def fake_load(train_set, seed, models_dir):
        calls.append((train_set, seed, models_dir.name))
        return types.SimpleNamespace()

    monkeypatch.setattr(agents.ppo_agent, "load_ppo_agent", fake_load)
    assert load_agent(" ppo:paper").name == "ppo:paper"
    load_agent("ppo:2x:seed3")
    load_agent("ppo-v2:4x:seed1")
    assert calls == [("paper", None, "ppo"), ("2x", 3, "ppo"), ("4x", 1, "ppo_v2")]


def test_ppo_v2_specs_load_the_runs_trained_on_v2():
    assert parse_spec("ppo-v2:paper") == ("ppo-v2", "paper", None)
    assert parse_spec("ppo-v2:paper:seed2") == ("ppo-v2", "paper", 2)
    agent = load_agent("ppo-v2:paper:seed0")
    assert agent.run_dir == ROOT / "models" / "ppo_v2" / "paper" / "seed0"
    with pytest.raises(ValueError, match="seed<k>"):
        parse_spec("ppo-v2:paper:3")


# ---- run folders ------------------------------------------------------------------------------
@pytest.mark.parametrize("spec, folder", [
    ("ppo:/tmp/run", "/tmp/run"), ("ppo:./run", "./run"), ("ppo:~/runs/a", "~/runs/a"),
    ("ppo:runs/ppo/smoke/seed0", "runs/ppo/smoke/seed0"), (" runs/ppo/smoke/seed0 ", "runs/ppo/smoke/seed0"),
    ("./run", "./run"), ("/abs/run:with-colon", "/abs/run:with-colon"), ("ppo:paper", None),
    ("ppo:paper:seed1", None), ("planner:./x", None), ("paper", None), ("random", None),
])
def test_run_folder_specs(spec, folder):
    assert run_folder(spec) == (None if folder is None else Path(folder))
    if folder is not None:
        assert parse_spec(spec) == ("ppo", None, None)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> Path:
    """A tiny trained run folder: configs/ppo/smoke.yaml for one rollout (512 steps)."""
    from agents.training import train

    out = tmp_path_factory.mktemp("smoke") / "run"
    train(ROOT / "configs" / "ppo" / "smoke.yaml", out_dir=out, n_timesteps=512, progress=False)
    return out


def test_a_run_folder_acts_as_its_model_loaded_by_hand(smoke_run):
    """``ppo:<folder>`` and the bare folder play an episode exactly as the folder's SB3 model
    with training.load_normalizer and the config's own action wrapper, stepped by hand."""
    from stable_baselines3 import PPO

    from agents.training import load_config, load_normalizer, make_env

    config = load_config(smoke_run / "config.yaml")
    model = PPO.load(smoke_run / "best_model.zip", device="cpu")
    normalize = load_normalizer(smoke_run / "best_vecnormalize.pkl")
    assert normalize is not None   # the smoke config normalizes observations
    wrapped = make_env(config.env_id, config.env_kwargs, config.hyperparams["env_wrapper"])
    native = gym.make(ENV_ID, **config.env_kwargs)

    def by_hand(seed):
        obs, _ = wrapped.reset(seed=seed)
        trace, done = [obs], False
        while not done:
            flat, _ = model.predict(normalize(obs[None].astype(np.float32)), deterministic=True)
            obs, reward, terminated, truncated, _ = wrapped.step(flat[0])
            trace.append((obs, reward))
            done = terminated or truncated
        return trace

    def by_spec(agent, seed):
        obs, _ = native.reset(seed=seed)
        trace, done, first = [obs], False, True
        while not done:
            action, _ = agent.predict(obs, episode_start=np.array([first]))
            obs, reward, terminated, truncated, _ = native.step(action)
            trace.append((obs, reward))
            done, first = terminated or truncated, False
        return trace

    for spec in (f"ppo:{smoke_run}", str(smoke_run)):
        agent = load_agent(spec)
        assert type(agent) is PPOAgent and agent.name == spec
        for seed in (3, 4):
            expected, got = by_hand(seed), by_spec(agent, seed)
            assert len(got) == len(expected) > 1
            np.testing.assert_array_equal(got[0], expected[0])
            for (o, r), (o_ref, r_ref) in zip(got[1:], expected[1:], strict=True):
                np.testing.assert_array_equal(o, o_ref)
                assert r == r_ref


def test_model_files_are_what_a_ppo_spec_loads(smoke_run):
    names = ["config.yaml", "best_model.zip", "best_vecnormalize.pkl"]
    assert model_files(f"ppo:{smoke_run}") == [smoke_run / n for n in names]
    assert model_files(str(smoke_run)) == [smoke_run / n for n in names]
    best = json.loads((MODELS_DIR / "paper" / "best.json").read_text())["seed"]
    assert model_files("ppo:paper") == [MODELS_DIR / "paper" / f"seed{best}" / n for n in names]
    assert model_files("ppo:paper:seed0") == [MODELS_DIR / "paper" / "seed0" / n for n in names]
    with pytest.raises(ValueError, match="'planner:paper' is not a PPO spec"):
        model_files("planner:paper")
    with pytest.raises(FileNotFoundError, match="seed 987654"):
        model_files("ppo:paper:seed987654")


def test_run_folder_errors_name_the_spec_and_the_problem(smoke_run, tmp_path):
    missing = tmp_path / "no-such-run"
    with pytest.raises(FileNotFoundError, match=f"'ppo:{missing}'.*it does not exist"):
        load_agent(f"ppo:{missing}")
    with pytest.raises(FileNotFoundError, match="it does not exist"):
        model_files(str(missing))
    (tmp_path / "a-file").write_text("")
    with pytest.raises(FileNotFoundError, match="it is a file"):
        load_agent(str(tmp_path / "a-file"))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="no best_model.zip in .*empty'.*not a finished training run"):
        load_agent(f"ppo:{empty}")
    unfinished = tmp_path / "unfinished"
    (unfinished / "checkpoints").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="--resume"):
        load_agent(str(unfinished))
    no_config = tmp_path / "no-config"
    no_config.mkdir()
    shutil.copy(smoke_run / "best_model.zip", no_config)
    with pytest.raises(FileNotFoundError, match="no config.yaml in .*no-config'"):
        load_agent(f"ppo:{no_config}")


# ---- observations -----------------------------------------------------------------------------
BAD_OBSERVATIONS = [
    (np.zeros(4, np.float32), r"shape \(5,\).*got shape \(4,\)"),
    (np.zeros((2, 4), np.float32), r"shape \(5,\).*got shape \(2, 4\)"),
    (np.zeros((1, 1, 5), np.float32), r"got shape \(1, 1, 5\)"),
    (np.array([0.1, np.nan, 1.0, 0.0, 1.0], np.float32), r"non-finite entries: entry 1 \(y/sy\) = nan"),
    (np.array([[0.1, 0.0, 1.0, 0.0, 1.0], [0.0, 0.0, np.inf, 0.0, -np.inf]], np.float32),
     r"row 1 entry 2 \(cos 2θ\) = inf, row 1 entry 4 \(pushes_left\) = -inf"),
    ("not an observation", r"numeric array of shape \(5,\)"),
]


@pytest.mark.parametrize("obs, message", BAD_OBSERVATIONS)
@pytest.mark.parametrize("spec", ["random", "planner:paper", "planner:paper:open-loop", "ppo:paper"])
def test_agents_reject_bad_observations_by_name(spec, obs, message):
    agent = load_agent(spec)
    with pytest.raises(ValueError, match=message) as err:
        agent.predict(obs, episode_start=np.array([True]))
    assert str(err.value).startswith(f"{spec}: ")


def test_a_run_folder_agent_rejects_bad_observations(smoke_run):
    agent = load_agent(str(smoke_run))
    with pytest.raises(ValueError, match=rf"^{re.escape(str(smoke_run))}: .*entry 0 \(x/sx\) = nan"):
        agent.predict(np.array([np.nan, 0.0, 1.0, 0.0, 1.0], np.float32))


def test_agents_built_by_hand_are_named_in_the_error():
    from agents.ablations import OpenLoopPlannerAgent

    for agent, name in ((RandomAgent(seed=2), "RandomAgent(seed=2)"),
                        (PlannerAgent("2x"), "PlannerAgent('2x')"),
                        (OpenLoopPlannerAgent("paper"), "OpenLoopPlannerAgent('paper')")):
        with pytest.raises(ValueError, match=re.escape(name) + r": an observation has shape \(5,\)"):
            agent.predict(np.zeros(4))


def test_good_observations_still_pass_in_their_own_dtype():
    env = gym.make(ENV_ID, uncertainty="paper", init="paper")
    obs, _ = env.reset(seed=5)
    planner = load_agent("planner:paper")
    one, _ = planner.predict(obs)
    from_list, _ = planner.predict(obs.tolist())
    batch, _ = planner.predict(obs[None])
    assert one == from_list == batch[0]
    open_loop = load_agent("planner:paper:open-loop")
    batch, _ = open_loop.predict(obs[None], episode_start=np.array([True]))
    assert len(batch) == 1
    with pytest.raises(ValueError, match="one observation at a time, got a batch of 2"):
        open_loop.predict(np.stack([obs, obs]))


def test_hybrid_specs_load_the_runs_over_primitives(tmp_path, monkeypatch):
    import agents.ppo_agent

    assert parse_spec("hybrid:paper:seed1") == ("hybrid", "paper", 1)
    calls = []
    monkeypatch.setattr(agents.ppo_agent, "load_ppo_agent",
                        lambda s, k, d: calls.append((s, k, d.name)) or types.SimpleNamespace())
    load_agent("hybrid:4x")
    assert calls == [("4x", None, "hybrid")]
