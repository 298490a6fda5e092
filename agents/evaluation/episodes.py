"""One benchmark episode (:func:`run_episode`, its row :data:`EPISODE_FIELDS`), the env it
runs on, and the names a run is given (test sets, starts). A failure of the agent's own is
the episode's outcome; anything else is a :class:`HarnessError`."""

from __future__ import annotations

import json
import math
import time
import traceback
from collections.abc import Iterable

import gymnasium as gym
import numpy as np

import meso_gym  # noqa: F401  (registers the env)
from agents.signals import reraise_interrupt
from meso_gym.envs import ENV_ID_V1, ENV_ID_V2
from meso_gym.task import INIT_REGIONS, angle_error_pi_rad
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

__all__ = [
    "EPISODE_FIELDS", "TIMING_FIELDS", "OUTCOMES", "HarnessError", "PYMUNK_SUFFIX", "TEST_SET_NAMES",
    "check_test_sets", "split_test_set", "check_inits", "ENV_IDS", "DEFAULT_ENV_ID", "make_env",
    "run_episode"
]

EPISODE_FIELDS = (
    "agent", "test_set", "init", "seed", "success", "outcome", "pushes", "elapsed_s", "jams",
    "x0_um", "y0_um", "theta0_deg", "params",
    "final_x_um", "final_y_um", "final_theta_deg", "position_error_um", "angle_error_deg",
    "decisions", "decision_ms", "episode_s", "episode_cpu_s", "error",
)
"""Columns of an episode row. ``outcome``: ``success``, ``jammed`` (v2: a push jammed,
which ends the episode as a failure), ``fov_exit`` (the part left the field of view),
``out_of_pushes`` (truncated) or ``agent_error``; ``jams``: jammed pushes; ``params``: the
episode's true parameters (``info["params"]`` as JSON); ``x0_um`` …:
the initial true pose; ``decision_ms``: each ``predict`` call's wall time, ``;``-joined;
``episode_s``, ``episode_cpu_s``: the episode's wall and CPU time (the worker's process)."""
TIMING_FIELDS = ("decision_ms", "episode_s", "episode_cpu_s")
"""Measured columns, which differ between two runs of the same cell."""
OUTCOMES = ("success", "jammed", "fov_exit", "out_of_pushes", "agent_error")


class HarnessError(RuntimeError):
    """A failure of the benchmark itself (the env, a worker, the compile, the warm-up, the
    store), not of the agent under test: it stops the run, naming the cell, with the
    original traceback chained (``__cause__``) and, from a worker, in the message."""
_INT_FIELDS = {"seed", "success", "pushes", "jams", "decisions"}
_STR_FIELDS = {"agent", "test_set", "init", "outcome", "params", "decision_ms", "error"}


# ---- validation -------------------------------------------------------------------------
def _check_names(names: Iterable[str], valid: Iterable[str], what: str) -> list[str]:
    names, valid = list(names), list(valid)
    for name in names:
        if name not in valid:
            raise ValueError(f"unknown {what} {name!r}; valid are {', '.join(valid)}")
    if not names:
        raise ValueError(f"no {what} given; valid are {', '.join(valid)}")
    return names


PYMUNK_SUFFIX = "@pymunk"
"""A test set ``<set>@pymunk`` runs the set's episodes on the pymunk engine
(``backend="pymunk"``): the sim-to-sim gap of agents made for the quasi-static model."""
TEST_SET_NAMES = (*UNCERTAINTY_SET_NAMES, *(f"{n}{PYMUNK_SUFFIX}" for n in UNCERTAINTY_SET_NAMES))
"""Every valid test set name, in report order."""


def check_test_sets(names: Iterable[str]) -> list[str]:
    """The test set names, each one of :data:`TEST_SET_NAMES` (an uncertainty set, or one
    with :data:`PYMUNK_SUFFIX`), else a ``ValueError``."""
    return _check_names(names, TEST_SET_NAMES, "test set")


def split_test_set(test_set: str) -> tuple[str, str]:
    """``(uncertainty set, backend)`` of a test set name."""
    if test_set.endswith(PYMUNK_SUFFIX):
        return test_set.removesuffix(PYMUNK_SUFFIX), "pymunk"
    return test_set, "quasi-static"


def check_inits(names: Iterable[str]) -> list[str]:
    """The initial regions, each a key of :data:`INIT_REGIONS`, else a ``ValueError``."""
    return _check_names(names, INIT_REGIONS, "init")


