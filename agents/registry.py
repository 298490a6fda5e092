"""Agents by name: ``load_agent(spec)`` for the benchmark and anything else that compares them.

======================== ==========================================================
spec                     agent
======================== ==========================================================
``planner:<set>``        :class:`agents.planner.PlannerAgent` built for that set
``nominal-planner``      the same planner on the nominal model alone
                         (:class:`NominalPlannerAgent`: no robust search, no
                         parameter-corner checks, no placement-error margins)
``ppo:<set>``            the committed PPO policy trained on that set (its best seed),
                         from ``agents.ppo_agent.load_ppo_agent``
``ppo:<set>:seed<k>``    the committed PPO policy of training seed ``k``
``random``               :class:`agents.random_agent.RandomAgent` (seeded, reproducible)
``planner:<set>:fixed-t2`` ablation: t2 offsets fixed, no Lemma 3 search
                         (:class:`agents.ablations.FixedT2Planner`)
``planner:<set>:open-loop`` ablation: the first plan executed without feedback
                         (:class:`agents.ablations.OpenLoopPlannerAgent`)
``planner:<set>:narrower`` variant: where no push is robust under the set, the push
                         robust under the set halved (twice at most) replaces the least-bad
                         choice (``Planner(fallback_levels=2)``)
``paper-plan``           ablation: the paper's literal plan, centred rotation at the
                         printed separation (857 µm) (:class:`agents.ablations.PaperPlanPlanner`)
``paper-plan:corrected-dv`` the same at the corrected jam-free separation
======================== ==========================================================

``<set>`` is one of :data:`meso_gym.uncertainty.UNCERTAINTY_SET_NAMES`. Every agent has
``predict(obs, state=None, episode_start=None, deterministic=True) -> (native Dict
action, state)`` on the env's native observation.
"""

from __future__ import annotations

import re

from agents.planner import PlannerAgent
from agents.random_agent import RandomAgent
from meso_gym.planning.planner import Planner
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

SPEC_FORMS = ("planner:<set>", "nominal-planner", "ppo:<set>", "ppo:<set>:seed<k>", "random",
              "planner:<set>:fixed-t2", "planner:<set>:open-loop", "planner:<set>:narrower", "paper-plan",
              "paper-plan:corrected-dv")
PLANNER_ABLATIONS = ("fixed-t2", "open-loop", "narrower")
"""The variants of ``planner:<set>:<variant>``; their kind is ``planner-<variant>``."""
KINDS = ("planner", "ppo", "nominal-planner", "random", "planner-fixed-t2", "planner-open-loop",
         "planner-narrower", "paper-plan", "paper-plan-corrected-dv")
"""The kinds :func:`parse_spec` returns."""
"""The forms :func:`load_agent` accepts."""

_PPO_SEED = re.compile(r"seed(\d+)")


def _spec_error(spec: str, why: str) -> ValueError:
    return ValueError(f"bad agent spec {spec!r}: {why}; valid forms are {', '.join(SPEC_FORMS)} "
                      f"with <set> one of {', '.join(UNCERTAINTY_SET_NAMES)} and <k> a "
                      f"non-negative integer")


def parse_spec(spec: str) -> tuple[str, str | None, int | None]:
    """``(kind, set, seed)`` of an agent spec, kind one of :data:`KINDS`; a ``ValueError``
    naming the spec and the valid forms otherwise."""
    if not isinstance(spec, str):
        raise _spec_error(repr(spec), "a spec is a string")
    parts = spec.strip().split(":")
    kind = parts[0]
    if kind in ("random", "nominal-planner"):
        if len(parts) != 1:
            raise _spec_error(spec, f"{kind!r} takes no arguments")
        return kind, None, None
    if kind == "paper-plan":
        if len(parts) == 1:
            return kind, None, None
        if len(parts) == 2 and parts[1] == "corrected-dv":
            return "paper-plan-corrected-dv", None, None
        raise _spec_error(spec, "'paper-plan' takes nothing or ':corrected-dv'")
    if kind not in ("planner", "ppo"):
        raise _spec_error(spec, f"unknown agent {kind!r}")
    if len(parts) < 2 or parts[1] not in UNCERTAINTY_SET_NAMES:
        got = parts[1] if len(parts) > 1 else None
        raise _spec_error(spec, f"unknown uncertainty set {got!r}" if got else "no uncertainty set")
    if kind == "planner":
        if len(parts) == 3 and parts[2] in PLANNER_ABLATIONS:
            return f"planner-{parts[2]}", parts[1], None
        if len(parts) != 2:
            raise _spec_error(spec, "'planner:<set>' takes one set, optionally ':fixed-t2', "
                              "':open-loop' or ':narrower'")
        return kind, parts[1], None
    if len(parts) == 2:
        return kind, parts[1], None
    match = _PPO_SEED.fullmatch(parts[2]) if len(parts) == 3 else None
    if match is None:
        raise _spec_error(spec, "a PPO seed is written 'seed<k>', e.g. 'ppo:paper:seed0'")
    return kind, parts[1], int(match.group(1))


def load_agent(spec: str):
    """The agent named by ``spec`` (see the module docstring).

    :raises ValueError: an unknown spec or set name (the message lists the valid forms).
    :raises FileNotFoundError: ``ppo:...`` with no committed model for it.
    """
    kind, uset, seed = parse_spec(spec)
    if kind == "random":
        return RandomAgent(seed=0)
    if kind == "nominal-planner":
        return NominalPlannerAgent("paper")
    if kind == "planner":
        return PlannerAgent(uset)
    if kind == "planner-narrower":
        from agents import ablations

        return ablations.AblationPlannerAgent(uset, lambda u: Planner(u, fallback_levels=2))
    if kind in ("planner-fixed-t2", "paper-plan", "paper-plan-corrected-dv", "planner-open-loop"):
        from agents import ablations

        if kind == "planner-open-loop":
            return ablations.OpenLoopPlannerAgent(uset)
        if kind == "planner-fixed-t2":
            return ablations.AblationPlannerAgent(uset, ablations.FixedT2Planner)
        return ablations.AblationPlannerAgent("paper", lambda u: ablations.PaperPlanPlanner(
            u, corrected_dv=kind == "paper-plan-corrected-dv"))
    try:
        from agents.ppo_agent import load_ppo_agent
    except ModuleNotFoundError as exc:
        if exc.name != "agents.ppo_agent":
            raise
        raise FileNotFoundError(f"agent {spec!r}: no PPO agent can be loaded, agents/ppo_agent.py "
                                f"(load_ppo_agent) is not in this checkout") from exc
    try:
        return load_ppo_agent(uset, seed)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"agent {spec!r}: {exc}") from exc


class NominalPlannerAgent(PlannerAgent):
    """The planner's primitives planned on the nominal model alone
    (:class:`~meso_gym.planning.planner.Planner` with ``robust=False``): t2 offsets checked
    at the nominal parameters and the sensed tilt only, rotations ranked by their nominal
    miss with no parameter-corner check, the rotation separation from the nominal μ with
    no placement-error margin. Against ``planner:<set>`` it measures what the robust
    search and the corner checks buy.

    :param uncertainty: the set whose nominal parameters it plans with (its bounds are
        ignored).
    """

    def __init__(self, uncertainty="paper"):
        super().__init__(uncertainty)
        self.planner = Planner(self.uncertainty, robust=False)
