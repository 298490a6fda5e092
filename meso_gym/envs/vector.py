"""Vector forms of the peg-in-hole environment, over ``PegInHoleEnv`` instances.

* :class:`PegInHoleVectorEnv`: a Gymnasium ``VectorEnv``, what
  ``gym.make_vec("meso_gym/PegInHole-v1", num_envs=N)`` returns. Native ``Dict``
  actions batched by key (each key an array of shape ``(N,)``); **next-step
  autoreset** (like ``SyncVectorEnv``'s default): the step after an episode ends resets
  that sub-env, ignores its action and returns its reset observation with reward 0 and
  both flags false. ``call``, ``get_attr`` and ``set_attr`` reach the sub-envs as in
  ``SyncVectorEnv``. ``make_vec(..., wrappers=[...])`` is not possible with a vector
  entry point (Gymnasium refuses it): pass ``vectorization_mode="sync"`` to get a
  ``SyncVectorEnv`` of wrapped single envs instead.
* :class:`PegInHoleVecEnv`: a stable-baselines3 ``VecEnv`` with a flat action
  (:mod:`meso_gym.wrappers` codecs); **same-step autoreset** with
  ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]``, and each
  episode's statistics in ``info["episode"]`` (``r``, ``l``, ``t``) exactly as
  ``VecMonitor`` writes them, so SB3 logs ``rollout/ep_rew_mean`` and ``evaluate_policy``
  counts episodes without wrapping it in ``VecMonitor``.

Sub-env ``i`` *is* a :class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv` (unwrapped, over
the vector env's one config) reset with seed ``s + i`` by ``reset(seed=s)``, as in
``SyncVectorEnv`` and ``DummyVecEnv``, so a vector env agrees step for step with ``N``
single envs. Both take the single env's arguments, with one default changed:
**``record_trajectory=False``** (the single env's is True), so that a vector env keeps no
push's trajectory unless asked. Both step all sub-envs through one
:class:`~meso_gym.envs.batched.EpisodeArrays`, whatever the action format: the sub-envs'
states kept as arrays, each sub-env's state object built only when read, the same bits as
``N`` single envs; the quasi-static pushes without trajectories in one compiled call, the
others (``record_trajectory=True``, a render mode, pymunk) made in Python around the same
compiled placement and outcome stages. ``max_pushes`` sets the episode length, or
``max_episode_steps`` (which ``make_vec`` passes on) where ``max_pushes`` is not given;
given both, ``max_episode_steps`` may not be shorter
(:func:`~meso_gym.envs.peg_in_hole.episode_length`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import VecEnv

from meso_gym.envs.batched import EpisodeArrays
from meso_gym.envs.config import PegInHoleConfig, make_config
from meso_gym.envs.core import PegInHoleState
from meso_gym.envs.peg_in_hole import PegInHoleEnv, episode_length, parse_reset_options
from meso_gym.envs.spaces import action_space, observation_space
from meso_gym.task import ACTION_KEYS, PushCommand, PushCommands, integer_scalar, parse_action
from meso_gym.uncertainty import UncertaintySet

__all__ = [
    "PegInHoleVectorEnv", "PegInHoleVecEnv"
]


def _make_envs(num_envs: int, config: PegInHoleConfig, render_mode: str | None) -> list[PegInHoleEnv]:
    if integer_scalar(num_envs) is None or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    return [PegInHoleEnv.from_config(config, render_mode) for _ in range(int(num_envs))]


def _seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """Per-env seeds: ``s + i`` for an int ``s``, a list as given, or all None."""
    if seed is None:
        return [None] * n
    if integer_scalar(seed) is not None:
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"got {len(seeds)} seeds for {n} environments")
    return seeds


class _SubEnvs:
    """What both vector forms say of their sub-envs (``self.envs``, and ``self._episodes``,
    their :class:`~meso_gym.envs.batched.EpisodeArrays`)."""

    @property
    def states(self) -> list[PegInHoleState | None]:
        """The sub-envs' states (read only)."""
        return [env.state for env in self.envs]

    @property
    def compiled_pushes(self) -> bool:
        """Whether each step's pushes run in its one compiled call (the quasi-static engine,
        no trajectories kept, no render mode), not in Python with their trajectories."""
        return self._episodes.compiled


