"""The benchmark: agents against each other on common seeds, cell by cell.

A **cell** is one agent (an :func:`agents.load_agent` spec) on one test uncertainty set
and one initial region, over episodes ``seed_start + i`` for ``i < episodes``. Every
agent of a cell plays the same seeds, so the episode's parameters, sensing, placement
and initial-pose draws (all from the env's seeded generator) are the same for all of
them, and outcomes can be paired (:func:`~agents.evaluation.statistics.mcnemar_exact`).

* :func:`~agents.evaluation.episodes.run_episode` plays one episode and returns its row
  (:data:`~agents.evaluation.episodes.EPISODE_FIELDS`). Only the agent's own failures are
  the episode's outcome: an exception raised in its ``predict``, or an action outside the
  env's action space, ends the episode as an ``agent_error`` with the traceback in
  ``error``. Anything else (the env's reset or step on a valid action, loading or warming
  up the agent, a worker, the store) is a :class:`~agents.evaluation.episodes.HarnessError`
  and stops the run: a harness failure is never a result.
* :func:`~agents.evaluation.runner.run_cells` warms up (compiles) each agent once, then
  runs the cells not yet stored under ``DIR/cells/`` (one CSV per cell, written when the
  cell is complete), in worker processes by chunks of episodes, with a progress bar; a
  rerun skips the stored cells, so a run stopped by an error or a signal goes on where it
  stopped.
* :func:`~agents.evaluation.statistics.summarize`,
  :func:`~agents.evaluation.statistics.pairwise_mcnemar`,
  :func:`~agents.evaluation.statistics.train_test_matrix`,
  :func:`~agents.evaluation.report.write_outputs`: the statistics, ``summary.json``,
  ``episodes.csv``, ``report.md`` and the plots.

Timing columns (``decision_ms``, ``episode_s``) are measured and vary between runs;
everything else in a row is a function of the agent, the cell and the seed.

The modules: :mod:`~agents.evaluation.episodes` (one episode, the env ids and test sets,
:class:`~agents.evaluation.episodes.HarnessError`), :mod:`~agents.evaluation.runner` (cells,
their fingerprint and store, the worker processes), :mod:`~agents.evaluation.statistics`
(summaries, McNemar with Holm–Bonferroni, the Wilson interval),
:mod:`~agents.evaluation.report` (``summary.json``, ``report.md``, the plots),
:mod:`~agents.evaluation.seed_stats` (aggregates over training seeds),
:mod:`~agents.evaluation.robustness` (sweeps of one uncertainty parameter) and
:mod:`~agents.evaluation.distributed` (the cells on a Dask cluster).
"""
