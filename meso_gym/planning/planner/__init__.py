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
:func:`~meso_gym.planning.pair_rotation.rotation_candidates` (clockwise towards ``θ = 0`` as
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

The package holds one part of the plan per module, each a mixin of :class:`Planner`:
:mod:`~meso_gym.planning.planner.plans` (:class:`Decision`, :class:`RotationPlan`),
:mod:`~meso_gym.planning.planner.caches` (the push and x-translation prediction caches),
:mod:`~meso_gym.planning.planner.scores` (plans scored in the set's cases),
:mod:`~meso_gym.planning.planner.t2` (robust t2 offsets, the aligning t2),
:mod:`~meso_gym.planning.planner.rotation` (the paper's rotation and the set-up search),
:mod:`~meso_gym.planning.planner.y_moves` (tilts and y translations before the rotation),
:mod:`~meso_gym.planning.planner.x_translation` (step 4) and
:mod:`~meso_gym.planning.planner.y_corrections` (the y corrections near horizontal); this
module holds the constructor, the decision that dispatches among them and the search.
"""

from __future__ import annotations

import math

import numpy as np

from meso_gym.physics.simulator import INTEGRATORS
from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.pair_rotation import rotation_candidates
from meso_gym.planning.planner.caches import PushCache, XTranslationCache
from meso_gym.planning.planner.plans import Decision, RotationPlan
from meso_gym.planning.planner.rotation import RotationSearch
from meso_gym.planning.planner.scores import Lookahead
from meso_gym.planning.planner.t2 import RobustT2
from meso_gym.planning.planner.x_translation import XTranslation
from meso_gym.planning.planner.y_corrections import YCorrections
from meso_gym.planning.planner.y_moves import YMoves
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, PushCommand

__all__ = ["Decision", "Planner", "PushCommand", "RotationPlan"]


class Planner(RotationSearch, YMoves, XTranslation, YCorrections, RobustT2, Lookahead,
              PushCache, XTranslationCache):
    """The paper's robust-primitive planner (see the package docstring).

    :param uset: the uncertainty set (only its bounds and nominal parameters are used).
    :param robust: ``False`` plans on the nominal model alone (the non-robust baseline):
        t2 offsets checked at the nominal parameters and sensed tilt only, rotations
        ranked by their nominal miss with no parameter-corner check, and the rotation
        separation from the nominal μ without the placement-error margins.
    :param integrator: the simulator's integrator for the look-ahead predictions
        (:data:`~meso_gym.physics.simulator.INTEGRATORS`): ``"ode"`` (the default) is faster than
        the fixed steps and closer to a fine-step reference
        (``results/benchmark_ode.md``); ``"fixed"`` predicts with the env's default
        stepper.
    :param fallback_levels: how many times the set may be halved when no push is robust
        under it (:attr:`narrower`); 0 (the default) turns the fall-back off. Under
        ``4x``, 2 levels help from the paper's start and hurt from wide, so it is a variant
        (``planner:<set>:narrower``), not the default.
    :param dv_um: the rotation's tip separation (µm), overriding the default one (the
        robust closed form :func:`~meso_gym.planning.primitives.rotation_separation` when
        ``robust``, the nominal μ's jam-free bound plus 2 µm otherwise); the margin-only
        baseline is ``Planner(uset, robust=False, dv_um=rotation_separation(uset))``. A
        :attr:`narrower` planner uses its own set's default.
    """

    align_tol_rad = math.radians(1.5)
    """Near ``θ = π/2``, the tilt beyond β (rad) from which the part is aligned (t2 on the
    long edge) before the paper's rotation."""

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
        self._rotations = rotation_candidates(self.dv_um, self.nominal)
        self.fallback_dv_um = props.existence_separation(self.nominal) + 2.0
        """The separation of the fallback rotations (µm): jam-free at the nominal μ only."""
        self._fallback_rotations = (
            rotation_candidates(self.fallback_dv_um, self.nominal)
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
        """:meth:`decide` under this set alone: near ``θ = π/2``, the paper's rotation
        (:meth:`_paper_rotation`) when the part is aligned and that plan ends near enough
        the goal, else the search's push (:meth:`search`), else the aligning t2 or the
        paper's plan (:meth:`_rotate_or_shift`); near horizontal, the x translation."""
        sensed = np.asarray(sensed_pose, float)
        theta = math.fmod(sensed[2], math.pi) % math.pi
        if abs(theta - 0.5 * math.pi) < 0.25 * math.pi:
            delta = theta - 0.5 * math.pi
            if abs(delta - self.nominal.beta) <= self.align_tol_rad:
                paper = self._paper_rotation(sensed)
                if paper is not None:
                    return paper
            found = self.search(sensed)
            if found is not None:
                return found
            if abs(delta - self.nominal.beta) > self.align_tol_rad:
                return self._align(sensed)
            return self._rotate_or_shift(sensed)
        return self._x_translation(sensed)

    # ---- the look-ahead search (beyond the paper) ---------------------------------------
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
