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
   which replaces the paper's y steps 1 and 3 within its reach (:data:`ROTATION_OFFSET_RANGE_UM`).
   Out of that reach, a y translation's first half (a one-point sticking tilt, Lemma 1)
   moves y by ``l_AB (1 − cos φ)`` per repetition;
3. near horizontal: the x translation to the goal, a t2 push on the short edge whose
   length puts the predicted centre at ``x = 0`` (step 4).

Beyond the paper, a look-ahead search (:meth:`Planner.search`) replaces steps 1–2
wherever the paper's rotation does not reach the goal (large y errors, tilted starts):
from the sensed pose it simulates, on the nominal model, every rotation set-up of
:func:`~meso_gym.planning.primitives.rotation_candidates` (clockwise towards ``θ = 0`` as
well as counter-clockwise towards ``π``, STP and DTP heights free) followed by the x
translation, and, when none ends within :attr:`Planner.search_good_um`, each of
:meth:`Planner.pre_rotation_pushes` (the aligning t2, Lemma 1 tilts) followed by the best
such plan; it makes the first push of the plan that ends nearest the goal, and plans
again from the next sensed pose. A rotation's y shift ranges over about ±350 µm
(clockwise and counter-clockwise mirror each other), which is what makes the wide
initial region reachable. The search plans on the nominal model; its nominally best
set-ups are re-checked at every parameter corner of the set (:meth:`Planner.best_rotation`); sensing
and placement errors are left to the closed loop, and the robustness is measured by
``scripts/evaluate_planner.py``.

:meth:`Planner.check_task` evaluates the paper's error-bound conditions of IV-E for a
task and says which fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.robust_search import robust_search
from meso_gym.task import GOAL_ANGLE_TOL_RAD, GOAL_POSITION_TOL_UM, PushCommand


@dataclass
class Decision:
    """One planned push and why."""

    command: PushCommand
    step: str
    note: str = ""


