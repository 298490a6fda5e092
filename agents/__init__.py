"""Agents that act on meso_gym environments (planner, PPO, baselines).

``agents.load_agent(spec)`` builds one by name (:mod:`agents.registry`).
"""

__all__ = ["load_agent"]


def __getattr__(name: str):
    # lazy, so that ``import agents.distributed`` (a Dask worker's check) does not load the planner
    # and the simulator
    if name == "load_agent":
        from agents.registry import load_agent

        return load_agent
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
