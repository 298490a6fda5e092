"""The Gymnasium env: :class:`PegInHoleEnv`, a thin adapter over the functional core
(:mod:`meso_gym.envs.core`, configured by :mod:`meso_gym.envs.config`), and its helpers
(reset options, episode length under a time limit, rendering). The vector envs of
:mod:`meso_gym.envs.vector` step ``PegInHoleEnv`` instances, so a vector env agrees with
single envs step for step."""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from meso_gym.envs import DEFAULT_MAX_PUSHES, ENV_ID, batched
from meso_gym.envs.config import PegInHoleConfig, make_config
from meso_gym.envs.core import (
    PegInHoleState,
    check_params,
    check_pose,
    episode_over,
    initial,
    observation,
    step_info,
)
from meso_gym.envs.spaces import action_space, observation_space
from meso_gym.task import (
    PushCommand,
    PushCommands,
    integer_scalar,
    parse_action,
)
from meso_gym.uncertainty import UncertaintySet

__all__ = ["PegInHoleEnv", "display_available", "episode_length", "parse_reset_options", "render_state"]

"""The one row of an env's own :class:`~meso_gym.envs.batched.EpisodeArrays`."""


# ---- adapters' helpers ---------------------------------------------------------------------
def display_available() -> bool:
    """Whether a window can be opened for ``render_mode="human"``."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def episode_length(max_pushes: Any, max_episode_steps: Any) -> Any:
    """The episode length (pushes) of an env made with ``max_pushes`` (None: not given)
    under a time limit of ``max_episode_steps`` steps (``gym.make``'s and ``make_vec``'s
    keyword; None or -1: none): the limit sets the length where ``max_pushes`` is not
    given. Given both, the limit may be longer (it never binds: the env truncates first)
    but not shorter, since it would cut episodes while ``obs[4]`` still counts towards
    ``max_pushes``. ``max_pushes`` itself is validated by :func:`make_config`.

    :raises ValueError: naming both numbers, or a limit that is not a positive integer.
    """
    steps = None if max_episode_steps is None else integer_scalar(max_episode_steps)
    if max_episode_steps is None or steps == -1:
        return DEFAULT_MAX_PUSHES if max_pushes is None else max_pushes
    if steps is None or steps < 1:
        raise ValueError(f"max_episode_steps must be a positive integer or -1, got {max_episode_steps!r}")
    if max_pushes is None:
        return steps
    given = integer_scalar(max_pushes)
    if given is not None and steps < given:
        raise ValueError(f"max_episode_steps={steps} is shorter than max_pushes={given}; the episode "
                         "length is max_pushes (obs[4] counts the pushes left of it), so pass "
                         f"max_pushes={steps} or max_episode_steps={steps} alone")
    return max_pushes


def _make_time_limit(frame) -> int | None:
    """The ``TimeLimit`` (steps) that ``gymnasium.make`` is about to put around the env,
    read from ``frame`` if it is ``make``'s own (where it sets ``env.unwrapped.spec``,
    just before it adds the ``TimeLimit``, by the same rule); None where ``frame`` is
    not ``make``'s or ``make`` adds none. Gymnasium gives the env no other way to see its
    ``max_episode_steps`` (the env's own spec has ``max_episode_steps=None``)."""
    from gymnasium.envs import registration

    if frame is None or frame.f_code is not registration.make.__code__:
        return None
    steps = frame.f_locals.get("max_episode_steps")
    if steps is None:
        steps = getattr(frame.f_locals.get("env_spec"), "max_episode_steps", None)
    return None if steps is None or steps == -1 else steps


def parse_reset_options(options: Mapping | None,
                        uncertainty: UncertaintySet | None = None) -> tuple[Any, Any]:
    """Validated ``(pose, params)`` from reset options (each None when not given);
    ``params`` as :class:`ModelParams` fields (see :func:`check_params`, which warns
    about values outside ``uncertainty``'s bounds)."""
    if options is None:
        return None, None
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict, got {options!r}")
    unknown = sorted(set(options) - {"pose", "params"})
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid options are ['params', 'pose']")
    pose = options.get("pose")
    params = options.get("params")
    return (None if pose is None else check_pose(pose),
            None if params is None else check_params(params, uncertainty))


def render_state(config: PegInHoleConfig, state: PegInHoleState, **kwargs: Any) -> np.ndarray:
    """:func:`meso_gym.rendering.render_frame` of ``state``, from its plain data."""
    from meso_gym import rendering

    push = state.last_push
    return rendering.render_frame(
        true_pose=state.true_pose, sensed_pose=state.sensed_pose,
        part_size_um=(state.params.length, state.params.width),
        centre_path_um=None if push is None else push.result.poses[:, :2],
        tip_paths_um=None if push is None else push.result.tip_positions_um,
        pushes=state.pushes, max_pushes=config.max_pushes, elapsed_s=state.elapsed_s,
        label=f"set '{config.uncertainty.name}'",
        jammed=push is not None and push.result.jammed,
        push_speed_um_s=None if push is None else push.command.speed_um_s,
        push_travel_um=None if push is None else push.travel_um,
        sensing_bounds=(config.uncertainty.sensing_position_um, config.uncertainty.sensing_angle_rad),
        **kwargs)


# ---- the Gymnasium adapter ----------------------------------------------------------------
class PegInHoleEnv(gym.Env[np.ndarray, dict]):
    """
    ## Description

    A rectangular peg (1616 × 837 µm) lies on an oiled plate under a microscope and is
    pushed by probes into a slot at the origin (Cheng, Cappelleri, Gavrea and Kumar,
    *Planning and Control of Meso-scale Manipulation Tasks with Uncertainties*, RSS 2007).
    One step is one push, simulated by the quasi-static complementarity model of
    :func:`meso_gym.physics.simulator.simulate_push`. Three bounded sources of uncertainty are
    drawn from a named set (:mod:`meso_gym.uncertainty`, ``configs/uncertainty``): the
    model parameters per episode, the sensing error per observation, the probes'
    placement error (and stopping overshoot) per push. The task's definitions (goal,
    field of view, controls, probe placement) are in :mod:`meso_gym.task`.

    Units: µm, s, rad. Poses are ``(x, y, θ)``, θ the angle of the long axis from x.

    ## Action Space

    A ``Dict`` that keeps the paper's controls, each a scalar in physical units. Its
    keys, in the **canonical order** (:data:`meso_gym.task.ACTION_KEYS`; the order of
    the ``Dict``, of ``gymnasium.spaces.flatten`` and of every codec's flat action,
    ``codec.keys``):

    | key | space | meaning |
    |-----|-------|---------|
    | `speed` | `Discrete(3)` | probe speed 140.0, 75.0 or 7.4 µm/s |
    | `dtp_height_um` | `Box(-1200, 1200, ())` | y of the DTP's top tip minus the sensed y (µm) |
    | `push_um` | `Box(0, 2000, ())` | commanded probe travel (µm); duration = travel / speed |
    | `stp` | `Discrete(2)` | 1: place the STP and hold it still during the push |
    | `stp_height_um` | `Box(-1200, 1200, ())` | y of the STP tip minus the sensed y (µm) |

    ``step`` accepts exactly what ``action_space.contains`` accepts: a ``dict`` with
    these keys in any order; ``speed`` and ``stp`` integers (a Python int, a NumPy
    integer or a 0-d integer array); the others real numbers (a Python int or float, a
    NumPy number or a 0-d array), finite and in range. Anything else (a string, a bool,
    a shape-(1,) array, a value out of range) raises ``ValueError`` naming the key:
    **nothing is clipped**, and a refused action leaves the env as it was.

    The DTP always pushes along −x; its bottom tip is ``d4`` (600 µm) below the top one
    on a line tilted by ``β``. **Where the probes start** (from the *sensed* pose and the
    nominal model): the DTP's x is the smallest that leaves each of its tips whose
    horizontal line crosses the sensed part 20 µm (``standoff_um``) to the +x side of
    the part; if neither line crosses it, the top tip starts at
    ``sensed_x + h_x + 20 µm``, with ``h_x = (L|cos θ| + W|sin θ|)/2``. The STP starts
    20 µm to the −x side of the sensed part on its line (or at ``sensed_x − h_x − 20``).
    Each probe then gets its placement error (±5 µm in x and y under ``paper``). A probe
    that would land inside the true part is slid out along x (the DTP towards +x, the
    STP towards −x) until 0.1 µm clear, as it would stop on contact while being brought
    in; ``info["backoff_um"]`` reports the shifts.

    **Why speed matters** (quasi-static paths do not depend on it): a push takes
    ``travel / speed`` plus 3 s of repositioning overhead, and the probe is stopped by
    the 30 Hz vision loop, so it overshoots the commanded travel by ``U(0, speed × 1
    frame)``, up to 4.7 µm at 140 µm/s and 0.25 µm at 7.4 µm/s (the set's
    ``stop_latency_s``; none under ``nominal``). Fast is quicker, slow more precise.

    Flat actions for stable-baselines3: :class:`meso_gym.wrappers.FlatBoxAction` (a
    ``Box(-1, 1, (5,))``) and :class:`meso_gym.wrappers.MultiDiscreteAction`.

    ## Observation Space

    ``Box(5,)`` float32 from the **sensed** pose ``(x̂, ŷ, θ̂)``, never the true one:

    | index | value | range |
    |-------|-------|-------|
    | 0 | x̂ / 1685 µm | [-2, 2] (clipped) |
    | 1 | ŷ / 1260 µm | [-2, 2] (clipped) |
    | 2 | cos 2θ̂ | [-1, 1] |
    | 3 | sin 2θ̂ | [-1, 1] |
    | 4 | pushes left / max_pushes | [0, 1] |

    The doubled angle encodes the orientation modulo π. The field of view
    (x ∈ [−850, 2520] µm, y ∈ [−1260, 1260] µm) maps into [−0.5, 1.5] × [−1, 1].
    ``obs[4]`` is exactly 0 on the last push of an episode that runs to its length.

    ## Rewards

    With the true poses ``q → q'`` of a push and ``Φ(q) = −(|p|/1000 µm + Δθ/(π/2))``
    (``Δθ`` the orientation error modulo π, in [0, π/2]):
    ``r = Φ(q') − Φ(q) − 0.01 − 0.001/s × push time`` plus **+10** on success and
    **−10** (``failure_reward``) on a failure: leaving the field of view, or a jam with
    ``jam="fail"`` (v2's default; a jammed push is then never a success). With
    ``jam="penalty"`` a jammed push costs ``jam_penalty`` (default 1.0, in reward units)
    and the episode goes on; with ``jam="free"`` (v1) a jam costs only its time. Slow
    pushes cost time (a 1000 µm push costs 0.010 at 140 µm/s and 0.138 at 7.4 µm/s,
    overhead included).

    ## Starting State

    ``init="paper"``: uniform in the paper's start ``(2060.4, −9.2, π/2)`` ±20 µm in x
    and y and ±1° in θ. ``init="wide"``: x ∈ [1200, 2200], y ∈ [−400, 400],
    θ ∈ π/2 ± 30°. Or a mapping ``{"low": (x, y, θ), "high": (x, y, θ)}``.

    ``reset(options={"pose": (x, y, θ), "params": {"mu": 0.3, "beta_deg": 0.1}})`` sets
    the true pose (θ in rad; a pose outside the field of view is a ``ValueError``) and
    any model parameter exactly. The parameters go by the names and units of the
    uncertainty set files (:data:`PARAM_KEYS`: ``mu``, ``e_x``, ``e_theta``,
    ``beta_deg`` **in degrees**, ``d4``, ``length``, ``width``), the same as in
    ``info["params"]``; ``beta`` is refused. A :class:`~meso_gym.physics.model.ModelParams` is
    accepted too (its own fields, β in rad). A value outside the episode's uncertainty
    bounds (outside the set's range, or different from its nominal value for a
    parameter the set does not vary) is used as given, with a ``UserWarning``: agents and
    the planner built for the set never meet it. With ``uncertainty="nominal"`` a push
    is then exact and noise-free.

    ## Episode End

    * **Terminated, success**: the true centre within 76 µm of the origin and the true
      orientation within 5° of 0 modulo π (``info["is_success"]``).
    * **Terminated, failure**: the true centre leaves the field of view, or (with
      ``jam="fail"``, v2's default) a push jams.
    * **Truncated**: ``max_pushes`` pushes done (default 10). This one number sets the
      length everywhere: the id is registered without a ``TimeLimit`` (the env
      truncates itself), ``gym.make_vec`` and both vector envs take it too.
      ``gym.make(..., max_episode_steps=N)`` (and ``make_vec``'s) sets it as well: the
      env reads the ``TimeLimit`` that ``gym.make`` adds, so without ``max_pushes`` the
      episodes are ``N`` pushes long, truncated by the env and the ``TimeLimit`` at the
      same step, ``obs[4]`` counting towards ``N``, and ``env.spec.kwargs`` says
      ``max_pushes=N``. Given both, ``N`` may be longer than ``max_pushes`` (it never
      binds) but not shorter: that is a ``ValueError``
      (:func:`episode_length`).

    After an episode ends (terminated or truncated), ``step`` raises
    ``gymnasium.error.ResetNeeded`` until ``reset``: the part is not pushed on and no
    reward is paid twice.

    A push that jams (the part wedged between probes, no rigid solution: on a real plate a
    crushed part, a bent probe or a part that flips out) stops there with
    ``info["jammed"] = True``; it is never an error. What it does to the episode is the
    ``jam`` argument's: ``"fail"`` (v2) ends it, terminated, as a failure;
    ``"penalty"`` charges ``jam_penalty``; ``"free"`` (v1) only counts it.

    ``info["outcome"]`` names where the episode stands, at reset and every step:
    ``"running"``, or at its end ``"success"``, ``"jammed"`` (``jam="fail"``),
    ``"fov_exit"`` or ``"out_of_pushes"`` (truncated; :data:`meso_gym.task.OUTCOMES`).

    ## Information

    ``true_pose`` (θ continuous, *not* wrapped: any real number, as the simulator
    integrated it; ``wrap_angle_pi`` gives the [0, π) value), ``sensed_pose`` (θ in
    [0, π), what the observation encodes), ``is_success``, ``in_view``, ``elapsed_s``
    (episode time), ``outcome`` (see Episode End), ``pushes``, ``jams``, ``params`` (this
    episode's true parameters, named as in the reset options, β as ``beta_deg``); after
    a push also ``jammed`` (this push jammed), ``max_tip_force`` (this push's largest
    tip normal force, see below), ``contact_modes`` (sorted names seen), ``push_time_s``, ``travel_um``,
    ``backoff_um`` (DTP, STP) and ``trajectory``, a :class:`PushTrajectory` with
    ``times_s``, ``poses``, ``tip_positions_um`` and ``modes`` (read-only copies).
    ``true_pose``, ``sensed_pose`` and ``backoff_um`` are the caller's own copies:
    nothing in ``info`` shares memory with the env's state.

    ``max_tip_force`` is in the model's force unit, that of
    :attr:`~meso_gym.physics.simulator.PushResult.normal_force_uN`: ``e_x`` (the paper's 160.89)
    × µm/s, the balance ``E q̇ = Σ w λ`` with ``q̇`` in µm/s (the paper's units of
    ``E`` are not consistent, so read it as relative, not as µN). It is the largest over
    the simulator's steps (the ``"ode"`` integrator's segment ends), with or without a
    kept trajectory, and as large as any sample of the trajectory's forces (with fixed
    steps and every step recorded, ``record_um <= step_um``, their largest). Issue 27
    measured ~4e5 for the planner's largest push against ~1e10 where PPO's pushes
    wedged the part; a jam met at first contact (two tips squeezing the part on one
    line) can stop at ordinary forces (2.2e4): ``jammed`` says whether a push jammed,
    and ``max_tip_force`` lets a user set a force limit of their own.

    ## Arguments

    | argument | default | meaning |
    |----------|---------|---------|
    | `uncertainty` | `"paper"` | `"nominal"`, `"paper"`, `"2x"`, `"4x"`, a set file, an `UncertaintySet` |
    | `init` | `"paper"` | `"paper"`, `"wide"` or `{"low": ..., "high": ...}` |
    | `max_pushes` | `10` | pushes per episode (the episode length) |
    | `render_mode` | `None` | `"rgb_array"`, or `"human"` (a window; shows nothing without a display) |
    | `standoff_um` | `20.0` | probe start gap from the sensed part (µm) |
    | `record_trajectory` | `True` | put the push trajectory in `info` (the vector envs' default: `False`) |
    | `backend` | `"quasi-static"` | push engine: the stepper, or `"pymunk"` (about 100× slower) |
    | `integrator` | `"fixed"` (v2 `"ode"`) | the integrator: `"fixed"` steps, or `"ode"` (3–8× faster) |
    | `jam` | `"free"` (v2 `"fail"`) | a jam: costs its time, `"penalty"`: `jam_penalty`, `"fail"`: ends it |
    | `jam_penalty` | `1.0` | reward cost of a jammed push with `jam="penalty"` (reward units) |

    The defaults are v1's; ``gym.make("meso_gym/PegInHole-v2")`` passes v2's
    (:data:`meso_gym.envs.ENV_DEFAULTS`), which a directly built env or
    :class:`~meso_gym.envs.vector.PegInHoleVecEnv` takes as keywords. Other
    :class:`PegInHoleConfig` fields (reward weights, simulator step) are accepted
    as keywords too; every value is checked when the env is made (``ValueError``), an
    unknown name is a ``TypeError``.

    ## Rendering

    ``render()`` (``render_mode="rgb_array"``) returns an RGB ``uint8`` frame: the field
    of view at 0.2 px/µm (the slot and its 76 µm circle, the true part, the sensed
    outline, the last push's centre path and tip travel with arrowheads, the probes),
    and a side panel with a ×7.5 inset around the part's centre (true against sensed
    centre, the sensing bound, the goal circle), a gauge of the orientation error
    against the ±5° tolerance (true against sensed), and the legend; a status line
    below. ``render_mode="human"`` shows the frames in a matplotlib window. Without a
    display (no ``DISPLAY`` or ``WAYLAND_DISPLAY`` on Linux) it falls back with one
    warning when the env is made: the env runs and ``render()`` returns None, showing
    nothing, so ``check_env`` (Gymnasium's, which remakes the env in every listed
    render mode, and SB3's) passes headless without ``skip_render_check=True``.

    ## Vectorized environment

    ``gym.make_vec("meso_gym/PegInHole-v1", num_envs=N)`` gives
    :class:`meso_gym.envs.vector.PegInHoleVectorEnv` (next-step autoreset), and
    :class:`meso_gym.envs.vector.PegInHoleVecEnv` is a stable-baselines3 ``VecEnv``; both
    step ``PegInHoleEnv`` instances seeded like single envs. They keep no trajectories
    unless asked (``record_trajectory=False`` by default) and then step all sub-envs in
    one compiled call, in every action format (``compiled_pushes``). With ``wrappers=[...]``,
    ``make_vec`` needs ``vectorization_mode="sync"``.

    ## Version History

    * v2 (issue 27): **jams are an outcome**. ``jam="fail"`` is the default: a jammed
      push ends the episode (terminated) as a failure, ``failure_reward`` added, never a
      success, ``info["outcome"] == "jammed"``. v1 charged a jam only its time, which
      rewarded policies for using jams as a brake (PPO jammed in 3–17 % of its pushes).
      ``jam="penalty"`` (cost ``jam_penalty``, the episode goes on) and ``jam="free"``
      (v1) remain. **The default integrator is ``"ode"``** (event-driven), not
      ``"fixed"`` 2 µm steps: against a fixed-step reference at 0.25 µm (``.venv/bin/python
      scripts/benchmark_ode.py``, ``results/benchmark_ode.md``) its final poses are within
      0.0675 µm / 0.0129° on the paper's primitives (fixed steps: 0.462 µm / 0.109°),
      0.343 µm / 0.044° on 300 random pushes (fixed: 1.59 µm / 0.414°) and 0.262 µm /
      0.0416° on 100 contact-rich ones (fixed: 2.69 µm / 0.443°), the worst case of the
      pushes within 1 µm / 0.05° (the 4 beyond it are the reference's own error, by finer
      references), both finding the same 134 jams; and its pushes are 2.9–8.0× faster.
      So v2 episodes differ from v1's in every push's last bits, and in jams. v1 stays
      registered with its defaults (``jam="free"``, ``"fixed"``), bit for bit, for the
      published v1 figures; both versions report ``info["outcome"]`` and
      ``info["max_tip_force"]`` (no v1 episode's bits change).
    * v1, later (issue 26; no episode's bits change): ``gym.make(...,
      max_episode_steps=N)`` sets the episode length where ``max_pushes`` is not given
      (before, the env ended at its default 10 whatever ``N``, and a shorter ``N`` cut
      episodes with ``obs[4] > 0``), and a shorter ``N`` than a given ``max_pushes`` is
      a ``ValueError``; ``render_mode="human"`` without a display warns and shows nothing
      (it was a ``ValueError``, which failed ``check_env`` headless); the vector envs'
      ``record_trajectory`` defaults to False (``info["trajectory"]`` only when asked).
    * v1: the episode length is ``max_pushes`` on every path (v0 was registered with a
      ``TimeLimit`` of 10 steps, which cut ``max_pushes=20`` at 10 with ``obs[4] = 0.5``);
      ``step`` after the episode's end raises ``ResetNeeded`` (v0 pushed on and paid the
      terminal reward again); the ``Dict`` action's keys in the canonical order (v0:
      alphabetical, so ``flatten`` changes) and ``step`` accepts what
      ``action_space.contains`` does (v0 also took strings and shape-(1,) arrays);
      reset and info parameters named as in the set files (β as ``beta_deg`` in
      degrees; v0 took ``beta`` in rad); every argument validated when made. v0 is no
      longer registered (``gym.make`` of it names v1).
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2}

    def __init__(self, uncertainty: str | UncertaintySet = "paper", init: str | Mapping = "paper",
                 max_pushes: int = DEFAULT_MAX_PUSHES, render_mode: str | None = None,
                 **config_overrides: Any):
        self._setup(make_config(uncertainty, init, max_pushes, **config_overrides), render_mode)

    @classmethod
    def from_config(cls, config: PegInHoleConfig, render_mode: str | None = None) -> PegInHoleEnv:
        """An env over an existing (validated) :class:`PegInHoleConfig`."""
        if not isinstance(config, PegInHoleConfig):
            raise ValueError(f"config must be a PegInHoleConfig, got {config!r}")
        env = cls.__new__(cls)
        env._setup(config, render_mode)
        return env

    def _setup(self, config: PegInHoleConfig, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; available are "
                             f"{self.metadata['render_modes']}")
        self._shows_frames = render_mode == "human" and display_available()
        if render_mode == "human" and not self._shows_frames:
            gym.logger.warn("render_mode='human' needs a display, and none was found (no DISPLAY or "
                            "WAYLAND_DISPLAY): the env runs, but render() shows nothing; use "
                            "render_mode='rgb_array' to get the frames")
        self.config = config
        self.render_mode = render_mode
        self.action_space = action_space()
        self.observation_space = observation_space()
        self._viewer = None
        self._home: tuple[batched.EpisodeArrays, int] | None = None
        """The arrays and row where the env's state lives (:meth:`_arrays_row`)."""

    @property
    def state(self) -> PegInHoleState | None:
        """The current state (None before the first reset), read from the env's row of its
        :class:`~meso_gym.envs.batched.EpisodeArrays` (built there when first read after a
        step, then the same object)."""
        arrays, row = self._arrays_row()
        return arrays.state(row)

    @state.setter
    def state(self, value: PegInHoleState | None) -> None:
        arrays, row = self._arrays_row()
        arrays.set_state(row, value)

    def _arrays_row(self) -> tuple[batched.EpisodeArrays, int]:
        """The :class:`~meso_gym.envs.batched.EpisodeArrays` and the row that hold the env's
        state and step it: a vector env's, for its sub-envs (:meth:`_bind`), else the env's
        own one-row arrays, made at the first use."""
        if self._home is None:
            self._home = (batched.EpisodeArrays(self.config, 1, self.render_mode), 0)
        return self._home

    def _bind(self, arrays: batched.EpisodeArrays, row: int) -> None:
        """Make row ``row`` of ``arrays`` (a vector env's, of this env's config and render
        mode) where the env's state lives, the state it had moved there."""
        state = self.state if self._home is not None else None
        self._home = (arrays, row)
        if state is not None:
            self.state = state

    _spec = None

    @property
    def spec(self):
        """The env's ``EnvSpec`` (None unless made by ``gym.make``)."""
        return self._spec

    @spec.setter
    def spec(self, spec) -> None:
        # gym.make sets the spec right before it adds its TimeLimit: the limit sets the episode
        # length (episode_length), and the spec's kwargs say it, so that spec.make() remakes it
        limit = _make_time_limit(sys._getframe(1))
        if limit is not None and spec is not None:
            length = episode_length(spec.kwargs.get("max_pushes"), limit)
            if length != self.config.max_pushes:
                state = self.state if self._home is not None else None
                self.config = dataclasses.replace(self.config, max_pushes=length)
                self._home = None  # arrays of the new config, the state moved there
                if state is not None:
                    self.state = state
            spec = dataclasses.replace(spec, kwargs={**spec.kwargs, "max_pushes": self.config.max_pushes})
        self._spec = spec

    @property
    def uncertainty(self) -> UncertaintySet:
        """The environment's uncertainty set."""
        return self.config.uncertainty

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        :param seed: seeds the env's generator (``None`` keeps its stream; the first
            reset without a seed seeds it from the OS).
        :param options: ``{"pose": (x µm, y µm, θ rad), "params": {...}}``, each
            optional: the true start pose and model parameters (names and units of the
            set files, β as ``beta_deg`` in degrees; a value outside the set's bounds
            warns); see the class docstring's Starting State.
        :returns: ``(observation, info)``.
        :raises ValueError: on an unknown option, a pose outside the field of view, an
            unknown parameter name or an invalid value; the env is then left as it was.
        """
        pose, params = parse_reset_options(options, self.config.uncertainty)
        return self._reset(seed, pose, params)

    def _reset(self, seed: int | None, pose, params):
        """:meth:`reset` with options already parsed (the vector envs' entry): without
        options the new episode is drawn in the env's row of its arrays
        (:meth:`~meso_gym.envs.batched.EpisodeArrays.reset`, :func:`initial`'s draws and
        bits, tested); with a pose or parameters, :func:`initial` makes the state."""
        super().reset(seed=seed)
        if pose is None and params is None:
            arrays, row = self._arrays_row()
            obs, infos = arrays.reset((self.np_random,), np.array([row]))
            obs, info = obs[0], infos[0]
        else:
            self.state = initial(self.config, self.np_random, pose=pose, params=params)
            obs, info = observation(self.config, self.state), step_info(self.config, self.state)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        """One push.

        :param action: a native action (see the class docstring's Action Space): exactly
            what ``action_space.contains`` accepts; nothing is clipped.
        :returns: ``(observation, reward, terminated, truncated, info)``.
        :raises ValueError: for an invalid action, naming the key; the env is unchanged.
        :raises gymnasium.error.ResetNeeded: before the first ``reset``, and after the
            episode has ended (terminated or truncated) until the next ``reset``.
        """
        self._steppable_row()
        return self._step_command(parse_action(action))

    def _steppable_row(self) -> tuple[batched.EpisodeArrays, int]:
        """:meth:`_arrays_row`, after checking in the arrays that the row's episode can be
        stepped (no state object is built unless it has ended).

        :raises gymnasium.error.ResetNeeded: before the first reset, or after the end."""
        arrays, row = self._arrays_row()
        arrays.check_ready((row,))
        if arrays.ended[row]:
            self._check_steppable()  # raises the episode's end
        return arrays, row

    def _check_steppable(self) -> None:
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        ended = episode_over(self.config, self.state)
        if ended is not None:
            raise gym.error.ResetNeeded(f"the episode has ended ({ended} after {self.state.pushes} "
                                        "pushes); call reset() before step()")

    def _step_command(self, command: PushCommand):
        """:meth:`step` with a parsed command: the push through the env's row of its
        :class:`~meso_gym.envs.batched.EpisodeArrays`; the state is built only when read."""
        arrays, row = self._steppable_row()
        obs, rewards, terminated, truncated_, infos = arrays.step(
            (self.np_random,), np.array([row]), PushCommands.from_commands((command,)))
        if self.render_mode == "human":
            self.render()
        return obs[0], rewards.item(), terminated.item(), truncated_.item(), infos[0]

    def render(self):
        """A picture of the current state.

        :returns: with ``render_mode="rgb_array"`` an RGB frame, ``uint8`` of shape
            ``(544, 934, 3)`` (see the class docstring's Rendering); with ``"human"``
            None, after drawing the frame in a window (without a display, drawing
            nothing: warned when made); with no render mode None and a warning.
        :raises gymnasium.error.ResetNeeded: before the first ``reset``.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' "
                            "to gym.make")
            return None
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        if self.render_mode == "human" and not self._shows_frames:
            return None  # no display (warned when made)
        frame = render_state(self.config, self.state)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            from meso_gym import rendering

            self._viewer = rendering.HumanViewer(fps=self.metadata["render_fps"],
                                                 title=self.spec.id if self.spec else ENV_ID)
        self._viewer.show(frame)
        return None

    def close(self):
        """Close the ``"human"`` window, if one is open."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