class Planner:
    """The paper's robust-primitive planner (see the module docstring).

    :param uset: the uncertainty set (only its bounds and nominal parameters are used).
    :param robust: ``False`` plans on the nominal model alone (the non-robust baseline):
        t2 offsets checked at the nominal parameters and sensed tilt only, rotations
        ranked by their nominal miss with no parameter-corner check, and the rotation
        separation from the nominal μ without the placement-error margins.
    """

    align_tol_rad = math.radians(1.5)
    y_shift_threshold_um = 0.75 * GOAL_POSITION_TOL_UM
    x_reserve_um = 600.0
    y_move_x_cost_um = 550.0

    def __init__(self, uset, robust: bool = True):
        self.uset = uset
        self.robust = robust
        self.nominal = uset.nominal
        self.dv_um = (prim.rotation_separation(uset) if robust
                      else props.existence_separation(self.nominal) + 2.0)
        self._beta_bounds = uset.param_bounds.get("beta", (self.nominal.beta, self.nominal.beta))
        self._rotations = prim.rotation_candidates(self.dv_um, self.nominal)
        self._corners = uset.param_corners() if robust else []

    # ---- robust t2 offsets via the corrected Lemma 3 ------------------------------------
    def robust_t2_offset(self, sensed_theta: float, edge: str, preferred: float | None = None):
        """The leading tip's offset for a robust t2 push, by the IV-C search over the
        offset with the corrected Lemma 3 (eq. 8) as the property, checked at every
        parameter corner and at the sensed tilt ± the sensing bound."""
        delta_s = prim.edge_tilt(sensed_theta)
        lever, half = prim.edge_geometry(self.nominal, edge)
        lead = prim.t2_lead(delta_s, self.nominal.beta)
        d4 = self.nominal.d4
        if lead == "top":  # top tip offset d, bottom at d − d4, both on the edge
            low, high = max(0.0, d4 - half) + 5.0, min(half, d4) - 5.0
        else:  # bottom tip offset d < 0, top at d + d4
            low, high = -min(half, d4) + 5.0, min(0.0, half - d4) - 5.0
        if high <= low:
            return None, lead
        s_t = self.uset.sensing_angle_rad
        cases = ([(p, d) for p in self.uset.param_corners() for d in (delta_s - s_t, delta_s + s_t)]
                 if self.robust else [])

        def ok(u, case):
            params, delta = case if case is not None else (self.nominal, delta_s)
            return props.lemma3_holds(delta, float(u[0]), params, lever, half, lead)

        pref = [0.5 * (low + high)] if preferred is None else [preferred]
        res = robust_search(ok, [low], [high], [self.uset.actuation_um + 1.0], cases,
                            preferred=pref)
        return (None if res.input is None else float(res.input[0])), lead

    # ---- the decision -------------------------------------------------------------------
    def decide(self, sensed_pose) -> Decision:
        sensed = np.asarray(sensed_pose, float)
        theta = math.fmod(sensed[2], math.pi) % math.pi
        if abs(theta - 0.5 * math.pi) < 0.25 * math.pi:
            delta = theta - 0.5 * math.pi
            if abs(delta - self.nominal.beta) <= self.align_tol_rad:
                # the paper's own rotation (towards π, centred set-up plus the offset) first
                offset, _ = self.rotation_offset(sensed)
                rot = prim.rotation_command(offset, self.dv_um, self.nominal)
                miss = self.miss_um(self.predict_plan(sensed, [rot, None]))
                if miss <= self.paper_rotation_accept_um:
                    return Decision(rot, "rotation (eq. 6-7)",
                                    f"offset {offset:.1f} µm, predicted miss {miss:.1f} µm")
            found = self.search(sensed)
            if found is not None:
                return found
            if abs(delta - self.nominal.beta) > self.align_tol_rad:
                return self._align(sensed)
            return self._rotate_or_shift(sensed)
        return self._x_translation(sensed)

    # ---- the look-ahead search (beyond the paper) ---------------------------------------
    paper_rotation_accept_um = 0.5 * GOAL_POSITION_TOL_UM
    """The paper's rotation is taken when its nominal plan ends this close to the goal (µm)."""
    search_good_um = 20.0
    """A rotation whose nominal plan ends this close to the goal is taken without trying
    a push before it (µm)."""
    search_accept_um = 0.8 * GOAL_POSITION_TOL_UM
    """Rotations whose nominal miss is below this (µm) are re-checked at the corners."""

    def predict_plan(self, pose, commands_or_none, params=None) -> np.ndarray | None:
        """The end pose of ``commands`` (``None`` entries: the x translation, planned from
        the pose reached), each planned with the nominal model and run with ``params``
        (default nominal) and no other error; None when a push jams."""
        pose = np.asarray(pose, float).copy()
        case = prim.nominal_case(self.nominal if params is None else params)
        for cmd in commands_or_none:
            if cmd is None:
                cmd = self._x_translation(pose).command
            res = prim.execute(pose, cmd, case, self.nominal)
            if res.jammed:
                return None
            pose = res.final_pose.copy()
        return pose

    @staticmethod
    def miss_um(pose) -> float:
        """Distance of a pose from the goal (µm), plus 1000 when its orientation is off by
        more than 3° (modulo π)."""
        if pose is None:
            return math.inf
        t = math.fmod(pose[2], math.pi) % math.pi
        off = min(t, math.pi - t) > math.radians(3.0)
        return math.hypot(pose[0], pose[1]) + 1000.0 * off

    robust_top_k = 4
    """How many of the nominally best rotations :meth:`best_rotation` re-checks at every
    parameter corner."""

    def best_rotation(self, sensed):
        """The rotation set-up (:func:`~meso_gym.planning.primitives.rotation_candidates`)
        whose plan (the rotation, then the x translation) ends nearest the goal in the
        worst case over the parameter corners of the set, among the
        :attr:`robust_top_k` nominally best: ``(worst miss µm, direction, command)``, or
        None when none ends near horizontal."""
        ranked = []
        for direction, _, _, cmd in self._rotations:
            res = prim.predict(sensed, cmd, self.nominal)
            if res.jammed:
                continue
            after = res.final_pose.copy()
            t = math.fmod(after[2], math.pi) % math.pi
            if min(t, math.pi - t) > math.radians(12.0):
                continue
            ranked.append((self.miss_um(self.predict_plan(after, [None])), direction, cmd))
        ranked.sort(key=lambda r: r[0])
        best = None
        for miss, direction, cmd in ranked[:self.robust_top_k]:
            if miss > self.search_accept_um:
                break
            worst = max([miss] + [self.miss_um(self.predict_plan(sensed, [cmd, None], p))
                                  for p in self._corners])
            if best is None or worst < best[0]:
                best = (worst, direction, cmd)
        if best is None and ranked:
            best = ranked[0]
        return best

    def pre_rotation_pushes(self, sensed) -> list[Decision]:
        """Pushes tried before the rotation when no rotation alone reaches the goal: the
        aligning t2 (Lemma 3) and one-point sticking tilts towards ``θ = π/2`` (Lemma 1)
        by half and all of the sensed tilt, and y-shifting tilts of ±8° (Fig. 7's first
        half)."""
        delta = prim.edge_tilt(sensed[2]) - self.nominal.beta
        out = [self._align(sensed)]
        for phi in (-0.5 * delta, -delta, math.radians(8.0), -math.radians(8.0)):
            if abs(phi) > math.radians(2.0):
                out.append(Decision(prim.tilt_command(sensed, phi, self.nominal),
                                    "tilt (Lemma 1) before the rotation",
                                    f"phi {math.degrees(phi):.1f} deg"))
        return out

    def search(self, sensed) -> Decision | None:
        """One push of the best nominal plan from the sensed pose (beyond the paper): a
        rotation of either direction with free heights, then the x translation, or one
        of :meth:`pre_rotation_pushes` before such a rotation (the best plan even when
        it misses: a start can be out of reach). Returns None when no plan ends near
        horizontal."""
        best = self.best_rotation(sensed)
        if best is not None and best[0] <= self.search_good_um:
            return self._rotation_decision(best)
        choice = None if best is None else (best[0], self._rotation_decision(best))
        for pre in self.pre_rotation_pushes(sensed):
            res = prim.predict(sensed, pre.command, self.nominal)
            if res.jammed:
                continue
            after = res.final_pose.copy()
            if prim.pushed_edge(after[2]) != "long":
                continue
            nxt = self.best_rotation(after)
            if nxt is not None and (choice is None or nxt[0] < choice[0]):
                choice = (nxt[0], Decision(pre.command, pre.step,
                                           f"{pre.note}; then {nxt[1]} rotation, predicted miss "
                                           f"{nxt[0]:.1f} um"))
        return None if choice is None else choice[1]

    @staticmethod
    def _rotation_decision(best) -> Decision:
        miss, direction, cmd = best
        return Decision(cmd, f"rotation ({direction}, searched set-up)",
                        f"predicted miss {miss:.1f} um")

    def _align(self, sensed) -> Decision:
        offset, lead = self.robust_t2_offset(sensed[2], "long")
        note = "robust t2 (Lemma 3 holds at all corners)"
        if offset is None:  # no robust offset: the best-effort t2, flagged
            offset = 150.0 if lead == "top" else -150.0
            note = "no robust t2 offset under this set: non-robust t2"
        return Decision(prim.t2_command(sensed, offset, self.nominal, lead=lead),
                        "align (t2, long edge)", note)

    def predicted_final_y(self, sensed, offset_um: float) -> float:
        """Nominal prediction of the final y after the rotation at ``offset_um`` and the
        x translation that follows."""
        rot = prim.rotation_command(offset_um, self.dv_um, self.nominal)
        after = prim.predict(sensed, rot, self.nominal)
        if after.jammed:
            return math.nan
        pose = after.final_pose.copy()
        cmd = self._x_translation(pose).command
        return float(prim.predict(pose, cmd, self.nominal).final_pose[1])

    def rotation_offset(self, sensed) -> tuple[float, float]:
        """The offset whose nominal final y is 0 (secant), clipped to the feasible range;
        returns ``(offset, predicted final y)``."""
        lo, hi = prim.ROTATION_OFFSET_RANGE_UM
        o0, o1 = 100.0, 160.0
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
            # the final y is too low (y_final < 0) → move up: clockwise tilt first
            signed = -phi if y_final < 0 else phi
            return Decision(prim.tilt_command(sensed, signed, self.nominal),
                            "y translation (tilt, Lemma 1)",
                            f"predicted final y {y_final:.1f} µm out of the rotation's reach")
        return Decision(prim.rotation_command(offset, self.dv_um, self.nominal),
                        "rotation (eq. 6-7)", f"offset {offset:.1f} µm, predicted y {y_final:.1f}")

    def _x_translation(self, sensed) -> Decision:
        offset, lead = self.robust_t2_offset(sensed[2], "short")
        note = "robust t2 on the short edge"
        if offset is None:
            offset = 300.0 if lead == "top" else -300.0
            note = "no robust t2 offset: non-robust"
        cmd = prim.t2_command(sensed, offset, self.nominal, lead=lead, target_x_um=0.0,
                              speed_index=prim.SLOW)
        return Decision(cmd, "x translation (t2, short edge)", note)

    # ---- the paper's error-bound conditions (IV-E) --------------------------------------
    def check_task(self, l_ab_um: float = 600.0, phi_rad: float = math.radians(11.0),
                   eps_p: float = GOAL_POSITION_TOL_UM, eps_theta: float = GOAL_ANGLE_TOL_RAD):
        """Each condition of IV-E's steps with its value; ``failed`` names those that fail."""
        u = self.uset
        s_p, c_p, s_t = u.sensing_position_um, u.actuation_um, u.sensing_angle_rad
        beta_max = max(abs(b) for b in self._beta_bounds)
        dvu = prim.y_error_bound(l_ab_um, phi_rad, s_p, c_p, s_t)
        x_b, y_b = prim.step4_bounds(self.nominal, beta_max, c_p)
        conds = {
            "step1: s_p + d_v^u <= eps_p/2": (s_p + dvu, eps_p / 2, s_p + dvu <= eps_p / 2),
            "step1: phi > 2 s_theta": (phi_rad, 2 * s_t, phi_rad > 2 * s_t),
            "step1: l_AB > 2 s_p + 2 c_p": (l_ab_um, 2 * s_p + 2 * c_p, l_ab_um > 2 * s_p + 2 * c_p),
            "step2: rotation separation d_v >= d_w sqrt(1+mu^2) + 2c (corrected eq. 6)":
                (self.dv_um, props.existence_separation(self.nominal.replace(
                    mu=u.param_bounds.get("mu", (0, self.nominal.mu))[1])) + 2 * c_p, True),
            "step4: r(cos(g-b)-cos g) + 2c_p < eps_p": (x_b, eps_p, x_b < eps_p),
            "step4: r sin(b_max) + 2c_p < eps_p": (y_b, eps_p, y_b < eps_p),
            "step4: beta_max < eps_theta": (beta_max, eps_theta, beta_max < eps_theta),
        }
        lead_ok = self.robust_t2_offset(math.pi - math.radians(6.0) - s_t, "short")[0]
        conds["step2/4: robust t2 on the short edge after the rotation (Lemma 3)"] = (
            lead_ok if lead_ok is not None else math.nan, math.nan, lead_ok is not None)
        failed = [k for k, v in conds.items() if not v[2]]
        return conds, failed
