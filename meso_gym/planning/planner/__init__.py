"""The planner of section IV-E, closed loop: one push per sensed pose.

From each sensed pose it picks the step the paper's algorithm is in and one robust
primitive for it (:mod:`meso_gym.planning.primitives`), using only the sensed pose, the
uncertainty set's bounds and the nominal parameters:

1. near ``θ = π/2`` and tilted by more than :attr:`Planner.align_tol_rad`: a t2 push on
   the long edge (Lemma 3) that aligns the part with the DTP (this is also the second
   half of the paper's y translation, Fig. 7);
2. near ``θ = π/2`` and aligned: the rotation towards ``π`` (eq. 6–7). Beyond the paper,
   the set-up's common vertical offset is a control: it is chosen (by the nominal model)
   so that the y shift of the rotation and of the final t2 bring the part to ``y = 0``,
   which replaces the paper's y steps 1 and 3 within its reach
   (:func:`~meso_gym.planning.primitives.rotation_offset_range`).
   Out of that reach, a y translation (a one-point sticking tilt, Lemma 1, then the
   aligning t2) moves y by about ``l_AB (1 − cos φ)`` per repetition, towards +y for a
   counter-clockwise tilt;
3. near horizontal: the x translation to the goal, a t2 push on the short edge whose
   length puts the predicted centre at ``x = 0`` (step 4). When no offset of it is
   robust, the paper's step 3, a y correction on the short edge (a one-point tilt of
   that edge, then the x translation), is weighed against it by look-ahead
   (:meth:`Planner.y_correction_plans`); it moves y by a few µm per push from an aligned
   part (``results/paper/caveats.md``), so it seldom wins. Beyond the paper, so is one
   DTP push at a searched height and length (:meth:`Planner.y_push_plans`: the tilted
   long edge's end as a ramp, or a tip on the short edge that turns the part on the
   way), which moves y by tens of µm before the x translation, and an STP pivot push
   (:meth:`Planner.y_pivot_plans`: the part turned about the still STP, which
   straightens a part the rotation left tilted and moves its y by tens of µm).

Beyond the paper, a look-ahead search (:meth:`Planner.search`) replaces steps 1–2
wherever the paper's rotation does not reach the goal (large y errors, tilted starts):
from the sensed pose it simulates, on the nominal model, every rotation set-up of
:func:`~meso_gym.planning.primitives.rotation_candidates` (clockwise towards ``θ = 0`` as
well as counter-clockwise towards ``π``, STP and DTP heights free) followed by the x
translation, and, when none is robust within :attr:`Planner.search_good_um`, each of
:meth:`Planner.pre_rotation_pushes` (the aligning t2, Lemma 1 tilts) and of
:meth:`Planner.y_move_plans` (the paper's step 1: a tilt, the aligning t2) followed by
the best such plan; it makes the first push of the best plan and plans again from the
next sensed pose. A rotation's y shift ranges over about ±350 µm (clockwise and
counter-clockwise mirror each other), which is what makes the wide initial region
reachable.

The robust check (IV-C) of the nominally best set-ups covers the set's real error
sources: every parameter corner, and the sensing corners with the probe placement
errors that add to them (:func:`~meso_gym.planning.primitives.rotation_check_cases`);
t2 offsets are checked by the corrected Lemma 3 at every corner, the sensed tilt ± the
angle bound and the contact moved by ± (sensing + placement) (:meth:`Planner.t2_cases`).
When nothing passes, the decision says so (:attr:`Decision.robust` is False, the note
names the least-bad choice) and takes the plan that reaches the goal in the most cases
(:class:`RotationPlan`), trying rotations at the nominal jam-free separation too and
choosing x-translation offsets by simulation (:meth:`Planner.simulated_x_offsets`).
Look-ahead outcomes are cached per sensed orientation (:meth:`Planner.push_outcome`,
:meth:`Planner.x_translation_outcome`); ``scripts/evaluate_planner.py`` measures the
result under every set.

:meth:`Planner.check_task` evaluates the paper's error-bound conditions of IV-E for a
task and says which fails.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.robust_search import robust_search_many
from meso_gym.simulator import INTEGRATORS
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, PushCommand, is_success

_EXACT = object()
"""The x translation cache's answer where a pose needs the exact prediction."""
_MISSING = object()
"""A push cache entry not computed yet (a cached None is a jam)."""


def _best_first(score: tuple[float, float]) -> tuple[float, float]:
    """Sort key of a ``(fraction of the cases ending in the goal, worst miss µm)`` score:
    the most cases first, then the smallest worst miss."""
    return -score[0], score[1]


@dataclass
class Decision:
    """One planned push and why."""

    command: PushCommand
    step: str
    note: str = ""
    robust: bool | None = None
    """Whether the push passed its robust check (``False``: none passed, and this is the
    least-bad choice, :attr:`note` says why); ``None``: a push with no robust check."""
    robust_for: str | None = None
    """The name of the uncertainty set whose robust check the push passed: the planner's
    own set when :attr:`robust`, a narrower one when the planner fell back to it
    (:attr:`Planner.narrower`), ``None`` when it passed none."""


@dataclass(frozen=True)
class RotationPlan:
    """A rotation set-up followed by the x translation, as :meth:`Planner.best_rotation`
    judged it.

    :param worst_um: the largest miss over the checked cases (the nominal miss when not
        checked) (µm).
    :param direction: ``"ccw"`` or ``"cw"``.
    :param command: the rotation's push.
    :param checked: whether it was checked in the set's cases.
    :param pass_fraction: the fraction of those cases that end within
        :attr:`Planner.search_accept_um` of the goal.
    :param fallback: a set-up at the nominal (not the robust) separation.
    """

    worst_um: float
    direction: str
    command: PushCommand
    checked: bool
    pass_fraction: float
    fallback: bool = False

    @property
    def robust(self) -> bool:
        """Checked, and within the goal's 76 µm in every case."""
        return self.checked and self.worst_um <= GOAL_POSITION_TOL_UM

    @property
    def jams(self) -> bool:
        """Whether the plan jams in one of the checked cases (an infinite worst miss)."""
        return math.isinf(self.worst_um)

    @property
    def key(self) -> tuple:
        """Sort key, best first: robust plans, then plans that jam in none of the cases,
        then the most cases reaching the goal, then the smallest worst miss.

        Jam-free before the pass fraction: a plan that misses leaves a part the closed
        loop can still push on, a jam stops the rotation part-way and leaves tens of
        degrees of tilt, from which the x translation fails. Under ``4x`` from the paper's
        start (no plan is robust there) this ordering raised the planner from 59 to 87
        successes in 100 episodes (95 to 95 from wide; seeds from 987654)."""
        return (0 if self.robust else 1, 1 if self.jams else 0, -self.pass_fraction,
                self.worst_um)

    def describe(self) -> str:
        what = "fallback " if self.fallback else ""
        if not self.checked:
            return (f"{what}{self.direction} rotation, nominal predicted miss "
                    f"{self.worst_um:.1f} um, not checked in the set's cases")
        if self.robust:
            return (f"{what}{self.direction} rotation, worst predicted miss "
                    f"{self.worst_um:.1f} um over the set's cases")
        return (f"{what}{self.direction} rotation: no rotation reaches the goal in every case; "
                f"least-bad, reaches it in {100 * self.pass_fraction:.0f}% of the cases "
                f"(worst miss {self.worst_um:.1f} um)")


