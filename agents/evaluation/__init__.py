"""The benchmark's parts: episodes, cells and their runner, statistics, the report.

:mod:`agents.benchmark` gathers them (its docstring says how a run goes)."""
