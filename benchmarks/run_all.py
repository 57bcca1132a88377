"""Run every ``benchmarks/bench_*.py`` module's ``main()`` in turn (``make bench``).

Usage: ``python -m benchmarks.run_all [name ...]`` where a name filters modules by substring.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

import benchmarks

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run the selected benchmark modules; return 1 if any of them failed."""
    wanted = sys.argv[1:] if argv is None else argv
    names = sorted(
        m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_")
    )
    if wanted:
        names = [n for n in names if any(w in n for w in wanted)]
    failed = []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        saved, sys.argv = sys.argv, [f"benchmarks.{name}"]  # each parses its own (none)
        try:
            importlib.import_module(f"benchmarks.{name}").main()
        except Exception as exc:  # report and go on with the other benchmarks
            print(f"{name} failed: {type(exc).__name__}: {exc}", flush=True)
            failed.append(name)
        finally:
            sys.argv = saved
        print(f"--- {name}: {time.perf_counter() - t0:.1f} s", flush=True)
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