class Planner:
    """The paper's robust-primitive planner (see the module docstring).

    :param uset: the uncertainty set (only its bounds and nominal parameters are used).
    :param robust: ``False`` plans on the nominal model alone (the non-robust baseline):
        t2 offsets checked at the nominal parameters and sensed tilt only, rotations
        ranked by their nominal miss with no parameter-corner check, and the rotation
        separation from the nominal μ without the placement-error margins.
    :param integrator: the simulator's integrator for the look-ahead predictions
        (:data:`~meso_gym.simulator.INTEGRATORS`): ``"ode"`` (the default) is 3–8× faster
        than the fixed steps and closer to a fine-step reference
        (``results/benchmark_ode.md``); ``"fixed"`` predicts with the env's default
        stepper.
    :param fallback_levels: how many times the set may be halved when no push is robust
        under it (:attr:`narrower`); 0 (the default) turns the fall-back off. Measured
        under ``4x`` (100 episodes per start, seeds from 987654): 2 levels raise the
        paper start from 59 to 78 successes and lower the wide start from 95 to 87, so it
        is a variant (``planner:<set>:narrower``), not the default.
    :param dv_um: the rotation's tip separation (µm), overriding the default one (the
        robust closed form :func:`~meso_gym.planning.primitives.rotation_separation` when
        ``robust``, the nominal μ's jam-free bound plus 2 µm otherwise); the margin-only
        baseline is ``Planner(uset, robust=False, dv_um=rotation_separation(uset))``. A
        :attr:`narrower` planner uses its own set's default.
    """

    align_tol_rad = math.radians(1.5)
    y_shift_threshold_um = 0.75 * GOAL_POSITION_TOL_UM
    x_reserve_um = 600.0
    y_move_x_cost_um = 550.0

    narrower_factor = 0.5
    """The scale of the set the planner falls back to (:attr:`narrower`)."""
    narrower_steps: tuple[str, ...] | None = None
    """The steps (prefixes of :attr:`Decision.step`) whose least-bad choice gives way to
    the narrower set's robust push; None: every step."""

    def __init__(self, uset, robust: bool = True, fallback_levels: int = 0,
                 integrator: str = "ode", dv_um: float | None = None):
        if fallback_levels < 0:
            raise ValueError(f"fallback_levels must be >= 0, got {fallback_levels}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {integrator!r}; expected one of {tuple(INTEGRATORS)}")
        self.uset = uset
        self.integrator = integrator
        self.robust = robust
        self.fallback_levels = fallback_levels if robust else 0
        self._narrower: Planner | None = None
        self.nominal = uset.nominal
        if dv_um is None:
            dv_um = (prim.rotation_separation(uset) if robust
                     else props.existence_separation(self.nominal) + 2.0)
        elif not (math.isfinite(dv_um) and dv_um > 0.0):
            raise ValueError(f"dv_um must be a positive finite separation (µm), got {dv_um!r}")
        self.dv_um = float(dv_um)
        """The rotation's tip separation (µm)."""
        self._beta_bounds = uset.param_bounds.get("beta", (self.nominal.beta, self.nominal.beta))
        self._rotations = prim.rotation_candidates(self.dv_um, self.nominal)
        self.fallback_dv_um = props.existence_separation(self.nominal) + 2.0
        """The separation of the fallback rotations (µm): jam-free at the nominal μ only."""
        self._fallback_rotations = (
            prim.rotation_candidates(self.fallback_dv_um, self.nominal)
            if robust and self.fallback_dv_um < self.dv_um - 10.0 else [])
        self._corners = uset.param_corners() if robust else []
        self._rotation_cases = prim.rotation_check_cases(uset) if robust else []
        self._params_cases: dict = {}
        self._nominal_case = self._params_case(self.nominal)
        self._x_cache: dict = {}
        self._x_command_cache: dict = {}
        self._t2_cache: dict = {}
        self._push_cache: dict = {}
        self._mirror_cache: dict = {}
        self._short_edge_frame = self.nominal.replace(length=self.nominal.width,
                                                      width=self.nominal.length)
        """The nominal part turned a quarter: its long-edge formulas (lever ``d1``) are the
        short edge's (lever ``L/2``), for the short-edge tilt of step 3."""

    # ---- robust t2 offsets via the corrected Lemma 3 ------------------------------------
    def t2_cases(self, sensed_theta: float) -> list[tuple]:
        """The maximal-uncertainty cases of a t2 push, ``(params, δ, d2 shift µm)``: every
        parameter corner, the sensed tilt ± the angle-sensing bound (plus half of
        :attr:`t2_quantum_rad`), and the contact
        moved along the edge by ± (position sensing + probe placement), which is how a
        sensed-centre error and a placement error both reach the contact (IV-C's
        "maximal perturbations"); empty for the non-robust planner."""
        if not self.robust:
            return []
        delta_s = prim.edge_tilt(sensed_theta)
        # half a quantum more than the sensing bound: the search plans from θ rounded
        s_t = self.uset.sensing_angle_rad + 0.5 * self.t2_quantum_rad
        shift = self.uset.sensing_position_um + self.uset.actuation_um
        return [(p, delta_s + dt, dd) for p in self._corners
                for dt in (-s_t, s_t) for dd in (-shift, shift)]

    def t2_offset_is_robust(self, sensed_theta: float, edge: str, offset_um: float) -> bool:
        """Whether a t2 push on ``edge`` with the leading tip at ``offset_um`` keeps the
        corrected Lemma 3 in the nominal case and every case of :meth:`t2_cases`."""
        delta_s = prim.edge_tilt(sensed_theta)
        lever, half = prim.edge_geometry(self.nominal, edge)
        lead = prim.t2_lead(delta_s, self.nominal.beta)
        return all(props.lemma3_holds(delta, offset_um + dd, params, lever, half, lead)
                   for params, delta, dd in [(self.nominal, delta_s, 0.0),
                                             *self.t2_cases(sensed_theta)])

    def robust_t2_offset(self, sensed_theta: float, edge: str, preferred: float | None = None,
                         *, fallback: bool = False):
        """The leading tip's offset for a robust t2 push, by the IV-C search over the
        offset with the corrected Lemma 3 (eq. 8) as the property, checked in every case
        of :meth:`t2_cases`. Returns ``(offset or None, lead)``; with ``fallback=True``
        returns ``(offset, lead, robust, pass fraction)`` where a missing robust offset is
        replaced by the least-bad one (Lemma 3 holding in the most cases)."""
        q = round(float(sensed_theta) / self.t2_quantum_rad)
        key = (edge, q, preferred, fallback)
        if key not in self._t2_cache:
            self._t2_cache[key] = self._robust_t2_offset(q * self.t2_quantum_rad, edge,
                                                         preferred, fallback)
        return self._t2_cache[key]

    t2_quantum_rad = 1e-3
    """:meth:`robust_t2_offset` plans from the sensed θ rounded to this (rad, 0.057°) and
    caches the answer; its cases widen the sensed tilt by half of it
    (:meth:`t2_cases`), so the rounding cannot make an offset pass that fails."""

    def _robust_t2_offset(self, sensed_theta: float, edge: str, preferred, fallback: bool):
        delta_s = prim.edge_tilt(sensed_theta)
        lever, half = prim.edge_geometry(self.nominal, edge)
        lead = prim.t2_lead(delta_s, self.nominal.beta)
        d4 = self.nominal.d4
        if lead == "top":  # top tip offset d, bottom at d − d4, both on the edge
            low, high = max(0.0, d4 - half) + 5.0, min(half, d4) - 5.0
        else:  # bottom tip offset d < 0, top at d + d4
            low, high = -min(half, d4) + 5.0, min(0.0, half - d4) - 5.0
        if high <= low:
            return (None, lead) if not fallback else (None, lead, False, 0.0)
        # Lemma 3 with the bottom tip leading is the y-mirror of the top-lead case: mirror
        # the cases once (β → −β, δ → −δ, d2 → −d2) instead of in every evaluation
        sign = 1.0 if lead == "top" else -1.0

        def frame(params, delta, dd):
            return (params if lead == "top" else self._mirrored(params)), sign * delta, sign * dd

        cases = [frame(*c) for c in self.t2_cases(sensed_theta)]
        every = [frame(self.nominal, delta_s, 0.0), *cases]  # the nominal case first
        params_seq = [c[0] for c in every]
        deltas, shifts = [c[1] for c in every], [c[2] for c in every]

        def ok_all(points):  # Lemma 3 in every case at every offset, one compiled call
            return props.lemma3_holds_cases(deltas, shifts, params_seq, points[:, 0], lever,
                                            half, sign)

        pref = [0.5 * (low + high)] if preferred is None else [preferred]
        res = robust_search_many(None, [low], [high], [self.uset.actuation_um + 1.0], cases,
                                 preferred=pref, fallback=fallback, admissible_all=ok_all)
        if not fallback:
            return (None if res.input is None else float(res.input[0])), lead
        if res.input is not None:
            return float(res.input[0]), lead, True, 1.0
        if res.fallback is not None:
            return float(res.fallback[0]), lead, False, res.fallback_pass_fraction
        return None, lead, False, 0.0

    def _mirrored(self, params):
        """``params`` with ``β → −β`` (Lemma 3's bottom-lead mirror), built once each."""
        mirrored = self._mirror_cache.get(params)
        if mirrored is None:
            mirrored = self._mirror_cache[params] = params.replace(beta=-params.beta)
        return mirrored

    # ---- the decision -------------------------------------------------------------------
    @property
    def narrower(self) -> Planner | None:
        """The planner of this set scaled by :attr:`narrower_factor` (built on first use),
        or None when :attr:`fallback_levels` is 0. When no push is robust under this set,
        :meth:`decide` takes the narrower planner's push if that one is robust for the
        narrower set (and so on down the levels): a push that holds over most of the set
        can beat the least-bad choice over all of it (under ``4x``, ``planner:2x`` beat
        ``planner:4x``'s least-bad choices from the paper's start,
        ``results/benchmark_matrix/``): the least-bad choice counts the set's corner
        cases, which uniform draws seldom come near."""
        if self._narrower is None and self.fallback_levels > 0:
            self._narrower = self._make_narrower(self.uset.scaled(self.narrower_factor))
        return self._narrower

    def _make_narrower(self, uset) -> Planner:
        """The planner of :attr:`narrower` (subclasses that change the planning override)."""
        return type(self)(uset, fallback_levels=self.fallback_levels - 1,
                          integrator=self.integrator)

    def decide(self, sensed_pose) -> Decision:
        """The push to make from the sensed pose ``(x µm, y µm, θ rad)``: the robust one
        of the step the plan is in, else the first push robust under a :attr:`narrower`
        set, else the least-bad choice (:attr:`Decision.robust` False)."""
        decision = self._decide(sensed_pose)
        if decision.robust is True:
            decision.robust_for = self.uset.name
        elif (decision.robust is False and self.narrower is not None
              and (self.narrower_steps is None or decision.step.startswith(self.narrower_steps))):
            alt = self.narrower.decide(sensed_pose)
            if alt.robust_for is not None:
                alt.note = (f"nothing robust under {self.uset.name}, robust under "
                            f"{alt.robust_for}: {alt.note}")
                alt.robust = False
                return alt
        return decision

    def _decide(self, sensed_pose) -> Decision:
        sensed = np.asarray(sensed_pose, float)
        theta = math.fmod(sensed[2], math.pi) % math.pi
        if abs(theta - 0.5 * math.pi) < 0.25 * math.pi:
            delta = theta - 0.5 * math.pi
            if abs(delta - self.nominal.beta) <= self.align_tol_rad:
                # the paper's own rotation (towards π, centred set-up plus the offset) first
                offset, _ = self.rotation_offset(sensed)
                rot = prim.rotation_command(offset, self.dv_um, self.nominal)
                miss = self.worst_miss_um(sensed, rot)
                if miss <= self.paper_rotation_accept_um:
                    what = "worst" if self.robust else "nominal"
                    return Decision(rot, "rotation (eq. 6-7)",
                                    f"offset {offset:.1f} µm, {what} predicted miss {miss:.1f} µm",
                                    True if self.robust else None)
            found = self.search(sensed)
            if found is not None:
                return found
            if abs(delta - self.nominal.beta) > self.align_tol_rad:
                return self._align(sensed)
            return self._rotate_or_shift(sensed)
        return self._x_translation(sensed)

    # ---- the look-ahead search (beyond the paper) ---------------------------------------
    paper_rotation_accept_um = 0.6 * GOAL_POSITION_TOL_UM
    """The paper's rotation is taken when its plan ends this close to the goal in every
    case of :func:`~meso_gym.planning.primitives.rotation_check_cases` (µm)."""
    search_good_um = 0.5 * GOAL_POSITION_TOL_UM
    """A rotation whose plan ends this close to the goal in every case is taken without
    trying a push before it (µm)."""

    def _case_misses(self, sensed, command, key=None):
        """The miss (:meth:`miss_um`) of the plan ``command`` then the x translation in the
        nominal case, then in each of :func:`~meso_gym.planning.primitives.rotation_check_cases`
        (none for the non-robust planner), the x translations batched. ``key``: see
        :meth:`push_outcome`."""
        return self._case_misses_many([(sensed, command, key)])[0]

    def _case_misses_many(self, plans) -> list[list[float]]:
        """:meth:`_case_misses` of each ``(sensed, command, key)`` plan, the pushes of them
        all in one batched call and their x translations in another (the same misses)."""
        indices = [None, *range(len(self._rotation_cases))]
        params = [self.nominal if i is None else self._rotation_cases[i].params for i in indices]
        self._fill_push_caches([(sensed, [(command, i, key) for i in indices])
                                for sensed, command, key in plans if key is not None])
        outcomes = []
        for sensed, command, key in plans:
            outcomes += (self.push_outcomes(sensed, command, indices) if key is None
                         else [self.push_outcome(sensed, command, i, key) for i in indices])
        ends = self.x_translation_outcomes(outcomes, params * len(plans))
        n = len(indices)
        return [[self.miss_um(end) for end in ends[k * n:(k + 1) * n]] for k in range(len(plans))]

    def worst_miss_um(self, sensed, command, key=None) -> float:
        """The largest miss of :meth:`_case_misses` (every case, in one batch)."""
        return max(self._case_misses(sensed, command, key))

    search_accept_um = 0.8 * GOAL_POSITION_TOL_UM
    """Rotations whose nominal miss is below this (µm) are checked in the set's cases."""

    def predict_plan(self, pose, commands_or_none, params=None) -> np.ndarray | None:
        """The end pose of ``commands`` (``None`` entries: the x translation, planned from
        the pose reached, :meth:`x_translation_outcome`), each planned with the nominal
        model and run with ``params`` (default nominal) and no other error; None when a
        push jams."""
        pose = np.asarray(pose, float).copy()
        params = self.nominal if params is None else params
        for cmd in commands_or_none:
            if cmd is None:
                pose = self.x_translation_outcome(pose, params)
            else:
                res = prim.execute(pose, cmd, self._params_case(params), self.nominal,
                                   integrator=self.integrator)
                pose = None if res.jammed else res.final_pose.copy()
            if pose is None:
                return None
        return pose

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

    @staticmethod
    def miss_um(pose) -> float:
        """Distance of a pose from the goal (µm), plus 1000 when its orientation is off by
        more than 3° (modulo π)."""
        if pose is None:
            return math.inf
        t = math.fmod(pose[2], math.pi) % math.pi
        off = min(t, math.pi - t) > math.radians(3.0)
        return math.hypot(pose[0], pose[1]) + 1000.0 * off

    robust_top_k = 2
    """How many of the nominally best rotations :meth:`best_rotation` re-checks at every
    parameter corner. With 2 instead of 4 and one y-move tilt (:attr:`y_move_tilts_deg`)
    a 4x decision took 35 % less time on the tuning seeds (from 987654, 150 episodes per
    start: median 73.8 -> 47.4 ms from wide) with as many successes (148 against 147 from
    wide, 149 against 147 from the paper's start)."""

    def best_rotation(self, sensed) -> RotationPlan | None:
        """The rotation set-up (:func:`~meso_gym.planning.primitives.rotation_candidates`)
        whose plan (the rotation, then the x translation) is best in the set's cases
        (:meth:`case_misses`: parameter corners, sensing and placement errors), among
        the :attr:`robust_top_k` nominally best (:class:`RotationPlan`, ordered by
        :attr:`RotationPlan.key`). When none of those is robust, the same is done over the
        fallback set-ups at the nominal jam-free separation (:attr:`fallback_dv_um`) and
        the least-bad plan, the one that reaches the goal in the most cases, is
        returned. Without any candidate within :attr:`search_accept_um` nominally: the
        nominally best, unchecked. None when none ends near horizontal."""
        return self.best_rotations([sensed])[0]

    def best_rotations(self, poses) -> list[RotationPlan | None]:
        """:meth:`best_rotation` from each sensed pose of ``poses``, the predictions of
        them all batched together (the same plans)."""
        bests = self._best_of_many(poses, self._rotations, "rotation")
        if not self._fallback_rotations:
            return bests
        todo = [i for i, best in enumerate(bests) if best is None or not best.robust]
        fallbacks = self._best_of_many([poses[i] for i in todo], self._fallback_rotations,
                                       "fallback rotation")
        for i, fallback in zip(todo, fallbacks, strict=True):
            if fallback is not None and (bests[i] is None or fallback.key < bests[i].key):
                bests[i] = fallback
        return bests

    def _best_of_many(self, poses, candidates, name: str) -> list[RotationPlan | None]:
        """The best plan of ``candidates`` from each sensed pose (:meth:`best_rotation`'s
        ranking), every pose's pushes and x translations in the same batched calls."""
        if not len(poses):
            return []
        keys = [(name, k) for k in range(len(candidates))]
        self._fill_push_caches([(sensed, [(cmd, None, key) for (*_, cmd), key
                                          in zip(candidates, keys, strict=True)])
                                for sensed in poses])
        near = []  # (pose index, end pose, direction, command, k): ends within 12° of horizontal
        near_rad = math.radians(12.0)
        for i, sensed in enumerate(poses):
            x, y, theta = float(sensed[0]), float(sensed[1]), float(sensed[2])
            q = round(theta / self.cache_quantum_rad)
            for k, (direction, _, _, cmd) in enumerate(candidates):
                rel = self._push_rel(cmd, None, keys[k], q)  # push_outcome's, filled above
                if rel is None:  # it jams
                    continue
                t = math.fmod(theta + rel[2], math.pi) % math.pi
                if min(t, math.pi - t) <= near_rad:
                    near.append((i, np.array([x + rel[0], y + rel[1], theta + rel[2]]), direction,
                                 cmd, k))
        ends = self.x_translation_outcomes([n[1] for n in near], [self.nominal] * len(near))
        ranked = [[] for _ in poses]
        for (i, _, direction, cmd, k), end in zip(near, ends, strict=True):
            ranked[i].append((self.miss_um(end), direction, cmd, k))
        checks = []  # (pose index, nominal miss, direction, command, k)
        for i, mine in enumerate(ranked):
            mine.sort(key=lambda r: r[0])
            for miss, direction, cmd, k in mine[:self.robust_top_k]:
                if miss > self.search_accept_um:
                    break
                checks.append((i, miss, direction, cmd, k))
        misses = self._case_misses_many([(poses[i], cmd, keys[k]) for i, _, _, cmd, k in checks])
        bests = [None] * len(poses)
        for (i, miss, direction, cmd, _), mine in zip(checks, misses, strict=True):
            worst = max(mine)
            frac = sum(m <= self.search_accept_um for m in mine) / len(mine)
            plan = RotationPlan(max(miss, worst), direction, cmd, bool(self.robust), frac,
                                name != "rotation")
            if bests[i] is None or plan.key < bests[i].key:
                bests[i] = plan
        for i, mine in enumerate(ranked):
            if bests[i] is None and mine:
                miss, direction, cmd, _ = mine[0]
                bests[i] = RotationPlan(miss, direction, cmd, False, 0.0, name != "rotation")
        return bests

    def case_misses(self, sensed, command, key=None) -> tuple[float, float]:
        """``(worst miss µm, fraction of cases within :attr:`search_accept_um`)`` of the
        plan ``command`` then the x translation over :meth:`_case_misses` (a jam is an
        infinite miss)."""
        misses = self._case_misses(sensed, command, key)
        return max(misses), sum(m <= self.search_accept_um for m in misses) / len(misses)

    cache_max_entries = 1_000_000
    """A bound on each cache's entries (memory: about 270 bytes per push cache entry, so
    about 270 MB when full): on reaching it, the older half of the entries is dropped
    (:meth:`_make_room`). The push cache keeps filling over a long run: under ``4x`` from
    wide (seeds from 5,000,000) it held 419,000 entries after 600 episodes, and the
    median decision of episodes 500-600 was 19.6 ms unbounded against 26.0 ms with a
    bound of 200,000 (which dropped half of it every 100 episodes or so)."""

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

    def pre_rotation_pushes(self, sensed) -> list[Decision]:
        """Pushes tried before the rotation when no rotation alone reaches the goal: the
        aligning t2 (Lemma 3) and one-point sticking tilts towards ``θ = π/2`` (Lemma 1)
        by half and all of the sensed tilt, and y-shifting tilts of ±8° (Fig. 7's first
        half)."""
        delta = prim.edge_tilt(sensed[2]) - self.nominal.beta
        out = [self._align(sensed)]
        for phi in (-0.5 * delta, -delta, math.radians(8.0), -math.radians(8.0)):
            if abs(phi) > math.radians(2.0):
                out.append(self._tilt(sensed, phi, "before the rotation"))
        return out

    def _tilt(self, sensed, phi_rad: float, why: str) -> Decision:
        """The one-point tilt by ``phi_rad``, labelled by Lemma 1 (corrected) checked at
        the nominal parameters: "tilt (Lemma 1)" when it holds, "tilt (sliding)" when it
        does not; ``robust`` says whether it also holds at every parameter corner, the
        sensed tilt ± the angle bound and the contact ± (sensing + placement)."""
        cmd = prim.tilt_command(sensed, phi_rad, self.nominal)
        sticks = prim.tilt_sticks(sensed, phi_rad, self.nominal)
        robust = sticks and prim.tilt_sticks(
            sensed, phi_rad, self.nominal, params=self._corners,
            sensing_rad=self.uset.sensing_angle_rad,
            placement_um=self.uset.sensing_position_um + self.uset.actuation_um)
        label = "tilt (Lemma 1)" if sticks else "tilt (sliding)"
        return Decision(cmd, f"{label} {why}", f"phi {math.degrees(phi_rad):.1f} deg",
                        robust if self.robust else None)

    def search(self, sensed) -> Decision | None:
        """One push of the best plan from the sensed pose (beyond the paper): a rotation
        of either direction with free heights, then the x translation, or one of
        :meth:`pre_rotation_pushes` before such a rotation, or a y translation before it
        (:meth:`y_move_plans`); plans are compared by :attr:`RotationPlan.key` (robust
        first, then the fraction of the set's cases that reach the goal, then the worst
        miss), and the best is taken even when it is not robust (a start can be out of
        reach; the decision says so). Returns None when no plan ends near horizontal."""
        best = self.best_rotation(sensed)
        if best is not None and best.robust and best.worst_um <= self.search_good_um:
            return self._rotation_decision(best)
        choice = None if best is None else (best.key, self._rotation_decision(best))
        pres = self.pre_rotation_pushes(sensed)
        afters = self.nominal_outcomes([sensed] * len(pres), [pre.command for pre in pres])
        kept = [(pre, after) for pre, after in zip(pres, afters, strict=True)
                if after is not None and prim.pushed_edge(after[2]) == "long"]
        nexts = self.best_rotations([after for _, after in kept])
        for (pre, _), nxt in zip(kept, nexts, strict=True):
            if nxt is not None and (choice is None or self._push_first(nxt.key) < choice[0]):
                robust = (pre.robust is not False and nxt.robust) if self.robust else None
                choice = (self._push_first(nxt.key), Decision(pre.command, pre.step,
                                            f"{pre.note}; then {nxt.describe()}", robust))
        if choice is None or not (choice[1].robust and choice[0][-1] <= self.search_good_um):
            for key, decision in self.y_move_plans(sensed):
                if choice is None or self._push_first(key) < choice[0]:
                    choice = (self._push_first(key), decision)
        return None if choice is None else choice[1]

    push_first_gain = 0.1
    """How much more of the set's cases (a fraction) a plan that pushes before its
    rotation (:meth:`pre_rotation_pushes`, :meth:`y_move_plans`) must reach the goal in
    than the best rotation now, when neither is robust: the push spends one of the
    episode's pushes and some of the x left, and the next decision re-plans from a pose
    whose own look-ahead may again favour a push by a case or two, so that without a
    margin the part was tilted back and forth until too little x was left for the
    rotation. Under ``4x`` on the tuning seeds (from 987654, 500 episodes per start) it
    raised the paper's start from 476 to 486 successes and wide from 471 to 475; 0.15
    and 0.2 gave less (0.2: 185 of the first 200 from the paper's start, against 191)."""

    def _push_first(self, key: tuple) -> tuple:
        """The :attr:`RotationPlan.key` of a plan that pushes once before its rotation, with
        its pass fraction lowered by :attr:`push_first_gain` unless it is robust."""
        if key[0] == 0 or not self.push_first_gain:
            return key
        return (key[0], key[1], key[2] + self.push_first_gain, *key[3:])

    y_move_tilts_deg = (16.0,)
    """The tilts (degrees, each sign) of the y translation :meth:`y_move_plans` tries;
    8° and 24° were tried as well until the measurement of :attr:`robust_top_k` (the two
    changes together)."""

    def y_move_plans(self, sensed) -> list[tuple[float, Decision]]:
        """The paper's step 1, a y translation before the rotation (Fig. 7), planned by
        look-ahead: for each tilt ``φ`` of :attr:`y_move_tilts_deg` (a counter-clockwise
        tilt then the aligning t2 moves the part by about ``+l_AB (1 − cos φ)`` in y, a
        clockwise one by as much in −y), the nominal outcome of the tilt and the aligning
        t2 from the sensed pose, then the best rotation from there
        (:meth:`best_rotation`, checked in the set's cases). Returns ``(the
        plan's :attr:`RotationPlan.key`, the tilt's decision)`` for each plan that stays
        on the long edge and does not jam."""
        tilts = [self._tilt(sensed, sign * math.radians(deg), "(y translation, step 1)")
                 for deg in self.y_move_tilts_deg for sign in (1.0, -1.0)]
        afters = self.nominal_outcomes([sensed] * len(tilts), [tilt.command for tilt in tilts])
        tilted = [(tilt, after) for tilt, after in zip(tilts, afters, strict=True)
                  if after is not None and prim.pushed_edge(after[2]) == "long"]
        aligns = self._aligns([after for _, after in tilted])
        ends = self.nominal_outcomes([after for _, after in tilted], [a.command for a in aligns])
        aligned = [(tilt, align, end) for (tilt, _), align, end in zip(tilted, aligns, ends, strict=True)
                   if end is not None and prim.pushed_edge(end[2]) == "long"]
        out = []
        for (tilt, align, end), nxt in zip(aligned, self.best_rotations([a[2] for a in aligned]),
                                           strict=True):
            if nxt is None:
                continue
            robust = (tilt.robust is not False and align.robust is not False and nxt.robust
                      if self.robust else None)
            note = (f"{tilt.note}; then the aligning t2 (predicted y "
                    f"{end[1]:+.1f} µm) and {nxt.describe()}")
            out.append((nxt.key, Decision(tilt.command, tilt.step, note, robust)))
        return out

    @staticmethod
    def _rotation_decision(plan: RotationPlan) -> Decision:
        return Decision(plan.command, f"rotation ({plan.direction}, searched set-up)",
                        plan.describe(), plan.robust if plan.checked else False)

    def _t2_offset_or_fallback(self, sensed, edge: str, default_um: float):
        """``(offset, lead, robust, note)`` for a t2 push on ``edge``: the robust offset,
        else the least-bad one (its Lemma 3 pass fraction in the note), else
        ``±default_um`` (no offset keeps Lemma 3 in any case)."""
        offset, lead, robust, frac = self.robust_t2_offset(sensed[2], edge, fallback=True)
        if robust:
            return offset, lead, True, "robust t2 (Lemma 3 holds in every case)"
        if offset is not None:
            return offset, lead, False, (f"no robust t2 offset under this set: least-bad offset, "
                                         f"Lemma 3 holds in {100 * frac:.0f}% of the cases")
        offset = default_um if lead == "top" else -default_um
        return offset, lead, False, "no t2 offset keeps Lemma 3 in any case: non-robust t2"

    def _align(self, sensed) -> Decision:
        return self._aligns([sensed])[0]

    def _aligns(self, poses) -> list[Decision]:
        """The aligning t2 on the long edge from each sensed pose, planned in one batch."""
        if not len(poses):
            return []
        found = [self._t2_offset_or_fallback(sensed, "long", 150.0) for sensed in poses]
        commands = prim.t2_commands(poses, [f[0] for f in found], self.nominal,
                                    leads=[f[1] for f in found], integrator=self.integrator)
        return [Decision(cmd, "align (t2, long edge)", note, robust)
                for cmd, (_, _, robust, note) in zip(commands, found, strict=True)]

    def predicted_final_y(self, sensed, offset_um: float) -> float:
        """Nominal prediction of the final y after the rotation at ``offset_um`` and the
        x translation that follows."""
        rot = prim.rotation_command(offset_um, self.dv_um, self.nominal)
        after = prim.predict(sensed, rot, self.nominal, integrator=self.integrator)
        if after.jammed:
            return math.nan
        pose = after.final_pose.copy()
        cmd = self._x_translation(pose, y_corrections=False).command
        return float(prim.predict(pose, cmd, self.nominal, integrator=self.integrator).final_pose[1])

    def rotation_offset(self, sensed) -> tuple[float, float]:
        """The offset whose nominal final y is 0 (secant), clipped to the feasible range;
        returns ``(offset, predicted final y)``."""
        lo, hi = prim.rotation_offset_range(self.dv_um, self.nominal)
        o1 = min(160.0, hi)
        o0 = o1 - 60.0
        y0, y1 = self.predicted_final_y(sensed, o0), self.predicted_final_y(sensed, o1)
        for _ in range(4):
            if not (math.isfinite(y0) and math.isfinite(y1)) or y1 == y0:
                break
            o2 = min(max(o1 - y1 * (o1 - o0) / (y1 - y0), lo), hi)
            o0, y0, o1 = o1, y1, o2
            y1 = self.predicted_final_y(sensed, o1)
            if abs(y1) < 0.5 or o1 in (lo, hi):
                break
        return o1, y1

    def _rotate_or_shift(self, sensed) -> Decision:
        offset, y_final = self.rotation_offset(sensed)
        tol = self.y_shift_threshold_um
        # a y translation costs about 500 µm of x: only while the x budget allows it
        x_budget = sensed[0] - self.x_reserve_um
        if math.isfinite(y_final) and abs(y_final) > tol and x_budget > self.y_move_x_cost_um:
            # out of the rotation's reach in y: a y translation first (Fig. 7), its tilt half
            l_ab = 600.0
            phi = math.acos(max(1.0 - min(abs(y_final), 15.0) / l_ab, 0.0))
            phi = min(phi, math.radians(12.0))
            # the final y is too low (y_final < 0) → move up: a counter-clockwise tilt
            # then the aligning t2 nets +l_AB (1 − cos φ) (tested against the env)
            signed = phi if y_final < 0 else -phi
            tilt = self._tilt(sensed, signed, "(y translation)")
            tilt.note += f"; predicted final y {y_final:.1f} µm out of the rotation's reach"
            return tilt
        return Decision(prim.rotation_command(offset, self.dv_um, self.nominal),
                        "rotation (eq. 6-7)", f"offset {offset:.1f} µm, predicted y {y_final:.1f}")

    def _x_translation(self, sensed, simulate_fallback: bool = True,
                       y_corrections: bool = True) -> Decision:
        """Step 4: the t2 push on the short edge whose nominal end is at ``x = 0``, with
        the leading tip's offset from the robust search. When no offset is robust and
        ``simulate_fallback`` (the decision, not the look-ahead), the offset is chosen by
        simulation instead (:meth:`simulated_x_offsets`), and, with ``y_corrections``,
        a y correction whose plan does better is taken instead (:meth:`y_correction_plans`,
        :meth:`y_push_plans`, :meth:`y_pivot_plans`); predictions of the x translation
        pass False."""
        offset, lead, robust, note = self._t2_offset_or_fallback(sensed, "short", 300.0)
        if self.robust and robust is False and simulate_fallback:
            (frac, worst), offset, lead, cmd = self.simulated_x_offsets(sensed)[0]
            note = (f"no robust t2 offset under this set: least-bad by simulation, offset "
                    f"{offset:+.0f} µm ({lead} tip) reaches the goal in {100 * frac:.0f}% of "
                    f"the set's cases (worst miss {worst:.0f} µm)")
            # a correction is taken only if its plan reaches the goal in y_correction_gain
            # more of the cases; when that would take more than all of them, none can be
            plans = [] if not y_corrections or frac + self.y_correction_gain > 1.0 else sorted(
                [*self.y_correction_plans(sensed), *self.y_push_plans(sensed),
                 *self.y_pivot_plans(sensed)],
                key=lambda p: _best_first(p[0]))
            if plans and plans[0][0][0] >= frac + self.y_correction_gain:
                (frac_y, worst_y), correction = plans[0]
                correction.note += (f"; then the x translation reaches the goal in "
                                    f"{100 * frac_y:.0f}% of the set's cases (worst miss "
                                    f"{worst_y:.0f} µm), against {100 * frac:.0f}% for the x "
                                    f"translation now ({note})")
                return correction
            return Decision(cmd, "x translation (t2, short edge)", note, False)
        cmd = prim.t2_command(sensed, offset, self.nominal, lead=lead, target_x_um=0.0,
                              speed_index=prim.SLOW, integrator=self.integrator)
        return Decision(cmd, "x translation (t2, short edge)", note, robust)

    y_correction_tilts_deg = (4.0, 8.0, 12.0)
    """The tilts (degrees, each sign) of the short-edge y correction
    (:meth:`y_correction_plans`)."""
    y_correction_gain = 0.1
    """How much more of the set's cases (a fraction) the plan of a y correction
    (:meth:`y_correction_plans`, :meth:`y_push_plans`, :meth:`y_pivot_plans`) must reach
    the goal in than the x translation made now, for the decision to take it: the
    correction spends a push and some of the x left."""

    def y_correction_plans(self, sensed) -> list[tuple[tuple[float, float], Decision]]:
        """The paper's step 3, the y correction on the short edge, planned by look-ahead
        from a sensed pose near horizontal: a one-point sticking tilt by ``±φ``
        (:attr:`y_correction_tilts_deg`) of the short edge, which faces +x there
        (:func:`~meso_gym.planning.primitives.tilt_command` in the short edge's frame:
        lever ``L/2``, the tip ``300 µm`` from the centre), then the x translation, whose
        t2 turns the part back into two-point contact: from a tilted part the pair moves y
        by tens of µm, from an aligned one by a few (``results/paper/``). Each plan is
        simulated in the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`. Returns ``((fraction
        of the cases ending in the goal, worst miss µm), the tilt's decision)``, best
        first; the decision's ``robust`` is whether the plan ends within the goal's 76 µm
        in every case (:meth:`miss_um`, as :attr:`RotationPlan.robust`)."""
        short = self._short_edge_frame
        tilts = [sign * math.radians(deg) for deg in self.y_correction_tilts_deg
                 for sign in (1.0, -1.0)]
        commands = [prim.tilt_command(sensed, phi, short) for phi in tilts]
        plans = []
        for phi, cmd, (frac, worst) in zip(tilts, commands, self._then_x_scores(sensed, commands),
                                           strict=True):
            sticks = prim.tilt_sticks(sensed, phi, short)
            label = "tilt (Lemma 1)" if sticks else "tilt (sliding)"
            note = f"phi {math.degrees(phi):.1f} deg on the short edge"
            plans.append(((frac, worst), Decision(cmd, f"y correction, short edge (step 3): {label}",
                                                  note, worst <= GOAL_POSITION_TOL_UM)))
        plans.sort(key=lambda p: _best_first(p[0]))
        return plans

    def _then_x_scores(self, sensed, commands, jams_stop: bool = False) -> list[tuple[float, float]]:
        """:meth:`_case_scores` of each plan "``command`` from the sensed pose, then the x
        translation"."""
        return self._case_scores(sensed, commands, then_x=True, jams_stop=jams_stop)

    def _case_scores(self, sensed, commands, *, then_x: bool,
                     jams_stop: bool = False) -> list[tuple[float, float]]:
        """``(fraction of the cases ending in the goal, worst miss µm)`` of each command
        from the sensed pose (followed, with ``then_x``, by the x translation), simulated
        in the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`, all in one batch (a
        jam is an infinite miss, or with ``jams_stop`` where it stopped the push)."""
        cases = [self._nominal_case, *self._rotation_cases]
        ends = self._end_poses([sensed - c.sensing for _ in commands for c in cases],
                               [cmd for cmd in commands for _ in cases],
                               [c for _ in commands for c in cases], jams_stop=jams_stop)
        if then_x:
            ends = self.x_translation_outcomes(ends, [c.params for _ in commands for c in cases])
        scores = []
        for k in range(len(commands)):
            mine = ends[k * len(cases):(k + 1) * len(cases)]
            scores.append((sum(e is not None and is_success(e) for e in mine) / len(mine),
                           max(self.miss_um(e) for e in mine)))
        return scores

    y_push_heights_um = tuple(float(h) for h in range(-1200, 1201, 50))
    """The DTP top-tip heights (µm from the sensed centre) :meth:`y_push_plans` tries."""
    y_push_lengths_um = (300.0, 700.0)
    """The push lengths (µm) :meth:`y_push_plans` tries at each height."""
    y_push_top_k = 10
    """How many of the nominally best searched pushes are simulated in the set's cases."""

    def y_push_plans(self, sensed) -> list[tuple[tuple[float, float], Decision]]:
        """A y correction beyond the paper, planned by look-ahead from a sensed pose near
        horizontal: one DTP push at a searched height and length before the x
        translation. Where a tip meets the tilted part decides how the part turns and
        slides, and so where its y is when the x translation starts: a tip above or below
        the short edge meets the tilted long edge near its end, which acts as a ramp (the
        part slides off in y, tens of µm for a few µm of x); a tip on the short edge turns
        the part about it on the way towards the goal. Every height of
        :attr:`y_push_heights_um` and length of :attr:`y_push_lengths_um` is predicted
        nominally, then the x translation; the :attr:`y_push_top_k` pushes whose plan ends
        nearest the goal are simulated in the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`. Returns ``((fraction
        of the cases ending in the goal, worst miss µm), decision)``, best first; the
        decision's ``robust`` is whether the plan ends within the goal's 76 µm in every
        case (:meth:`miss_um`, as :attr:`RotationPlan.robust`)."""
        commands = [prim.make_command(h, push, prim.FAST) for h in self.y_push_heights_um
                    for push in self.y_push_lengths_um]

        def describe(cmd, after):
            return (f"DTP at {cmd.dtp_height_um:+.0f} µm, push {cmd.push_um:.0f} "
                    f"µm: predicted y {sensed[1]:+.1f} -> {after[1]:+.1f} µm")

        return self._searched_plans(sensed, commands, self.y_push_top_k,
                                    "y correction, searched DTP push", describe)

    def _searched_plans(self, sensed, commands, top_k: int, step: str, describe,
                        jams_stop: bool = False) -> list[tuple[tuple[float, float], Decision]]:
        """The search of :meth:`y_push_plans` and :meth:`y_pivot_plans`: each command
        predicted nominally from the sensed pose (where it moves the part by over 1 µm),
        then the x translation; the ``top_k`` whose plan ends nearest the goal simulated in
        every case (:meth:`_then_x_scores`; ``jams_stop``: a jam ends the push where it
        stops, else it is no outcome). Returns ``((fraction of the cases ending in the
        goal, worst miss µm), decision)``, best first, the decision named ``step`` with
        the note ``describe(command, nominal end pose)``."""
        firsts = self.nominal_outcomes([sensed] * len(commands), commands, jams_stop=jams_stop)
        moved = [j for j, end in enumerate(firsts)
                 if end is not None and np.abs(end - sensed).max() > 1.0]
        ends = self.x_translation_outcomes([firsts[j] for j in moved], [self.nominal] * len(moved))
        ranked = sorted((self.miss_um(end), j) for j, end in zip(moved, ends, strict=True))
        chosen = [j for miss, j in ranked[:top_k] if math.isfinite(miss)]
        if not chosen:
            return []
        scores = self._then_x_scores(sensed, [commands[j] for j in chosen], jams_stop=jams_stop)
        plans = [((frac, worst), Decision(commands[j], step, describe(commands[j], firsts[j]),
                                          worst <= GOAL_POSITION_TOL_UM))
                 for j, (frac, worst) in zip(chosen, scores, strict=True)]
        plans.sort(key=lambda p: _best_first(p[0]))
        return plans

    y_pivot_dtp_heights_um = tuple(float(h) for h in range(-1200, 1201, 100))
    """The DTP top-tip heights (µm from the sensed centre) :meth:`y_pivot_plans` tries."""
    y_pivot_stp_heights_um = (-600.0, -400.0, -200.0, 200.0, 400.0, 600.0)
    """The still STP's heights (µm from the sensed centre) :meth:`y_pivot_plans` tries."""
    y_pivot_lengths_um = (300.0, 700.0)
    """The push lengths (µm) :meth:`y_pivot_plans` tries at each pair of heights."""
    y_pivot_top_k = 10
    """How many of the nominally best pivot pushes are simulated in the set's cases."""

    def y_pivot_plans(self, sensed) -> list[tuple[tuple[float, float], Decision]]:
        """A y correction beyond the paper, planned by look-ahead from a sensed pose near
        horizontal: the STP held still at a searched height on the part's far (−x) side
        while the DTP pushes at another, before the x translation. The part turns about
        the STP's contact and slides along it, which straightens a part the rotation left
        tilted and moves its y by tens of µm on the way (from ``(1063, 76.5, 8.2°)`` the
        chosen push ends at ``(416, 48.6, 1.1°)``), what the other corrections cannot do
        from there; where the part wedges between the probes the jam ends the push, and
        the env leaves it there, so a jam is an outcome here, not a miss. The trained
        ``ppo:4x`` policy makes such pushes; under ``4x`` from wide on the tuning seeds
        (from 987654) the planner went from 288 to 296 successes of 300 with them. Every
        pair of :attr:`y_pivot_dtp_heights_um` and :attr:`y_pivot_stp_heights_um` and each
        of :attr:`y_pivot_lengths_um` is predicted nominally, then the x translation;
        the :attr:`y_pivot_top_k` pushes whose plan ends nearest the goal are simulated in
        the nominal case and every case of
        :func:`~meso_gym.planning.primitives.rotation_check_cases`, a jam ending the push
        where it stops (:meth:`_case_scores`). Returns ``((fraction of the cases ending in
        the goal, worst miss µm), decision)``, best first, as :meth:`y_push_plans`."""
        commands = [prim.make_command(h, push, prim.FAST, stp_height_um=stp)
                    for h in self.y_pivot_dtp_heights_um for stp in self.y_pivot_stp_heights_um
                    for push in self.y_pivot_lengths_um]

        def describe(cmd, after):
            return (f"DTP at {cmd.dtp_height_um:+.0f} µm against the STP at "
                    f"{cmd.stp_height_um:+.0f} µm, push {cmd.push_um:.0f} µm: predicted y "
                    f"{sensed[1]:+.1f} -> {after[1]:+.1f} µm, tilt "
                    f"{math.degrees(prim.edge_tilt(sensed[2])):+.1f} -> "
                    f"{math.degrees(prim.edge_tilt(after[2])):+.1f} deg")

        return self._searched_plans(sensed, commands, self.y_pivot_top_k,
                                    "y correction, STP pivot push", describe, jams_stop=True)

    x_fallback_offsets = 6
    """Offsets per leading tip that :meth:`simulated_x_offsets` tries."""

    def simulated_x_offsets(self, sensed) -> list[tuple]:
        """The x translation's offsets judged by simulation in the set's cases (nominal and
        :func:`~meso_gym.planning.primitives.rotation_check_cases`), best first:
        ``((fraction of cases ending in the goal, worst miss µm), offset µm, lead,
        command)``, for :attr:`x_fallback_offsets` offsets across each tip's usable range
        on the short edge (a jam is an infinite miss)."""
        _, half = prim.edge_geometry(self.nominal, "short")
        d4 = self.nominal.d4
        ranges = {"top": (max(0.0, d4 - half) + 5.0, min(half, d4) - 5.0),
                  "bottom": (-min(half, d4) + 5.0, min(0.0, half - d4) - 5.0)}
        tried = [(float(offset), lead) for lead, (low, high) in ranges.items() if high > low
                 for offset in np.linspace(low, high, self.x_fallback_offsets)]
        commands = prim.t2_commands([sensed] * len(tried), [o for o, _ in tried], self.nominal,
                                    leads=[lead for _, lead in tried], target_x_um=0.0,
                                    speed_index=prim.SLOW, integrator=self.integrator)
        scores = self._case_scores(sensed, commands, then_x=False)
        scored = [(score, offset, lead, cmd)
                  for score, (offset, lead), cmd in zip(scores, tried, commands, strict=True)]
        scored.sort(key=lambda r: _best_first(r[0]))
        return scored

    # ---- the paper's error-bound conditions (IV-E) --------------------------------------
    def check_task(self, l_ab_um: float = 600.0, phi_rad: float = math.radians(11.0),
                   eps_p: float = GOAL_POSITION_TOL_UM, eps_theta: float = GOAL_ANGLE_TOL_RAD):
        """Each condition of IV-E's steps with its value; ``failed`` names those that fail."""
        u = self.uset
        s_p, c_p, s_t = u.sensing_position_um, u.actuation_um, u.sensing_angle_rad
        beta_max = max(abs(b) for b in self._beta_bounds)
        dvu = prim.y_error_bound(l_ab_um, phi_rad, s_p, c_p, s_t)
        x_b, y_b = prim.step4_bounds(self.nominal, beta_max, c_p)
        step2_bound = props.existence_separation(self.nominal.replace(
            mu=u.param_bounds.get("mu", (0, self.nominal.mu))[1])) + 2 * c_p
        conds = {
            "step1: s_p + d_v^u <= eps_p/2": (s_p + dvu, eps_p / 2, s_p + dvu <= eps_p / 2),
            "step1: phi > 2 s_theta": (phi_rad, 2 * s_t, phi_rad > 2 * s_t),
            "step1: l_AB > 2 s_p + 2 c_p": (l_ab_um, 2 * s_p + 2 * c_p, l_ab_um > 2 * s_p + 2 * c_p),
            "step2: rotation separation d_v >= d_w sqrt(1+mu^2) + 2c (corrected eq. 6)":
                (self.dv_um, step2_bound, self.dv_um >= step2_bound),
            "step4: r(cos(g-b)-cos g) + 2c_p < eps_p": (x_b, eps_p, x_b < eps_p),
            "step4: r sin(b_max) + 2c_p < eps_p": (y_b, eps_p, y_b < eps_p),
            "step4: beta_max < eps_theta": (beta_max, eps_theta, beta_max < eps_theta),
        }
        lead_ok = self.robust_t2_offset(math.pi - math.radians(6.0) - s_t, "short")[0]
        conds["step2/4: robust t2 on the short edge after the rotation (Lemma 3)"] = (
            lead_ok if lead_ok is not None else math.nan, math.nan, lead_ok is not None)
        failed = [k for k, v in conds.items() if not v[2]]
        return conds, failed
