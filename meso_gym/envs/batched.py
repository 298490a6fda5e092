"""The env step: the states of ``N`` episodes kept as arrays, the one form every env steps.

:class:`EpisodeArrays` holds what the pushes of ``N`` sub-envs read (true and sensed
poses, pushes, episode times, jams, the parameters' kernel rows) as arrays, steps them
(:meth:`EpisodeArrays.step`) and autoresets them (:meth:`EpisodeArrays.reset`) with
whole-batch calls, and builds each sub-env's info dict directly from the arrays. A single
env is its one-row case; both vector envs hold one for all their sub-envs.

A step is :func:`~meso_gym.envs.step_kernel.push_step`, one compiled call, where the pushes
are the quasi-static engine's and keep no trajectory (no render mode, no
``record_trajectory``: the vector envs' defaults). Otherwise (the pymunk engine, or the
trajectories kept) the same placement (``step_kernel._step_start``) and outcome
(``step_kernel._step_finish``) stages run around pushes made in Python
(:func:`~meso_gym.physics.batch_simulator.simulate_pushes` with trajectories, or
:func:`~meso_gym.backends.pymunk.simulate_push_pymunk`), whose full
:class:`~meso_gym.physics.simulator.PushResult` the state's push record keeps.

The arrays are where the envs' states live: a
:class:`~meso_gym.envs.peg_in_hole.PegInHoleEnv` reads and sets its state through its row
(:meth:`EpisodeArrays.state`, :meth:`EpisodeArrays.set_state`). The state object of a row
(a :class:`~meso_gym.envs.core.PegInHoleState` with its
:class:`~meso_gym.envs.records.PushRecord`) is built from the row's latest record only
when something reads it; a state set from outside (a reset with options, ``set_attr``) is
loaded into the arrays at once. Every observation, reward, flag, info and state has the
bits of the plain numpy step that ``tests/env_oracle.py`` keeps as the oracle
(``transition`` and ``step_outcomes``, tested), and every sub-env draws from its own
generator in the same order.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from meso_gym.envs.config import PARAM_KEYS, PegInHoleConfig, _to_key_units
from meso_gym.envs.core import (
    PegInHoleState,
    _modes_of_mask,
    _sorted_modes,
    jam_failed,
    max_tip_force,
    params_info,
)
from meso_gym.envs.records import PushRecord, PushSummary, PushTrajectory
from meso_gym.envs.step_kernel import (
    BACKOFF,
    DTP_COMMAND,
    DTP_TOP,
    DURATION,
    ELAPSED,
    FINAL,
    IN_VIEW,
    JAM_FAIL,
    JAM_FREE,
    JAM_PENALTY,
    JAMMED,
    JAMS,
    MAX_FORCE,
    MODES_SEEN,
    N_STEPS,
    PUSH_TIME,
    PUSHES,
    SENSED,
    STEP_BAD_START,
    STEP_NOT_FINITE,
    STP,
    STP_COMMAND,
    SUCCESS,
    TERMINATED,
    TRAVEL,
    TRUE,
    TRUNCATED,
    _step_finish,
    _step_start,
    before_pushes,
    new_episodes,
    push_step,
    push_step_parallel,
)
from meso_gym.physics.batch import _batch_arrays
from meso_gym.physics.batch_simulator import param_row, run_tip_batch, simulate_pushes, use_threads
from meso_gym.physics.fixed_step import STATUS_DONE, STATUS_JAMMED
from meso_gym.physics.model import ModelParams
from meso_gym.physics.simulator import INTEGRATORS, SOLVERS, call_kernel, simulate_push
from meso_gym.task import (
    FOV_X_UM,
    FOV_Y_UM,
    GOAL_ANGLE_TOL_RAD,
    GOAL_POSE,
    GOAL_POSITION_TOL_UM,
    JAM_MODES,
    OBS_POSITION_LIMIT,
    OBS_POSITION_SCALE_UM,
    SPEEDS_UM_S,
    PushCommands,
    episode_outcome,
    in_views,
    successes,
)
from meso_gym.uncertainty import PARAM_FIELDS, PUSH_DRAW_COUNTS, random_rows

__all__ = [
    "compiled_pushes", "EpisodeArrays"
]

_SPEEDS_UM_S = np.array(SPEEDS_UM_S)
_JAM_CODES = dict(zip(JAM_MODES, (JAM_FREE, JAM_PENALTY, JAM_FAIL), strict=True))
_E_X_FIELD = PARAM_FIELDS.index("e_x")
_BETA_KEY = next(key for key, name in PARAM_KEYS.items() if name == "beta")
_BETA_FIELD = PARAM_FIELDS.index("beta")
"""info["params"]'s one key in other units than its field's (params_info), and the field's index."""


