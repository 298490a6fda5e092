"""The planner's prediction caches: push outcomes relative to the sensed pose, per case and
orientation quantum (:class:`PushCache`), and the x translation's outcome per parameter
set and orientation quantum (:class:`XTranslationCache`).

A push free of walls is invariant under translation, so its outcome relative to the
pose it starts from depends only on the case and the orientation: each entry is computed
once from a canonical pose and reused at every position. Both caches are bounded
(:attr:`CacheBound.cache_max_entries`); an entry is the same whenever it is computed, so
dropping one changes no prediction.

The mixins work on the state :class:`~meso_gym.planning.planner.Planner`'s constructor
sets: ``nominal``, ``integrator``, ``_rotation_cases``, ``_nominal_case`` and the dicts
``_push_cache``, ``_x_cache``, ``_x_command_cache``, ``_params_cases``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from meso_gym.planning import primitives as prim

__all__ = [
    "CacheBound", "PushCache", "XTranslationCache"
]

_EXACT = object()
"""The x translation cache's answer where a pose needs the exact prediction."""
_MISSING = object()
"""A push cache entry not computed yet (a cached None is a jam)."""


class CacheBound:
    """The bound on each cache's entries, shared by the caches."""

    cache_max_entries = 1_000_000
    """A bound on each cache's entries (memory: about 270 bytes per push cache entry, so
    about 270 MB when full): on reaching it, the older half of the entries is dropped
    (:meth:`_make_room`). The push cache keeps filling over a long run (hundreds of
    thousands of entries after some hundred episodes under ``4x`` from wide), and a
    bound that drops entries the next decisions need again slows them down, hence a
    bound well above that."""

    def _make_room(self, cache: dict, needed: int) -> bool:
        """Drop the oldest entries of ``cache`` (insertion order) until ``needed`` more fit
        in :attr:`cache_max_entries` with half of it kept; True when any was dropped. An
        entry is the same whenever it is computed (from its canonical pose), so dropping
        one changes no prediction, only the time to the next."""
        if len(cache) + needed <= self.cache_max_entries:
            return False
        keep = max(0, min(len(cache), self.cache_max_entries // 2, self.cache_max_entries - needed))
        for key in list(itertools.islice(cache, len(cache) - keep)):
            del cache[key]
        return True


class PushCache(CacheBound):
    """Push outcomes in the nominal case and the set's cases
    (:func:`~meso_gym.planning.primitives.rotation_check_cases`), cached per named
    command, case and sensed-orientation quantum, and batched uncached outcomes."""

    cache_quantum_rad = 1e-3
    """Orientation quantum of :meth:`push_outcome`'s cache (rad, 0.057°)."""

    def push_outcome(self, sensed, command, case_index: int | None = None, key=None):
        """The true end pose of ``command`` planned from the sensed pose ``sensed``, in the
        nominal case (``case_index=None``) or in case ``case_index`` of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`; None if it jams.

        With a hashable ``key`` naming the command (a rotation candidate), the outcome
        relative to the sensed pose is cached per case and sensed-orientation quantum
        (:attr:`cache_quantum_rad`): a push free of walls is invariant under translation.
        ``tests/test_planning_robustness.py`` bounds the cache's error (2 µm, 0.1° at
        the worst rounding)."""
        if key is None:
            sensed = np.asarray(sensed, float)
            case = self._case_at(case_index)
            res = prim.execute(sensed - case.sensing, command, case, self.nominal,
                               integrator=self.integrator)
            return None if res.jammed else res.final_pose.copy()
        rel = self._push_rel(command, case_index, key, round(float(sensed[2]) / self.cache_quantum_rad))
        if rel is None:
            return None
        return np.array([sensed[0] + rel[0], sensed[1] + rel[1], sensed[2] + rel[2]])

    def _push_rel(self, command, case_index: int | None, key, q: int):
        """The cached outcome of :meth:`push_outcome` relative to the sensed pose, for the
        orientation quantum ``q``: simulated from the canonical pose when missing; None
        if it jams."""
        ckey = (key, case_index, q)
        rel = self._push_cache.get(ckey, _MISSING)
        if rel is _MISSING:
            self._make_room(self._push_cache, 1)
            self._cache_pushes({ckey: (command, case_index, q)})
            rel = self._push_cache[ckey]
        return rel

    def _case_at(self, case_index: int | None) -> prim.Case:
        """Case ``case_index`` of :func:`~meso_gym.planning.primitives.rotation_check_cases`,
        or the nominal case for None."""
        return self._nominal_case if case_index is None else self._rotation_cases[case_index]

    def _params_case(self, params) -> prim.Case:
        """:func:`~meso_gym.planning.primitives.nominal_case` of ``params``, made once."""
        case = self._params_cases.get(params)
        if case is None:
            case = self._params_cases[params] = prim.nominal_case(params)
        return case

    def _end_poses(self, true_poses, commands, cases, jams_stop: bool = False) -> list:
        """The end pose of each ``(true pose, command, case)`` push, all in one batched call
        (:func:`~meso_gym.planning.primitives.execute_batch`), None where it jams, or with
        ``jams_stop`` the pose where the jam stopped it (what the env leaves)."""
        if not len(commands):
            return []
        batch = prim.execute_batch(np.asarray(true_poses, float).reshape(-1, 3), list(commands),
                                   list(cases), self.nominal, integrator=self.integrator)
        return [None if batch.jammed[j] and not jams_stop else batch.final_poses[j].copy()
                for j in range(len(batch))]

    def nominal_outcomes(self, poses, commands, jams_stop: bool = False) -> list:
        """:meth:`push_outcome` (nominal, uncached) of each command from its sensed pose,
        all in one batched call (the same outcomes; ``jams_stop``: see :meth:`_end_poses`)."""
        return self._end_poses(poses, commands, [self._nominal_case] * len(commands),
                               jams_stop=jams_stop)

    def push_outcomes(self, sensed, command, case_indices, key=None) -> list:
        """:meth:`push_outcome` for each of ``case_indices`` (None: the nominal case), the
        pushes not yet cached simulated in one batched call
        (:func:`~meso_gym.planning.primitives.execute_batch`, the same outcomes)."""
        sensed = np.asarray(sensed, float)
        cases = [self._case_at(i) for i in case_indices]
        if key is None:
            return self._end_poses([sensed - c.sensing for c in cases], [command] * len(cases),
                                   cases)
        self._fill_push_caches([(sensed, [(command, i, key) for i in case_indices])])
        return [self.push_outcome(sensed, command, i, key) for i in case_indices]

    def _fill_push_caches(self, groups) -> None:
        """Simulate, in one batched call, the items of every ``(sensed, [(command,
        case_index, key), ...])`` group whose :meth:`push_outcome` is not cached yet, and
        cache them."""
        def missing():  # cache key -> (command, case index, orientation quantum)
            todo = {}
            for sensed, items in groups:
                q = round(float(sensed[2]) / self.cache_quantum_rad)
                for command, i, key in items:
                    if (key, i, q) not in self._push_cache:
                        todo[(key, i, q)] = (command, i, q)
            return todo

        todo = missing()
        if not todo:
            return
        if self._make_room(self._push_cache, len(todo)):
            todo = missing()
        self._cache_pushes(todo)

    def _cache_pushes(self, todo: dict) -> None:
        """Simulate each ``cache key -> (command, case index, orientation quantum)`` of
        ``todo`` from its canonical pose (x = 2000 µm, y = 0, the quantum's θ), in one
        batched call, and cache its outcome relative to that pose (None: it jams)."""
        cases = [self._case_at(i) for _, i, _ in todo.values()]
        canon = [np.array([2000.0, 0.0, q * self.cache_quantum_rad]) for *_, q in todo.values()]
        batch = prim.execute_batch([pose - c.sensing for pose, c in zip(canon, cases, strict=True)],
                                   [command for command, _, _ in todo.values()],
                                   cases, self.nominal, integrator=self.integrator)
        for n, ckey in enumerate(todo):
            self._push_cache[ckey] = None if batch.jammed[n] else batch.final_poses[n] - canon[n]


class XTranslationCache(CacheBound):
    """The x translation's outcome (step 4) from a pose, cached per parameter set and
    orientation quantum where the start leaves room for it, predicted exactly elsewhere."""

    x_cache_quantum_rad = 1e-3
    """Orientation quantum of :meth:`x_translation_outcome`'s cache (rad, 0.057°)."""
    x_cache_start_um = 1500.0
    """The centre x from which the cached x translation is computed (µm)."""

    def x_translation_outcome(self, pose, params=None) -> np.ndarray | None:
        """The pose after the x translation (step 4) planned from ``pose`` with the
        nominal model and run with ``params``, no other error; None if it jams.

        The push is free of walls and, once the part is in two-point sticking contact,
        translates it 1:1; so when the start x leaves room for the part to turn into
        two-point contact before the target, the end pose is ``(x_end, y + Δy(θ),
        θ_end(θ))`` with ``x_end`` fixed by the planned target (x = 0). That outcome is
        computed once per parameter set and orientation quantum
        (:attr:`x_cache_quantum_rad`, θ taken modulo the part's half-turn symmetry) from
        ``x = x_cache_start_um, y = 0``, with the x travel the part needs to reach
        two-point contact, and cached; a start with less room than that (plus 30 µm), or
        one whose push would exceed the 2000 µm push range, is predicted exactly, and a
        part already 50 µm past the goal stays where it is (the push is 0).
        ``tests/test_planning_robustness.py`` bounds the cache's error against the exact
        prediction (1 µm, 0.1°)."""
        params = self.nominal if params is None else params
        pose = np.asarray(pose, float)
        out = self._x_translation_cached(pose, params)
        return self._x_translation_exact(pose, params) if out is _EXACT else out

    def x_translation_outcomes(self, poses, params_seq) -> list:
        """:meth:`x_translation_outcome` for each ``(pose or None, params)`` pair (None
        stays None), the exact predictions of them all batched
        (:meth:`_x_translations_exact`: the same outcomes)."""
        self._fill_x_cache([(np.asarray(pose, float), params)
                            for pose, params in zip(poses, params_seq, strict=True)
                            if pose is not None])
        out = [None if pose is None else self._x_translation_cached(np.asarray(pose, float), params)
               for pose, params in zip(poses, params_seq, strict=True)]
        exact = [j for j, o in enumerate(out) if o is _EXACT]
        if exact:
            ends = self._x_translations_exact([poses[j] for j in exact],
                                              [params_seq[j] for j in exact])
            for j, end in zip(exact, ends, strict=True):
                out[j] = end
        return out

    def _x_cache_key(self, pose) -> tuple[int, int]:
        """``(half turns, orientation quantum)`` of a pose for the x translation's cache."""
        turns = math.floor(float(pose[2]) / math.pi)
        return turns, round((float(pose[2]) - turns * math.pi) / self.x_cache_quantum_rad)

    def _fill_x_cache(self, items) -> None:
        """Cache :meth:`_x_translation_cached`'s entries that the ``(pose, params)`` items
        need and that are missing: the x translations planned from the canonical poses
        (:func:`~meso_gym.planning.primitives.t2_commands`, one batch) and run with each
        params (one batched call, each push :func:`~meso_gym.planning.primitives.execute`'s
        bits)."""
        keys = {}
        for pose, params in items:
            if pose[0] > -50.0:
                key = (params, self._x_cache_key(pose)[1])
                if key not in self._x_cache:
                    keys[key] = None
        if not keys:
            return
        self._make_room(self._x_cache, len(keys))
        canon = {q: np.array([self.x_cache_start_um, 0.0, q * self.x_cache_quantum_rad])
                 for _, q in keys}
        plan = [q for q in canon if q not in self._x_command_cache]
        if plan:  # the plan depends on the sensed pose only
            for q, cmd in zip(plan, self._x_translation_commands([canon[q] for q in plan]),
                              strict=True):
                self._x_command_cache[q] = cmd
        keys = list(keys)
        batch = prim.execute_batch([canon[q] for _, q in keys],
                                   [self._x_command_cache[q] for _, q in keys],
                                   [self._params_case(params) for params, _ in keys],
                                   self.nominal, integrator=self.integrator, records=True)
        for j, (params, q) in enumerate(keys):
            _, poses, modes = batch.record(j)
            both = prim.first_two_point_sample(modes)
            if batch.jammed[j] or both is None:
                self._x_cache[(params, q)] = None     # no two-point phase: predict exactly
            else:
                room = canon[q][0] - poses[both, 0]
                # the largest start x whose push still fits in the push range
                reach = canon[q][0] + prim.MAX_PUSH_UM - 1.0 - self._x_command_cache[q].push_um
                self._x_cache[(params, q)] = (poses[-1].copy(), room, reach)  # PushResult.final_pose

    def _x_translation_cached(self, pose: np.ndarray, params):
        """:meth:`x_translation_outcome` from the orientation cache, or ``_EXACT`` where
        the pose needs the exact prediction."""
        if pose[0] <= -50.0:  # past the goal: the probes push towards −x only, the push is 0
            return pose.copy()
        turns, q = self._x_cache_key(pose)
        key = (params, q)
        if key not in self._x_cache:
            self._fill_x_cache([(pose, params)])
        entry = self._x_cache[key]
        if entry is None or not entry[1] + 30.0 <= pose[0] <= entry[2]:
            return _EXACT
        rel = entry[0]
        return np.array([rel[0], pose[1] + rel[1], rel[2] + turns * math.pi])

    def _x_translation_exact(self, pose, params) -> np.ndarray | None:
        return self._x_translations_exact([pose], [params])[0]

    def _x_translations_exact(self, poses, params_seq) -> list:
        """The x translation planned (nominal model) from each pose and run with its
        params, predicted exactly: the commands by :meth:`_x_translation_commands` and the
        pushes in one batch (a nominal run is the planning's own last prediction); None
        where it jams."""
        poses = np.asarray(poses, float).reshape(-1, 3)
        commands, planned = self._x_translation_commands(poses, with_ends=True)
        # a nominal run is the planning's own last prediction (the same call, the same bits)
        ends = [planned[j] if params_seq[j] == self.nominal else None for j in range(len(poses))]
        todo = [j for j, end in enumerate(ends) if end is None]
        if todo:
            batch = prim.execute_batch(poses[todo], [commands[j] for j in todo],
                                       [self._params_case(params_seq[j]) for j in todo],
                                       self.nominal, integrator=self.integrator)
            for k, j in enumerate(todo):
                ends[j] = (batch.final_poses[k].copy(), bool(batch.jammed[k]))
        return [None if jammed else pose for pose, jammed in ends]

    lookahead_x_tol_um = 0.05
    """How close to ``x = 0`` the look-ahead's x translations are planned (µm): the
    decision's own is planned to :data:`~meso_gym.planning.primitives.TARGET_X_TOL_UM`;
    a prediction needs far less than the goal's 76 µm, and each correction round costs a
    push per case checked."""

    def _x_translation_commands(self, poses, with_ends: bool = False):
        """The x translation's command from each pose, as the look-ahead predicts it
        (:meth:`_x_translation` without the simulated fallback, to within
        :attr:`lookahead_x_tol_um`), planned in one batch
        (:func:`~meso_gym.planning.primitives.t2_commands`, ``with_ends`` passed on)."""
        offsets, leads = [], []
        for pose in poses:
            offset, lead, _, _ = self._t2_offset_or_fallback(pose, "short", 300.0)
            offsets.append(offset)
            leads.append(lead)
        return prim.t2_commands(poses, offsets, self.nominal, leads=leads, target_x_um=0.0,
                                speed_index=prim.SLOW, integrator=self.integrator,
                                with_ends=with_ends, tol_um=self.lookahead_x_tol_um)
