"""The worker processes evaluations run in (``dob bench`` and ``dob evaluate``, ``--jobs N``).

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
agent's spec: :func:`worker_agent`).

Each worker runs one thread of everything: torch (``torch.set_num_threads(1)``), the
BLAS and OpenMP pools (``threadpoolctl``, and ``OMP_NUM_THREADS`` etc. for the ones
loaded later), numba and the kernel's own threads (``DOB_ENV_THREADS``), so ``N``
workers use ``N`` cores and do not oversubscribe them. A worker ignores SIGINT: Ctrl-C
(and SIGTERM, turned into :class:`KeyboardInterrupt` while the pool runs) reaches the
main process, which stops the workers and keeps every row already written.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from agents.registry import load_agent_seeds
from dob_env.errors import check_int

__all__ = [
    "EVALUATE_POOL_MIN_EPISODES",
    "POOL_MIN_EPISODES",
    "THREAD_VARIABLES",
    "auto_jobs",
    "check_jobs",
    "default_jobs",
    "worker_agent",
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
    return check_int("--jobs", jobs, 1)


# ---------------------------------------------------------------------- in the worker
#: Per worker: the loaded seeds of each agent spec.
_AGENTS: dict[str, list] = {}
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


def _init_worker(parent: int, trust: bool, preload: tuple[str, ...] = ()) -> None:
    """Worker start-up: one thread of everything, SIGINT left to the main process, and
    the agents ``preload`` names loaded (:func:`worker_agent`) while the main process
    loads its own; one that fails to load is left for its first task to report."""
    global _TRUST
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _TRUST = trust
    _one_thread_everywhere()
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    for spec in preload:
        with contextlib.suppress(Exception):  # an initializer that raises breaks the pool
            worker_agent(spec)


def worker_agent(name: str) -> list:
    """The seeds of agent ``name`` in this worker, loaded on its first use."""
    if name not in _AGENTS:
        _AGENTS[name] = load_agent_seeds(name, trust=_TRUST)
        _one_thread_everywhere()  # torch may have been imported by this load
    return _AGENTS[name]


# ---------------------------------------------------------------------- in the main process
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
def worker_pool(workers: int, *, trust: bool = False, preload: Sequence[str] = ()) -> Iterator[Any]:
    """A ``spawn`` :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` workers.

    The workers are started at once (each then loads the agents ``preload`` names), so
    that their start-up runs while the caller prepares the tasks. On any exception (a
    :class:`KeyboardInterrupt` from Ctrl-C or SIGTERM included) the pending evaluations
    are cancelled and the workers ended at once; the caller has already written every
    finished result. On a normal exit the workers are told to stop and left to end on
    their own (their interpreters' clean-up overlaps the caller's next work; the
    interpreter joins them before it exits).
    """
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(os.getpid(), trust, tuple(str(p) for p in preload)),
    )
    for _ in range(workers):  # start them now, not at the first submit
        pool.submit(int)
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
    pool.shutdown(wait=False)
