"""The paper's planner as an agent with stable-baselines3's ``predict`` interface.

It sees only the observation (the scaled sensed pose) and the uncertainty set's bounds
and nominal parameters, never the true state; it decides one push per observation by
re-planning from the sensed pose (:class:`meso_gym.planning.planner.Planner`).
"""

from __future__ import annotations

from agents.observations import check_observations
from meso_gym.planning.planner import Decision, Planner
from meso_gym.task import sensed_pose_from_observation
from meso_gym.uncertainty import load_uncertainty_set

__all__ = [
    "PlannerAgent"
]


class PlannerAgent:
    """``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``.

    :param uncertainty: the uncertainty set (name, path or object) the planner is built for.

    ``name`` (what an error about an observation names; :func:`agents.load_agent` sets it
    to the spec) defaults to the class and the set.
    """

    def __init__(self, uncertainty="paper"):
        self.uncertainty = load_uncertainty_set(uncertainty)
        self.planner = Planner(self.uncertainty)
        self.last_decision: Decision | None = None
        self.name = f"{type(self).__name__}({self.uncertainty.name!r})"

    def decide(self, obs) -> Decision:
        """The planner's decision (command, step name, note) for one observation."""
        self.last_decision = self.planner.decide(sensed_pose_from_observation(obs))
        return self.last_decision

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """One native action per observation (a list of them for a batch), and ``state``.

        :raises ValueError: an observation of the wrong shape or with non-finite entries.
        """
        rows, batched = check_observations(observation, self.name)
        if batched:
            return [self.decide(o).command.as_action() for o in rows], state
        return self.decide(rows[0]).command.as_action(), state