def compiled_pushes(config: PegInHoleConfig, render_mode: str | None) -> bool:
    """Whether :meth:`EpisodeArrays.step` makes the pushes of envs of ``config`` in its one
    compiled call (the quasi-static engine, no trajectories kept: no ``record_trajectory``
    and no render mode), rather than in Python with their trajectories."""
    return config.backend == "quasi-static" and not config.record_trajectory and render_mode is None


@functools.lru_cache(maxsize=64)
def _contact_modes(mask: int) -> tuple[str, ...]:
    """``info["contact_modes"]`` of a ``modes_seen`` mask."""
    return _sorted_modes(_modes_of_mask(mask))


class _GivenState:
    """A state set from outside (a reset with options, ``env.state = ...``): the record
    whose row 0 is that very object."""

    __slots__ = ("given",)

    def __init__(self, state: PegInHoleState):
        self.given = state

    def state(self, j: int) -> PegInHoleState:
        return self.given


class _StepRecord:
    """One batched step's outcomes for the sub-envs it stepped, as
    :func:`~meso_gym.envs.step_kernel.push_step`'s tables; row ``j``'s state is what
    ``tests/env_oracle.py``'s ``transition_batch`` gives."""

    def __init__(self, commands: PushCommands, floats: np.ndarray, ints: np.ndarray,
                 jammed: np.ndarray, params: list[_EpisodeParams], max_forces: list[float],
                 results: list | None = None):
        self.commands, self.floats, self.ints = commands, floats, ints
        self.jammed, self.params, self.max_forces = jammed, params, max_forces
        self.results = results
        """The pushes' full :class:`~meso_gym.physics.simulator.PushResult` where they were
        made in Python (trajectories kept), else None (a :class:`PushSummary` from the
        tables)."""
        self._lists = None

    def state(self, j: int) -> PegInHoleState:
        if self._lists is None:
            self._lists = (self.floats.tolist(), self.ints.tolist(), self.jammed.tolist())
        floats, ints, jammed = self._lists
        row, counts, table = floats[j], ints[j], self.floats[j]
        command = self.commands.command(j)
        summary = (self.results[j] if self.results is not None else
                   PushSummary(final_pose=table[FINAL:FINAL + 3], duration_s=row[DURATION],
                               jammed=jammed[j], modes_seen=_modes_of_mask(counts[MODES_SEEN]),
                               n_steps=counts[N_STEPS], max_normal_force_uN=self.max_forces[j]))
        use_stp = command.use_stp
        record = PushRecord(result=summary, command=command, travel_um=row[TRAVEL],
                            dtp_top_command_um=table[DTP_COMMAND:DTP_COMMAND + 2],
                            dtp_top_um=table[DTP_TOP:DTP_TOP + 2],
                            stp_command_um=table[STP_COMMAND:STP_COMMAND + 2] if use_stp else None,
                            stp_um=table[STP:STP + 2] if use_stp else None,
                            backoff_um=(row[BACKOFF], row[BACKOFF + 1]), push_time_s=row[PUSH_TIME])
        return PegInHoleState(true_pose=table[TRUE:TRUE + 3], sensed_pose=table[SENSED:SENSED + 3],
                              params=self.params[j].get(), pushes=counts[PUSHES], elapsed_s=row[ELAPSED],
                              jams=counts[JAMS], last_push=record)


class _ResetRecord:
    """One batched autoreset's new episodes; row ``j``'s state is what
    :func:`~meso_gym.envs.core.initial` gives."""

    def __init__(self, poses: np.ndarray, params: list[_EpisodeParams]):
        self.poses, self.params = poses, params

    def state(self, j: int) -> PegInHoleState:
        return PegInHoleState(true_pose=self.poses[j, :3], sensed_pose=self.poses[j, 3:],
                              params=self.params[j].get())


