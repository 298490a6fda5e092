"""Agents by name: ``load_agent(spec)`` for the benchmark and anything else that compares them.

======================== ==========================================================
spec                     agent
======================== ==========================================================
``planner:<set>``        :class:`agents.planner.PlannerAgent` built for that set
``nominal-planner``      the same planner on the nominal model alone, zero margin
                         (:class:`NominalPlannerAgent`: no robust search, no
                         parameter-corner checks, no placement-error margins, the
                         rotation separation jam-free at the nominal μ only)
``margin-planner[:<set>]`` the nominal planner with one margin: the rotation separation
                         at the robust closed form for the set's μ range (default set
                         ``paper``: 901.6 µm) (:class:`MarginPlannerAgent`: still no
                         robust search, no corner checks, no other placement margins)
``ppo:<set>``            the committed PPO policy trained on that set (its best seed),
                         from ``agents.ppo_agent.load_ppo_agent``
``ppo:<set>:seed<k>``    the committed PPO policy of training seed ``k``
``ppo-v2:<set>[:seed<k>]`` the same for the runs trained on PegInHole-v2, where a jam
                         fails the episode (``models/ppo_v2/``, ``configs/ppo/<set>-v2.yaml``)
``hybrid:<set>[:seed<k>]`` PPO over the planner's primitives (:mod:`agents.hybrid`), trained
                         on v2 (``models/hybrid/``, ``configs/ppo/hybrid-<set>.yaml``)
``ppo:<run folder>``     the best model of any run folder of ``scripts/train.py``
                         (``agents.ppo_agent.load_ppo_run``); ``<run folder>`` alone
                         says the same. A folder is written with a ``/`` in it (or
                         starting with ``~`` or ``.``): ``ppo:./myrun``, ``runs/ppo/x/seed0``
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
action, state)`` on the env's native observation, which it checks
(:func:`agents.observations.check_observations`: a ``ValueError`` naming the agent's
spec for a wrong shape or a non-finite entry).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from agents import ppo_agent
from agents.planner import PlannerAgent
from agents.random_agent import RandomAgent
from meso_gym.planning import primitives as prim
from meso_gym.planning.planner import Planner
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

__all__ = [
    "SPEC_FORMS", "PLANNER_ABLATIONS", "KINDS", "PPO_KINDS", "run_folder", "parse_spec", "parse_specs",
    "load_agent", "NominalPlannerAgent", "MarginPlannerAgent", "spec_run", "model_files"
]

SPEC_FORMS = ("planner:<set>", "nominal-planner", "margin-planner", "margin-planner:<set>", "ppo:<set>",
              "ppo:<set>:seed<k>", "ppo-v2:<set>", "ppo-v2:<set>:seed<k>", "hybrid:<set>",
              "hybrid:<set>:seed<k>", "ppo:<run folder>", "<run folder>", "random", "planner:<set>:fixed-t2",
              "planner:<set>:open-loop", "planner:<set>:narrower", "paper-plan", "paper-plan:corrected-dv")
"""The forms :func:`load_agent` accepts."""
PLANNER_ABLATIONS = ("fixed-t2", "open-loop", "narrower")
"""The variants of ``planner:<set>:<variant>``; their kind is ``planner-<variant>``."""
KINDS = ("planner", "ppo", "ppo-v2", "hybrid", "margin-planner", "nominal-planner", "random",
         "planner-fixed-t2",
         "planner-open-loop", "planner-narrower", "paper-plan", "paper-plan-corrected-dv")
"""The kinds :func:`parse_spec` returns."""
PPO_KINDS = ("ppo", "ppo-v2", "hybrid")
"""The kinds of committed PPO runs (``models/ppo/``, ``models/ppo_v2/``, ``models/hybrid/``)."""

_PPO_SEED = re.compile(r"seed(\d+)")
_NAMED_AGENTS = ("planner", "nominal-planner", "margin-planner", "ppo", "ppo-v2", "hybrid", "random",
                 "paper-plan")
"""The first words of the specs that are not a bare run folder."""


def _spec_error(spec: str, why: str) -> ValueError:
    return ValueError(f"bad agent spec {spec!r}: {why}; valid forms are {', '.join(SPEC_FORMS)} "
                      f"with <set> one of {', '.join(UNCERTAINTY_SET_NAMES)}, <k> a "
                      f"non-negative integer and <run folder> a path with a '/' in it (e.g. ./myrun)")


def _is_path(text: str) -> bool:
    return "/" in text or os.sep in text or text.startswith(("~", "."))


def run_folder(spec: str) -> Path | None:
    """The run folder a ``ppo:<run folder>`` or bare ``<run folder>`` spec names (``~`` not
    expanded), None for any other spec. It need not exist: :func:`load_agent` says so."""
    if not isinstance(spec, str):
        return None
    text = spec.strip()
    if text.startswith("ppo:") and _is_path(text[len("ppo:"):]):
        return Path(text[len("ppo:"):])
    if text.split(":")[0] not in _NAMED_AGENTS and _is_path(text):
        return Path(text)
    return None


def parse_specs(text: str) -> list[str]:
    """The agent specs of a comma-separated list (a script's ``--agents``), each checked
    by :func:`parse_spec`.

    :raises ValueError: a list that names no agent, or a spec that is not one.
    """
    specs = [a.strip() for a in text.split(",") if a.strip()]
    if not specs:
        raise ValueError(f"--agents {text!r} names no agent")
    for spec in specs:
        parse_spec(spec)
    return specs


def parse_spec(spec: str) -> tuple[str, str | None, int | None]:
    """``(kind, set, seed)`` of an agent spec, kind one of :data:`KINDS`; a ``ValueError``
    naming the spec and the valid forms otherwise.

    A run folder (``ppo:<run folder>`` or ``<run folder>``) is ``("ppo", None, None)``:
    the set it was trained on is in its config, which parsing does not read;
    :func:`run_folder` gives the folder. A bare ``margin-planner`` is
    ``("margin-planner", "paper", None)``, the set it is built for.
    """
    if not isinstance(spec, str):
        raise _spec_error(repr(spec), "a spec is a string")
    if run_folder(spec) is not None:
        return "ppo", None, None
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
    if kind == "margin-planner":
        if len(parts) == 1:
            return kind, "paper", None
        if len(parts) == 2 and parts[1] in UNCERTAINTY_SET_NAMES:
            return kind, parts[1], None
        raise _spec_error(spec, "'margin-planner' takes nothing or one uncertainty set")
    if kind not in ("planner", *PPO_KINDS):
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
        raise _spec_error(spec, f"a PPO seed is written 'seed<k>', e.g. '{kind}:paper:seed0'")
    return kind, parts[1], int(match.group(1))


def load_agent(spec: str):
    """The agent named by ``spec`` (see the module docstring).

    :raises ValueError: an unknown spec or set name (the message lists the valid forms).
    :raises FileNotFoundError: ``ppo:...`` with no committed model for it, or a run folder
        that is missing or holds no finished run.
    """
    agent = _load(spec)
    agent.name = spec.strip()
    return agent


def _load(spec: str):
    kind, uset, seed = parse_spec(spec)
    if kind == "random":
        return RandomAgent(seed=0)
    if kind == "nominal-planner":
        return NominalPlannerAgent("paper")
    if kind == "margin-planner":
        return MarginPlannerAgent(uset)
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
    folder = run_folder(spec)
    try:
        if folder is None:
            return ppo_agent.load_ppo_agent(uset, seed, ppo_agent.PPO_MODELS[kind])
        return ppo_agent.load_ppo_run(folder)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"agent {spec!r}: {exc}") from exc


class NominalPlannerAgent(PlannerAgent):
    """The planner's primitives planned on the nominal model alone, with zero margin
    (:class:`~meso_gym.planning.planner.Planner` with ``robust=False``): t2 offsets checked
    at the nominal parameters and the sensed tilt only, rotations ranked by their nominal
    miss with no parameter-corner check, and the rotation separation jam-free at the
    nominal μ only (``d_w √(1 + μ²) + 2`` µm, 883.4 µm) with no placement-error margin. A
    part whose true μ is above the nominal one can jam in its rotation. Against
    :class:`MarginPlannerAgent` it measures what one margin on the separation buys.

    :param uncertainty: the set whose nominal parameters it plans with (its bounds are
        ignored).
    """

    def __init__(self, uncertainty="paper"):
        super().__init__(uncertainty)
        self.planner = Planner(self.uncertainty, robust=False)


class MarginPlannerAgent(PlannerAgent):
    """The nominal planner (:class:`NominalPlannerAgent`) with one margin, the simplest fix
    for its rotation jams: the rotation separation at the robust closed form
    :func:`~meso_gym.planning.primitives.rotation_separation`, the corrected eq. 6 bound
    ``d_w √(1 + μ_max²)`` at the set's largest μ plus both probes' placement errors and
    2 µm (901.6 µm under ``paper``, 959.8 µm under ``4x``).

    It is *not* the robust planner: no robust search (t2 offsets checked by Lemma 3 at the
    nominal parameters and the sensed tilt only), no parameter-corner or sensing-corner
    checks of any push, no placement-error margins anywhere but in that separation, no
    fall-back rotations. Everything but the separation is the nominal planner's, so
    against ``nominal-planner`` it measures that margin, and against ``planner:<set>``
    and its ablations what the robust search and the checks buy beyond it.

    :param uncertainty: the set whose μ range and placement error size the separation
        and whose nominal parameters it plans with (its other bounds are ignored).
    """

    def __init__(self, uncertainty="paper"):
        super().__init__(uncertainty)
        self.planner = Planner(self.uncertainty, robust=False,
                               dv_um=prim.rotation_separation(self.uncertainty))


# ---- what a PPO spec loads ----------------------------------------------------------------------
def spec_run(spec: str, models_dir: str | os.PathLike | None = None) -> Path:
    """The run folder a PPO spec loads: ``ppo:<set>``, ``ppo:<set>:seed<k>`` (committed,
    in ``models_dir``, by default :data:`MODELS_DIR`), ``ppo-v2:<set>[:seed<k>]`` (by
    default in :data:`MODELS_DIR_V2`), ``ppo:<run folder>`` or a bare run folder.

    :raises ValueError: a spec that is not a PPO spec.
    :raises FileNotFoundError: no such run.
    """
    kind, train_set, seed = parse_spec(spec)
    if kind not in PPO_KINDS:
        raise ValueError(f"agent spec {spec!r} is not a PPO spec (its kind is {kind!r})")
    folder = run_folder(spec)
    if folder is None:
        return ppo_agent.committed_run(train_set, seed, ppo_agent.PPO_MODELS[kind] if models_dir is None
                                        else models_dir)
    return folder.expanduser()


def model_files(spec: str, models_dir: str | os.PathLike | None = None) -> list[Path]:
    """The files that the agent of PPO spec ``spec`` loads, hence what decides its actions:
    its run's ``config.yaml``, ``best_model.zip`` and ``best_vecnormalize.pkl`` (when the
    run normalizes observations). A benchmark fingerprints them.

    :raises ValueError: a spec that is not a PPO spec.
    :raises FileNotFoundError: no such run, or a run folder without its config or model.
    """
    run_dir = spec_run(spec, models_dir)
    names = ppo_agent.run_file_names(run_dir, "best")
    return [run_dir / name for name in names if (run_dir / name).is_file()]