class PegInHoleVectorEnv(_SubEnvs, VectorEnv):
    """``num_envs`` peg-in-hole episodes as one Gymnasium ``VectorEnv``.

    Takes :class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv`'s arguments, with
    ``record_trajectory=False`` by default (pass True to get ``info["trajectory"]``), plus
    ``max_episode_steps`` (what ``make_vec`` passes on from its own keyword): the episode
    length where ``max_pushes`` is not given, else no shorter than it. Only
    ``render_mode="rgb_array"`` is offered; ``render()`` returns a tuple of frames.

    ``reset(options=...)`` passes ``pose``/``params`` to every sub-env reset, and honours
    ``options["reset_mask"]`` (a boolean array of shape ``(num_envs,)`` with at least one
    True, as ``SyncVectorEnv`` requires): only those sub-envs are reset, the others keep
    their state and observation; a sub-env never reset must be in the mask.

    ``step(actions)`` takes a dict with the keys of the native action, each an array of
    shape ``(num_envs,)``; every sub-env's action is validated before any is stepped.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"],
                "render_fps": PegInHoleEnv.metadata["render_fps"]}

    def __init__(self, num_envs: int = 1, uncertainty: str | UncertaintySet = "paper",
                 init: str | Mapping = "paper", max_pushes: int | None = None,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 **config_overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r} for the vector env; available "
                             f"are {self.metadata['render_modes']}")
        config = make_config(uncertainty, init, episode_length(max_pushes, max_episode_steps),
                             **{"record_trajectory": False, **config_overrides})
        self.envs = _make_envs(num_envs, config, render_mode)
        self.config = config
        self.num_envs = len(self.envs)
        self._episodes = EpisodeArrays(config, self.num_envs, render_mode)
        for i, env in enumerate(self.envs):  # the sub-envs' states live in its rows
            env._bind(self._episodes, i)
        self.render_mode = render_mode
        self.single_action_space = action_space()
        self.single_observation_space = observation_space()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)

    def _reset_mask(self, mask) -> np.ndarray:
        if mask is None:
            return np.ones(self.num_envs, dtype=np.bool_)
        if not isinstance(mask, np.ndarray):
            raise TypeError(f"options['reset_mask'] must be a numpy array, got {type(mask).__name__}")
        if mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must have shape ({self.num_envs},), got {mask.shape}")
        if mask.dtype != np.bool_:
            raise TypeError(f"options['reset_mask'] must have dtype bool, got {mask.dtype}")
        if not mask.any():
            raise ValueError("options['reset_mask'] must reset at least one sub-env (all False)")
        never = [i for i in range(self.num_envs) if not mask[i] and self.envs[i].state is None]
        if never:
            raise ValueError(f"options['reset_mask'] leaves out sub-env(s) {never}, which were never "
                             "reset; the first reset must include every sub-env")
        return mask

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        """Reset the sub-envs in ``options["reset_mask"]`` (default all); see the class doc.

        :returns: ``(observations, infos)``, infos batched as Gymnasium does (with
            ``_key`` masks).
        """
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        pose, params = parse_reset_options(options or None, self.config.uncertainty)
        seeds = _seeds(seed, self.num_envs)
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(mask):
            self._obs[i], info = self.envs[i]._reset(seeds[i], pose, params)
            infos = self._add_info(infos, info, int(i))
            self._autoreset[i] = False
        return self._obs.copy(), infos

    def _batched_actions(self, actions) -> dict[str, np.ndarray]:
        if not isinstance(actions, Mapping) or set(actions) != set(ACTION_KEYS):
            got = sorted(actions) if isinstance(actions, Mapping) else type(actions).__name__
            raise ValueError(f"vector actions must be a dict with keys {ACTION_KEYS}, each an array "
                             f"of shape ({self.num_envs},); got {got}")
        batched = {}
        for key in ACTION_KEYS:
            arr = np.asarray(actions[key])
            if arr.shape != (self.num_envs,):
                raise ValueError(f"actions[{key!r}] must have shape ({self.num_envs},), one value per "
                                 f"sub-env, got shape {arr.shape}")
            batched[key] = arr
        return batched

    def step(self, actions):
        """One push in every sub-env (a reset in those whose episode ended last step).

        :raises ValueError: for a malformed batch or an invalid action (``"sub-env i:
            ..."``); no sub-env is stepped then.
        """
        batched = self._batched_actions(actions)
        self._episodes.check_ready(range(self.num_envs))  # raises ResetNeeded before the first reset
        commands = []
        for i in range(self.num_envs):
            try:
                commands.append(None if self._autoreset[i]
                                else parse_action({k: batched[k][i] for k in ACTION_KEYS}))
            except ValueError as err:
                raise ValueError(f"sub-env {i}: {err}") from None
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminations = np.zeros(self.num_envs, dtype=np.bool_)
        truncations = np.zeros(self.num_envs, dtype=np.bool_)
        infos: dict[str, Any] = {}
        stepped, resets = self._step_arrays(commands)
        for i, command in enumerate(commands):
            if command is None:
                self._obs[i], info = resets[i]
            else:
                self._obs[i], rewards[i], terminations[i], truncations[i], info = stepped[i]
            infos = self._add_info(infos, info, i)
        self._autoreset = terminations | truncations
        return self._obs.copy(), rewards, terminations, truncations, infos

    def _step_arrays(self, commands) -> tuple[dict[int, tuple], dict[int, tuple]]:
        """The pushes of the sub-envs with a command, and the autoresets of the others,
        through :class:`~meso_gym.envs.batched.EpisodeArrays`.

        :returns: ``({i: (observation, reward, terminated, truncated, info)},
            {i: (observation, info)})``.
        """
        episodes = self._episodes
        idx = np.array([i for i, c in enumerate(commands) if c is not None], dtype=np.int64)
        stepped: dict[int, tuple] = {}
        if len(idx):
            for i in idx[episodes.ended[idx]].tolist():
                self.envs[i]._check_steppable()  # raises the single env's error
            obs, rewards, terminated, truncated, infos = episodes.step(
                [self.envs[i].np_random for i in idx.tolist()], idx,
                PushCommands.from_commands([commands[i] for i in idx.tolist()]))
            stepped = {i: row for i, row in zip(idx.tolist(), zip(obs, rewards.tolist(), terminated.tolist(),
                                                                  truncated.tolist(), infos, strict=True),
                                                strict=True)}
        resets: dict[int, tuple] = {}
        reset_idx = np.array([i for i, c in enumerate(commands) if c is None], dtype=np.int64)
        if len(reset_idx):
            obs, infos = episodes.reset([self.envs[i].np_random for i in reset_idx.tolist()], reset_idx)
            resets = dict(zip(reset_idx.tolist(), zip(obs, infos, strict=True), strict=True))
        return stepped, resets

    def render(self):
        """A tuple of ``rgb_array`` frames, one per sub-env (None without a render mode)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return tuple(env.render() for env in self.envs)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call sub-env method ``name`` on every sub-env (or read the attribute, if it is
        not callable), as ``SyncVectorEnv.call``."""
        results = []
        for env in self.envs:
            value = getattr(env, name)
            results.append(value(*args, **kwargs) if callable(value) else value)
        return tuple(results)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Every sub-env's attribute ``name`` (e.g. ``"state"``, ``"np_random"``, ``"config"``)."""
        return self.call(name)

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        """Set attribute ``name`` of the sub-envs: one value for all, or a list or tuple
        with one per sub-env (as ``SyncVectorEnv.set_attr``)."""
        if not isinstance(values, list | tuple):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"set_attr needs one value per sub-env ({self.num_envs}), got {len(values)}")
        for env, value in zip(self.envs, values, strict=True):
            setattr(env, name, value)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