class _EpisodeParams:
    """One episode's :class:`~meso_gym.physics.model.ModelParams`, made from its field values
    the first time a state reads them (one object per episode, as a single env has)."""

    __slots__ = ("_params", "_values")

    def __init__(self, values: list[float] | None = None, params: ModelParams | None = None):
        self._values, self._params = values, params

    def get(self) -> ModelParams:
        if self._params is None:
            self._params = ModelParams(*self._values)
        return self._params


class EpisodeArrays:
    """The states of ``num_envs`` sub-envs of one config as arrays (see the module doc).

    :param config: the sub-envs' config.
    :param num_envs: number of sub-envs.
    :param render_mode: the sub-envs' render mode: with one (or ``record_trajectory``, or
        the pymunk engine) the pushes are made in Python and keep their trajectories
        (:func:`compiled_pushes`).
    """

    def __init__(self, config: PegInHoleConfig, num_envs: int, render_mode: str | None = None):
        self.config = config
        self.compiled = compiled_pushes(config, render_mode)
        """Whether the pushes run inside the one compiled call of a step."""
        n = num_envs
        self.true_pose = np.zeros((n, 3))
        self.sensed_pose = np.zeros((n, 3))
        self.pushes = np.zeros(n, dtype=np.int64)
        self.elapsed_s = np.zeros(n)
        self.jams = np.zeros(n, dtype=np.int64)
        self.e_x = np.zeros(n)  # each episode's e_x: the kernel's forces are divided by it
        self.params: list[_EpisodeParams | None] = [None] * n
        self.param_rows = np.zeros((n, 6))  # batch_simulator.param_row of each sub-env's params
        self.geometry = np.zeros((n, 4))  # d4 µm, β rad, L µm, W µm: what the placement reads
        self.params_info: list[dict[str, float] | None] = [None] * n
        self.ended = np.zeros(n, dtype=np.bool_)
        # each row's latest record and its row there (the rows of a step of all: range(n)),
        # and the state last built from it
        self._latest_record: list[object | None] = [None] * n
        self._all_rows = list(range(n))
        self._latest_row = self._all_rows.copy()
        self._built: list[PegInHoleState | None] = [None] * n
        self._built_from: list[object | None] = [None] * n
        nom = config.uncertainty.nominal
        self._nominal_geometry = np.array([nom.d4, nom.beta, nom.length, nom.width])
        self._init_low = np.asarray(config.init_low)
        self._init_span = np.asarray(config.init_high) - self._init_low
        unc = config.uncertainty
        bounds = [unc.param_bounds.get(name, (0.0, 0.0)) for name in PARAM_FIELDS]
        self._param_bounded = np.array([name in unc.param_bounds for name in PARAM_FIELDS])
        self._nominal_values = np.array([float(getattr(nom, name)) for name in PARAM_FIELDS])
        self._param_low = np.array([b[0] for b in bounds])
        self._param_high = np.array([b[1] for b in bounds])
        self._sensing_scale = np.array([unc.sensing_position_um, unc.sensing_position_um,
                                        unc.sensing_angle_rad])
        self._goal = np.array([*GOAL_POSE, GOAL_POSITION_TOL_UM, GOAL_ANGLE_TOL_RAD])
        self._fov = np.array([*FOV_X_UM, *FOV_Y_UM])
        self._obs_scale_um = np.array(OBS_POSITION_SCALE_UM)
        self._reward_terms = (float(config.progress_position_um), float(config.progress_angle_rad),
                              float(config.push_cost), float(config.time_cost_per_s),
                              float(config.success_reward), float(config.failure_reward),
                              float(config.jam_penalty))
        self._jam_fails = config.jam == "fail"
        # push_step's arguments that stay the same (the arrays are written in place)
        self._state_arrays = (self.true_pose, self.sensed_pose, self.elapsed_s, self.pushes, self.jams,
                              self.ended)
        self._episode_arrays = (self.param_rows, self.geometry)
        self._setup = (_SPEEDS_UM_S, float(unc.actuation_um), float(unc.stop_latency_s),
                       self._nominal_geometry, float(config.standoff_um), float(config.step_um),
                       float(config.record_um), SOLVERS["modes"], INTEGRATORS[config.integrator])
        self._outcome = (self._sensing_scale, float(config.push_overhead_s), self._goal, self._fov,
                         self._obs_scale_um, float(OBS_POSITION_LIMIT), self._reward_terms,
                         config.max_pushes, _JAM_CODES[config.jam])

    # ---- the states, as objects --------------------------------------------------------
    def state(self, i: int) -> PegInHoleState | None:
        """Row ``i``'s state (None before its first reset), built from its latest step's or
        reset's record when first read, then the same object until the row moves on."""
        record = self._latest_record[i]
        if record is None:
            return None
        if record is not self._built_from[i]:
            self._built[i] = record.state(self._latest_row[i])
            self._built_from[i] = record
        return self._built[i]

    def set_state(self, i: int, state: PegInHoleState | None) -> None:
        """Make ``state`` row ``i``'s state (the arrays read it; :meth:`state` gives this
        object back); None: no state, as before the first reset."""
        if state is None:
            self._record([i], None)
            return
        self._load(i, state)
        self._record([i], _GivenState(state))

    def check_ready(self, idx) -> None:
        """:raises gymnasium.error.ResetNeeded: when a row of ``idx`` has no state (never
        reset)."""
        records = self._latest_record
        if any(records[i] is None for i in np.atleast_1d(idx).tolist()):
            raise gym.error.ResetNeeded("call reset() before step()")

    def _load(self, i: int, state: PegInHoleState) -> None:
        self.true_pose[i] = state.true_pose
        self.sensed_pose[i] = state.sensed_pose
        self.pushes[i] = state.pushes
        self.elapsed_s[i] = state.elapsed_s
        self.jams[i] = state.jams
        params = state.params
        self.params[i] = _EpisodeParams(params=params)
        self.params_info[i] = params_info(params)
        self.e_x[i] = params.e_x
        self.param_rows[i] = param_row.__wrapped__(params)  # the episode's own, not the cache's
        self.geometry[i] = (params.d4, params.beta, params.length, params.width)
        pose = state.true_pose[None, :]
        self.ended[i] = bool(successes(pose)[0] or not in_views(pose)[0]
                             or state.pushes >= self.config.max_pushes or jam_failed(self.config, state))

    # ---- one push in some sub-envs -----------------------------------------------------
    def step(self, rngs: Sequence[np.random.Generator], idx: np.ndarray, commands: PushCommands):
        """One push in each row ``idx[j]`` with command row ``j``, drawing from generator
        ``rngs[j]`` (each row must have a state, :meth:`check_ready`, and none may have
        ended: the caller checks :attr:`ended`).

        :returns: ``(observations (M, 5) float32, rewards (M,) float64, terminated (M,),
            truncated (M,), infos)``, what ``tests/env_oracle.py``'s ``step_outcomes``
            gives (rewards and flags as arrays).
        """
        config = self.config
        unc = config.uncertainty
        rows = idx.tolist()
        uniform = not unc.worst_case
        draws = random_rows(rngs, 8) if uniform else unc.unit_draws_rows(rngs, 8, PUSH_DRAW_COUNTS)
        commands_arrays = (commands.speed_index, commands.push_um, commands.dtp_height_um,
                           commands.stp_height_um, commands.use_stp)
        results = None
        if self.compiled:
            step = push_step_parallel if use_threads(len(rows)) else push_step
            code, obs, rewards, flags, floats, ints, true, sensed, backoff = call_kernel(
                step, idx, commands_arrays, draws, uniform, self._state_arrays, self._episode_arrays,
                self._setup, self._outcome)
        else:
            (code, obs, rewards, flags, floats, ints, true, sensed, backoff), results = self._python_pushes(
                idx, commands_arrays, draws, uniform)
        if code == STEP_NOT_FINITE:
            raise ValueError("poses must be finite")
        if code == STEP_BAD_START:
            self._raise_bad_start(idx, *commands_arrays, -1.0 + 2.0 * draws if uniform else draws)
        params = self.params
        if results is None:
            max_forces = (floats[:, MAX_FORCE] * self.e_x[idx]).tolist()  # simulate_push's product
        else:
            max_forces = [max_tip_force(result) for result in results]
        record = _StepRecord(commands, floats, ints, flags[:, JAMMED], [params[i] for i in rows], max_forces,
                             results)
        pinfo = self.params_info
        flag, count = flags.T.tolist(), ints.T.tolist()
        fails = self._jam_fails
        columns = zip(true, sensed, flag[SUCCESS], flag[IN_VIEW], flag[TRUNCATED],
                      floats[:, ELAPSED].tolist(), count[PUSHES], count[JAMS], [pinfo[i] for i in rows],
                      flag[JAMMED], max_forces,
                      count[MODES_SEEN], floats[:, PUSH_TIME].tolist(), floats[:, TRAVEL].tolist(), backoff,
                      strict=True)
        infos = [{"true_pose": t, "sensed_pose": s, "is_success": ok, "in_view": seen,
                  "outcome": episode_outcome(ok, seen, fails and jm, tc), "elapsed_s": el,
                  "pushes": pu, "jams": ja, "params": pi.copy(), "jammed": jm, "max_tip_force": mf,
                  "contact_modes": _contact_modes(mask), "push_time_s": pt, "travel_um": tr, "backoff_um": b}
                 for t, s, ok, seen, tc, el, pu, ja, pi, jm, mf, mask, pt, tr, b in columns]
        if results is not None:
            for info, result in zip(infos, results, strict=True):
                info["contact_modes"] = _sorted_modes(frozenset(result.modes_seen))
                if config.record_trajectory:
                    info["trajectory"] = PushTrajectory(result)
        self._record(rows, record)
        return obs, rewards, flags[:, TERMINATED], flags[:, TRUNCATED], infos

    def _python_pushes(self, idx: np.ndarray, commands_arrays: tuple, draws: np.ndarray, uniform: bool):
        """:func:`~meso_gym.envs.step_kernel.push_step` with its pushes made in Python, each
        keeping its trajectory: the placement stage (``_step_start``), the pushes from the
        placed probes (the quasi-static engine's in one batched call,
        :func:`~meso_gym.physics.batch_simulator.simulate_pushes`, or pymunk's one by one),
        then the outcome stage (``_step_finish``) on their final poses, durations and
        jams. Returns ``(push_step's outputs, the PushResults)``; a bad start raises the
        engine's error."""
        config = self.config
        finite, unit, true0, _, elapsed0, pushes0, jams0, placed = call_kernel(
            _step_start, idx, commands_arrays, draws, uniform, self._state_arrays, self._episode_arrays,
            self._setup)
        m = len(idx)
        if not finite:
            return (STEP_NOT_FINITE, *([None] * 8)), None
        speeds, duration, dtp_top, stp = placed[0].tolist(), placed[2].tolist(), placed[4], placed[6]
        use_stp = commands_arrays[4].tolist()
        params = [self.params[i].get() for i in idx.tolist()]
        arrangements = ["dtp+stp" if u else "dtp" for u in use_stp]
        if config.backend == "pymunk":
            from meso_gym.backends.pymunk import simulate_push_pymunk

            results = [simulate_push_pymunk(true0[j], params[j], dtp_top[j], speed_um_s=speeds[j],
                                            duration_s=duration[j], arrangement=arrangements[j],
                                            stp_um=stp[j] if use_stp[j] else None,
                                            record_um=config.record_um) for j in range(m)]
        elif m == 1:  # simulate_pushes' bits, without its batch's set-up
            results = [simulate_push(true0[0], params[0], dtp_top[0], speed_um_s=speeds[0],
                                     duration_s=duration[0], arrangement=arrangements[0],
                                     stp_um=stp[0] if use_stp[0] else None, step_um=config.step_um,
                                     record_um=config.record_um, integrator=config.integrator)]
        else:
            results = simulate_pushes(
                true0, params, dtp_top, speed_um_s=placed[0], duration_s=placed[2],
                arrangement=arrangements, stp_um=np.where(np.array(use_stp)[:, None], stp, np.nan),
                step_um=config.step_um, record_um=config.record_um, trajectories=True,
                integrator=config.integrator).results
        pushed = _batch_arrays(m, 0)
        for j, result in enumerate(results):
            pushed[0][j] = result.final_pose
            pushed[1][j] = STATUS_JAMMED if result.jammed else STATUS_DONE
            pushed[2][j] = result.duration_s
            pushed[3][j] = result.n_steps
            pushed[5][j] = 0  # the modes and the largest force come from the results
            pushed[14][j] = 0.0
        return call_kernel(_step_finish, idx, unit, self._state_arrays, self._outcome, true0, elapsed0,
                           pushes0, jams0, placed, pushed), results

    def _record(self, rows: list[int], record) -> None:
        """Make row ``j`` of ``record`` row ``rows[j]``'s state, built when read."""
        if rows == self._all_rows:
            self._latest_record = [record] * len(rows)
            self._latest_row = self._all_rows
            return
        if self._latest_row is self._all_rows:
            self._latest_row = self._all_rows.copy()
        latest_record, latest_row = self._latest_record, self._latest_row
        for j, i in enumerate(rows):
            latest_record[i] = record
            latest_row[i] = j

    def _raise_bad_start(self, idx, speed_index, push_um, dtp_height_um, stp_height_um, use_stp, unit):
        """Raise :func:`~meso_gym.physics.batch_simulator.run_tip_batch`'s error for the step that
        :func:`~meso_gym.envs.step_kernel.push_step` refused (a tip starting inside the
        part): the same placement, then the pushes that name it."""
        config, unc = self.config, self.config.uncertainty
        true0, rows = self.true_pose[idx], self.param_rows[idx]
        placed = call_kernel(before_pushes, speed_index, push_um, unit, _SPEEDS_UM_S,
                             float(unc.actuation_um), float(unc.stop_latency_s), self.sensed_pose[idx],
                             true0, dtp_height_um, stp_height_um, use_stp, self._nominal_geometry,
                             self.geometry[idx], float(config.standoff_um),
                             np.ascontiguousarray(rows[:, 4:6]))
        command_s, (tips, present, velocity) = placed[2], placed[-3:]
        run_tip_batch(true0, rows, tips, present, velocity, command_s, config.step_um, config.record_um,
                      SOLVERS["modes"], np.zeros(len(idx) + 1, dtype=np.int64),
                      INTEGRATORS[config.integrator], None)
        raise AssertionError("push_step found a bad start that run_tip_batch does not")

    # ---- new episodes in some sub-envs --------------------------------------------------
    def reset(self, rngs: Sequence[np.random.Generator], idx: np.ndarray):
        """A new episode in each row ``idx[j]``, from generator ``rngs[j]``'s stream (what
        ``env._reset(None, None, None)`` does: :func:`~meso_gym.envs.core.initial`'s
        draws, in its order).

        :returns: ``(observations (M, 5) float32, infos)``.
        """
        unc = self.config.uncertainty
        rows = idx.tolist()
        n_params = len(PARAM_FIELDS)
        if unc.worst_case:
            draws = np.array([np.concatenate([unc._unit_draws(rng, n_params), rng.random(3),
                                              unc._unit_draws(rng, 3)]) for rng in rngs])
        else:
            draws = random_rows(rngs, n_params + 6)
        values, obs, poses, success, view = call_kernel(
            new_episodes, idx, draws, not unc.worst_case, self._param_bounded, self._nominal_values,
            self._param_low, self._param_high, self._init_low, self._init_span, self._state_arrays,
            self._episode_arrays, self._sensing_scale, self._fov, self._goal, self._obs_scale_um,
            float(OBS_POSITION_LIMIT))
        value_rows = values.tolist()
        self.e_x[idx] = values[:, _E_X_FIELD]
        params = [_EpisodeParams(values=row) for row in value_rows]
        record = _ResetRecord(poses, params)
        true, sensed = poses[:, :3].copy(), poses[:, 3:].copy()
        params_infos = self.params_info
        infos = []
        outcomes = zip(rows, value_rows, true, sensed, success.tolist(), view.tolist(), strict=True)
        for j, (i, value_row, t, s, ok, seen) in enumerate(outcomes):
            self.params[i] = params[j]
            info_params = dict(zip(PARAM_KEYS, value_row, strict=True))  # params_info's
            info_params[_BETA_KEY] = _to_key_units("beta", value_row[_BETA_FIELD])
            params_infos[i] = info_params
            infos.append({"true_pose": t, "sensed_pose": s, "is_success": ok, "in_view": seen,
                          "outcome": episode_outcome(ok, seen, False, False), "elapsed_s": 0.0,
                          "pushes": 0, "jams": 0, "params": dict(info_params)})
        self._record(rows, record)
        return obs, infos

