"""The layers of the code (docs/architecture.md): no import cycle, no import against the layers.

Every import counts, at module level or inside a function; an import of a package's
``__init__`` from inside that package (``from meso_gym.envs import ENV_ID`` in
``meso_gym.envs.peg_in_hole``) does not make a cycle with it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PHYSICS = ("meso_gym.physics", "meso_gym.envs.step_kernel")
"""The physics layer (the model, the contact problem, the integrators, batching and
placement) and the env's compiled step, which is arithmetic over them."""
ADAPTERS = ("agents.registry", "agents.planner", "agents.ppo_agent", "agents.hybrid", "agents.random_agent",
            "agents.ablations", "agents.observations", "agents.config", "agents.run_files")
"""The top of ``agents/``: ``load_agent`` and the ``predict()`` adapters, with what loading a
PPO run reads (its training config, ``agents.config``, and its folder, ``agents.run_files``)."""
CROSS_CUTTING = ("agents.signals", "agents.distributed", "agents.cli")
"""Also at the top of ``agents/``: stop signals, the Dask cluster (training's and the
benchmark's) and the console entry points."""
AGENT_LAYERS = ("agents.training", "agents.tuning", "agents.evaluation")
"""The subpackages over the adapters: PPO training, the sweeps, the benchmark."""


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("meso_gym", "agents"):
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module → the project modules it imports anywhere in its source (a package's ``__init__``
    left out as the target of its own modules)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            graph[name] |= {t for t in targets if t in mods and t != name
                            and not (mods[t].name == "__init__.py" and name.startswith(t + "."))}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    assert cycles(import_graph()) == []


@pytest.mark.parametrize("lower, upper", [
    (PHYSICS, ("meso_gym.task", "meso_gym.envs", "meso_gym.planning", "agents")),
    (("meso_gym.backends.pymunk",), ("meso_gym.planning", "meso_gym.envs", "agents")),
    (("meso_gym.task", "meso_gym.uncertainty"), ("meso_gym.envs", "meso_gym.planning", "agents")),
    (("meso_gym.planning",), ("meso_gym.envs", "agents")),
    (("meso_gym",), ("agents",)),
    (ADAPTERS + ("agents.signals", "agents.cli"), AGENT_LAYERS),
    (("agents.training",), ("agents.tuning", "agents.evaluation")),
    (("agents.evaluation",), ("agents.training", "agents.tuning")),
])
def test_no_import_against_the_layers(lower, upper):
    graph = import_graph()
    bad = sorted(f"{m} -> {t}" for m, targets in graph.items()
                 if m.startswith(lower) for t in targets if t.startswith(upper))
    assert bad == []


def test_every_agents_module_has_its_layer():
    """A module of ``agents/`` is an adapter, a cross-cutting module or in a subpackage."""
    mods = _modules()
    assert all(mods[layer].name == "__init__.py" for layer in AGENT_LAYERS)
    top = {m for m in mods if m.startswith("agents.") and not m.startswith(AGENT_LAYERS)}
    assert top == set(ADAPTERS + CROSS_CUTTING)


def test_the_wheel_ships_every_package():
    """``pyproject.toml`` lists its packages by hand: a package missing there is missing from
    a non-editable install (``pip install .``), though an editable one still finds it."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    present = {".".join(p.parent.relative_to(ROOT).parts)
               for pkg in ("meso_gym", "agents") for p in (ROOT / pkg).rglob("__init__.py")}
    assert present <= listed, sorted(present - listed)