class PegInHoleVecEnv(_SubEnvs, VecEnv):
    """``num_envs`` peg-in-hole episodes as a stable-baselines3 ``VecEnv``.

    :param num_envs: number of sub-envs.
    :param action_format: ``"box"`` (:class:`~meso_gym.wrappers.FlatBoxCodec`),
        ``"multidiscrete"`` (:class:`~meso_gym.wrappers.MultiDiscreteCodec`) or a codec
        object (see :mod:`meso_gym.wrappers`); a codec whose ``needs_observation`` is
        True gets each sub-env's current native observation in ``decode``.
    :param env_kwargs: :class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv`'s arguments
        (``uncertainty``, ``init``, ``max_pushes``, ``render_mode`` (None or
        ``"rgb_array"``), ...), with ``record_trajectory=False`` by default, and
        ``max_episode_steps`` as :class:`PegInHoleVectorEnv` takes it.

    Every action format steps through :class:`~meso_gym.envs.batched.EpisodeArrays`, the
    pushes in its one compiled call unless trajectories are kept or frames rendered
    (``compiled_pushes``): ``"box"`` decodes
    its batch as one array, a codec with ``decode_command_arrays`` (or, needing the
    observation, ``decode_command_arrays_at``) likewise, any other codec row by row
    with ``decode`` into the same batched step.

    Agrees step for step with ``VecMonitor(DummyVecEnv(...))`` over the wrapped single
    envs with the same seeds (``seed(s)`` then ``reset()`` seeds sub-env ``i`` with
    ``s + i``), ``info["episode"]`` included. ``env_is_wrapped(Monitor)`` is True for
    that reason (it is what SB3 asks to know whether ``info["episode"]`` is there);
    nothing else wraps the sub-envs, which are native ``PegInHoleEnv`` instances: the
    codec is applied by the VecEnv. ``get_attr``, ``set_attr`` and ``env_method`` reach
    them as in ``DummyVecEnv``.
    """

    def __init__(self, num_envs: int = 1, action_format="box", **env_kwargs: Any):
        from meso_gym.wrappers import make_codec

        self.codec = make_codec(action_format)
        self._needs_observation = bool(getattr(self.codec, "needs_observation", False))
        self._batch_decode = (None if self._needs_observation
                              else getattr(self.codec, "decode_commands", None))
        self._batch_decode_arrays = (None if self._needs_observation
                                     else getattr(self.codec, "decode_command_arrays", None))
        self._batch_decode_at = (getattr(self.codec, "decode_command_arrays_at", None)
                                 if self._needs_observation else None)
        render_mode = env_kwargs.pop("render_mode", None)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r} for the VecEnv; use 'rgb_array'")
        max_pushes = episode_length(env_kwargs.pop("max_pushes", None),
                                    env_kwargs.pop("max_episode_steps", None))
        config = make_config(**{"uncertainty": "paper", "record_trajectory": False, **env_kwargs},
                             max_pushes=max_pushes)
        self.config = config
        self.envs = _make_envs(num_envs, config, render_mode)
        self._episodes = EpisodeArrays(config, len(self.envs), render_mode)
        for i, env in enumerate(self.envs):  # the sub-envs' states live in its rows
            env._bind(self._episodes, i)
        self._all = np.arange(len(self.envs))
        self._actions: np.ndarray | None = None
        super().__init__(len(self.envs), observation_space(), self.codec.space)
        # SB3 would list "human" (shown with OpenCV); this VecEnv only returns frames
        self.metadata = {"render_modes": ["rgb_array"] if render_mode else [],
                         "render_fps": PegInHoleEnv.metadata["render_fps"]}
        self._obs = np.zeros((self.num_envs, *self.observation_space.shape), dtype=np.float32)
        self._t_start = time.time()
        self._episode_returns = np.zeros(self.num_envs, dtype=np.float32)
        self._episode_lengths = np.zeros(self.num_envs, dtype=np.int32)

    def reset(self) -> np.ndarray:
        """Reset every sub-env (with the seeds of :meth:`seed` and options of
        ``set_options``, then cleared), and the episode statistics."""
        obs = np.zeros_like(self._obs)
        parsed = [parse_reset_options(self._options[i] or None, self.config.uncertainty)
                  for i in range(self.num_envs)]
        for i, (pose, params) in enumerate(parsed):
            obs[i], self.reset_infos[i] = self.envs[i]._reset(self._seeds[i], pose, params)
        self._reset_seeds()
        self._reset_options()
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        self._obs = obs.copy()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        arr = np.asarray(actions)
        shape = self.action_space.shape
        expected = (self.num_envs, *shape) if shape is not None else None
        if expected is None:
            wrong = arr.ndim == 0 or len(arr) != self.num_envs
        else:
            wrong = arr.shape != expected
        if wrong:
            raise ValueError(f"expected a batch of {self.num_envs} actions, shape {expected}, got "
                             f"shape {arr.shape}")
        self._actions = arr

    def _decode(self, i: int, action) -> dict[str, Any]:
        if self._needs_observation:
            return self.codec.decode(action, self._obs[i].copy())
        return self.codec.decode(action)

    def _commands(self, actions) -> list[PushCommand]:
        """The parsed commands of a batch of flat actions, one per sub-env."""
        if self._batch_decode is not None:
            return self._batch_decode(actions)
        commands = []
        for i in range(self.num_envs):
            try:
                commands.append(parse_action(self._decode(i, actions[i])))
            except ValueError as err:
                raise ValueError(f"sub-env {i}: {err}") from None
        return commands

    def _step_arrays(self, actions):
        """Every sub-env's push through :class:`~meso_gym.envs.batched.EpisodeArrays`."""
        episodes = self._episodes
        episodes.check_ready(self._all)  # raises ResetNeeded before the first reset
        if self._batch_decode_arrays is not None:
            commands = self._batch_decode_arrays(actions)
        elif self._batch_decode_at is not None:
            commands = self._batch_decode_at(actions, self._obs)
        else:
            commands = PushCommands.from_commands(self._commands(actions))
        if episodes.ended.any():
            for i in np.flatnonzero(episodes.ended).tolist():
                self.envs[i]._check_steppable()  # raises the single env's error
        return episodes.step([env.np_random for env in self.envs], self._all, commands)

    def step_wait(self):
        actions, self._actions = self._actions, None
        if actions is None:
            raise ValueError("call step_async(actions) before step_wait()")
        obs, rewards, terminated, truncated, infos = self._step_arrays(actions)
        rewards = np.asarray(rewards, dtype=np.float32)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        self._episode_returns += rewards
        self._episode_lengths += 1
        for info, value in zip(infos, (truncated & ~terminated).tolist(), strict=True):
            info["TimeLimit.truncated"] = value
        ended = dones.nonzero()[0]
        for i in ended.tolist():
            info = infos[i]
            info["terminal_observation"] = obs[i].copy()
            info["episode"] = {"r": self._episode_returns[i], "l": self._episode_lengths[i],
                               "t": round(time.time() - self._t_start, 6)}
            self._episode_returns[i] = 0.0
            self._episode_lengths[i] = 0
        if len(ended):
            obs[ended], reset_infos = self._episodes.reset([self.envs[i].np_random for i in ended.tolist()],
                                                           ended)
            for i, info in zip(ended.tolist(), reset_infos, strict=True):
                self.reset_infos[i] = info
        self._obs = obs.copy()
        return obs, rewards, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def render(self, mode: str | None = None):
        """The sub-envs' frames tiled (``"rgb_array"``); ``"human"`` is not offered."""
        if mode == "human":
            raise ValueError("PegInHoleVecEnv offers render mode 'rgb_array' only (tiled frames)")
        return super().render(mode)

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return [env.render() for env in self.envs]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.envs[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._get_indices(indices):
            setattr(self.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self.envs[i], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        from stable_baselines3.common.monitor import Monitor

        wrapped = isinstance(wrapper_class, type) and issubclass(Monitor, wrapper_class)
        return [wrapped for _ in self._get_indices(indices)]
