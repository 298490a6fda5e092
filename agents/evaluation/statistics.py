"""The benchmark's statistics: each cell's summary (:func:`summarize`), exact McNemar
tests with Holm–Bonferroni (:func:`pairwise_mcnemar`), the train × test matrix and the
spread over training seeds; the Wilson interval (:func:`wilson`) of the evaluation scripts."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import numpy as np
from scipy.stats import binomtest

import meso_gym  # noqa: F401  (registers the env)
from agents.evaluation.runner import Cell
from agents.registry import KINDS, PPO_KINDS, load_agent, parse_spec
from meso_gym.uncertainty import UNCERTAINTY_SET_NAMES

__all__ = [
    "wilson", "mcnemar_exact", "holm", "summarize", "errored_cell", "pairwise_mcnemar", "train_test_matrix",
    "seed_spread", "spread", "check_agents_load"
]


# ---- statistics ----------------------------------------------------------------------------
def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval (95 % for the default ``z``) of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value of ``b`` and ``c`` discordant pairs
    (``binomtest(b, b + c, 0.5)``); 1 when there are none."""
    if b + c == 0:
        return 1.0
    return float(binomtest(b, b + c, 0.5).pvalue)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values of one family of tests, in the given order:
    with ``p_(1) ≤ … ≤ p_(m)`` sorted, ``p̃_(i) = max_{j ≤ i} min(1, (m − j + 1) p_(j))``.
    Rejecting every test with ``p̃ ≤ α`` is Holm's step-down procedure at family-wise
    error rate ``α``."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted, running = [1.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(p_values[i])))
        adjusted[i] = running
    return adjusted


def _stats(values: Sequence[float]) -> dict:
    if not len(values):
        return {"median": None, "mean": None, "p90": None, "max": None}
    a = np.asarray(values, float)
    return {"median": float(np.median(a)), "mean": float(a.mean()),
            "p90": float(np.quantile(a, 0.9)), "max": float(a.max())}


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def summarize(cell: Cell, rows: Sequence[dict]) -> dict:
    """The cell's statistics: success rate with its Wilson 95 % interval, pushes and
    elapsed time of the successes, jams, field-of-view exits, errors, final errors and
    decision times.

    ``status`` is ``"ok"``, or ``"error"`` when every episode ended in an agent error:
    such a cell measured nothing, so its ``rate`` and ``ci95`` are None, never 0 %.
    """
    n = len(rows)
    k = sum(r["success"] for r in rows)
    wins = [r for r in rows if r["success"]]
    decisions = [float(t) for r in rows for t in r["decision_ms"].split(";") if t]
    errored = n > 0 and all(r["outcome"] == "agent_error" for r in rows)
    return {
        "agent": cell.agent, "test_set": cell.test_set, "init": cell.init, "episodes": n,
        "seed_start": cell.seed_start, "status": "error" if errored else "ok", "successes": k,
        "rate": None if errored else k / n, "ci95": None if errored else list(wilson(k, n)),
        "mean_pushes": _mean([r["pushes"] for r in wins]),
        "median_pushes": _median([r["pushes"] for r in wins]),
        "mean_elapsed_s": _mean([r["elapsed_s"] for r in wins]),
        "median_elapsed_s": _median([r["elapsed_s"] for r in wins]),
        "jams": sum(r["jams"] for r in rows),
        "jammed_episodes": sum(r["jams"] > 0 for r in rows),
        "jam_free_successes": sum(r["success"] and r["jams"] == 0 for r in rows),
        "jam_failures": sum(r["outcome"] == "jammed" for r in rows),
        "fov_exits": sum(r["outcome"] == "fov_exit" for r in rows),
        "out_of_pushes": sum(r["outcome"] == "out_of_pushes" for r in rows),
        "agent_errors": sum(r["outcome"] == "agent_error" for r in rows),
        "position_error_um": _stats([r["position_error_um"] for r in rows]),
        "angle_error_deg": _stats([r["angle_error_deg"] for r in rows]),
        "decisions": len(decisions),
        "decision_ms": _stats(decisions),
        "episode_s": _stats([r["episode_s"] for r in rows]),
        "episode_cpu_s": _stats([r["episode_cpu_s"] for r in rows]),
    }


def errored_cell(rows: Sequence[dict]) -> bool:
    """Whether every episode of a cell ended in an agent error (:func:`summarize`'s
    ``status == "error"``)."""
    return bool(rows) and all(r["outcome"] == "agent_error" for r in rows)


