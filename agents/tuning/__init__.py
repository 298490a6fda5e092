"""Training config sweeps on Optuna (docs/sweeps.md).

:mod:`~agents.tuning.config` is a sweep config's format, schema and checks,
:mod:`~agents.tuning.sweeps` the study (objective, pruning, the cap, workers and their
trials), :mod:`~agents.tuning.storage` where a study is stored and
:mod:`~agents.tuning.report` its report. Each trial trains with
:func:`agents.training.train`.
"""
