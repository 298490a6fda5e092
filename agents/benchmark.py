"""The benchmark: agents against each other on common seeds, cell by cell.

A **cell** is one agent (an :func:`agents.load_agent` spec) on one test uncertainty set
and one initial region, over episodes ``seed_start + i`` for ``i < episodes``. Every
agent of a cell plays the same seeds, so the episode's parameters, sensing, placement
and initial-pose draws (all from the env's seeded generator) are the same for all of
them, and outcomes can be paired (:func:`mcnemar_exact`).

* :func:`run_episode` plays one episode and returns its row (:data:`EPISODE_FIELDS`).
  Only the agent's own failures are the episode's outcome: an exception raised in its
  ``predict``, or an action outside the env's action space, ends the episode as an
  ``agent_error`` with the traceback in ``error``. Anything else (the env's reset or
  step on a valid action, loading or warming up the agent, a worker, the store) is a
  :class:`HarnessError` and stops the run: a harness failure is never a result.
* :func:`run_cells` warms up (compiles) each agent once, then runs the cells not yet
  stored under ``DIR/cells/`` (one CSV per cell, written when the cell is complete), in
  worker processes by chunks of episodes, with a progress bar; a rerun skips the stored
  cells, so a run stopped by an error or a signal goes on where it stopped.
* :func:`summarize`, :func:`pairwise_mcnemar`, :func:`train_test_matrix`,
  :func:`write_outputs`: the statistics, ``summary.json``, ``episodes.csv``,
  ``report.md`` and the plots.

Timing columns (``decision_ms``, ``episode_s``) are measured and vary between runs;
everything else in a row is a function of the agent, the cell and the seed.
"""

from __future__ import annotations

from agents.evaluation.episodes import (  # noqa: F401
    _INT_FIELDS,
    _STR_FIELDS,
    DEFAULT_ENV_ID,
    ENV_IDS,
    EPISODE_FIELDS,
    OUTCOMES,
    PYMUNK_SUFFIX,
    TEST_SET_NAMES,
    TIMING_FIELDS,
    HarnessError,
    _check_names,
    _in_space,
    _reraise_interrupt,
    _traceback,
    check_inits,
    check_test_sets,
    make_env,
    run_episode,
    split_test_set,
)
from agents.evaluation.report import (  # noqa: F401
    _fmt,
    _plot_final_errors,
    _plot_matrices,
    _plot_rates,
    cell_table,
    report_lines,
    write_outputs,
)
from agents.evaluation.runner import (  # noqa: F401
    _ENV_SOURCES,
    _PLANNER_SOURCES,
    _ROOT,
    _WORKER_AGENTS,
    _WORKER_ENVS,
    _WORKER_THREADS,
    Cell,
    _cell_name,
    _csv_row,
    _hash_paths,
    _worker_init,
    agent_fingerprint,
    chunk_seeds,
    make_cells,
    prepare,
    read_cell,
    run_cells,
    run_cells_for_script,
    run_chunk,
    share_cores,
    stored_rows,
    threads_per_worker,
    warm_up,
    warm_up_agents,
    write_rows,
)
from agents.evaluation.statistics import (  # noqa: F401
    _agent_order,
    _mean,
    _median,
    _stats,
    check_agents_load,
    errored_cell,
    holm,
    mcnemar_exact,
    pairwise_mcnemar,
    seed_spread,
    spread,
    summarize,
    train_test_matrix,
)
