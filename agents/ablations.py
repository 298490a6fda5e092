"""Ablations of the planner: each removes one ingredient, so the benchmark shows what it buys.

* :class:`FixedT2Planner` (``planner:<set>:fixed-t2``): the planner with the t2 pushes'
  leading-tip offset fixed (the fallback offsets, ±150 µm on the long edge, ±300 µm on
  the short edge) instead of found by the IV-C search over Lemma 3: isolates the search.
* :class:`PaperPlanPlanner` (``paper-plan`` and ``paper-plan:corrected-dv``): the paper's
  literal plan of IV-E with no look-ahead search and no offset control: align (t2), the
  centred rotation (eq. 6–7, offset 0) at the printed separation ``d_w + 2s + 2c``
  (857 µm under ``paper``) or at the corrected jam-free one
  (:func:`~meso_gym.planning.primitives.rotation_separation`), then the x translation.
* :class:`OpenLoopPlannerAgent` (``planner:<set>:open-loop``): the planner's first plan,
  predicted on the nominal model from the first observation, executed without looking
  at another observation: separates feedback from robustness.

Their reference is ``margin-planner`` (:class:`agents.registry.MarginPlannerAgent`, the
planner's primitives at the robust closed-form separation, no robust search and no corner
checks) as well as ``planner:<set>``: what an ingredient buys is what it adds beyond that
one margin (``results/benchmark_ablations_margin/``).
"""

from __future__ import annotations

import math

import numpy as np

from agents.observations import check_observations
from agents.planner import PlannerAgent
from meso_gym.envs import DEFAULT_MAX_PUSHES
from meso_gym.planning import primitives as prim
from meso_gym.planning import properties as props
from meso_gym.planning.planner import Decision, Planner
from meso_gym.task import is_success, sensed_pose_from_observation

__all__ = [
    "FixedT2Planner", "PaperPlanPlanner", "AblationPlannerAgent", "OpenLoopPlannerAgent"
]


class FixedT2Planner(Planner):
    """:class:`~meso_gym.planning.planner.Planner` with fixed, unchecked t2 offsets."""

    fixed_offsets_um = {"long": 150.0, "short": 300.0}

    def _t2_offset_or_fallback(self, sensed, edge: str, default_um: float):
        lead = prim.t2_lead(prim.edge_tilt(sensed[2]), self.nominal.beta)
        offset = self.fixed_offsets_um[edge] * (1.0 if lead == "top" else -1.0)
        return offset, lead, None, f"fixed t2 offset {offset:+.0f} µm (no Lemma 3 search)"


class PaperPlanPlanner(Planner):
    """The paper's literal plan (see the module docstring).

    :param corrected_dv: use the corrected separation instead of eq. 6 as printed.
    """

    def __init__(self, uset, corrected_dv: bool = False):
        super().__init__(uset)
        u = self.uset
        self.dv_um = (prim.rotation_separation(u) if corrected_dv else
                      props.eq6_separation(u.sensing_position_um, u.actuation_um, self.nominal))

    def decide(self, sensed_pose) -> Decision:
        sensed = np.asarray(sensed_pose, float)
        if prim.pushed_edge(sensed[2]) == "short":  # the paper's plan: no y correction
            return self._x_translation(sensed, y_corrections=False)
        delta = prim.edge_tilt(sensed[2])
        if abs(delta - self.nominal.beta) > self.align_tol_rad:
            return self._align(sensed)
        return Decision(prim.rotation_command(0.0, self.dv_um, self.nominal), "rotation (eq. 6-7)",
                        f"centred set-up, d_v {self.dv_um:.1f} µm")


class AblationPlannerAgent(PlannerAgent):
    """A :class:`~agents.planner.PlannerAgent` around a given planner."""

    def __init__(self, uncertainty, planner_factory):
        super().__init__(uncertainty)
        self.planner = planner_factory(self.uncertainty)


class OpenLoopPlannerAgent(PlannerAgent):
    """The planner's first plan executed open loop (see the module docstring).

    At the first observation of an episode (``episode_start``, or the observation's
    pushes-left fraction at 1) it plans the whole episode on the nominal model: the
    decision from the sensed pose, its nominal outcome, the next decision from that
    predicted pose, ... until the prediction succeeds, jams or reaches ``max_pushes``.
    Later calls replay that plan and ignore the observation; past its end it repeats
    a zero-length push.
    """

    max_pushes = DEFAULT_MAX_PUSHES

    def __init__(self, uncertainty="paper"):
        super().__init__(uncertainty)
        self._plan: list[Decision] = []
        self._next = 0

    def _make_plan(self, obs) -> None:
        pose = sensed_pose_from_observation(obs)
        plan = []
        for _ in range(self.max_pushes):
            decision = self.planner.decide(pose)
            plan.append(decision)
            res = prim.predict(pose, decision.command, self.planner.nominal,
                               integrator=self.planner.integrator)
            if res.jammed:
                break
            pose = res.final_pose.copy()
            if is_success(pose):
                break
        self._plan, self._next = plan, 0

    def decide(self, obs, episode_start: bool | None = None) -> Decision:
        start = bool(episode_start) if episode_start is not None else math.isclose(
            float(np.asarray(obs)[4]), 1.0)
        if start or not self._plan:
            self._make_plan(obs)
        if self._next < len(self._plan):
            decision = self._plan[self._next]
            self._next += 1
        else:
            decision = Decision(prim.make_command(0.0, 0.0), "open loop: plan over", "", None)
        self.last_decision = decision
        return decision

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        rows, batched = check_observations(observation, self.name)
        starts = (None if episode_start is None else np.atleast_1d(episode_start))
        if batched and len(rows) != 1:
            raise ValueError(f"{self.name}: the open-loop agent keeps one plan: one observation at a "
                             f"time, got a batch of {len(rows)}")
        action = self.decide(rows[0], None if starts is None else starts[0]).command.as_action()
        return ([action] if batched else action), state
