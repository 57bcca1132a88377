"""The evaluations of ``dob bench`` in worker processes (``--jobs N``).

Each evaluation (:func:`train.bench.row.evaluate_row`) is deterministic given its seeds,
so a worker (:mod:`train.evaluation.workers`: ``spawn``, one thread of everything)
computes exactly the numbers the main process would: the pool changes where an evaluation
runs, never what it computes. Results come back to the main process, which alone writes
files (``results.jsonl`` is appended there as each evaluation finishes, and put back in
suite order when all have, :meth:`train.bench.journal.BenchJournal.rewrite`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass
from typing import Any

from dob_env.sim.randomization import load_scenario_or_distribution
from train.bench.row import evaluate_row, fixed_source
from train.evaluation.workers import auto_jobs, check_jobs, worker_agent, worker_pool

__all__ = ["EvalTask", "auto_jobs", "run_tasks"]


@dataclass(frozen=True)
class EvalTask:
    """One evaluation of the suite: agent ``name`` on the scenario or sweep point ``label``.

    Attributes
    ----------
    index : int
        Its place in the suite's order.
    name : str
        The agent's spec, as :func:`agents.registry.load_agent_seeds` reads it.
    label, scenario, run, value
        As :func:`train.bench.config.suite_runs` lists them.
    cost : float
        Its expected work, in episode-seconds (episodes x training seeds x the longest
        episode): the workers take the costliest first (:func:`run_tasks`).
    """

    index: int
    name: str
    label: str
    scenario: Any
    run: Any
    value: float | None
    cost: float = 0.0


# ---------------------------------------------------------------------- in the worker
#: Per worker: each scenario source.
_SOURCES: dict[str, Any] = {}


def _source(scenario, run, value):
    key = f"{scenario}|{getattr(run, 'key', '')}|{value}"
    if key not in _SOURCES:
        src = load_scenario_or_distribution(scenario)
        _SOURCES[key] = src if value is None else fixed_source(src, run.key, value)
    return _SOURCES[key]


def _bench_task(task: EvalTask, env_overrides: dict, families: frozenset) -> tuple[int, tuple]:
    """One evaluation of ``dob bench`` in a worker: ``(index, evaluate_row's result)``."""
    source = _source(task.scenario, task.run, task.value)
    out = evaluate_row(
        task.name, worker_agent(task.name), task.label, task.scenario, source, task.run, task.value,
        env_overrides, families,
    )  # fmt: skip
    return task.index, out


# ---------------------------------------------------------------------- in the main process
def run_tasks(
    tasks: Sequence[EvalTask],
    *,
    jobs: int,
    env_overrides: dict,
    families: set[str],
    trust: bool = False,
    local: Callable[[EvalTask], tuple] | None = None,
    pool: Any = None,
) -> Iterator[tuple[int, tuple]]:
    """Run the bench's evaluations; yield ``(index, result)`` as each finishes.

    With ``jobs == 1`` (or a single task) they run here, in order, through ``local``
    (the main process's own agents); otherwise in ``min(jobs, len(tasks))`` workers, in
    the order they finish (the caller puts them back in the suite's order). The workers
    are handed the tasks costliest first (the longest-processing-time rule: the suite's
    order ends with its largest evaluations, the families, which left one worker idle
    while the other ran the last of them); ties keep the suite's order. ``pool``: workers
    already started (:func:`~train.evaluation.workers.worker_pool`), used for any number
    of tasks instead of ``jobs``.
    """
    workers = min(check_jobs(jobs), len(tasks))
    if pool is None and workers <= 1:
        for task in tasks:
            yield task.index, local(task)
        return
    own = contextlib.nullcontext(pool) if pool is not None else worker_pool(workers, trust=trust)
    with own as executor:
        fams = frozenset(families)
        queue = sorted(tasks, key=lambda t: (-t.cost, t.index))
        pending = {executor.submit(_bench_task, t, env_overrides, fams) for t in queue}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: f.result()[0]):
                yield fut.result()
