"""Start-up: ``import dob_env``, ``dob --help``, ``dob --version`` and ``dob agents``.

Usage: ``python -m benchmarks.bench_startup`` (also run by ``make bench``).

Each command runs as a fresh process, :data:`ROUNDS` times, in turns with its peer
``python -c pass`` (the interpreter's own start-up), so that the load of a shared machine
hits all of them alike. The table gives the median wall time and the median CPU time
(user + system of the child) of each, and the ratio of the wall time to the peer's; it
also lists which of torch, stable_baselines3, matplotlib and python-control each command
imported (none for the first four, by design: ``tests/test_package.py`` checks the same;
``dob evaluate`` of the classical ``two-dof`` on case2 loads python-control for its robust
metrics, never torch or SB3). Issue 15's targets: ``import dob_env`` <= 0.5 s, ``dob --help``
<= 0.5 s, ``dob agents`` <= 1.5 s; issue 23's: a classical ``dob evaluate`` <= 1 s.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import time

__all__ = ["COMMANDS", "HEAVY", "main", "run_timed"]

ROUNDS = 7
#: Modules whose import costs seconds; none of these commands may load them.
HEAVY = ("torch", "stable_baselines3", "matplotlib", "control")
_PROBE = (
    "\nimport json, sys\n"
    f"print('HEAVY=' + json.dumps([m for m in {HEAVY!r} if m in sys.modules]), file=sys.stderr)"
)


def _dob(*args: str) -> str:
    """Python code that runs ``dob args`` in-process (as the console script does)."""
    return (
        "import sys\nfrom train.cli import main\n"
        f"try:\n    main({list(args)!r})\nexcept SystemExit:\n    pass\n"
    )


#: Command -> Python code run by ``python -c``.
COMMANDS: dict[str, str] = {
    "python -c pass (peer)": "pass",
    "import dob_env": "import dob_env",
    "dob --help": _dob("--help"),
    "dob --version": _dob("--version"),
    "dob agents": _dob("agents"),
    "dob evaluate two-dof case2": _dob(
        "evaluate", "--agent", "two-dof", "--scenario", "case2", "--no-progress"
    ),
}


def run_timed(argv: list[str]) -> tuple[float, float, str]:
    """``(wall s, child CPU s, stderr)`` of one run of ``argv``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stderr


def main() -> dict[str, dict[str, float]]:
    """Time every command in turns; print the table and return the medians."""
    walls: dict[str, list[float]] = {name: [] for name in COMMANDS}
    cpus: dict[str, list[float]] = {name: [] for name in COMMANDS}
    heavy: dict[str, list[str]] = {}
    load = [os.getloadavg()[0]]
    for _ in range(ROUNDS):
        for name, code in COMMANDS.items():
            wall, cpu, err = run_timed([sys.executable, "-c", code + _PROBE])
            walls[name].append(wall)
            cpus[name].append(cpu)
            heavy[name] = json.loads(err.rsplit("HEAVY=", 1)[1].splitlines()[0])
        load.append(os.getloadavg()[0])
    med = {
        name: {"wall": statistics.median(walls[name]), "cpu": statistics.median(cpus[name])}
        for name in COMMANDS
    }
    peer = med["python -c pass (peer)"]["wall"]
    print(
        f"start-up, median of {ROUNDS} fresh processes each, in turns; load average "
        f"{min(load):.2f}-{max(load):.2f} over the run"
    )
    print(f"{'command':28s} {'wall s':>7} {'cpu s':>7} {'vs peer':>8}  heavy imports")
    for name, m in med.items():
        print(
            f"{name:28s} {m['wall']:7.3f} {m['cpu']:7.3f} {m['wall'] / peer:7.1f}x  "
            f"{', '.join(heavy[name]) or 'none'}"
        )
    return med


if __name__ == "__main__":
    main()