# ---- one episode --------------------------------------------------------------------------
def _traceback() -> str:
    """The current exception's traceback without the lines of ``^`` markers."""
    return "\n".join(line for line in traceback.format_exc().splitlines() if line.strip(" ^~"))


def _in_space(space: gym.Space, action) -> bool:
    """Whether ``action`` is an element of ``space`` (a malformed action that ``contains``
    cannot even compare counts as outside)."""
    try:
        return bool(space.contains(action))
    except Exception:  # noqa: BLE001  (e.g. a dict action with the wrong keys)
        return False


ENV_IDS = {"v1": ENV_ID_V1, "v2": ENV_ID_V2}
"""The env versions a benchmark runs on, by name. v2 (the default) ends an episode as a
failure when a push jams; v1 (jams cost only their time) remakes the published v1 figures."""
DEFAULT_ENV_ID = ENV_ID_V2


def make_env(test_set: str, init: str, env_id: str = DEFAULT_ENV_ID) -> gym.Env:
    """The benchmark's env for a cell (no trajectories recorded in ``info``)."""
    uset, backend = split_test_set(test_set)
    return gym.make(env_id, uncertainty=uset, init=init, record_trajectory=False, backend=backend)


def run_episode(agent, env: gym.Env, seed: int, *, spec: str = "", test_set: str = "",
                init: str = "") -> dict:
    """Play one episode on ``env.reset(seed=seed)`` and return its row (:data:`EPISODE_FIELDS`).

    The agent is re-seeded first when it has ``reset(seed)`` (:class:`agents.random_agent.
    RandomAgent`), so its draws depend only on the seed. Each ``predict`` is timed.
    """
    t_episode, cpu_episode = time.perf_counter(), time.process_time()
    if hasattr(agent, "reset"):
        agent.reset(seed)
    try:
        obs, info = env.reset(seed=seed)
    except Exception as exc:
        reraise_interrupt(exc)
        raise HarnessError(f"env.reset failed in {test_set}/{init}, seed {seed}: {exc!r}") from exc
    x0, y0, theta0 = (float(v) for v in info["true_pose"])
    params = dict(info["params"])
    decision_ms: list[float] = []
    state, error, first = None, "", True
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        try:
            action, state = agent.predict(obs, state=state, episode_start=np.array([first]),
                                          deterministic=True)
        except Exception as exc:  # noqa: BLE001  (the agent's failure is the episode's outcome)
            reraise_interrupt(exc)
            error = "agent.predict: " + _traceback()
            break
        finally:
            decision_ms.append(1000.0 * (time.perf_counter() - t0))
        first = False
        if not _in_space(env.action_space, action):
            error = f"agent.predict returned an action outside the action space: {action!r}"
            break
        try:
            obs, _, terminated, truncated, info = env.step(action)
        except Exception as exc:
            reraise_interrupt(exc)
            raise HarnessError(f"env.step failed on a valid action of {spec!r} in {test_set}/{init}, "
                               f"seed {seed}: {exc!r}") from exc
    x, y, theta = (float(v) for v in info["true_pose"])  # the last state the env reached
    success = not error and bool(info["is_success"])
    if error:
        outcome = "agent_error"
    elif success:
        outcome = "success"
    elif info.get("outcome") == "jammed":  # v2: a jam ended the episode
        outcome = "jammed"
    elif not info["in_view"]:
        outcome = "fov_exit"
    else:
        outcome = "out_of_pushes"
    row = {"agent": spec, "test_set": test_set, "init": init, "seed": int(seed),
           "success": int(success), "outcome": outcome, "pushes": int(info["pushes"]),
           "elapsed_s": float(info["elapsed_s"]), "jams": int(info["jams"]),
           "x0_um": x0, "y0_um": y0, "theta0_deg": math.degrees(theta0),
           "params": json.dumps({k: float(format(v, ".7g")) for k, v in params.items()}, sort_keys=True),
           "final_x_um": x, "final_y_um": y, "final_theta_deg": math.degrees(theta),
           "position_error_um": math.hypot(x, y),
           "angle_error_deg": math.degrees(angle_error_pi_rad(theta)),
           "decisions": len(decision_ms), "decision_ms": ";".join(f"{t:.3f}" for t in decision_ms),
           "episode_s": time.perf_counter() - t_episode,
           "episode_cpu_s": time.process_time() - cpu_episode, "error": error}
    return row
