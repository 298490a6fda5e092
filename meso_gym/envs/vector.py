"""Vector forms of the peg-in-hole environment, over the same functional core.

* :class:`PegInHoleVectorEnv`: a Gymnasium ``VectorEnv``, what
  ``gym.make_vec("meso_gym/PegInHole-v0", num_envs=N)`` returns. Native ``Dict``
  actions batched by key; **next-step autoreset** (like ``SyncVectorEnv``'s default): the
  step after an episode ends resets that sub-env, ignores its action and returns its
  reset observation with reward 0 and both flags false.
* :class:`PegInHoleVecEnv`: a stable-baselines3 ``VecEnv`` with a flat action
  (:mod:`meso_gym.wrappers` codecs); **same-step autoreset** with
  ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]``.

Sub-env ``i`` owns a generator seeded exactly as a single
:class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv` reset with the same seed would be
(``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``, as ``SyncVectorEnv`` and
``DummyVecEnv`` do), and all of them call :func:`~meso_gym.envs.peg_in_hole.initial`
and :func:`~meso_gym.envs.peg_in_hole.transition`, so a vector env agrees step for step
with ``N`` single envs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import VecEnv

from meso_gym.envs import DEFAULT_MAX_PUSHES
from meso_gym.envs.peg_in_hole import (
    ACTION_KEYS,
    PegInHoleConfig,
    PegInHoleEnv,
    PegInHoleState,
    action_space,
    initial,
    make_config,
    observation,
    observation_space,
    parse_action,
    parse_reset_options,
    reward,
    step_info,
    terminal,
    transition,
    truncated,
)
from meso_gym.uncertainty import UncertaintySet


class _SubEnvs:
    """``N`` independent episodes of the functional core: generators, states, limits."""

    def __init__(self, num_envs: int, config: PegInHoleConfig, time_limit: int | None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.config = config
        # a gym.make TimeLimit of `time_limit` steps around each single env, emulated
        self.time_limit = time_limit
        self.rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self.states: list[PegInHoleState | None] = [None] * self.num_envs

    @staticmethod
    def seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
        if seed is None:
            return [None] * n
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"got {len(seeds)} seeds for {n} environments")
        return seeds

    def reset_one(self, i: int, seed: int | None, pose, params):
        if seed is not None or self.rngs[i] is None:
            self.rngs[i], _ = seeding.np_random(seed)
        self.states[i] = initial(self.config, self.rngs[i], pose=pose, params=params)
        return observation(self.config, self.states[i]), step_info(self.config, self.states[i])

    def step_one(self, i: int, command):
        state = self.states[i]
        if state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        nxt = transition(self.config, state, command, self.rngs[i])
        self.states[i] = nxt
        trunc = truncated(self.config, nxt) or (self.time_limit is not None
                                                and nxt.pushes >= self.time_limit)
        return (observation(self.config, nxt), reward(self.config, state, nxt),
                terminal(self.config, nxt), bool(trunc), step_info(self.config, nxt))

    def render(self, i: int) -> np.ndarray:
        from meso_gym import rendering

        if self.states[i] is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        return rendering.render_frame(self.config, self.states[i])


def _time_limit(max_pushes: int, max_episode_steps: int | None) -> int | None:
    if max_episode_steps is None or max_episode_steps == -1:
        return None
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int | np.integer) \
            or max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be a positive integer or -1, got {max_episode_steps!r}")
    return int(max_episode_steps)


class PegInHoleVectorEnv(VectorEnv):
    """``num_envs`` peg-in-hole episodes as one Gymnasium ``VectorEnv``.

    Takes :class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv`'s arguments, plus
    ``max_episode_steps`` (what ``gym.make`` would put in a ``TimeLimit``; ``make_vec``
    passes the registered one). Only ``render_mode="rgb_array"`` is offered; ``render()``
    returns a tuple of frames. ``reset(options=...)`` passes ``pose``/``params`` to every
    sub-env reset, and honours ``options["reset_mask"]`` (reset only those sub-envs).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": PegInHoleEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int = 1, uncertainty: str | UncertaintySet = "paper",
                 init: str | Mapping = "paper", max_pushes: int = DEFAULT_MAX_PUSHES,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 **config_overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r} for the vector env; available "
                             f"are {self.metadata['render_modes']}")
        config = make_config(uncertainty, init, max_pushes, **config_overrides)
        self._subs = _SubEnvs(num_envs, config, _time_limit(max_pushes, max_episode_steps))
        self.config = config
        self.num_envs = self._subs.num_envs
        self.render_mode = render_mode
        self.single_action_space = action_space()
        self.single_observation_space = observation_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)

    @property
    def states(self) -> list[PegInHoleState | None]:
        """The sub-envs' states (read only)."""
        return list(self._subs.states)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        pose, params = parse_reset_options(options or None)
        seeds = self._subs.seeds(seed, self.num_envs)
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        infos: dict[str, Any] = {}
        for i in range(self.num_envs):
            if mask[i]:
                obs[i], info = self._subs.reset_one(i, seeds[i], pose, params)
                infos = self._add_info(infos, info, i)
                self._autoreset[i] = False
            else:
                obs[i] = observation(self.config, self._subs.states[i])
        return obs, infos

    def step(self, actions):
        if not isinstance(actions, Mapping) or set(actions) != set(ACTION_KEYS):
            raise ValueError(f"vector actions must be a dict with keys {ACTION_KEYS}, each batched "
                             f"over {self.num_envs} envs")
        commands = []
        for i in range(self.num_envs):
            try:
                commands.append(None if self._autoreset[i]
                                else parse_action({k: np.asarray(actions[k])[i] for k in ACTION_KEYS}))
            except (IndexError, ValueError) as err:
                raise ValueError(f"sub-env {i}: {err}") from None
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminations = np.zeros(self.num_envs, dtype=np.bool_)
        truncations = np.zeros(self.num_envs, dtype=np.bool_)
        infos: dict[str, Any] = {}
        for i, command in enumerate(commands):
            if command is None:
                obs[i], info = self._subs.reset_one(i, None, None, None)
            else:
                obs[i], rewards[i], terminations[i], truncations[i], info = self._subs.step_one(i, command)
            infos = self._add_info(infos, info, i)
        self._autoreset = terminations | truncations
        return obs, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return tuple(self._subs.render(i) for i in range(self.num_envs))


class PegInHoleVecEnv(VecEnv):
    """``num_envs`` peg-in-hole episodes as a stable-baselines3 ``VecEnv``.

    :param num_envs: number of sub-envs.
    :param action_format: ``"box"`` (:class:`~meso_gym.wrappers.FlatBoxCodec`),
        ``"multidiscrete"`` (:class:`~meso_gym.wrappers.MultiDiscreteCodec`) or a codec.
    :param env_kwargs: :class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv`'s arguments
        (``uncertainty``, ``init``, ``max_pushes``, ``render_mode``, ...).

    Agrees step for step with ``DummyVecEnv`` over the wrapped single envs with the same
    seeds (``seed(s)`` then ``reset()`` seeds sub-env ``i`` with ``s + i``).
    """

    def __init__(self, num_envs: int = 1, action_format="box", **env_kwargs: Any):
        from meso_gym.wrappers import make_codec

        self.codec = make_codec(action_format)
        render_mode = env_kwargs.pop("render_mode", None)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r} for the VecEnv; use 'rgb_array'")
        max_episode_steps = env_kwargs.pop("max_episode_steps", None)
        config = make_config(**{"uncertainty": "paper", **env_kwargs})
        self.config = config
        self._subs = _SubEnvs(num_envs, config, _time_limit(config.max_pushes, max_episode_steps))
        self._render_mode = render_mode
        self._actions: np.ndarray | None = None
        super().__init__(self._subs.num_envs, observation_space(), self.codec.space)

    @property
    def states(self) -> list[PegInHoleState | None]:
        """The sub-envs' states (read only)."""
        return list(self._subs.states)

    def reset(self) -> np.ndarray:
        obs = np.zeros((self.num_envs, *self.observation_space.shape), dtype=np.float32)
        for i in range(self.num_envs):
            pose, params = parse_reset_options(self._options[i] or None)
            obs[i], self.reset_infos[i] = self._subs.reset_one(i, self._seeds[i], pose, params)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        actions, self._actions = self._actions, None
        if actions is None or len(actions) != self.num_envs:
            raise ValueError(f"step_wait needs {self.num_envs} actions from step_async")
        commands = []
        for i in range(self.num_envs):
            try:
                commands.append(parse_action(self.codec.decode(actions[i])))
            except ValueError as err:
                raise ValueError(f"sub-env {i}: {err}") from None
        obs = np.zeros((self.num_envs, *self.observation_space.shape), dtype=np.float32)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = []
        for i, command in enumerate(commands):
            o, r, term, trunc, info = self._subs.step_one(i, command)
            rewards[i], dones[i] = r, term or trunc
            info["TimeLimit.truncated"] = trunc and not term
            if dones[i]:
                info["terminal_observation"] = o
                o, self.reset_infos[i] = self._subs.reset_one(i, None, None, None)
            obs[i] = o
            infos.append(info)
        return obs, rewards, dones, infos

    def close(self) -> None:
        pass

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self._render_mode != "rgb_array":
            return [None] * self.num_envs
        return [self._subs.render(i) for i in range(self.num_envs)]

    # attributes of the sub-envs: they share the config, and have state and generator
    def _sub_attr(self, i: int, name: str):
        if name == "render_mode":
            return self._render_mode
        if name == "state":
            return self._subs.states[i]
        if name == "np_random":
            return self._subs.rngs[i]
        if name in ("config", "uncertainty"):
            return self.config if name == "config" else self.config.uncertainty
        raise AttributeError(f"PegInHoleVecEnv sub-envs have no attribute {name!r}")

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [self._sub_attr(i, attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"PegInHoleVecEnv sub-env attributes are read only ({attr_name!r})")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        if method_name == "render":
            return [self._subs.render(i) for i in self._get_indices(indices)]
        raise AttributeError(f"PegInHoleVecEnv sub-envs have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
