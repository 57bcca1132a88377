"""Evaluations of ``dob bench`` and ``dob evaluate`` in worker processes (``--jobs N``).

Each evaluation is deterministic given its seeds (episode ``k`` of a scenario uses seed
``seed + k``; :mod:`train.evaluation.evaluate`), so a worker computes exactly the numbers the main
process would: the pool changes where an evaluation runs, never what it computes. Results
come back to the main process, which alone writes files (``results.jsonl`` is appended
there as each evaluation finishes, and put back in suite order when all have,
:meth:`train.bench.journal.BenchJournal.rewrite`).

The workers are started with the ``spawn`` method, a fresh interpreter each: the main
process has by then loaded torch (the learned agents, for their certificates), and a
``fork`` of a process whose torch/OpenMP threads exist copies locks those threads may
hold (a worker can deadlock). ``forkserver`` would save each worker its imports, but it
exists on POSIX only and its server must itself stay free of threads; ``spawn`` behaves
alike on Linux, macOS and Windows, and its start-up (imports, agent loads) is paid once
per worker (:func:`_init_worker` and the per-worker cache of loaded agents, keyed by the
agent's spec).

Each worker runs one thread of everything: torch (``torch.set_num_threads(1)``), the
BLAS and OpenMP pools (``threadpoolctl``, and ``OMP_NUM_THREADS`` etc. for the ones
loaded later), numba and the kernel's own threads (``DOB_ENV_THREADS``), so ``N``
workers use ``N`` cores and do not oversubscribe them. A worker ignores SIGINT: Ctrl-C
(and SIGTERM, turned into :class:`KeyboardInterrupt` while the pool runs) reaches the
main process, which stops the workers and keeps every row already written.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from dob_env.errors import ConfigError

__all__ = [
    "EVALUATE_POOL_MIN_EPISODES",
    "POOL_MIN_EPISODES",
    "EvalTask",
    "auto_jobs",
    "check_jobs",
    "default_jobs",
    "run_seeds_in_workers",
    "run_tasks",
    "worker_pool",
]

#: Environment variables that size thread pools, set to 1 in each worker (for the libraries
#: it loads after its start: torch's OpenMP, MKL).
THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
    "DOB_ENV_THREADS",
)


def default_jobs() -> int:
    """The cores this process may run on (``os.process_cpu_count`` or the affinity mask)."""
    count = getattr(os, "process_cpu_count", None)  # Python >= 3.13
    if count is not None:
        n = count()
    elif hasattr(os, "sched_getaffinity"):
        n = len(os.sched_getaffinity(0))
    else:  # pragma: no cover - macOS, Windows before 3.13
        n = os.cpu_count()
    return max(1, int(n or 1))


#: Episodes (times training seeds) of ``dob bench`` from which workers pay for their
#: start-up. A spawned worker costs 1.5 s of CPU before its first episode (imports, the
#: kernel's compiled code), 3-4 s with a learned agent (torch, SB3, five seeds' loads),
#: and a worker of the bench loads every agent of the suite. ``--quick`` (4046) on the
#: 2-core machine: 116.9 s of CPU in one process, 99.2 s with two workers (theirs
#: included); 40 evaluations of two classical agents (238): 1.6x slower with two.
POOL_MIN_EPISODES = 2048
#: The same for ``dob evaluate``, whose episodes cost less than the bench's evaluations
#: (1.5-3 ms each): ``two-dof`` on 4096 test episodes took 14.3 s of CPU in one process
#: and 12.4 s with two workers; ``residual``'s five seeds on 1000 (5000 episodes) 14.0 s
#: and 22.2 s, on 320 (1600) 6.3 s and 14.3 s.
EVALUATE_POOL_MIN_EPISODES = 8192


def auto_jobs(episodes: int, minimum: int = POOL_MIN_EPISODES) -> int:
    """The default ``--jobs``: :func:`default_jobs` for at least ``minimum`` episodes
    (summed over the training seeds) to run, else 1 (all in this process)."""
    return default_jobs() if episodes >= minimum else 1


def check_jobs(jobs: Any) -> int:
    """``jobs`` as a worker count >= 1 (``None``: :func:`default_jobs`).

    Raises
    ------
    ConfigError
        Naming ``--jobs``.
    """
    if jobs is None:
        return default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError("--jobs", f"expected an integer >= 1, got {jobs!r}")
    return jobs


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
        As :func:`train.bench.run._runs` lists them.
    """

    index: int
    name: str
    label: str
    scenario: Any
    run: Any
    value: float | None


# ---------------------------------------------------------------------- in the worker
#: Per worker: the loaded seeds of each agent spec, and each scenario source.
_AGENTS: dict[str, list] = {}
_SOURCES: dict[str, Any] = {}
_TRUST = False