def pairwise_mcnemar(results: dict[Cell, list[dict]]) -> list[dict]:
    """Exact McNemar tests on the paired outcomes of every pair of agents of the same test
    set and init (common seeds), each pair once, ``a`` before ``b`` in the report's
    agent order (planners first): ``a_only`` episodes ``a`` solved and ``b`` did not,
    ``b_only`` the reverse. Cells that only errored take part in no test.

    Training seeds (``<kind>:<set>:seed<k>``) take part in no test: they are samples of one
    agent, whose spread :func:`seed_spread` reports; pairing each with every other agent
    would only grow the family. The tests of one call are one family: ``p_holm`` is each
    test's Holm–Bonferroni adjusted p-value over all of them (:func:`holm`), which is what
    to compare with α."""
    by_key: dict[tuple[str, str], dict[str, list[dict]]] = {}
    for cell, rows in results.items():
        if not errored_cell(rows) and parse_spec(cell.agent)[2] is None:
            by_key.setdefault((cell.test_set, cell.init), {})[cell.agent] = rows
    tests = []
    for (test_set, init), agents in by_key.items():
        order = sorted(agents, key=_agent_order)
        for i, a in enumerate(order):
            rows_a = agents[a]
            for b in order[i + 1:]:
                rows_b = agents[b]
                pairs = dict((r["seed"], r["success"]) for r in rows_b)
                common = [(r["success"], pairs[r["seed"]]) for r in rows_a if r["seed"] in pairs]
                a_only = sum(1 for x, y in common if x and not y)
                b_only = sum(1 for x, y in common if y and not x)
                tests.append({"test_set": test_set, "init": init, "a": a, "b": b,
                              "pairs": len(common), "both": sum(1 for x, y in common if x and y),
                              "a_only": a_only, "b_only": b_only,
                              "neither": sum(1 for x, y in common if not x and not y),
                              "p_value": mcnemar_exact(a_only, b_only)})
    for t, adjusted in zip(tests, holm([t["p_value"] for t in tests]), strict=True):
        t["p_holm"] = adjusted
    return tests


def train_test_matrix(summary: Sequence[dict], kind: str) -> dict:
    """``{init: {agent: {test_set: {"rate", "ci95", "episodes"}}}}`` for the agents of
    ``kind`` (``"ppo"`` or ``"planner"``): success by the set an agent was trained or
    built for (its spec) against the set it is tested on. PPO rows are the ``ppo:<set>``
    agents (the selected seeds), or the per-seed agents where no such agent ran."""
    out: dict = {}
    plain = any(parse_spec(s["agent"])[0] == kind and parse_spec(s["agent"])[1] is not None
                and parse_spec(s["agent"])[2] is None for s in summary)
    for s in summary:
        spec_kind, uset, seed = parse_spec(s["agent"])
        if spec_kind != kind or uset is None or (plain and seed is not None):
            continue
        out.setdefault(s["init"], {}).setdefault(s["agent"], {})[s["test_set"]] = {
            "rate": s["rate"], "ci95": s["ci95"], "episodes": s["episodes"]}
    return out


def seed_spread(summary: Sequence[dict]) -> list[dict]:
    """Success of PPO across its training seeds: for each training set, test set and init
    with at least two ``ppo:<set>:seed<k>`` cells, the rate of each seed, their median
    and range (training seeds are samples too)."""
    groups: dict[tuple[str, str, str], dict[int, float]] = {}
    for s in summary:
        kind, train, seed = parse_spec(s["agent"])
        if kind in PPO_KINDS and seed is not None:
            if s["rate"] is not None:
                groups.setdefault((kind, train, s["test_set"], s["init"]), {})[seed] = s["rate"]
    out = []
    for (kind, train, test_set, init), rates in groups.items():
        if len(rates) < 2:
            continue
        out.append({"agent": f"{kind}:{train}", "train_set": train, "test_set": test_set, "init": init,
                    **spread(rates)})
    return out


def spread(rates: dict[int, float]) -> dict:
    """A rate's spread over training seeds: ``seeds`` (sorted), their ``rates``, the
    ``median``, ``min`` and ``max``."""
    values = np.array([rates[k] for k in sorted(rates)])
    return {"seeds": sorted(rates), "rates": values.tolist(), "median": float(np.median(values)),
            "min": float(values.min()), "max": float(values.max())}


def check_agents_load(agents: Sequence[str], notes: Sequence[str] = (), explicit: bool = True) -> bool:
    """A script's agents before any work: with ``explicit`` (named by the user), load each
    once, an agent that cannot load being an error: False, with the error printed to
    stderr, when one cannot. Then each of ``notes`` (on agents left out) is printed to
    stderr."""
    for spec in agents if explicit else ():
        try:
            load_agent(spec)
        except FileNotFoundError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return False
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    return True


def _agent_order(agent: str) -> tuple:
    kind, uset, seed = parse_spec(agent)
    return (KINDS.index(kind), UNCERTAINTY_SET_NAMES.index(uset) if uset else -1,
            -1 if seed is None else seed, agent)