def _one_thread_everywhere() -> None:
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"
    with contextlib.suppress(ImportError):
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)  # the BLAS / OpenMP pools already loaded (numpy's)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _watch_parent(parent: int) -> None:
    """End this worker when the main process is gone (a ``kill -9`` leaves no orphan)."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def _init_worker(parent: int, trust: bool) -> None:
    """Worker start-up: one thread of everything, SIGINT left to the main process."""
    global _TRUST
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _TRUST = trust
    _one_thread_everywhere()
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _source(scenario, run, value):
    from dob_env.sim.randomization import load_scenario_or_distribution
    from train.bench.run import fixed_source

    key = f"{scenario}|{getattr(run, 'key', '')}|{value}"
    if key not in _SOURCES:
        src = load_scenario_or_distribution(scenario)
        _SOURCES[key] = src if value is None else fixed_source(src, run.key, value)
    return _SOURCES[key]


def _agent(name: str) -> list:
    if name not in _AGENTS:
        from agents.registry import load_agent_seeds

        _AGENTS[name] = load_agent_seeds(name, trust=_TRUST)
        _one_thread_everywhere()  # torch may have been imported by this load
    return _AGENTS[name]


def _bench_task(task: EvalTask, env_overrides: dict, families: frozenset) -> tuple[int, tuple]:
    """One evaluation of ``dob bench`` in a worker: ``(index, _evaluate_row's result)``."""
    from train.bench.run import _evaluate_row

    source = _source(task.scenario, task.run, task.value)
    out = _evaluate_row(
        task.name, _agent(task.name), task.label, task.scenario, source, task.run, task.value,
        env_overrides, families,
    )  # fmt: skip
    return task.index, out


def _episode_chunk(spec: str, source, n: int, seed: int, env_overrides, batch: int) -> list:
    """Episodes ``seed .. seed + n - 1`` of every training seed of ``spec``, in a worker."""
    from train.evaluation.evaluate import run_seeds

    return run_seeds(_agent(spec), source, n, seed, env_overrides=env_overrides, batch=batch)


# ---------------------------------------------------------------------- in the main process
@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`KeyboardInterrupt` in the main thread while the pool runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextlib.contextmanager
def worker_pool(workers: int, *, trust: bool = False) -> Iterator[Any]:
    """A ``spawn`` :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` workers.

    On any exception (a :class:`KeyboardInterrupt` from Ctrl-C or SIGTERM included) the
    pending evaluations are cancelled and the workers ended at once; the caller has
    already written every finished result.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(os.getpid(), trust),
    )
    try:
        with _sigterm_as_interrupt():
            yield pool
    except BaseException:
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            with contextlib.suppress(Exception):
                p.terminate()
        for p in processes:
            with contextlib.suppress(Exception):
                p.join(timeout=5)
        raise
    pool.shutdown(wait=True)


def run_tasks(
    tasks: Sequence[EvalTask],
    *,
    jobs: int,
    env_overrides: dict,
    families: set[str],
    trust: bool = False,
    local: Callable[[EvalTask], tuple] | None = None,
) -> Iterator[tuple[int, tuple]]:
    """Run the bench's evaluations; yield ``(index, result)`` as each finishes.

    With ``jobs == 1`` (or a single task) they run here, in order, through ``local``
    (the main process's own agents); otherwise in ``min(jobs, len(tasks))`` workers, in
    the order they finish (the caller puts them back in the suite's order).
    """
    workers = min(check_jobs(jobs), len(tasks))
    if workers <= 1:
        for task in tasks:
            yield task.index, local(task)
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    fams = frozenset(families)
    with worker_pool(workers, trust=trust) as pool:
        pending = {pool.submit(_bench_task, t, env_overrides, fams) for t in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: f.result()[0]):
                yield fut.result()


def run_seeds_in_workers(
    spec: str,
    agents: Sequence,
    source,
    episodes: int,
    seed: int,
    *,
    jobs: int,
    trust: bool = False,
    env_overrides: dict | None = None,
    batch: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> list:
    """:func:`train.evaluation.evaluate.run_seeds` of the seeds ``agents`` of ``spec``, in workers.

    One task per batch of episodes (the batches :func:`~train.evaluation.evaluate.run_seeds` itself
    runs: the same sub-env seeds, the same batch sizes, every training seed in the one
    vector env as there), each in a worker that loads ``spec`` once; the chunks are
    joined in order, so each :class:`~train.evaluation.evaluate.EpisodeBatch` is the one
    ``run_seeds`` gives. Splitting the training seeds instead would cost more than it
    gains: one vector env steps them all at once. ``progress`` is called with the
    episodes of each chunk (times the seeds) as it finishes.
    """
    from concurrent.futures import FIRST_COMPLETED, wait

    from train.evaluation.evaluate import BATCH, join_batches

    batch = BATCH if batch is None else batch
    starts = list(range(0, episodes, batch))
    workers = min(check_jobs(jobs), len(starts))
    parts: dict[int, list] = {}
    with worker_pool(workers, trust=trust) as pool:
        futures = {
            pool.submit(
                _episode_chunk, str(spec), source, min(batch, episodes - start), seed + start,
                env_overrides, batch,
            ): start
            for start in starts
        }  # fmt: skip
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                chunk = parts[futures[fut]] = fut.result()
                if len(chunk) != len(agents):
                    raise RuntimeError(f"{spec}: a worker loaded {len(chunk)} training seeds")
                if progress is not None:
                    progress(float(sum(b.episodes for b in chunk)))
    return [
        join_batches(a, seed, [parts[start][j] for start in starts]) for j, a in enumerate(agents)
    ]
